/*
 * hcx.c: the bench's native per-sample exchange (hcx.h). Only moves and records frames: what they
 * mean is for the bench's Python side, which decodes the record with the DBC.
 */
#define _GNU_SOURCE
#include "hcx.h"

#include <errno.h>
#include <math.h>
#include <poll.h>
#include <pthread.h>
#include <sched.h>
#include <string.h>
#include <sys/socket.h>
#include <sys/uio.h>
#include <time.h>
#include <unistd.h>

#include <linux/can.h>

size_t hcx_frame_size(void)
{
    return sizeof(hcx_frame_t);
}

static int64_t mono_ns(void)
{
    struct timespec ts;
    (void)clock_gettime(CLOCK_MONOTONIC, &ts);
    return (int64_t)ts.tv_sec * 1000000000 + (int64_t)ts.tv_nsec;
}

static double epoch_s(void)
{
    struct timespec ts;
    (void)clock_gettime(CLOCK_REALTIME, &ts);
    return (double)ts.tv_sec + (double)ts.tv_nsec * 1e-9;
}

typedef struct {
    const hcx_params_t *p;
    hcx_frame_t *out;
    size_t n, max;
    hcx_result_t *r;
    int rx_seen;
} rec_t;

static hcx_frame_t *next_record(rec_t *c)
{
    if (c->n >= c->max) {
        c->r->error = ENOSPC;
        return NULL;
    }
    hcx_frame_t *f = &c->out[c->n++];
    memset(f, 0, sizeof *f);
    return f;
}

/* Send one sample; retries while the interface queue is full (ENOBUFS) for up to 100 ms. */
static int send_sample(rec_t *c, uint32_t k, const uint8_t *payload)
{
    struct can_frame fr;
    memset(&fr, 0, sizeof fr);
    fr.can_id = c->p->sample_id;
    fr.can_dlc = 8;
    memcpy(fr.data, payload, 8);
    hcx_frame_t *f = next_record(c);
    if (f == NULL) {
        return -1;
    }
    f->can_id = fr.can_id;
    f->k = k;
    f->dlc = 8;
    memcpy(f->data, payload, 8);
    const int64_t give_up = mono_ns() + 100000000;
    for (;;) {
        f->t_s = epoch_s();
        const ssize_t w = write(c->p->fd, &fr, sizeof fr);
        if (w == (ssize_t)sizeof fr) {
            c->r->sent++;
            return 0;
        }
        if (w < 0 && (errno == ENOBUFS || errno == EAGAIN) && mono_ns() < give_up) {
            /* the interface's queue is full (a real bus drains it a frame at a time); POLLOUT does not
             * say when it has room, so wait a little and try again */
            const struct timespec pause = {0, 200000};
            (void)nanosleep(&pause, NULL);
            continue;
        }
        c->r->error = w < 0 ? errno : EIO;
        c->n--; /* not sent: no record */
        return -1;
    }
}

/* Take every frame waiting (none blocks). Returns how many, -1 on error; *echo gets the newest
 * reply's SEQUENCE_ECHO_LOW (-1 if none came). */
