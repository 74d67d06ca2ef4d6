/*
 * hcx.h: the bench's native per-sample exchange on a SocketCAN raw socket.
 *
 * The bench hands over the precomputed INTEG_COUNTS payloads of a block of samples and an open,
 * bound CAN_RAW socket (python-can's own); this sends them and records every frame both ways
 * (the trace and the judge read the record afterwards, in bulk). Two pacings:
 *
 *   lockstep  (window > 0): at most `window` samples without their reply in flight; a sample's
 *             reply is complete with its ATTITUDE_TILT (SEQUENCE_ECHO_LOW = k mod 128); a sample
 *             whose reply does not come within reply_timeout_ns counts as missing.
 *   realtime  (window == 0): sample k goes at the absolute deadline t0_ns + (k - k0) period_ns
 *             (CLOCK_MONOTONIC), receiving in between; a send more than half a period late counts.
 *             Returns right after the last send (its reply comes with the next block's first wait).
 *
 * Times: t_s of a record is epoch seconds (CLOCK_REALTIME just before a send; the kernel's receive
 * stamp, SO_TIMESTAMPNS, for a frame received), as python-can stamps them.
 */
#ifndef HCX_H
#define HCX_H

#include <stddef.h>
#include <stdint.h>

#define HCX_NO_SAMPLE UINT32_MAX

typedef struct {
    double t_s;      /* epoch seconds */
    uint32_t can_id; /* Linux can_id, CAN_EFF_FLAG / CAN_RTR_FLAG / CAN_ERR_FLAG kept */
    uint32_t k;      /* the sample a sent INTEG_COUNTS frame carries; HCX_NO_SAMPLE otherwise */
    uint8_t rx;      /* 1: received, 0: sent */
    uint8_t dlc;
    uint8_t data[8];
    uint8_t pad[6];
} hcx_frame_t;

typedef struct {
    int fd;                   /* bound CAN_RAW socket */
    uint32_t sample_id;       /* INTEG_COUNTS */
    uint32_t reply_id;        /* ATTITUDE_TILT */
    uint32_t window;          /* lockstep: samples in flight (>= 1); 0: realtime */
    uint32_t max_missing;     /* lockstep: stop after this many consecutive samples without a reply */
    int64_t reply_timeout_ns; /* lockstep: per sample */
    int64_t period_ns;        /* realtime */
    int64_t t0_ns;            /* realtime: deadline of sample k0, CLOCK_MONOTONIC */
} hcx_params_t;

typedef struct {
    uint32_t sent;        /* samples sent */
    uint32_t answered;    /* samples whose reply completed */
    uint32_t missing;     /* lockstep: samples given up */
    uint32_t late;        /* realtime: sends more than half a period late */
    uint32_t rx_overflow; /* the socket's dropped frames since it was opened, as of the block's last (SO_RXQ_OVFL) */
    uint32_t rx_overflow_first; /* the same, as the block's first frame received carried it (0: none) */
    int32_t error;              /* errno of the system call that failed, ENOSPC if out ran short; 0 */
    uint32_t stopped;           /* lockstep: max_missing consecutive samples unanswered */
} hcx_result_t;

size_t hcx_frame_size(void);

/* Samples k0 .. k0 + n - 1 (payload n x 8). Returns the records written to out (at most out_max). */
size_t hcx_exchange(const hcx_params_t *p, uint32_t k0, uint32_t n, const uint8_t *payload, hcx_frame_t *out,
                    size_t out_max, hcx_result_t *r);

/* hcx_trace.c: the trace lines of records f[0..n) (standard 8-byte data frames only) as python-can's writers print
 * them: candump log "(S.ffffff) CHANNEL III#HHHHHHHHHHHHHHHH R|T" (log), or Vector ASC
 * " S.ffffff CH  III<15> Rx|Tx   d 8 HH HH HH HH HH HH HH HH" with times less started_s (asc).
 * Times print as the microsecond llrint(t 1e6) says (the records are on the microsecond grid).
 * Returns the bytes written to out, or 0 if cap is too small (a line is at most HCX_LINE_MAX). */
#define HCX_LINE_MAX 128u
size_t hcx_format_log(const hcx_frame_t *f, size_t n, const char *channel, char *out, size_t cap);
size_t hcx_format_asc(const hcx_frame_t *f, size_t n, double started_s, unsigned channel, char *out, size_t cap);

/* hcx_bits.c: the bits frame f takes on the wire (ISO 11898-1 classic frame: SOF to CRC stuffed, then 13 tail
 * bits); the sum over f[0..n), error frames counting none, each frame's into out[i] unless out is NULL. */
uint16_t hcx_wire_bits(const hcx_frame_t *f);
uint64_t hcx_block_bits(const hcx_frame_t *f, size_t n, uint16_t *out);

#endif /* HCX_H */
