/*
 * hc_core.c: modes, DCM update, earth rate, bias observation, frames.
 * Pure: no syscalls, no clock, no allocation, no printing (see hc_core.h).
 */
#include "hc_core.h"

#include <math.h>
#include <string.h>

#include "hc_state.h"
#include "hc_wrap.h"

static const double k_earth_rate_rad_s = HC_EARTH_RATE_RAD_S;

/* ---------------------------------------------------------------- helpers */

/* Matrices are row-major double[9]: m[3 * i + j] is C_(i+1)(j+1). */
static double mat_det(const double *m)
{
    return m[0] * (m[4] * m[8] - m[5] * m[7]) - m[1] * (m[3] * m[8] - m[5] * m[6]) + m[2] * (m[3] * m[7] - m[4] * m[6]);
}

static double mat_ortho_error(const double *m)
{
    double worst = 0.0;
    for (int i = 0; i < 3; i++) {
        for (int j = 0; j < 3; j++) {
            const double dot = m[i] * m[j] + m[3 + i] * m[3 + j] + m[6 + i] * m[6 + j];
            const double e = fabs(dot - ((i == j) ? 1.0 : 0.0));
            worst = (e > worst) ? e : worst;
        }
    }
    return worst;
}

/* C = Rz(heading) Ry(pitch) Rx(roll). */
static void matrix_from_entry(double m[9], double pitch, double roll, double heading)
{
    const double cp = cos(pitch), sp = sin(pitch);
    const double cr = cos(roll), sr = sin(roll);
    const double ch = cos(heading), sh = sin(heading);
    m[0] = cp * ch;
    m[1] = sr * sp * ch - cr * sh;
    m[2] = cr * sp * ch + sr * sh;
    m[3] = cp * sh;
    m[4] = sr * sp * sh + cr * ch;
    m[5] = cr * sp * sh - sr * ch;
    m[6] = -sp;
    m[7] = sr * cp;
    m[8] = cr * cp;
}

/* Earth rate seen in body axes: C^T * Omega_n (rad/s). */
static void earth_rate_body(const hc_state_t *s, double out[3])
{
    double m[9];
    hc_att_matrix(&s->att, m);
    for (int i = 0; i < 3; i++) {
        out[i] =
            m[i] * s->earth_rate_n_rad_s[0] + m[3 + i] * s->earth_rate_n_rad_s[1] + m[6 + i] * s->earth_rate_n_rad_s[2];
    }
}

static uint32_t rad_to_bam(double rad)
{
    double turns = rad / (2.0 * k_pi);
    turns -= floor(turns);
    const long long v = llround(turns * 4294967296.0);
    return (uint32_t)((unsigned long long)v & 0xFFFFFFFFull);
}

/* ---------------------------------------------------------------- numeric API */

size_t hc_state_size(void)
{
    return sizeof(hc_state_t);
}

size_t hc_config_size(void)
{
    return sizeof(hc_config_t);
}

size_t hc_attitude_size(void)
{
    return sizeof(hc_attitude_t);
}

size_t hc_frame_size(void)
{
    return sizeof(hc_frame_t);
}

hc_us_t hc_clamp_time(hc_us_t t)
{
    return (t < 0) ? 0 : (t > HC_US_MAX) ? HC_US_MAX : t;
}

void hc_init(hc_state_t *s, hc_us_t now_us)
{
    now_us = hc_clamp_time(now_us);
    memset(s, 0, sizeof *s);
    s->cfg.sample_period_us = 10000u;
    s->cfg.lsb_rad = 0.06 / k_rad_to_deg;
    s->cfg.algorithm = HC_ALG_SECOND_ORDER;
    s->cfg.arithmetic = HC_ARITH_DOUBLE;
    s->cfg.rounding = 1u;
    s->cfg.orthonormalize = 0u;
    s->cfg.update_divider = 1u;
    s->mode = HC_MODE_IDLE;
    s->restarted = true;
    s->prev_us = -1;
    const double identity[9] = {1, 0, 0, 0, 1, 0, 0, 0, 1};
    const double no_earth[3] = {0.0, 0.0, 0.0};
    hc_att_init(&s->att, &s->cfg, identity, no_earth, 0.0);
    s->boot_us = now_us;
    s->next_health_us = now_us;
    s->next_counters_us = now_us;
    s->next_heartbeat_us = now_us;
    s->next_config_us = now_us;
}

