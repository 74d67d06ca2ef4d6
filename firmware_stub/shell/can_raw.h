/*
 * can_raw.h: a raw SocketCAN socket bound to one interface: the set-up the unit's shell (main.c) and the
 * bench's raw exchange (bench/native/hcx_raw.c) share.
 */
#ifndef CAN_RAW_H
#define CAN_RAW_H

#include <sys/socket.h>

/* A CAN_RAW socket bound to CHANNEL (e.g. vcan0), or -1 with the reason on stderr after WHO: a name too
 * long for an interface is refused, not cut. */
int can_raw_open(const char *who, const char *channel);

/* setsockopt, or -1 with the reason on stderr (WHO: WHAT: ...); the socket is then closed. */
int can_raw_option(int fd, const char *who, const char *what, int level, int name, const void *value, socklen_t len);

#endif