static int receive_waiting(rec_t *c, int *echo)
{
    int got = 0;
    for (;;) {
        struct can_frame fr;
        char ctrl[CMSG_SPACE(sizeof(struct timespec)) + CMSG_SPACE(sizeof(uint32_t))];
        struct iovec iov = {&fr, sizeof fr};
        struct msghdr mh;
        memset(&mh, 0, sizeof mh);
        mh.msg_iov = &iov;
        mh.msg_iovlen = 1;
        mh.msg_control = ctrl;
        mh.msg_controllen = sizeof ctrl;
        const ssize_t rd = recvmsg(c->p->fd, &mh, MSG_DONTWAIT);
        if (rd < 0) {
            if (errno == EAGAIN || errno == EWOULDBLOCK) {
                return got;
            }
            if (errno == EINTR) {
                continue;
            }
            c->r->error = errno;
            return -1;
        }
        if (rd != (ssize_t)sizeof fr) {
            continue; /* a CAN FD frame on a classic socket cannot come; anything short is not a frame */
        }
        hcx_frame_t *f = next_record(c);
        if (f == NULL) {
            return -1;
        }
        int stamped = 0;
        uint32_t carried = 0u;
        for (struct cmsghdr *cm = CMSG_FIRSTHDR(&mh); cm != NULL; cm = CMSG_NXTHDR(&mh, cm)) {
            if (cm->cmsg_level == SOL_SOCKET && cm->cmsg_type == SO_TIMESTAMPNS) {
                struct timespec ts;
                memcpy(&ts, CMSG_DATA(cm), sizeof ts);
                f->t_s = (double)ts.tv_sec + (double)ts.tv_nsec * 1e-9;
                stamped = 1;
            } else if (cm->cmsg_level == SOL_SOCKET && cm->cmsg_type == SO_RXQ_OVFL) {
                /* the kernel's count of frames this socket dropped since it was opened, as it stood when
                 * this frame was queued (no cmsg before the first drop) */
                uint32_t dropped;
                memcpy(&dropped, CMSG_DATA(cm), sizeof dropped);
                if (dropped > c->r->rx_overflow) {
                    c->r->rx_overflow = dropped;
                }
                carried = dropped;
            }
        }
        if (!c->rx_seen) { /* what the block's first frame carried: the drops before the block */
            c->r->rx_overflow_first = carried;
            c->rx_seen = 1;
        }
        if (!stamped) {
            f->t_s = epoch_s();
        }
        f->can_id = fr.can_id;
        f->k = HCX_NO_SAMPLE;
        f->rx = 1;
        f->dlc = fr.can_dlc > 8 ? 8 : fr.can_dlc;
        memcpy(f->data, fr.data, 8);
        if (fr.can_id == c->p->reply_id && fr.can_dlc == 8) {
            *echo = fr.data[7] >> 1;
        }
        got++;
    }
}

/* Wait up to timeout_ns for the socket to be readable; 0 if nothing came, -1 on error. */
static int wait_readable(rec_t *c, int64_t timeout_ns)
{
    struct pollfd pfd = {c->p->fd, POLLIN, 0};
    struct timespec ts = {(time_t)(timeout_ns / 1000000000), (long)(timeout_ns % 1000000000)};
    const int rc = ppoll(&pfd, 1, &ts, NULL);
    if (rc < 0 && errno != EINTR) {
        c->r->error = errno;
        return -1;
    }
    return rc > 0 ? 1 : 0;
}

/* The bench's own time awake: the monotonic clock less every step between two readings that took more than
 * HCX_STALL_NS longer than the wait asked for (the bench, or the machine it runs in, was not scheduled). A
 * reply is waited for in this time, so a stall of the bench is never a reply the unit missed. */
#define HCX_STALL_NS 100000000
typedef struct {
    int64_t last, awake, asked;
} awake_t;

static int64_t awake_now(awake_t *a)
{
    const int64_t now = mono_ns();
    int64_t step = now - a->last;
    if (step > a->asked + HCX_STALL_NS) {
        step = a->asked;
    }
    a->awake += step;
    a->last = now;
    a->asked = 0;
    return a->awake;
}

static size_t lockstep(rec_t *c, uint32_t k0, uint32_t n, const uint8_t *payload)
{
    const hcx_params_t *p = c->p;
    awake_t clock = {mono_ns(), 0, 0};
    int64_t sent_ns[256];
    const uint32_t window = p->window > 128u ? 128u : p->window; /* 7 bits of echo tell 128 apart */
    uint32_t next = 0u, oldest = 0u, run_missing = 0u;
    while (oldest < n) {
        while (next < n && next - oldest < window) {
            if (send_sample(c, k0 + next, payload + 8u * next) != 0) {
                return c->n;
            }
            sent_ns[next % 256u] = awake_now(&clock);
            next++;
        }
        int echo = -1;
        if (receive_waiting(c, &echo) < 0) {
            return c->n;
        }
        if (echo >= 0) {
            /* the reply completes the first in-flight sample with that echo; older ones went unanswered */
            for (uint32_t j = oldest; j < next; j++) {
                if (((k0 + j) & 0x7Fu) == (uint32_t)echo) {
                    c->r->missing += j - oldest;
                    c->r->answered++;
                    oldest = j + 1u;
                    run_missing = 0u;
                    break;
                }
            }
            continue;
        }
        const int64_t left = sent_ns[oldest % 256u] + p->reply_timeout_ns - awake_now(&clock);
        if (left <= 0) {
            c->r->missing++;
            oldest++;
            if (++run_missing >= p->max_missing) {
                c->r->stopped = 1u;
                return c->n;
            }
            continue;
        }
        clock.asked = left;
        if (wait_readable(c, left) < 0) {
            return c->n;
        }
    }
    return c->n;
}