bool hc_configure(hc_state_t *s, const hc_config_t *cfg)
{
    const bool ok = s->mode == HC_MODE_IDLE && hc_att_supported(cfg);
    s->config_error = !ok;
    if (!ok) {
        hc_count(s, HC_CNT_CONFIGS_REFUSED);
        return false;
    }
    s->cfg = *cfg;
    s->restarted = false;
    return true;
}

bool hc_set_entry(hc_state_t *s, uint8_t item, double value_rad)
{
    static const double limit_deg[4][2] = {{-90.0, 90.0}, {-90.0, 90.0}, {-180.0, 180.0}, {0.0, 360.0}};
    const double deg = value_rad * k_rad_to_deg;
    if (item > 3u || !(deg >= limit_deg[item][0] && deg <= limit_deg[item][1])) {
        hc_count(s, HC_CNT_ENTRIES_REJECTED);
        return false;
    }
    s->entry_rad[item] = value_rad;
    s->entry_have = (uint8_t)(s->entry_have | (1u << item));
    return true;
}

static void start_observation(hc_state_t *s, uint8_t bias_est)
{
    s->bias_est = bias_est;
    memset(s->obs_angle_rad, 0, sizeof s->obs_angle_rad);
    memset(s->obs_sum_at, 0, sizeof s->obs_sum_at);
    memset(s->obs_sum_at2, 0, sizeof s->obs_sum_at2);
    s->obs_time_s = 0.0;
    s->obs_sum_t2 = s->obs_sum_t3 = s->obs_sum_t4 = 0.0;
    if (bias_est != HC_BIAS_EST_NONE) {
        s->bias_state = HC_BIAS_STATE_OBSERVING;
    }
}

static void finish_observation(hc_state_t *s)
{
    if (s->bias_est == HC_BIAS_EST_NONE || s->obs_time_s <= 0.0) {
        if (s->bias_state == HC_BIAS_STATE_OBSERVING) {
            s->bias_state = HC_BIAS_STATE_NONE;
        }
        return;
    }
    /* BIAS: b = A(T) / T, within 2 LSB / T of the true bias (the integrator residuals at both ends
     * are below one LSB). BIAS_AND_RATE: least squares of A(t) = b t + r t^2 / 2 over the
     * observation; the bias at its end is b + r T. */
    const double det = s->obs_sum_t2 * s->obs_sum_t4 / 4.0 - s->obs_sum_t3 * s->obs_sum_t3 / 4.0;
    const bool rate = s->bias_est == HC_BIAS_EST_BIAS_AND_RATE && det > 0.0;
    for (int i = 0; i < 3; i++) {
        if (rate) {
            const double a = s->obs_sum_at[i], b = s->obs_sum_at2[i] / 2.0;
            const double b0 = (a * s->obs_sum_t4 / 4.0 - b * s->obs_sum_t3 / 2.0) / det;
            const double r = (b * s->obs_sum_t2 - a * s->obs_sum_t3 / 2.0) / det;
            s->bias_rad_s[i] = b0 + r * s->obs_time_s;
            s->bias_rate_rad_s2[i] = r;
        } else {
            s->bias_rad_s[i] = s->obs_angle_rad[i] / s->obs_time_s;
            s->bias_rate_rad_s2[i] = 0.0;
        }
    }
    s->since_obs_s = 0.0;
    s->bias_applied = true;
    s->bias_state = HC_BIAS_STATE_VALID;
}

