/*
 * main.c: the SocketCAN shell around the pure core (hc_core.h).
 *
 * usage: hc_unit [CHANNEL]      (default vcan0)
 *
 * Reads every frame on CHANNEL, hands it to the core with the monotonic time,
 * writes the core's replies, polls the core for its periodic frames, and runs
 * until SIGINT or SIGTERM. All policy is in the core; this file only moves
 * frames and checks every system call.
 */
#define _GNU_SOURCE
#include <errno.h>
#include <poll.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/prctl.h>
#include <sys/socket.h>
#include <sys/uio.h>
#include <time.h>
#include <unistd.h>

#include <linux/can.h>
#include <linux/can/raw.h>

#include "can_raw.h"
#include "hc_core.h"

static volatile sig_atomic_t g_running = 1;

static void on_signal(int sig)
{
    (void)sig;
    g_running = 0;
}

static hc_us_t monotonic_us(void)
{
    struct timespec ts;
    if (clock_gettime(CLOCK_MONOTONIC, &ts) != 0) {
        perror("clock_gettime");
        exit(1);
    }
    return (hc_us_t)ts.tv_sec * 1000000 + (hc_us_t)(ts.tv_nsec / 1000);
}

static int open_can(const char *channel)
{
    const int fd = can_raw_open("hc_unit", channel);
    if (fd < 0) {
        return -1;
    }
    /* Not the frames of our own transmit ids (0x2xx, 0x3xx: another unit's, or a replay of ours), which
     * the core would only count as unknown; every other id, extended frames included, still comes in. */
    const struct can_filter mine[2] = {
        {.can_id = 0x200u | CAN_INV_FILTER, .can_mask = 0x700u | CAN_EFF_FLAG | CAN_RTR_FLAG},
        {.can_id = 0x300u | CAN_INV_FILTER, .can_mask = 0x700u | CAN_EFF_FLAG | CAN_RTR_FLAG},
    };
    const int join = 1;
    const int on = 1; /* the kernel tells, with each frame, how many the socket's queue has dropped */
    if (can_raw_option(fd, "hc_unit", "CAN_RAW_FILTER", SOL_CAN_RAW, CAN_RAW_FILTER, mine, sizeof mine) < 0 ||
        can_raw_option(fd, "hc_unit", "CAN_RAW_JOIN_FILTERS", SOL_CAN_RAW, CAN_RAW_JOIN_FILTERS, &join, sizeof join) <
            0 ||
        can_raw_option(fd, "hc_unit", "SO_RXQ_OVFL", SOL_SOCKET, SO_RXQ_OVFL, &on, sizeof on) < 0) {
        return -1;
    }
    return fd;
}

/* One frame, and what the kernel says its queue dropped since the last (SO_RXQ_OVFL), told to the core. */
static ssize_t read_frame(int fd, struct can_frame *f, hc_state_t *hc)
{
    static uint32_t dropped_before = 0;
    struct iovec iov = {.iov_base = f, .iov_len = sizeof *f};
    char control[CMSG_SPACE(sizeof(uint32_t))];
    struct msghdr msg;
    memset(&msg, 0, sizeof msg);
    msg.msg_iov = &iov;
    msg.msg_iovlen = 1;
    msg.msg_control = control;
    msg.msg_controllen = sizeof control;
    const ssize_t r = recvmsg(fd, &msg, 0);
    for (struct cmsghdr *c = CMSG_FIRSTHDR(&msg); r >= 0 && c != NULL; c = CMSG_NXTHDR(&msg, c)) {
        if (c->cmsg_level == SOL_SOCKET && c->cmsg_type == SO_RXQ_OVFL) {
            uint32_t dropped;
            memcpy(&dropped, CMSG_DATA(c), sizeof dropped);
            hc_note_rx_dropped(hc, dropped - dropped_before);
            dropped_before = dropped;
        }
    }
    return r;
}

static unsigned long g_write_errors = 0;

static void send_frames(int fd, const hc_frame_t *tx, size_t n)
{
    for (size_t i = 0; i < n; i++) {
        struct can_frame f;
        memset(&f, 0, sizeof f);
        f.can_id = tx[i].id;
        f.len = tx[i].len;
        memcpy(f.data, tx[i].data, tx[i].len);
        const ssize_t w = write(fd, &f, sizeof f);
        if (w != (ssize_t)sizeof f) {
            if (g_write_errors++ == 0) {
                perror("write");
            }
        }
    }
}

int main(int argc, char **argv)
{
    const char *channel = (argc > 1) ? argv[1] : "vcan0";
    if (argc > 2 || (argc == 2 && (strcmp(argv[1], "-h") == 0 || strcmp(argv[1], "--help") == 0))) {
        fprintf(stderr, "usage: %s [CHANNEL]   (default vcan0)\n", argv[0]);
        return (argc > 2) ? 2 : 0;
    }

    /* End with the process that started us (the bench), never run on answering alone. */
    if (prctl(PR_SET_PDEATHSIG, SIGTERM) != 0) {
        perror("prctl");
        return 1;
    }
    if (getppid() == 1) { /* the parent died before the prctl */
        return 1;
    }

    struct sigaction sa;
    memset(&sa, 0, sizeof sa);
    sa.sa_handler = on_signal;
    if (sigaction(SIGINT, &sa, NULL) != 0 || sigaction(SIGTERM, &sa, NULL) != 0) {
        perror("sigaction");
        return 1;
    }

    const int fd = open_can(channel);
    if (fd < 0) {
        return 1;
    }

    static hc_state_storage_t storage; /* the core's state, opaque here */
    hc_state_t *const hc = (hc_state_t *)(void *)&storage;
    hc_init(hc, monotonic_us());
    hc_frame_t tx[HC_TX_MAX];
    fprintf(stderr, "hc_unit: listening on %s\n", channel);

    while (g_running) {
        struct pollfd pfd = {.fd = fd, .events = POLLIN, .revents = 0};
        const int pr = poll(&pfd, 1, 10);
        if (pr < 0 && errno != EINTR) {
            perror("poll");
            break;
        }
        if (pr > 0 && (pfd.revents & POLLIN)) {
            struct can_frame f;
            const ssize_t r = read_frame(fd, &f, hc);
            if (r < 0) {
                if (errno != EINTR && errno != EAGAIN) {
                    perror("recvmsg");
                    break;
                }
            } else if (r == (ssize_t)sizeof f && (f.can_id & (CAN_ERR_FLAG | CAN_RTR_FLAG))) {
                hc_note_remote_frame(hc);
            } else if (r == (ssize_t)sizeof f) {
                const uint32_t id = f.can_id & ((f.can_id & CAN_EFF_FLAG) ? CAN_EFF_MASK : CAN_SFF_MASK);
                const uint32_t key = (f.can_id & CAN_EFF_FLAG) ? (id | HC_ID_EXTENDED) : id;
                const size_t n = hc_handle_frame(hc, monotonic_us(), key, f.data, f.len, tx, HC_TX_MAX);
                send_frames(fd, tx, n);
            }
        }
        send_frames(fd, tx, hc_poll(hc, monotonic_us(), tx, HC_TX_MAX));
    }

    fprintf(stderr, "hc_unit: stopped; write errors %lu; counters:", g_write_errors);
    for (uint8_t id = 0; id < HC_CNT_COUNT; id++) {
        fprintf(stderr, " %s %u", hc_counter_name(id), hc_counter(hc, id));
    }
    fprintf(stderr, "\n");
    if (close(fd) != 0) {
        perror("close");
        return 1;
    }
    return 0;
}
