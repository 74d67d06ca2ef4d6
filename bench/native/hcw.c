/*
 * hcw.c: the bench's watchdog of its own scheduling (hcw.h).
 */
#define _GNU_SOURCE
#include "hcw.h"

#include <errno.h>
#include <pthread.h>
#include <stdatomic.h>
#include <string.h>
#include <time.h>

static pthread_t thread;
static pthread_mutex_t lock = PTHREAD_MUTEX_INITIALIZER;
static atomic_int running;
static int started;
static int64_t period, threshold;
static double epoch_offset_s; /* CLOCK_REALTIME - CLOCK_MONOTONIC at the start */
static hcw_stall_t stalls[HCW_MAX_STALLS];
static size_t count;
static int64_t total;
static uint64_t wakes;
static atomic_llong stalled;

static int64_t mono_ns(void)
{
    struct timespec ts;
    (void)clock_gettime(CLOCK_MONOTONIC, &ts);
    return (int64_t)ts.tv_sec * 1000000000 + (int64_t)ts.tv_nsec;
}

static double epoch_of(int64_t mono)
{
    return epoch_offset_s + (double)mono * 1e-9;
}

static void *watch(void *arg)
{
    (void)arg;
    int64_t due = mono_ns() + period;
    while (atomic_load(&running)) {
        const struct timespec ts = {(time_t)(due / 1000000000), (long)(due % 1000000000)};
        while (clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &ts, NULL) == EINTR) {
        }
        const int64_t now = mono_ns();
        const int64_t late = now - due;
        (void)pthread_mutex_lock(&lock);
        wakes++;
        if (late > threshold) {
            if (count < HCW_MAX_STALLS) {
                stalls[count].start_s = epoch_of(due);
                stalls[count].end_s = epoch_of(now);
            }
            count++;
            total += late;
            atomic_fetch_add(&stalled, (long long)late);
        }
        (void)pthread_mutex_unlock(&lock);
        due = now + period; /* after a stall, on from now: the ticks missed are one stall, not many */
    }
    return NULL;
}

int hcw_start(int64_t period_ns, int64_t threshold_ns)
{
    if (started || period_ns <= 0 || threshold_ns < 0) {
        return EINVAL;
    }
    struct timespec rt, mono;
    (void)clock_gettime(CLOCK_REALTIME, &rt);
    (void)clock_gettime(CLOCK_MONOTONIC, &mono);
    epoch_offset_s = ((double)rt.tv_sec - (double)mono.tv_sec) + ((double)rt.tv_nsec - (double)mono.tv_nsec) * 1e-9;
    period = period_ns;
    threshold = threshold_ns;
    count = 0u;
    total = 0;
    wakes = 0u;
    atomic_store(&stalled, 0);
    atomic_store(&running, 1);
    const int rc = pthread_create(&thread, NULL, watch, NULL);
    if (rc != 0) {
        atomic_store(&running, 0);
        return rc;
    }
    started = 1;
    return 0;
}

void hcw_stop(void)
{
    if (!started) {
        return;
    }
    atomic_store(&running, 0);
    (void)pthread_join(thread, NULL);
    started = 0;
}

size_t hcw_stalls(hcw_stall_t *out, size_t max, int64_t *total_ns, uint64_t *wakes_out)
{
    (void)pthread_mutex_lock(&lock);
    const size_t kept = count < HCW_MAX_STALLS ? count : HCW_MAX_STALLS;
    const size_t n = kept < max ? kept : max;
    if (n > 0u) {
        memcpy(out, stalls, n * sizeof *out);
    }
    const size_t all = count;
    *total_ns = total;
    *wakes_out = wakes;
    (void)pthread_mutex_unlock(&lock);
    return all;
}

int64_t hcw_stalled_ns(void)
{
    return (int64_t)atomic_load(&stalled);
}
