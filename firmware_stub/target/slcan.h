/*
 * slcan.h: the SLCAN (Lawicel) line protocol of a USB-serial CAN adapter, as the unit's end of a serial
 * link: the commands python-can's `slcan` interface and the can-utils' slcand send (open O, listen L,
 * close C, bitrate S0-S8 / sBTR, version V / v, serial N, flags F, timestamps Z, filters M / m / W / X),
 * frames t / T / r / R in, and the lines of frames out.
 *
 * Pure: bytes in, replies and frames out; the board shell (main.c) moves them. A malformed line
 * (a bad command, a bad hex digit, a bad length, an id out of range, a line over SLCAN_LINE_MAX, a frame
 * while closed) is answered with BEL (0x07) and reported as SLCAN_ERROR; nothing is lost but that line.
 */
#ifndef HC_SLCAN_H
#define HC_SLCAN_H

#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

#define SLCAN_LINE_MAX  30u /* 'T' + 8 id + 1 DLC + 16 data = 26 characters, then room */
#define SLCAN_REPLY_MAX 32u

typedef struct {
    char line[SLCAN_LINE_MAX];
    uint8_t len;
    bool overlong; /* the line outgrew line[]: the rest is dropped up to its CR */
    bool open;
    bool listen_only;
    bool timestamps;
} slcan_t;

typedef struct {
    uint32_t id;
    bool extended;
    bool remote;
    uint8_t len;
    uint8_t data[8];
} slcan_frame_t;

typedef enum {
    SLCAN_NONE = 0,  /* the byte went into the line */
    SLCAN_REPLY = 1, /* a command: send `reply` */
    SLCAN_FRAME = 2, /* a frame: hand `frame` on, send `reply` (its acknowledgement) */
    SLCAN_ERROR = 3, /* a malformed or refused line: send `reply` (BEL) and count it */
} slcan_event_t;

void slcan_init(slcan_t *s);
/* One byte from the link. `reply` gets a NUL-terminated answer (SLCAN_REPLY_MAX). */
slcan_event_t slcan_feed(slcan_t *s, uint8_t byte, slcan_frame_t *frame, char reply[SLCAN_REPLY_MAX]);
/* The line of a frame to send ("tIIILDD..\r"); returns its length (at most SLCAN_REPLY_MAX - 1). */
size_t slcan_format(const slcan_frame_t *frame, char out[SLCAN_REPLY_MAX]);

#endif
