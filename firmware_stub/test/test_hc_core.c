/*
 * test_hc_core.c: host tests of the pure core and the generated codec,
 * replaying the shared vectors of tests/vectors (written by `make vectors`).
 *
 * usage: test_hc_core VECTOR_DIR
 */
#include <inttypes.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "hc_can.h"
#include "hc_core.h"
#include "hc_state.h"
#include "hc_wrap.h"

static int g_failures = 0;
static int g_checks = 0;

#define CHECK(cond, ...)                                                                                               \
    do {                                                                                                               \
        g_checks++;                                                                                                    \
        if (!(cond)) {                                                                                                 \
            g_failures++;                                                                                              \
            fprintf(stderr, "%s:%d: check failed: %s: ", __FILE__, __LINE__, #cond);                                   \
            fprintf(stderr, __VA_ARGS__);                                                                              \
            fputc('\n', stderr);                                                                                       \
        }                                                                                                              \
    } while (0)

static const double k_deg = 3.14159265358979323846 / 180.0;

/* ---------------------------------------------------------------- helpers */

static void test_fixed(void)
{
    CHECK(hc_crc8((const uint8_t *)"123456789", 9u) == 0x4Bu, "crc8 check value");
    CHECK(hc_count_delta(2u, 65534u) == 4, "delta across wrap up");
    CHECK(hc_count_delta(65534u, 2u) == -4, "delta across wrap down");
    CHECK(hc_count_delta(100u, 100u) == 0, "zero delta");
    CHECK(hc_count_delta(32767u, 0u) == 32767, "largest positive delta");
    CHECK(hc_count_delta(32768u, 0u) == -32768, "largest negative delta");
    CHECK(hc_seq_distance(3u, 254u) == 5u, "sequence distance across wrap");
    CHECK(hc_bam_diff(5u, 0xFFFFFFFBu) == 10, "bam diff across wrap");
    CHECK(hc_bam_diff(0xFFFFFFFBu, 5u) == -10, "bam diff negative");
}

/* frames.csv: NAME,SIG=raw;SIG=raw,...,HEX */
static long long kv_get(const char *kv, const char *key, int *found)
{
    const size_t n = strlen(key);
    for (const char *p = kv; p != NULL && *p != '\0';) {
        if (strncmp(p, key, n) == 0 && p[n] == '=') {
            *found = 1;
            return strtoll(p + n + 1, NULL, 10);
        }
        p = strchr(p, ';');
        p = (p != NULL) ? p + 1 : NULL;
    }
    *found = 0;
    return 0;
}

#define KV(field, key)                                                                                                 \
    do {                                                                                                               \
        int found_;                                                                                                    \
        const long long v_ = kv_get(kv, key, &found_);                                                                 \
        if (found_) {                                                                                                  \
            (field) = (__typeof__(field))v_;                                                                           \
        }                                                                                                              \
    } while (0)

static int pack_row(const char *name, const char *kv, uint8_t out[8], char *check, size_t check_len)
{
    if (strcmp(name, "INTEG_COUNTS") == 0) {
        struct hc_can_integ_counts_t m, back;
        hc_can_integ_counts_init(&m);
        KV(m.count_x, "COUNT_X");
        KV(m.count_y, "COUNT_Y");
        KV(m.count_z, "COUNT_Z");
        KV(m.sequence, "SEQUENCE");
        hc_can_integ_counts_pack(out, &m, 8u);
        hc_can_integ_counts_unpack(&back, out, 8u);
        snprintf(check, check_len, "%d",
                 back.count_x == m.count_x && back.count_y == m.count_y && back.count_z == m.count_z &&
                     back.sequence == m.sequence);
        return 1;
    }
    if (strcmp(name, "HC_COMMAND") == 0) {
        struct hc_can_hc_command_t m, back;
        hc_can_hc_command_init(&m);
        KV(m.mode_request, "MODE_REQUEST");
        KV(m.bias_estimation, "BIAS_ESTIMATION");
        KV(m.report_request, "REPORT_REQUEST");
        KV(m.reset_counters, "RESET_COUNTERS");
        KV(m.command_counter, "COMMAND_COUNTER");
        hc_can_hc_command_pack(out, &m, 8u);
        hc_can_hc_command_unpack(&back, out, 8u);
        snprintf(check, check_len, "%d",
                 back.mode_request == m.mode_request && back.command_counter == m.command_counter);
        return 1;
    }
    if (strcmp(name, "ALIGN_ENTRY") == 0) {
        struct hc_can_align_entry_t m, back;
        hc_can_align_entry_init(&m);
        KV(m.entry_item, "ENTRY_ITEM");
        KV(m.latitude, "LATITUDE");
        KV(m.pitch, "PITCH");
        KV(m.roll, "ROLL");
        KV(m.heading, "HEADING");
        KV(m.entry_counter, "ENTRY_COUNTER");
        hc_can_align_entry_pack(out, &m, 8u);
        hc_can_align_entry_init(&back);
        hc_can_align_entry_unpack(&back, out, 8u);
        snprintf(check, check_len, "%d",
                 back.entry_item == m.entry_item && back.latitude == m.latitude && back.roll == m.roll &&
                     back.heading == m.heading);
        return 1;
    }
    if (strcmp(name, "HC_CONFIG") == 0) {
        struct hc_can_hc_config_t m, back;
        hc_can_hc_config_init(&m);
        KV(m.sample_period, "SAMPLE_PERIOD");
        KV(m.integ_lsb, "INTEG_LSB");
        KV(m.algorithm, "ALGORITHM");
        KV(m.arithmetic, "ARITHMETIC");
        KV(m.rounding, "ROUNDING");
        KV(m.orthonormalize, "ORTHONORMALIZE");
        KV(m.update_divider, "UPDATE_DIVIDER");
        hc_can_hc_config_pack(out, &m, 8u);
        hc_can_hc_config_unpack(&back, out, 8u);
        snprintf(check, check_len, "%d",
                 back.sample_period == m.sample_period && back.integ_lsb == m.integ_lsb &&
                     back.update_divider == m.update_divider);
        return 1;
    }
    if (strcmp(name, "ATTITUDE") == 0) {
        struct hc_can_attitude_t m, back;
        hc_can_attitude_init(&m);
        KV(m.heading, "HEADING");
        KV(m.sequence_echo, "SEQUENCE_ECHO");
        KV(m.mode, "MODE");
        KV(m.attitude_valid, "ATTITUDE_VALID");
        KV(m.bias_applied, "BIAS_APPLIED");
        KV(m.config_error, "CONFIG_ERROR");
        KV(m.numeric_fault, "NUMERIC_FAULT");
        KV(m.gap_before, "GAP_BEFORE");
        KV(m.attitude_counter, "ATTITUDE_COUNTER");
        hc_can_attitude_pack(out, &m, 8u);
        hc_can_attitude_unpack(&back, out, 8u);
        snprintf(check, check_len, "%d", back.heading == m.heading && back.gap_before == m.gap_before);
        return 1;
    }
    if (strcmp(name, "ATTITUDE_TILT") == 0) {
        struct hc_can_attitude_tilt_t m, back;
        hc_can_attitude_tilt_init(&m);
        KV(m.pitch, "PITCH");
        KV(m.roll, "ROLL");
        KV(m.sequence_echo_low, "SEQUENCE_ECHO_LOW");
        hc_can_attitude_tilt_pack(out, &m, 8u);
        hc_can_attitude_tilt_unpack(&back, out, 8u);
        snprintf(check, check_len, "%d", back.pitch == m.pitch && back.roll == m.roll);
        return 0; /* no CRC */
    }
    return -1;
}

static void test_frames(const char *dir)
{
    char path[512];
    snprintf(path, sizeof path, "%s/frames.csv", dir);
    FILE *f = fopen(path, "r");
    CHECK(f != NULL, "open %s", path);
    if (f == NULL) {
        return;
    }
    char line[512];
    int row = 0;
    while (fgets(line, sizeof line, f) != NULL) {
        if (line[0] == '#' || line[0] == '\n') {
            continue;
        }
        row++;
        char *name = strtok(line, ",");
        char *kv = strtok(NULL, ",");
        char *hex = strtok(NULL, ",\n");
        if (name == NULL || kv == NULL || hex == NULL) {
            CHECK(0, "%s: row %d malformed", path, row);
            continue;
        }
        uint8_t want[8];
        for (int i = 0; i < 8; i++) {
            unsigned b = 0;
            sscanf(hex + 2 * i, "%2x", &b);
            want[i] = (uint8_t)b;
        }
        uint8_t got[8];
        char ok[8] = "0";
        const int has_crc = pack_row(name, kv, got, ok, sizeof ok);
        CHECK(has_crc >= 0, "%s: row %d: unknown message %s", path, row, name);
        if (has_crc > 0) {
            got[7] = hc_frame_crc(got);
        }
        CHECK(memcmp(got, want, 8u) == 0, "%s: row %d (%s): payload differs from Python cantools", path, row, name);
        CHECK(strcmp(ok, "1") == 0, "%s: row %d (%s): unpack does not give the packed values", path, row, name);
    }
    fclose(f);
    CHECK(row >= 8, "%s: only %d rows", path, row);
}

/* ---------------------------------------------------------------- scenario vectors */

typedef struct {
    uint32_t sample_period_us;
    double lsb_rad, lat, pitch, roll, heading;
    int algorithm;
    long navigate_after_row;
    long n;
    long long (*rows)[7];
} vector_t;

static int load_vector(const char *path, vector_t *v)
{
    FILE *f = fopen(path, "r");
    if (f == NULL) {
        return 0;
    }
    memset(v, 0, sizeof *v);
    long cap = 1024;
    v->rows = malloc((size_t)cap * sizeof *v->rows);
    char line[256];
    while (fgets(line, sizeof line, f) != NULL) {
        char key[64];
        char val[64];
        if (line[0] == '#') {
            if (sscanf(line, "# %63[^=]=%63s", key, val) == 2) {
                if (strcmp(key, "sample_period_us") == 0)
                    v->sample_period_us = (uint32_t)strtoul(val, NULL, 10);
                if (strcmp(key, "lsb_rad") == 0)
                    v->lsb_rad = strtod(val, NULL);
                if (strcmp(key, "algorithm") == 0)
                    v->algorithm = atoi(val);
                if (strcmp(key, "latitude_rad") == 0)
                    v->lat = strtod(val, NULL);
                if (strcmp(key, "pitch_rad") == 0)
                    v->pitch = strtod(val, NULL);
                if (strcmp(key, "roll_rad") == 0)
                    v->roll = strtod(val, NULL);
                if (strcmp(key, "heading_rad") == 0)
                    v->heading = strtod(val, NULL);
                if (strcmp(key, "navigate_after_row") == 0)
                    v->navigate_after_row = atol(val);
            }
            continue;
        }
        long long r[7];
        if (sscanf(line, "%lld,%lld,%lld,%lld,%lld,%lld,%lld", &r[0], &r[1], &r[2], &r[3], &r[4], &r[5], &r[6]) != 7) {
            continue; /* column header */
        }
        if (v->n == cap) {
            cap *= 2;
            v->rows = realloc(v->rows, (size_t)cap * sizeof *v->rows);
        }
        memcpy(v->rows[v->n++], r, sizeof r);
    }
    fclose(f);
    return v->n > 0;
}

static uint8_t g_arithmetic = HC_ARITH_DOUBLE; /* of the vector replays */
static double g_worst = 0.0;                   /* worst |heading error| / tolerance seen */
static uint8_t g_algorithm = 0xFFu;            /* 0xFF: the vector's own */

static void setup_unit(hc_state_t *s, const vector_t *v)
{
    hc_init(s, 0);
    const uint8_t alg = (g_algorithm == 0xFFu) ? (uint8_t)v->algorithm : g_algorithm;
    const hc_config_t cfg = {v->sample_period_us, v->lsb_rad, alg, g_arithmetic, 1u, 0u, 1u, 0u};
    CHECK(hc_configure(s, &cfg), "configure");
    CHECK(hc_set_entry(s, 0u, v->lat) && hc_set_entry(s, 1u, v->pitch) && hc_set_entry(s, 2u, v->roll) &&
              hc_set_entry(s, 3u, v->heading),
          "alignment entry");
    CHECK(hc_command(s, HC_MODE_ALIGN, HC_BIAS_EST_NONE), "ALIGN");
}

static hc_frame_t counts_frame(const long long *row)
{
    struct hc_can_integ_counts_t m;
    hc_can_integ_counts_init(&m);
    m.count_x = (uint16_t)row[1];
    m.count_y = (uint16_t)row[2];
    m.count_z = (uint16_t)row[3];
    m.sequence = (uint8_t)row[4];
    hc_frame_t f = {HC_CAN_INTEG_COUNTS_FRAME_ID, 8u, {0}};
    hc_can_integ_counts_pack(f.data, &m, 8u);
    f.data[7] = hc_frame_crc(f.data);
    return f;
}

/* Replay through the frame API; skip_every > 0 drops every skip_every-th frame
 * (never the first), which must cost no angle. Returns the worst |error|/tol. */
static double replay_frames(const char *path, const vector_t *v, long skip_every, hc_state_t *s)
{
    setup_unit(s, v);
    double worst = 0.0;
    long dropped = 0;
    hc_frame_t tx[HC_TX_MAX];
    for (long k = 0; k < v->n; k++) {
        if (k > 0 && k == v->navigate_after_row + 1) {
            CHECK(hc_command(s, HC_MODE_NAVIGATE, HC_BIAS_EST_NONE), "NAVIGATE");
        }
        if (skip_every > 0 && k > v->navigate_after_row + 1 && k % skip_every == 0 && k + 1 < v->n) {
            dropped++;
            continue;
        }
        const hc_frame_t in = counts_frame(v->rows[k]);
        const size_t n = hc_handle_frame(s, (hc_us_t)v->rows[k][0], in.id, in.data, in.len, tx, HC_TX_MAX);
        CHECK(n == 2u && tx[0].id == HC_CAN_ATTITUDE_FRAME_ID && tx[1].id == HC_CAN_ATTITUDE_TILT_FRAME_ID,
              "%s row %ld: %zu replies", path, k, n);
        if (n < 1u) {
            continue;
        }
        CHECK(hc_frame_crc(tx[0].data) == tx[0].data[7], "%s row %ld: reply CRC", path, k);
        struct hc_can_attitude_t a;
        hc_can_attitude_unpack(&a, tx[0].data, 8u);
        CHECK(a.sequence_echo == (uint8_t)v->rows[k][4], "%s row %ld: echo %u", path, k, a.sequence_echo);
        const int32_t err = hc_bam_diff(a.heading, (uint32_t)v->rows[k][5]);
        const double ratio = fabs((double)err) / (double)v->rows[k][6];
        worst = (ratio > worst) ? ratio : worst;
        if (ratio > 1.0) {
            fprintf(stderr, "%s:%ld: heading_bam %" PRIu32 ", want %lld (tol %lld)\n", path, k, a.heading,
                    v->rows[k][5], v->rows[k][6]);
            g_failures++;
            break;
        }
    }
    if (skip_every > 0) {
        CHECK(s->counters[HC_CNT_SAMPLES_LOST] == (uint32_t)dropped, "%s: lost %" PRIu32 ", dropped %ld", path,
              s->counters[HC_CNT_SAMPLES_LOST], dropped);
        CHECK(s->counters[HC_CNT_GAP_EVENTS] == (uint32_t)dropped, "%s: gap events", path);
    }
    return worst;
}

static void test_vector(const char *dir, const char *name)
{
    char path[512];
    snprintf(path, sizeof path, "%s/%s.csv", dir, name);
    vector_t v = {0};
    CHECK(load_vector(path, &v), "load %s", path);
    if (v.n == 0) {
        return;
    }
    static hc_state_t s;

    const double worst = replay_frames(path, &v, 0, &s);
    if (worst > g_worst) {
        g_worst = worst;
    }
    CHECK(s.counters[HC_CNT_SAMPLES_ACCEPTED] == (uint32_t)v.n, "accepted %" PRIu32 " of %ld", s.counters[0], v.n);

    const double worst_gaps = replay_frames(path, &v, 7, &s);
    if (worst_gaps > g_worst) {
        g_worst = worst_gaps;
    }

    /* The numeric batch API gives the same headings as the frame API. */
    setup_unit(&s, &v);
    const size_t n = (size_t)v.n;
    uint16_t *counts = malloc(3u * n * sizeof *counts);
    uint8_t *seq = malloc(n);
    uint32_t *heading = malloc(n * sizeof *heading);
    for (size_t k = 0; k < n; k++) {
        for (int i = 0; i < 3; i++) {
            counts[3u * k + (size_t)i] = (uint16_t)v.rows[k][1 + i];
        }
        seq[k] = (uint8_t)v.rows[k][4];
    }
    const size_t split = (size_t)v.navigate_after_row + 1u;
    size_t acc = hc_run_counts(&s, split, counts, seq, heading, NULL);
    CHECK(hc_command(&s, HC_MODE_NAVIGATE, 0u), "NAVIGATE");
    acc += hc_run_counts(&s, n - split, counts + 3u * split, seq + split, heading + split, NULL);
    CHECK(acc == n, "batch accepted %zu of %zu", acc, n);
    long bad = 0;
    for (size_t k = 0; k < n; k++) {
        bad += fabs((double)hc_bam_diff(heading[k], (uint32_t)v.rows[k][5])) > (double)v.rows[k][6];
    }
    CHECK(bad == 0, "%s: batch API: %ld rows outside tolerance", path, bad);

    /* The frame batch (hc_handle_frames) sends what hc_poll and hc_handle_frame send frame by frame, in
     * order, the periodic frames included. */
    static hc_state_t one;
    setup_unit(&s, &v);
    setup_unit(&one, &v);
    CHECK(hc_command(&s, HC_MODE_NAVIGATE, 0u) && hc_command(&one, HC_MODE_NAVIGATE, 0u), "NAVIGATE");
    hc_us_t *t_us = malloc(n * sizeof *t_us);
    uint32_t *ids = malloc(n * sizeof *ids);
    uint8_t *data = malloc(8u * n);
    const size_t cap = 4u * n + 2u * HC_TX_MAX;
    hc_frame_t *batch = malloc(cap * sizeof *batch);
    uint32_t *src = malloc(cap * sizeof *src);
    for (size_t k = 0; k < n; k++) {
        const hc_frame_t in = counts_frame(v.rows[k]);
        t_us[k] = (hc_us_t)v.rows[k][0] + 1000000; /* a second on: heartbeats and reports fall due */
        ids[k] = in.id;
        memcpy(data + 8u * k, in.data, 8u);
    }
    size_t done = 0u;
    const size_t m = hc_handle_frames(&s, n, t_us, ids, data, batch, src, cap, &done);
    CHECK(done == n, "%s: frame batch took %zu of %zu", path, done, n);
    size_t j = 0u, periodic = 0u;
    hc_frame_t tx[2u * HC_TX_MAX];
    for (size_t k = 0; k < n && j <= m; k++) {
        size_t got = hc_poll(&one, t_us[k], tx, HC_TX_MAX);
        periodic += got;
        got += hc_handle_frame(&one, t_us[k], ids[k], data + 8u * k, 8u, tx + got, HC_TX_MAX);
        for (size_t i = 0; i < got; i++, j++) {
            const int same = j < m && batch[j].id == tx[i].id && batch[j].len == tx[i].len &&
                             memcmp(batch[j].data, tx[i].data, 8u) == 0 && src[j] == (uint32_t)k;
            if (!same) {
                CHECK(0, "%s: frame batch differs at reply %zu (frame %zu)", path, j, k);
                k = n;
                break;
            }
        }
    }
    CHECK(j == m && periodic > 0u, "%s: frame batch: %zu replies, one by one %zu (%zu periodic)", path, m, j, periodic);
    free(t_us);
    free(ids);
    free(data);
    free(batch);
    free(src);
    free(counts);
    free(seq);
    free(heading);
    free(v.rows);
}

/* ---------------------------------------------------------------- rejections and modes */

static size_t feed(hc_state_t *s, uint32_t id, const uint8_t *data, size_t len)
{
    hc_frame_t tx[HC_TX_MAX];
    return hc_handle_frame(s, 0, id, data, len, tx, HC_TX_MAX);
}

static void test_rejections(void)
{
    static hc_state_t s;
    hc_init(&s, 0);
    const long long row0[7] = {0, 10, 20, 30, 5, 0, 0};
    hc_frame_t f = counts_frame(row0);
    CHECK(feed(&s, f.id, f.data, 8u) == 2u, "good frame answered");

    const long long row1[7] = {0, 11, 21, 31, 6, 0, 0};
    hc_frame_t bad = counts_frame(row1);
    bad.data[0] ^= 0x01u; /* corrupt a count, keep the old CRC */
    CHECK(feed(&s, bad.id, bad.data, 8u) == 0u, "bad CRC not answered");
    CHECK(s.counters[HC_CNT_REJECTED_CHECKSUM] == 1u, "checksum counter %" PRIu32 "",
          s.counters[HC_CNT_REJECTED_CHECKSUM]);

    CHECK(feed(&s, f.id, f.data, 7u) == 0u, "short frame not answered");
    CHECK(s.counters[HC_CNT_REJECTED_LENGTH] == 1u, "length counter");

    CHECK(feed(&s, 0x7FFu, f.data, 8u) == 0u, "unknown id not answered");
    CHECK(s.counters[HC_CNT_UNKNOWN_ID] == 1u, "unknown id counter");

    CHECK(feed(&s, f.id, f.data, 8u) == 0u, "duplicate not answered");
    CHECK(s.counters[HC_CNT_REJECTED_DUPLICATE] == 1u, "duplicate counter");

    const long long row_old[7] = {0, 10, 20, 30, 4, 0, 0};
    hc_frame_t old = counts_frame(row_old);
    CHECK(feed(&s, old.id, old.data, 8u) == 0u, "older sequence not answered");
    CHECK(s.counters[HC_CNT_REJECTED_STALE] == 1u, "stale counter");

    const long long row_gap[7] = {0, 13, 23, 33, 9, 0, 0};
    hc_frame_t gap = counts_frame(row_gap);
    CHECK(feed(&s, gap.id, gap.data, 8u) == 2u, "frame after a gap answered");
    CHECK(s.counters[HC_CNT_SAMPLES_LOST] == 3u && s.counters[HC_CNT_GAP_EVENTS] == 1u, "lost %" PRIu32 "",
          s.counters[HC_CNT_SAMPLES_LOST]);
    CHECK(s.counters[HC_CNT_SAMPLES_ACCEPTED] == 2u, "accepted %" PRIu32 "", s.counters[HC_CNT_SAMPLES_ACCEPTED]);

    CHECK(feed(&s, f.id, NULL, 0u) == 0u, "empty frame not answered");
    CHECK(s.counters[HC_CNT_REJECTED_LENGTH] == 2u, "length counter 2");
}

static void test_modes(void)
{
    static hc_state_t s;
    hc_init(&s, 0);
    CHECK(s.restarted, "restarted after init");
    CHECK(!hc_command(&s, HC_MODE_NAVIGATE, 0u), "NAVIGATE from IDLE refused");
    CHECK(!hc_command(&s, HC_MODE_ALIGN, 0u), "ALIGN without entry refused");
    CHECK(s.counters[HC_CNT_COMMANDS_REFUSED] == 2u, "refusals counted");
    CHECK(!hc_set_entry(&s, 0u, 91.0 * k_deg), "latitude 91 refused");
    CHECK(!hc_set_entry(&s, 3u, -1.0 * k_deg), "heading -1 refused");
    CHECK(s.counters[HC_CNT_ENTRIES_REJECTED] == 2u, "entry rejections counted");
    hc_config_t cfg = s.cfg;
    cfg.algorithm = 9u;
    CHECK(!hc_configure(&s, &cfg), "unknown algorithm refused");
    cfg.algorithm = HC_ALG_SECOND_ORDER;
    cfg.update_divider = 9u;
    CHECK(!hc_configure(&s, &cfg), "divider 9 refused");
    cfg.update_divider = 1u;
    CHECK(s.config_error, "config error flagged");
    cfg.algorithm = HC_ALG_EXACT;
    CHECK(hc_configure(&s, &cfg), "exact accepted");
    CHECK(hc_set_entry(&s, 0u, 45.0 * k_deg) && hc_set_entry(&s, 1u, 0.0) && hc_set_entry(&s, 2u, 0.0) &&
              hc_set_entry(&s, 3u, 90.0 * k_deg),
          "entry");
    CHECK(hc_command(&s, HC_MODE_ALIGN, HC_BIAS_EST_BIAS), "ALIGN");
    CHECK(!hc_configure(&s, &cfg), "config outside IDLE refused");
    hc_attitude_t att;
    hc_attitude(&s, &att);
    CHECK(fabs(att.heading_rad - 90.0 * k_deg) < 1e-12, "heading from entry %.15f", att.heading_rad);
    CHECK(!hc_command(&s, HC_MODE_STOP, 0u), "STOP from ALIGN refused");

    /* Stationary at 45 deg with a Z bias of 36 counts per 1000 samples (10 s): the estimate is
     * net of the earth rate the unit expects, within one count over the observation. */
    const uint16_t zero[3] = {0u, 0u, 0u};
    CHECK(hc_ingest_counts(&s, zero, 0u), "baseline");
    const double lsb = s.cfg.lsb_rad;
    const double earth_z = -HC_EARTH_RATE_RAD_S * sin(45.0 * k_deg); /* body Z is down */
    for (uint32_t k = 1; k <= 1000u; k++) {
        const double t = (double)k * 0.01;
        const double angle = (1e-3 * t + earth_z * t) / lsb; /* bias 1e-3 rad/s */
        const uint16_t c[3] = {0u, 0u, (uint16_t)(int32_t)floor(angle)};
        hc_ingest_counts(&s, c, (uint8_t)k);
    }
    CHECK(hc_command(&s, HC_MODE_NAVIGATE, HC_BIAS_EST_BIAS), "NAVIGATE");
    CHECK(s.bias_state == HC_BIAS_STATE_VALID && s.bias_applied, "bias valid");
    CHECK(fabs(s.bias_rad_s[2] - 1e-3) <= lsb / 10.0, "bias z %.9g (bound %.3g)", s.bias_rad_s[2], lsb / 10.0);
    CHECK(fabs(s.bias_rad_s[0]) < 1e-6, "earth rate on X not taken for bias: %.3g", s.bias_rad_s[0]);
    CHECK(hc_command(&s, HC_MODE_STOP, HC_BIAS_EST_BIAS), "STOP from NAVIGATE");
    CHECK(hc_command(&s, HC_MODE_IDLE, 0u), "IDLE");
    CHECK(!s.restarted, "restarted cleared by commands");
}

static void test_periodic(void)
{
    static hc_state_t s;
    hc_init(&s, 1000);
    hc_frame_t tx[HC_TX_MAX];
    const size_t n0 = hc_poll(&s, 1000, tx, HC_TX_MAX);
    CHECK(n0 == 2u + HC_HEALTH_FRAMES + HC_CNT_COUNT, "boot burst %zu", n0);
    CHECK(tx[0].id == HC_CAN_HC_HEARTBEAT_FRAME_ID, "heartbeat first");
    struct hc_can_hc_heartbeat_t hb;
    hc_can_hc_heartbeat_unpack(&hb, tx[0].data, 8u);
    CHECK(hb.restarted == 1u && hb.protocol_version == HC_PROTOCOL_VERSION, "heartbeat says restarted");
    CHECK(hc_poll(&s, 1000 + 50000, tx, HC_TX_MAX) == 0u, "nothing due at 50 ms");
    CHECK(hc_poll(&s, 1000 + 100000, tx, HC_TX_MAX) == HC_HEALTH_FRAMES, "health and bias at 100 ms");
    CHECK(hc_poll(&s, 1000 + 100000, tx, 4u) == 0u, "not twice");
    CHECK(hc_poll(&s, 1000 + 1000000, tx, HC_TX_MAX) == 2u + HC_HEALTH_FRAMES + HC_CNT_COUNT, "all at 1 s");
    CHECK(hc_poll(&s, 1000 + 2000000, tx, 4u) == 4u, "truncated to the caller's array");
    CHECK(s.counters[HC_CNT_TX_OVERFLOW] == 2u + HC_HEALTH_FRAMES + HC_CNT_COUNT - 4u, "overflow counted %" PRIu32 "",
          s.counters[HC_CNT_TX_OVERFLOW]);
}

static void navigate_fixed32(hc_state_t *s, hc_us_t now_us)
{
    hc_init(s, now_us);
    const hc_config_t cfg = {10000u, 0.06 * k_deg, HC_ALG_SECOND_ORDER, HC_ARITH_FIXED32, 1u, 0u, 1u, 0u};
    CHECK(hc_configure(s, &cfg), "configure fixed32");
    CHECK(hc_set_entry(s, 0u, 45.0 * k_deg) && hc_set_entry(s, 1u, 0.0) && hc_set_entry(s, 2u, 0.0) &&
              hc_set_entry(s, 3u, 0.0),
          "entry");
    CHECK(hc_command(s, HC_MODE_ALIGN, HC_BIAS_EST_NONE) && hc_command(s, HC_MODE_NAVIGATE, HC_BIAS_EST_NONE),
          "ALIGN, NAVIGATE");
}

/* The caller's time can be anything, and a silence of any length costs a bounded amount of work. */
static void test_far_times_and_bounds(void)
{
    static hc_state_t s;
    hc_frame_t tx[HC_TX_MAX];
    const uint16_t c0[3] = {0u, 0u, 0u}, c1[3] = {10u, 0u, 0u};
    navigate_fixed32(&s, 0);
    CHECK(hc_ingest_counts_at(&s, 0, c0, 0u), "baseline");
    /* an hour of silence at 10 ms: 360,000 samples, told from the clock, spread over at most 256 updates */
    CHECK(hc_ingest_counts_at(&s, 3600000000LL, c1, 1u), "after an hour");
    CHECK(s.counters[HC_CNT_GAPS_BOUNDED] == 1u, "the long gap is counted as bounded (%" PRIu32 ")",
          s.counters[HC_CNT_GAPS_BOUNDED]);
    /* the gap that is 1 modulo 256 (the sequence distance) nearest 360,000: 1 + 256 x 1406 */
    CHECK(s.counters[HC_CNT_SAMPLES_LOST] == 256u * 1406u, "lost samples told from the clock (%" PRIu32 ")",
          s.counters[HC_CNT_SAMPLES_LOST]);
    /* times at the ends of the range: clamped, no overflow (the sanitizer builds check) */
    const hc_us_t far[] = {INT64_MAX, INT64_MIN, -1, (hc_us_t)1 << 62, INT64_MAX - 1};
    for (size_t i = 0; i < sizeof far / sizeof far[0]; i++) {
        (void)hc_poll(&s, far[i], tx, HC_TX_MAX);
        const hc_frame_t f = counts_frame((const long long[7]){0, 20, 0, 0, (long long)(2u + i), 0, 0});
        (void)hc_handle_frame(&s, far[i], f.id, f.data, f.len, tx, HC_TX_MAX);
    }
    CHECK(s.counters[HC_CNT_SAMPLES_LOST] <= HC_MAX_GAP_SAMPLES * 3u, "a silence counts as at most %u samples",
          HC_MAX_GAP_SAMPLES);
    hc_attitude_t att;
    hc_attitude(&s, &att);
    CHECK(fabs(att.det_minus_one) < 1e-3, "the matrix survives (det - 1 = %g)", att.det_minus_one);
    CHECK(strcmp(hc_counter_name(HC_CNT_GAPS_BOUNDED), "GAPS_BOUNDED") == 0 && strcmp(hc_counter_name(99u), "?") == 0,
          "counter names");
    /* what the shell tells: its queue's drops add up (and saturate), remote frames count one each */
    hc_note_rx_dropped(&s, 5u);
    hc_note_rx_dropped(&s, UINT32_MAX);
    hc_note_remote_frame(&s);
    CHECK(s.counters[HC_CNT_RX_OVERFLOW] == UINT32_MAX && s.counters[HC_CNT_REJECTED_REMOTE] == 1u,
          "shell-side losses counted");
}

/* The silence rule reads the unit's clock only where the samples come on the sample clock: never across a
 * command (the bench may pause between procedure steps), never in lockstep (the bench may stall). */
static void test_pauses_the_bench_may_make(void)
{
    static hc_state_t s;
    const uint16_t c[3] = {0u, 0u, 0u};
    navigate_fixed32(&s, 0);
    CHECK(hc_ingest_counts_at(&s, 0, c, 0u) && hc_ingest_counts_at(&s, 3000000, c, 1u), "timed: 3 s, one step");
    CHECK(s.counters[HC_CNT_SAMPLES_LOST] == 256u, "timed: the silence is read from the clock (%" PRIu32 ")",
          s.counters[HC_CNT_SAMPLES_LOST]);
    navigate_fixed32(&s, 0);
    CHECK(hc_ingest_counts_at(&s, 0, c, 0u), "before the command");
    CHECK(hc_command(&s, HC_MODE_STOP, HC_BIAS_EST_NONE), "STOP");
    CHECK(hc_ingest_counts_at(&s, 3000000, c, 1u), "3 s later, just after a command");
    CHECK(s.counters[HC_CNT_SAMPLES_LOST] == 0u, "a pause around a command loses nothing (%" PRIu32 ")",
          s.counters[HC_CNT_SAMPLES_LOST]);
    CHECK(hc_ingest_counts_at(&s, 6000000, c, 2u), "3 s later again, no command between");
    CHECK(s.counters[HC_CNT_SAMPLES_LOST] == 256u, "then the rule holds again (%" PRIu32 ")",
          s.counters[HC_CNT_SAMPLES_LOST]);
    navigate_fixed32(&s, 0);
    hc_set_lockstep(&s, true);
    CHECK(hc_ingest_counts_at(&s, 0, c, 0u) && hc_ingest_counts_at(&s, 3000000, c, 1u) &&
              hc_ingest_counts_at(&s, 3000000 + 2000, c, 3u),
          "lockstep: a stall, then a real gap");
    CHECK(s.counters[HC_CNT_SAMPLES_LOST] == 1u, "lockstep: by the sequence alone (%" PRIu32 ")",
          s.counters[HC_CNT_SAMPLES_LOST]);
}

/* Fixed point saturates on a 5 deg sample (beyond its +-2^-7 rad increment): counted, and flagged. */
static void test_saturation_is_reported(void)
{
    static hc_state_t s;
    hc_frame_t tx[HC_TX_MAX];
    navigate_fixed32(&s, 0);
    const uint16_t c0[3] = {0u, 0u, 0u}, c1[3] = {84u, 0u, 0u}; /* 5.04 deg in 10 ms: plausible, too big */
    CHECK(hc_ingest_counts_at(&s, 0, c0, 0u) && hc_ingest_counts_at(&s, 10000, c1, 1u), "samples taken");
    CHECK(s.counters[HC_CNT_SATURATIONS] >= 1u, "saturation counted (%" PRIu32 ")", s.counters[HC_CNT_SATURATIONS]);
    const size_t n = hc_poll(&s, 10000, tx, HC_TX_MAX);
    CHECK(n >= 1u && tx[0].id == HC_CAN_HC_HEARTBEAT_FRAME_ID, "heartbeat");
    struct hc_can_hc_heartbeat_t hb;
    hc_can_hc_heartbeat_unpack(&hb, tx[0].data, 8u);
    CHECK(hb.saturated == 1u, "heartbeat says SATURATED");
    CHECK(hc_command(&s, HC_MODE_IDLE, HC_BIAS_EST_NONE) && hc_command(&s, HC_MODE_ALIGN, HC_BIAS_EST_NONE), "realign");
    CHECK(!s.saturated, "a new ALIGN clears the flag");
}

int main(int argc, char **argv)
{
    if (argc < 2) {
        fprintf(stderr, "usage: %s VECTOR_DIR\n", argv[0]);
        return 2;
    }
    setvbuf(stdout, NULL, _IONBF, 0);
    printf("test_hc_core\n");
    test_fixed();
    test_frames(argv[1]);
    /* Every algorithm in every arithmetic but 24-bit meets the quantisation tolerance of the vectors. */
    for (uint8_t arith = HC_ARITH_DOUBLE; arith <= HC_ARITH_FIXED32; arith++) {
        for (uint8_t alg = 0; alg < HC_ALG_COUNT; alg++) {
            g_arithmetic = arith;
            g_algorithm = alg;
            test_vector(argv[1], "coning");
            test_vector(argv[1], "section4");
        }
    }
    printf("  vectors: every algorithm in double, float and fixed32, with and without lost frames: "
           "worst |heading error| %.3f of the tolerance\n",
           g_worst);
    g_arithmetic = HC_ARITH_DOUBLE;
    g_algorithm = 0xFFu;
    test_rejections();
    test_modes();
    test_periodic();
    test_far_times_and_bounds();
    test_pauses_the_bench_may_make();
    test_saturation_is_reported();
    printf("%d checks, %d failed\n", g_checks, g_failures);
    return g_failures == 0 ? 0 : 1;
}
