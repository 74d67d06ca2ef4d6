/*
 * can_raw.c: a raw SocketCAN socket bound to one interface (can_raw.h).
 */
#define _GNU_SOURCE
#include "can_raw.h"

#include <errno.h>
#include <net/if.h>
#include <stdio.h>
#include <string.h>
#include <sys/ioctl.h>
#include <unistd.h>

#include <linux/can.h>

int can_raw_open(const char *who, const char *channel)
{
    struct ifreq ifr;
    memset(&ifr, 0, sizeof ifr);
    if (strlen(channel) >= sizeof ifr.ifr_name) {
        fprintf(stderr, "%s: %s: an interface name is at most %zu characters\n", who, channel,
                sizeof ifr.ifr_name - 1u);
        return -1;
    }
    const int fd = socket(PF_CAN, SOCK_RAW, CAN_RAW);
    if (fd < 0) {
        fprintf(stderr, "%s: socket(PF_CAN): %s\n", who, strerror(errno));
        return -1;
    }
    memcpy(ifr.ifr_name, channel, strlen(channel) + 1u);
    if (ioctl(fd, SIOCGIFINDEX, &ifr) < 0) {
        fprintf(stderr, "%s: %s: %s\n", who, channel, strerror(errno));
        close(fd);
        return -1;
    }
    struct sockaddr_can addr;
    memset(&addr, 0, sizeof addr);
    addr.can_family = AF_CAN;
    addr.can_ifindex = ifr.ifr_ifindex;
    if (bind(fd, (struct sockaddr *)&addr, sizeof addr) < 0) {
        fprintf(stderr, "%s: bind %s: %s\n", who, channel, strerror(errno));
        close(fd);
        return -1;
    }
    return fd;
}

int can_raw_option(int fd, const char *who, const char *what, int level, int name, const void *value, socklen_t len)
{
    if (setsockopt(fd, level, name, value, len) < 0) {
        fprintf(stderr, "%s: setsockopt(%s): %s\n", who, what, strerror(errno));
        close(fd);
        return -1;
    }
    return 0;
}