bool hc_command(hc_state_t *s, uint8_t mode, uint8_t bias_est)
{
    const uint8_t from = s->mode;
    bool ok = bias_est <= HC_BIAS_EST_BIAS_AND_RATE;
    if (ok) {
        switch ((hc_mode_t)mode) {
        case HC_MODE_IDLE: s->have_prev = false; break;
        case HC_MODE_ALIGN:
            ok = s->entry_have == 0x0Fu;
            if (ok) {
                const double lat = s->entry_rad[0];
                double m[9];
                matrix_from_entry(m, s->entry_rad[1], s->entry_rad[2], s->entry_rad[3]);
                s->earth_rate_n_rad_s[0] = k_earth_rate_rad_s * cos(lat);
                s->earth_rate_n_rad_s[1] = 0.0;
                s->earth_rate_n_rad_s[2] = -k_earth_rate_rad_s * sin(lat);
                hc_att_init(&s->att, &s->cfg, m, s->earth_rate_n_rad_s, lat);
                memset(s->bias_rad_s, 0, sizeof s->bias_rad_s);
                memset(s->bias_rate_rad_s2, 0, sizeof s->bias_rate_rad_s2);
                s->bias_applied = false;
                s->bias_state = HC_BIAS_STATE_NONE;
                s->valid = true;
                s->numeric_fault = false;
                s->saturated = false;
                s->have_prev = false;
                start_observation(s, bias_est);
            }
            break;
        case HC_MODE_NAVIGATE:
            ok = from == HC_MODE_ALIGN || from == HC_MODE_STOP || from == HC_MODE_NAVIGATE;
            if (ok && from != HC_MODE_NAVIGATE) {
                finish_observation(s);
            }
            break;
        case HC_MODE_STOP:
            ok = from == HC_MODE_NAVIGATE || from == HC_MODE_STOP;
            if (ok && from == HC_MODE_NAVIGATE) {
                start_observation(s, bias_est);
            }
            break;
        default: ok = false; break;
        }
    }
    if (!ok) {
        hc_count(s, HC_CNT_COMMANDS_REFUSED);
        return false;
    }
    s->mode = mode;
    s->restarted = false;
    s->prev_us = -1; /* a pause around a command is legal: the next sample is counted by its sequence alone */
    return true;
}

void hc_set_lockstep(hc_state_t *s, bool lockstep)
{
    s->lockstep = lockstep;
}

/* NAVIGATE: the sensed increment less the bias correction goes to the attitude update. After a
 * sequence gap the angle of the lost samples is in this increment: it is spread evenly over the gap's
 * sample periods (constant rate over the gap), one update each, so every update sees one period. */
static void navigate(hc_state_t *s, const double sensed_rad[3], uint32_t gap)
{
    const double dt_s = (double)s->cfg.sample_period_us * 1e-6;
    /* at most HC_MAX_UPDATES_PER_SAMPLE updates; update u stands for periods[u] sample periods */
    const uint32_t updates = (gap > HC_MAX_UPDATES_PER_SAMPLE) ? HC_MAX_UPDATES_PER_SAMPLE : gap;
    if (updates < gap) {
        hc_count(s, HC_CNT_GAPS_BOUNDED);
    }
    for (uint32_t u = 0; u < updates; u++) {
        const uint32_t periods = (uint32_t)(((uint64_t)gap * (u + 1u)) / updates - ((uint64_t)gap * u) / updates);
        const double span_s = (double)periods * dt_s;
        const double t_mid = s->since_obs_s + 0.5 * span_s; /* the bias at mid-update, when it drifts */
        double dth[3];
        for (int i = 0; i < 3; i++) {
            dth[i] = sensed_rad[i] * ((double)periods / (double)gap) -
                     (s->bias_rad_s[i] + s->bias_rate_rad_s2[i] * t_mid) * span_s;
        }
        hc_att_step(&s->att, dth, periods);
        s->since_obs_s += span_s;
    }
    if (s->att.saturations != 0u) {
        s->saturated = true;
        hc_count_by(s, HC_CNT_SATURATIONS, s->att.saturations);
        s->att.saturations = 0u;
    }
    double m[9];
    hc_att_matrix(&s->att, m);
    const double det = mat_det(m);
    if (!(fabs(det - 1.0) <= 0.1)) {
        s->numeric_fault = true;
    }
}

/* ALIGN and STOP: the vehicle stands still, the matrix holds, and what the
 * sensors report beyond the expected earth rate is bias. */
static void observe(hc_state_t *s, const double sensed_rad[3], double dt_s)
{
    double earth_b[3];
    earth_rate_body(s, earth_b);
    for (int i = 0; i < 3; i++) {
        s->obs_angle_rad[i] += sensed_rad[i] - earth_b[i] * dt_s;
    }
    s->obs_time_s += dt_s;
    s->since_obs_s += dt_s; /* a STOP that estimates nothing: the bias drifts on through it */
    const double t = s->obs_time_s, t2 = t * t;
    s->obs_sum_t2 += t2;
    s->obs_sum_t3 += t2 * t;
    s->obs_sum_t4 += t2 * t2;
    for (int i = 0; i < 3; i++) {
        s->obs_sum_at[i] += s->obs_angle_rad[i] * t;
        s->obs_sum_at2[i] += s->obs_angle_rad[i] * t2;
    }
}

