/*
 * hcw.c: the bench's watchdog of its own scheduling (hcw.h): one thread on each CPU, as cyclictest -S does. A VM's
 * vCPUs are threads of the host's, each scheduled on its own: a unit process on a vCPU the host did not run for
 * 2.7 s is silent while a watchdog on the other vCPU wakes on time, so each CPU is watched.
 */
#define _GNU_SOURCE
#include "hcw.h"

#include <errno.h>
#include <pthread.h>
#include <sched.h>
#include <stdatomic.h>
#include <string.h>
#include <time.h>
#include <unistd.h>

#define HCW_MAX_CPUS 64

static pthread_t threads[HCW_MAX_CPUS];
static int cpus[HCW_MAX_CPUS];
static int n_threads;
static pthread_mutex_t lock = PTHREAD_MUTEX_INITIALIZER;
static atomic_int running;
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
    const int cpu = *(const int *)arg;
    if (cpu >= 0) {
        cpu_set_t one;
        CPU_ZERO(&one);
        CPU_SET((size_t)cpu, &one);
        (void)pthread_setaffinity_np(pthread_self(), sizeof one, &one);
    }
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
                stalls[count].cpu = cpu;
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
    if (n_threads > 0 || period_ns <= 0 || threshold_ns < 0) {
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
    /* the CPUs this process may run on, each watched; none known: one thread, wherever it runs */
    cpu_set_t allowed;
    int n = 0;
    if (sched_getaffinity(0, sizeof allowed, &allowed) == 0) {
        for (int c = 0; c < CPU_SETSIZE && n < HCW_MAX_CPUS; c++) {
            if (CPU_ISSET((size_t)c, &allowed)) {
                cpus[n++] = c;
            }
        }
    }
    if (n == 0) {
        cpus[n++] = -1;
    }
    for (int i = 0; i < n; i++) {
        const int rc = pthread_create(&threads[i], NULL, watch, &cpus[i]);
        if (rc != 0) {
            n_threads = i;
            hcw_stop();
            return rc;
        }
    }
    n_threads = n;
    return 0;
}

void hcw_stop(void)
{
    atomic_store(&running, 0);
    for (int i = 0; i < n_threads; i++) {
        (void)pthread_join(threads[i], NULL);
    }
    n_threads = 0;
}

int hcw_cpus(void)
{
    return n_threads;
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