/* Keeps the calling thread on the CPU it runs on from its first block on. A frame written on SocketCAN reaches
 * the other sockets of the host through the backlog of the CPU that wrote it (netif_rx): a sender that moves
 * from one CPU to another while the first one's backlog waits (its softirq deferred to ksoftirqd on a busy or
 * descheduled CPU) has its next frame delivered before the one still waiting. Measured in the VM on a loaded
 * host: sample 10504 reached the unit before 10503. On one CPU the frames keep their order. */
static void stay_on_this_cpu(void)
{
    static _Thread_local int pinned;
    if (pinned) {
        return;
    }
    pinned = 1;
    const int cpu = sched_getcpu();
    if (cpu < 0) {
        return;
    }
    cpu_set_t one;
    CPU_ZERO(&one);
    CPU_SET((size_t)cpu, &one);
    (void)pthread_setaffinity_np(pthread_self(), sizeof one, &one);
}

/* Receives until each deadline, sends on it; returns just after the last send, so that the caller has a
 * whole period to call again for the next block (whose first wait takes the replies to this one's last). */
static size_t realtime_paced(rec_t *c, uint32_t k0, uint32_t n, const uint8_t *payload);

/* At real-time priority (SCHED_FIFO) where the process may have it (root, CAP_SYS_NICE), as before after. */
static size_t realtime(rec_t *c, uint32_t k0, uint32_t n, const uint8_t *payload)
{
    int policy;
    struct sched_param before;
    const struct sched_param rt = {.sched_priority = 20};
    const int raised = pthread_getschedparam(pthread_self(), &policy, &before) == 0 &&
                       pthread_setschedparam(pthread_self(), SCHED_FIFO, &rt) == 0;
    const size_t got = realtime_paced(c, k0, n, payload);
    if (raised) {
        (void)pthread_setschedparam(pthread_self(), policy, &before);
    }
    return got;
}

static size_t realtime_paced(rec_t *c, uint32_t k0, uint32_t n, const uint8_t *payload)
{
    const hcx_params_t *p = c->p;
    const int64_t early_ns = 300000; /* stop receiving this long before a deadline, then sleep to it */
    const int64_t spin_ns = 200000;
    for (uint32_t i = 0u; i < n; i++) {
        const int64_t deadline = p->t0_ns + (int64_t)i * p->period_ns;
        int echo = -1;
        for (;;) {
            if (receive_waiting(c, &echo) < 0) {
                return c->n;
            }
            const int64_t left = deadline - early_ns - mono_ns();
            if (left <= 0) {
                break;
            }
            if (wait_readable(c, left) < 0) {
                return c->n;
            }
        }
        /* sleep to just before the deadline, then spin to it: a sleeping CPU may wake late */
        const int64_t wake = deadline - spin_ns;
        struct timespec ts = {(time_t)(wake / 1000000000), (long)(wake % 1000000000)};
        while (clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &ts, NULL) == EINTR) {
        }
        while (mono_ns() < deadline) {
        }
        if (mono_ns() - deadline > p->period_ns / 2) {
            c->r->late++;
        }
        if (send_sample(c, k0 + i, payload + 8u * i) != 0) {
            return c->n;
        }
    }
    return c->n;
}

size_t hcx_exchange(const hcx_params_t *p, uint32_t k0, uint32_t n, const uint8_t *payload, hcx_frame_t *out,
                    size_t out_max, hcx_result_t *r)
{
    memset(r, 0, sizeof *r);
    rec_t c = {p, out, 0u, out_max, r, 0};
    stay_on_this_cpu();
    return p->window > 0u ? lockstep(&c, k0, n, payload) : realtime(&c, k0, n, payload);
}