bool hc_ingest_counts(hc_state_t *s, const uint16_t count_now[3], uint8_t seq)
{
    return hc_ingest_counts_at(s, -1, count_now, seq);
}

/* Samples since the last accepted one: the sequence distance d, or d + 256 m when the caller's clock
 * says that much more time went by (m >= 1 only for silences of more than 128 samples, and only when the
 * samples come on the sample clock: never in lockstep, never across a command). 0: stale. */
static uint32_t samples_since(const hc_state_t *s, hc_us_t now_us, uint8_t seq)
{
    const uint32_t d = hc_seq_distance(seq, s->seq_prev);
    if (!s->lockstep && now_us >= 0 && s->prev_us >= 0 && now_us >= s->prev_us) {
        const double elapsed = (double)(now_us - s->prev_us) / (double)s->cfg.sample_period_us;
        if (elapsed > 128.0) {
            const double limit = (double)(HC_MAX_GAP_SAMPLES / 256u);
            const double m = floor((elapsed - (double)d) / 256.0 + 0.5);
            const uint32_t g = d + 256u * (uint32_t)((m > limit) ? limit : (m > 0.0) ? m : 0.0);
            return (g == 0u) ? 256u : g;
        }
    }
    return (d == 0u || d > 128u) ? 0u : d;
}

/* The angle the counts of one sample say, rad. With COUNT_CORRECTION each axis is read 1/2 LSB ahead in the
 * direction of its last pulse (the lag of an integrator with +-1 LSB thresholds): the increment takes the
 * change of that half LSB too, a whole LSB when the direction turns. */
static void read_counts(hc_state_t *s, const int32_t delta[3], double sensed_rad[3])
{
    for (int i = 0; i < 3; i++) {
        double lsb = (double)delta[i];
        if (s->cfg.count_correction != 0u && delta[i] != 0) {
            const int8_t dir = (delta[i] > 0) ? 1 : -1;
            lsb += 0.5 * (double)(dir - s->last_pulse[i]);
            s->last_pulse[i] = dir;
        }
        sensed_rad[i] = lsb * s->cfg.lsb_rad;
    }
}

bool hc_ingest_counts_at(hc_state_t *s, hc_us_t now_us, const uint16_t count_now[3], uint8_t seq)
{
    now_us = (now_us < 0) ? -1 : (now_us > HC_US_MAX) ? HC_US_MAX : now_us; /* -1: not known */
    s->gap_before = false;
    if (!s->have_prev) {
        s->have_prev = true;
        memset(s->last_pulse, 0, sizeof s->last_pulse);
    } else {
        const uint32_t gap = samples_since(s, now_us, seq);
        if (gap == 0u) {
            hc_count(s, (seq == s->seq_prev) ? HC_CNT_REJECTED_DUPLICATE : HC_CNT_REJECTED_STALE);
            return false;
        }
        const int32_t delta[3] = {hc_count_delta(count_now[0], s->count_prev[0]),
                                  hc_count_delta(count_now[1], s->count_prev[1]),
                                  hc_count_delta(count_now[2], s->count_prev[2])};
        const double max_counts =
            HC_MAX_RATE_DEG_S / k_rad_to_deg * (double)gap * (double)s->cfg.sample_period_us * 1e-6 / s->cfg.lsb_rad;
        for (int i = 0; i < 3; i++) {
            if (fabs((double)delta[i]) > max_counts) {
                hc_count(s, HC_CNT_REJECTED_IMPLAUSIBLE);
                return false;
            }
        }
        if (gap > 1u) {
            s->gap_before = true;
            hc_count_by(s, HC_CNT_SAMPLES_LOST, gap - 1u);
            hc_count(s, HC_CNT_GAP_EVENTS);
        }
        const double dt_s = (double)gap * (double)s->cfg.sample_period_us * 1e-6;
        double sensed[3];
        read_counts(s, delta, sensed);
        switch ((hc_mode_t)s->mode) {
        case HC_MODE_NAVIGATE: navigate(s, sensed, gap); break;
        case HC_MODE_ALIGN:
        case HC_MODE_STOP: observe(s, sensed, dt_s); break;
        case HC_MODE_IDLE:
        default: break;
        }
    }
    memcpy(s->count_prev, count_now, sizeof s->count_prev);
    s->seq_prev = seq;
    s->prev_us = now_us;
    s->seq_last_accepted = seq;
    hc_count(s, HC_CNT_SAMPLES_ACCEPTED);
    return true;
}

