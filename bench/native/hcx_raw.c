/*
 * hcx_raw.c: the raw limit of the per-sample exchange, C on both ends (bench perf vcan).
 *
 * usage: hcx_raw CHANNEL PAYLOADS K0 WINDOW
 *
 * Sends the INTEG_COUNTS payloads of PAYLOADS (8 bytes a sample, samples K0 on) to the unit on
 * CHANNEL with WINDOW samples in flight (the same exchange as the bench's, hcx.c), or with WINDOW 0
 * in real time at INTEG_COUNTS' cycle time (the DBC's 10 ms), and prints one JSON line: samples,
 * seconds, samples_per_s, answered, missing, and for real time the send jitter |interval - cycle|
 * p50, p99, max (ms) and late sends. Ids and cycle time come from the header cantools generates from
 * the DBC; the socket is set up as the unit's shell sets up its own (firmware_stub/shell/can_raw.c).
 * The unit must be in ALIGN or NAVIGATE already.
 */
#define _GNU_SOURCE
#include <errno.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/socket.h>
#include <time.h>
#include <unistd.h>

#include "can_raw.h"
#include "hc_can.h"
#include "hcx.h"

enum { BLOCK = 4096 };

static int cmp_double(const void *a, const void *b)
{
    const double x = *(const double *)a, y = *(const double *)b;
    return (x > y) - (x < y);
}

/* A whole decimal number within 0..max, or -1. */
static long long parse_count(const char *text, unsigned long long max)
{
    char *end = NULL;
    errno = 0;
    const unsigned long long v = strtoull(text, &end, 10);
    if (errno != 0 || end == text || *end != '\0' || text[0] == '-' || v > max) {
        return -1;
    }
    return (long long)v;
}

int main(int argc, char **argv)
{
    if (argc != 5) {
        fprintf(stderr, "usage: hcx_raw CHANNEL PAYLOADS K0 WINDOW\n");
        return 2;
    }
    const long long k0_arg = parse_count(argv[3], UINT32_MAX), window_arg = parse_count(argv[4], 1u << 20);
    if (k0_arg < 0 || window_arg < 0) {
        fprintf(stderr, "hcx_raw: K0 and WINDOW are whole numbers (K0 < 2^32, WINDOW <= 2^20), not %s, %s\n", argv[3],
                argv[4]);
        return 2;
    }
    FILE *f = fopen(argv[2], "rb");
    if (f == NULL) {
        fprintf(stderr, "hcx_raw: %s: %s\n", argv[2], strerror(errno));
        return 1;
    }
    long bytes = -1;
    if (fseek(f, 0, SEEK_END) == 0) {
        bytes = ftell(f);
    }
    if (bytes < 0 || fseek(f, 0, SEEK_SET) != 0) {
        fprintf(stderr, "hcx_raw: %s: %s\n", argv[2], strerror(errno));
        fclose(f);
        return 1;
    }
    if (bytes == 0 || bytes % 8 != 0) {
        fprintf(stderr, "hcx_raw: %s: not a whole number of 8-byte payloads\n", argv[2]);
        fclose(f);
        return 1;
    }
    const size_t n = (size_t)bytes / 8u;
    uint8_t *payload = malloc((size_t)bytes);
    hcx_frame_t *out = malloc(sizeof(hcx_frame_t) * (4u * BLOCK + 1024u));
    if (payload == NULL || out == NULL || fread(payload, 1, (size_t)bytes, f) != (size_t)bytes) {
        fprintf(stderr, "hcx_raw: %s: cannot read\n", argv[2]);
        fclose(f);
        return 1;
    }
    fclose(f);
    const int on = 1;
    const int fd = can_raw_open("hcx_raw", argv[1]);
    if (fd < 0 || can_raw_option(fd, "hcx_raw", "SO_TIMESTAMPNS", SOL_SOCKET, SO_TIMESTAMPNS, &on, sizeof on) < 0) {
        return 1;
    }
    const hcx_params_t p = {
        .fd = fd,
        .sample_id = HC_CAN_INTEG_COUNTS_FRAME_ID,
        .reply_id = HC_CAN_ATTITUDE_TILT_FRAME_ID, /* the second reply to a sample: the exchange's pairing */
        .window = (uint32_t)window_arg,
        .max_missing = 20u,
        .reply_timeout_ns = 1000000000,
    };
    const uint32_t k0 = (uint32_t)k0_arg;
    uint64_t answered = 0, missing = 0, late = 0;
    const int64_t period_ns = (int64_t)HC_CAN_INTEG_COUNTS_CYCLE_TIME_MS * 1000000; /* the DBC's cycle time */
    double *send_t = malloc(sizeof(double) * n);
    size_t n_sent = 0u;
    if (send_t == NULL) {
        return 1;
    }
    struct timespec a, b;
    (void)clock_gettime(CLOCK_MONOTONIC, &a);
    hcx_params_t q = p;
    q.period_ns = period_ns;
    for (size_t i = 0u; i < n; i += BLOCK) {
        const uint32_t m = (uint32_t)(n - i < BLOCK ? n - i : BLOCK);
        hcx_result_t r;
        q.t0_ns = ((int64_t)a.tv_sec * 1000000000 + a.tv_nsec) + period_ns + (int64_t)i * period_ns;
        const size_t got = hcx_exchange(&q, k0 + (uint32_t)i, m, payload + 8u * i, out, 4u * BLOCK + 1024u, &r);
        for (size_t j = 0u; j < got; j++) {
            if (out[j].rx == 0u && out[j].k != HCX_NO_SAMPLE) {
                send_t[n_sent++] = out[j].t_s;
            }
        }
        answered += r.answered;
        missing += r.missing;
        late += r.late;
        if (r.error != 0 || r.stopped != 0u) {
            fprintf(stderr, "hcx_raw: stopped at sample %zu: %s\n", (size_t)k0 + i,
                    r.error != 0 ? strerror(r.error) : "no replies");
            return 1;
        }
    }
    (void)clock_gettime(CLOCK_MONOTONIC, &b);
    const double s = (double)(b.tv_sec - a.tv_sec) + (double)(b.tv_nsec - a.tv_nsec) * 1e-9;
    printf("{\"samples\": %zu, \"seconds\": %.6f, \"samples_per_s\": %.1f, \"answered\": %llu, \"missing\": %llu", n, s,
           (double)n / s, (unsigned long long)answered, (unsigned long long)missing);
    if (p.window == 0u && n_sent > 2u) {
        for (size_t j = 0u; j + 1u < n_sent; j++) {
            send_t[j] = fabs(send_t[j + 1u] - send_t[j] - (double)period_ns * 1e-9) * 1e3;
        }
        qsort(send_t, n_sent - 1u, sizeof(double), cmp_double);
        printf(", \"send_jitter_p50_ms\": %.4f, \"send_jitter_p99_ms\": %.4f, \"send_jitter_max_ms\": %.4f, "
               "\"late\": %llu",
               send_t[(n_sent - 1u) / 2u], send_t[(size_t)((double)(n_sent - 2u) * 0.99)], send_t[n_sent - 2u],
               (unsigned long long)late);
    }
    printf("}\n");
    free(send_t);
    close(fd);
    free(payload);
    free(out);
    return 0;
}
