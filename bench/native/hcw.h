/*
 * hcw.h: the bench's watchdog of its own scheduling, as cyclictest measures a host's: a thread on each CPU the
 * process may use that asks to wake every period_ns (CLOCK_MONOTONIC, absolute) and records each wake-up later
 * than threshold_ns as a stall of the bench (its process, a CPU of the machine, or a vCPU of the VM it runs in,
 * was not scheduled). It runs beside
 * the exchange for the whole run; the judge holds nothing against the unit that falls within a stall.
 *
 * Times: start_s and end_s are epoch seconds (CLOCK_REALTIME, as the frames' receive stamps are), taken from
 * the monotonic clock's reading and its offset to the epoch at the watchdog's start; a stall's start is
 * when the watchdog was due to wake, its end when it woke.
 */
#ifndef HCW_H
#define HCW_H

#include <stddef.h>
#include <stdint.h>

typedef struct {
    double start_s; /* epoch seconds: when the watchdog was due */
    double end_s;   /* epoch seconds: when it woke */
    int32_t cpu;    /* the CPU watched (-1: not known) */
    int32_t pad;
} hcw_stall_t;

/* Starts the watchdog (one at a time in a process). 0, or an errno. */
int hcw_start(int64_t period_ns, int64_t threshold_ns);

/* Stops and joins it; what it recorded stays readable. */
void hcw_stop(void);

/* The CPUs watched (threads running). */
int hcw_cpus(void);

/* Stalls recorded since the start: copies the first max of them to out, returns how many there were in all
 * (past HCW_MAX_STALLS only the count and total go on). *total_ns gets their summed length, *wakes the
 * wake-ups so far. */
#define HCW_MAX_STALLS 4096u
size_t hcw_stalls(hcw_stall_t *out, size_t max, int64_t *total_ns, uint64_t *wakes);

/* The bench's stalled time so far, ns (monotonic, updated at each late wake-up): the exchange counts its
 * timeouts in the time the bench was awake. */
int64_t hcw_stalled_ns(void);

#endif /* HCW_H */