bool hc_ingest_angles(hc_state_t *s, const double dtheta_rad[3], uint32_t gap)
{
    if (s->mode != HC_MODE_NAVIGATE || gap == 0u) {
        return false;
    }
    navigate(s, dtheta_rad, gap);
    return true;
}

size_t hc_run_angles(hc_state_t *s, size_t n, const double *dtheta_rad, double *mat_nb)
{
    for (size_t k = 0; k < n; k++) {
        if (!hc_ingest_angles(s, &dtheta_rad[3u * k], 1u)) {
            return k;
        }
        if (mat_nb != NULL) {
            hc_att_matrix(&s->att, &mat_nb[9u * k]);
        }
    }
    return n;
}

void hc_attitude(const hc_state_t *s, hc_attitude_t *out)
{
    double m[9];
    hc_att_matrix(&s->att, m);
    const double c11 = m[0], c21 = m[3], c31 = m[6], c32 = m[7], c33 = m[8];
    const double sp = (c31 > 1.0) ? 1.0 : (c31 < -1.0) ? -1.0 : c31;
    out->heading_rad = atan2(c21, c11);
    out->pitch_rad = asin(-sp);
    out->roll_rad = atan2(c32, c33);
    out->heading_bam = rad_to_bam(out->heading_rad);
    out->det_minus_one = mat_det(m) - 1.0;
    out->ortho_error = mat_ortho_error(m);
}

uint32_t hc_counter(const hc_state_t *s, uint8_t id)
{
    return (id < HC_CNT_COUNT) ? s->counters[id] : 0u;
}

/* As the DBC's VAL_ table of HC_COUNTERS.COUNTER_ID (the values are checked against it in hc_frames.c;
 * tests/test_contract.py checks the names). */
static const char *const k_counter_names[] = {
    "SAMPLES_ACCEPTED", "REJECTED_CHECKSUM",    "REJECTED_LENGTH",    "REJECTED_STALE",  "SAMPLES_LOST",
    "GAP_EVENTS",       "UNKNOWN_ID",           "COMMANDS_REFUSED",   "CONFIGS_REFUSED", "ENTRIES_REJECTED",
    "TX_OVERFLOW",      "REJECTED_IMPLAUSIBLE", "REJECTED_DUPLICATE", "SATURATIONS",     "GAPS_BOUNDED",
    "RX_OVERFLOW",      "REJECTED_REMOTE",      "LINK_ERRORS",
};
_Static_assert(sizeof k_counter_names / sizeof k_counter_names[0] == HC_CNT_COUNT, "a name for every counter");

void hc_note_rx_dropped(hc_state_t *s, uint32_t n)
{
    hc_count_by(s, HC_CNT_RX_OVERFLOW, n);
}

void hc_note_remote_frame(hc_state_t *s)
{
    hc_count(s, HC_CNT_REJECTED_REMOTE);
}

void hc_note_link_error(hc_state_t *s)
{
    hc_count(s, HC_CNT_LINK_ERRORS);
}

const char *hc_counter_name(uint8_t id)
{
    return (id < HC_CNT_COUNT) ? k_counter_names[id] : "?";
}

size_t hc_run_counts(hc_state_t *s, size_t n, const uint16_t *counts, const uint8_t *seq, uint32_t *heading_bam,
                     double *mat_nb)
{
    size_t accepted = 0;
    for (size_t k = 0; k < n; k++) {
        if (hc_ingest_counts(s, &counts[3u * k], seq[k])) {
            accepted++;
        }
        if (heading_bam != NULL || mat_nb != NULL) {
            double m[9];
            hc_att_matrix(&s->att, m);
            if (heading_bam != NULL) {
                heading_bam[k] = rad_to_bam(atan2(m[3], m[0]));
            }
            if (mat_nb != NULL) {
                memcpy(&mat_nb[9u * k], m, sizeof m);
            }
        }
    }
    return accepted;
}
