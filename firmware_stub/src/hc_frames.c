/*
 * hc_frames.c: the frame API of the core: dispatch of received frames (length, CRC, handler) and the
 * reply and periodic frames, packed by the code cantools generates from dbc/heading.dbc.
 * Pure like hc_core.c (see hc_core.h).
 */
#include <math.h>
#include <string.h>

#include "hc_can.h"
#include "hc_core.h"
#include "hc_state.h"
#include "hc_wrap.h"

/* ---------------------------------------------------------------- frames */

typedef struct {
    hc_state_t *s;
    hc_frame_t *tx;
    size_t max;
    size_t n;
    hc_us_t now_us;
} outbox_t;

/* Seal a packed payload with its CRC (if the frame has one) and queue it. */
static void emit(outbox_t *o, uint32_t id, const uint8_t data[8], bool has_crc)
{
    if (o->n >= o->max) {
        hc_count(o->s, HC_CNT_TX_OVERFLOW);
        return;
    }
    hc_frame_t *f = &o->tx[o->n++];
    f->id = id;
    f->len = 8u;
    memcpy(f->data, data, 8u);
    if (has_crc) {
        f->data[7] = hc_frame_crc(f->data);
    }
}

/* ATTITUDE and ATTITUDE_TILT, the reply to an accepted sample. */
static void emit_attitude(outbox_t *o)
{
    hc_state_t *s = o->s;
    uint8_t data[8];
    hc_attitude_t att;
    hc_attitude(s, &att);

    struct hc_can_attitude_t a;
    hc_can_attitude_init(&a);
    a.heading = att.heading_bam;
    a.sequence_echo = s->seq_last_accepted;
    a.mode = s->mode;
    a.attitude_valid = s->valid ? 1u : 0u;
    a.bias_applied = s->bias_applied ? 1u : 0u;
    a.config_error = s->config_error ? 1u : 0u;
    a.numeric_fault = s->numeric_fault ? 1u : 0u;
    a.gap_before = s->gap_before ? 1u : 0u;
    a.attitude_counter = s->tx_counter[0]++;
    (void)hc_can_attitude_pack(data, &a, sizeof data);
    emit(o, HC_CAN_ATTITUDE_FRAME_ID, data, true);

    struct hc_can_attitude_tilt_t t;
    hc_can_attitude_tilt_init(&t);
    t.pitch = hc_clamp_i32(llround(att.pitch_rad * k_rad_to_deg / k_deg_per_raw_tilt), -(1 << 27), (1 << 27) - 1);
    t.roll = hc_clamp_i32(llround(att.roll_rad * k_rad_to_deg / k_deg_per_raw_tilt), -(1 << 28), (1 << 28) - 1);
    t.sequence_echo_low = (uint8_t)(s->seq_last_accepted & 0x7Fu);
    (void)hc_can_attitude_tilt_pack(data, &t, sizeof data);
    emit(o, HC_CAN_ATTITUDE_TILT_FRAME_ID, data, false);
}

static void emit_config_report(outbox_t *o)
{
    const hc_config_t *c = &o->s->cfg;
    uint8_t data[8];
    struct hc_can_hc_config_report_t r;
    hc_can_hc_config_report_init(&r);
    r.sample_period = c->sample_period_us;
    r.integ_lsb = (uint32_t)llround(c->lsb_rad * k_rad_to_deg / k_deg_per_raw_entry);
    r.algorithm = c->algorithm;
    r.arithmetic = c->arithmetic;
    r.rounding = c->rounding;
    r.orthonormalize = c->orthonormalize;
    r.update_divider = (uint8_t)(c->update_divider - 1u);
    r.count_correction = c->count_correction;
    (void)hc_can_hc_config_report_pack(data, &r, sizeof data);
    emit(o, HC_CAN_HC_CONFIG_REPORT_FRAME_ID, data, true);
}

/* Three per-axis values in rad per second (to the power given by per_hour = 3600^n) as the raw 18-bit
 * signals of HC_BIAS / HC_BIAS_RATE (0.001 deg/h or deg/h/h), clamped to their range. */
static void to_raw_deg_h(int32_t raw[3], const double v[3], double per_hour)
{
    for (int i = 0; i < 3; i++) {
        raw[i] = hc_clamp_i32(llround(v[i] * k_rad_to_deg * per_hour / k_deg_h_per_raw_bias), -131072, 131071);
    }
}

/* HC_HEALTH (det(C) - 1 and orthogonality of the matrix in force), HC_BIAS and HC_BIAS_RATE. */
static void emit_health(outbox_t *o)
{
    hc_state_t *s = o->s;
    hc_attitude_t m;
    hc_attitude(s, &m);
    uint8_t data[8];

    struct hc_can_hc_health_t h;
    hc_can_hc_health_init(&h);
    h.det_minus_one = (float)m.det_minus_one;
    h.mode = s->mode;
    h.bias_state = s->bias_state;
    h.ortho_error = (uint16_t)hc_clamp_i32(llround(m.ortho_error * 1e6), 0, 2047);
    h.health_counter = s->tx_counter[1]++;
    (void)hc_can_hc_health_pack(data, &h, sizeof data);
    emit(o, HC_CAN_HC_HEALTH_FRAME_ID, data, true);

    int32_t v[3];
    to_raw_deg_h(v, s->bias_rad_s, 3600.0); /* rad/s -> deg/h; the CRC is sealed by emit */
    const struct hc_can_hc_bias_t b = {.bias_x = v[0], .bias_y = v[1], .bias_z = v[2], .bias_state = s->bias_state};
    (void)hc_can_hc_bias_pack(data, &b, sizeof data);
    emit(o, HC_CAN_HC_BIAS_FRAME_ID, data, true);

    to_raw_deg_h(v, s->bias_rate_rad_s2, 3600.0 * 3600.0); /* rad/s^2 -> deg/h/h */
    const struct hc_can_hc_bias_rate_t r = {
        .rate_x = v[0], .rate_y = v[1], .rate_z = v[2], .bias_state = s->bias_state};
    (void)hc_can_hc_bias_rate_pack(data, &r, sizeof data);
    emit(o, HC_CAN_HC_BIAS_RATE_FRAME_ID, data, true);
}

static void emit_counters(outbox_t *o)
{
    hc_state_t *s = o->s;
    uint8_t data[8];
    for (uint8_t id = 0; id < HC_CNT_COUNT; id++) {
        struct hc_can_hc_counters_t c;
        hc_can_hc_counters_init(&c);
        c.counter_id = id;
        c.counter_value = s->counters[id];
        c.counters_counter = s->tx_counter[2]++;
        (void)hc_can_hc_counters_pack(data, &c, sizeof data);
        emit(o, HC_CAN_HC_COUNTERS_FRAME_ID, data, true);
    }
}

static void emit_heartbeat(outbox_t *o, hc_us_t now_us)
{
    hc_state_t *s = o->s;
    uint8_t data[8];
    struct hc_can_hc_heartbeat_t h;
    hc_can_hc_heartbeat_init(&h);
    h.uptime = (uint32_t)((uint64_t)((now_us - s->boot_us) / 1000) & 0xFFFFFFFFu);
    h.mode = s->mode;
    h.restarted = s->restarted ? 1u : 0u;
    h.saturated = s->saturated ? 1u : 0u;
    h.protocol_version = HC_PROTOCOL_VERSION;
    h.heartbeat_counter = s->tx_counter[3]++;
    (void)hc_can_hc_heartbeat_pack(data, &h, sizeof data);
    emit(o, HC_CAN_HC_HEARTBEAT_FRAME_ID, data, true);
}

static void on_counts(outbox_t *o, const uint8_t *data)
{
    struct hc_can_integ_counts_t m;
    (void)hc_can_integ_counts_unpack(&m, data, 8u);
    const uint16_t c[3] = {m.count_x, m.count_y, m.count_z};
    if (hc_ingest_counts_at(o->s, o->now_us, c, m.sequence)) {
        emit_attitude(o);
    }
}

static void on_command(outbox_t *o, const uint8_t *data)
{
    struct hc_can_hc_command_t m;
    (void)hc_can_hc_command_unpack(&m, data, 8u);
    if (m.reset_counters) {
        memset(o->s->counters, 0, sizeof o->s->counters);
    }
    hc_set_lockstep(o->s, m.lockstep != 0u);
    (void)hc_command(o->s, m.mode_request, m.bias_estimation);
    if (m.report_request) {
        emit_config_report(o);
        emit_health(o);
        emit_counters(o);
    }
}

static void on_entry(outbox_t *o, const uint8_t *data)
{
    struct hc_can_align_entry_t m;
    (void)hc_can_align_entry_unpack(&m, data, 8u);
    double deg;
    switch (m.entry_item) {
    case 0u: deg = (double)m.latitude * k_deg_per_raw_entry; break;
    case 1u: deg = (double)m.pitch * k_deg_per_raw_entry; break;
    case 2u: deg = (double)m.roll * k_deg_per_raw_entry; break;
    case 3u: deg = (double)m.heading * k_deg_per_raw_entry; break;
    default: deg = (double)NAN; break;
    }
    (void)hc_set_entry(o->s, m.entry_item, deg / k_rad_to_deg);
}

static void on_config(outbox_t *o, const uint8_t *data)
{
    struct hc_can_hc_config_t m;
    (void)hc_can_hc_config_unpack(&m, data, 8u);
    const hc_config_t cfg = {
        .sample_period_us = m.sample_period,
        .lsb_rad = (double)m.integ_lsb * k_deg_per_raw_entry / k_rad_to_deg,
        .algorithm = m.algorithm,
        .arithmetic = m.arithmetic,
        .rounding = m.rounding,
        .orthonormalize = m.orthonormalize,
        .update_divider = (uint8_t)(m.update_divider + 1u),
        .count_correction = m.count_correction,
    };
    (void)hc_configure(o->s, &cfg);
    emit_config_report(o);
}

size_t hc_handle_frame(hc_state_t *s, hc_us_t now_us, uint32_t id, const uint8_t *data, size_t len, hc_frame_t *tx,
                       size_t tx_max)
{
    now_us = hc_clamp_time(now_us);
    outbox_t o = {s, tx, tx_max, 0u, now_us};
    void (*handler)(outbox_t *, const uint8_t *) = NULL;
    switch (id) {
    case HC_CAN_INTEG_COUNTS_FRAME_ID: handler = on_counts; break;
    case HC_CAN_HC_COMMAND_FRAME_ID: handler = on_command; break;
    case HC_CAN_ALIGN_ENTRY_FRAME_ID: handler = on_entry; break;
    case HC_CAN_HC_CONFIG_FRAME_ID: handler = on_config; break;
    default:
        if (id < HC_UNIT_IDS_FIRST || id > HC_UNIT_IDS_LAST) { /* the unit's own range, handed back: not counted */
            hc_count(s, HC_CNT_UNKNOWN_ID);
        }
        return 0u;
    }
    if (len != 8u || data == NULL) {
        hc_count(s, HC_CNT_REJECTED_LENGTH);
        return 0u;
    }
    if (hc_frame_crc(data) != data[7]) {
        hc_count(s, HC_CNT_REJECTED_CHECKSUM);
        return 0u;
    }
    handler(&o, data);
    return o.n;
}

/* Next deadline one period on; a caller that fell behind resynchronises. Times are within 0..HC_US_MAX
 * (hc_clamp_time), so the sums cannot overflow. */
static hc_us_t next_deadline(hc_us_t deadline, hc_us_t now_us, hc_us_t period)
{
    deadline += period;
    return (deadline <= now_us) ? now_us + period : deadline;
}

size_t hc_poll(hc_state_t *s, hc_us_t now_us, hc_frame_t *tx, size_t tx_max)
{
    now_us = hc_clamp_time(now_us);
    outbox_t o = {s, tx, tx_max, 0u, now_us};
    if (now_us >= s->next_heartbeat_us) {
        emit_heartbeat(&o, now_us);
        s->next_heartbeat_us = next_deadline(s->next_heartbeat_us, now_us, HC_HEARTBEAT_PERIOD_US);
    }
    if (now_us >= s->next_health_us) {
        emit_health(&o);
        s->next_health_us = next_deadline(s->next_health_us, now_us, HC_HEALTH_PERIOD_US);
    }
    if (now_us >= s->next_counters_us) {
        emit_counters(&o);
        s->next_counters_us = next_deadline(s->next_counters_us, now_us, HC_COUNTERS_PERIOD_US);
    }
    if (now_us >= s->next_config_us) {
        emit_config_report(&o);
        s->next_config_us = next_deadline(s->next_config_us, now_us, HC_CONFIG_PERIOD_US);
    }
    return o.n;
}

/* The core's enumerations are the DBC's value tables (the generated choice macros). */
_Static_assert(HC_MODE_IDLE == HC_CAN_HC_COMMAND_MODE_REQUEST_IDLE_CHOICE, "MODE");
_Static_assert(HC_MODE_ALIGN == HC_CAN_HC_COMMAND_MODE_REQUEST_ALIGN_CHOICE, "MODE");
_Static_assert(HC_MODE_NAVIGATE == HC_CAN_HC_COMMAND_MODE_REQUEST_NAVIGATE_CHOICE, "MODE");
_Static_assert(HC_MODE_STOP == HC_CAN_HC_COMMAND_MODE_REQUEST_STOP_CHOICE, "MODE");
_Static_assert(HC_BIAS_EST_NONE == HC_CAN_HC_COMMAND_BIAS_ESTIMATION_NONE_CHOICE, "BIAS_ESTIMATION");
_Static_assert(HC_BIAS_EST_BIAS == HC_CAN_HC_COMMAND_BIAS_ESTIMATION_BIAS_CHOICE, "BIAS_ESTIMATION");
_Static_assert(HC_BIAS_EST_BIAS_AND_RATE == HC_CAN_HC_COMMAND_BIAS_ESTIMATION_BIAS_AND_RATE_CHOICE, "BIAS_ESTIMATION");
_Static_assert(HC_BIAS_STATE_NONE == HC_CAN_HC_HEALTH_BIAS_STATE_NONE_CHOICE, "BIAS_STATE");
_Static_assert(HC_BIAS_STATE_OBSERVING == HC_CAN_HC_HEALTH_BIAS_STATE_OBSERVING_CHOICE, "BIAS_STATE");
_Static_assert(HC_BIAS_STATE_VALID == HC_CAN_HC_HEALTH_BIAS_STATE_VALID_CHOICE, "BIAS_STATE");
_Static_assert(HC_ALG_FIRST_ORDER == HC_CAN_HC_CONFIG_ALGORITHM_FIRST_ORDER_CHOICE, "ALGORITHM");
_Static_assert(HC_ALG_SECOND_ORDER == HC_CAN_HC_CONFIG_ALGORITHM_SECOND_ORDER_CHOICE, "ALGORITHM");
_Static_assert(HC_ALG_EXACT == HC_CAN_HC_CONFIG_ALGORITHM_EXACT_CHOICE, "ALGORITHM");
_Static_assert(HC_ALG_CONING_1_12 == HC_CAN_HC_CONFIG_ALGORITHM_CONING_1_12_CHOICE, "ALGORITHM");
_Static_assert(HC_ALG_CONING_TWO_PREVIOUS == HC_CAN_HC_CONFIG_ALGORITHM_CONING_TWO_PREVIOUS_CHOICE, "ALGORITHM");
_Static_assert(HC_ALG_INERTIAL_APPENDIX_B == HC_CAN_HC_CONFIG_ALGORITHM_INERTIAL_APPENDIX_B_CHOICE, "ALGORITHM");
_Static_assert(HC_ARITH_DOUBLE == HC_CAN_HC_CONFIG_ARITHMETIC_DOUBLE_CHOICE, "ARITHMETIC");
_Static_assert(HC_ARITH_FLOAT == HC_CAN_HC_CONFIG_ARITHMETIC_FLOAT_CHOICE, "ARITHMETIC");
_Static_assert(HC_ARITH_FIXED32 == HC_CAN_HC_CONFIG_ARITHMETIC_FIXED32_CHOICE, "ARITHMETIC");
_Static_assert(HC_ARITH_FIXED24 == HC_CAN_HC_CONFIG_ARITHMETIC_FIXED24_CHOICE, "ARITHMETIC");
_Static_assert(HC_CNT_SAMPLES_ACCEPTED == HC_CAN_HC_COUNTERS_COUNTER_ID_SAMPLES_ACCEPTED_CHOICE, "COUNTER_ID");
_Static_assert(HC_CNT_REJECTED_CHECKSUM == HC_CAN_HC_COUNTERS_COUNTER_ID_REJECTED_CHECKSUM_CHOICE, "COUNTER_ID");
_Static_assert(HC_CNT_REJECTED_LENGTH == HC_CAN_HC_COUNTERS_COUNTER_ID_REJECTED_LENGTH_CHOICE, "COUNTER_ID");
_Static_assert(HC_CNT_REJECTED_STALE == HC_CAN_HC_COUNTERS_COUNTER_ID_REJECTED_STALE_CHOICE, "COUNTER_ID");
_Static_assert(HC_CNT_SAMPLES_LOST == HC_CAN_HC_COUNTERS_COUNTER_ID_SAMPLES_LOST_CHOICE, "COUNTER_ID");
_Static_assert(HC_CNT_GAP_EVENTS == HC_CAN_HC_COUNTERS_COUNTER_ID_GAP_EVENTS_CHOICE, "COUNTER_ID");
_Static_assert(HC_CNT_UNKNOWN_ID == HC_CAN_HC_COUNTERS_COUNTER_ID_UNKNOWN_ID_CHOICE, "COUNTER_ID");
_Static_assert(HC_CNT_COMMANDS_REFUSED == HC_CAN_HC_COUNTERS_COUNTER_ID_COMMANDS_REFUSED_CHOICE, "COUNTER_ID");
_Static_assert(HC_CNT_CONFIGS_REFUSED == HC_CAN_HC_COUNTERS_COUNTER_ID_CONFIGS_REFUSED_CHOICE, "COUNTER_ID");
_Static_assert(HC_CNT_ENTRIES_REJECTED == HC_CAN_HC_COUNTERS_COUNTER_ID_ENTRIES_REJECTED_CHOICE, "COUNTER_ID");
_Static_assert(HC_CNT_TX_OVERFLOW == HC_CAN_HC_COUNTERS_COUNTER_ID_TX_OVERFLOW_CHOICE, "COUNTER_ID");
_Static_assert(HC_CNT_REJECTED_IMPLAUSIBLE == HC_CAN_HC_COUNTERS_COUNTER_ID_REJECTED_IMPLAUSIBLE_CHOICE, "COUNTER_ID");
_Static_assert(HC_CNT_REJECTED_DUPLICATE == HC_CAN_HC_COUNTERS_COUNTER_ID_REJECTED_DUPLICATE_CHOICE, "COUNTER_ID");
_Static_assert(HC_CNT_SATURATIONS == HC_CAN_HC_COUNTERS_COUNTER_ID_SATURATIONS_CHOICE, "COUNTER_ID");
_Static_assert(HC_CNT_GAPS_BOUNDED == HC_CAN_HC_COUNTERS_COUNTER_ID_GAPS_BOUNDED_CHOICE, "COUNTER_ID");
_Static_assert(HC_CNT_RX_OVERFLOW == HC_CAN_HC_COUNTERS_COUNTER_ID_RX_OVERFLOW_CHOICE, "COUNTER_ID");
_Static_assert(HC_CNT_REJECTED_REMOTE == HC_CAN_HC_COUNTERS_COUNTER_ID_REJECTED_REMOTE_CHOICE, "COUNTER_ID");
_Static_assert(HC_CNT_LINK_ERRORS == HC_CAN_HC_COUNTERS_COUNTER_ID_LINK_ERRORS_CHOICE, "COUNTER_ID");
_Static_assert(HC_CNT_COUNT == HC_CNT_LINK_ERRORS + 1, "COUNTER_ID: a counter the DBC does not name");

size_t hc_handle_frames(hc_state_t *s, size_t n, const hc_us_t *now_us, const uint32_t *id, const uint8_t *data,
                        hc_frame_t *tx, uint32_t *src, size_t tx_max, size_t *n_done)
{
    size_t out = 0u;
    size_t i = 0u;
    /* Room for the most one frame can bring: what falls due (hc_poll) and the frame's own replies. */
    const size_t room = 2u * (size_t)HC_TX_MAX;
    for (; i < n && tx_max - out >= room; ++i) {
        const size_t polled = hc_poll(s, now_us[i], tx + out, tx_max - out);
        const size_t replied =
            hc_handle_frame(s, now_us[i], id[i], data + 8u * i, 8u, tx + out + polled, tx_max - out - polled);
        for (size_t j = 0u; j < polled + replied; ++j) {
            src[out + j] = (uint32_t)i;
        }
        out += polled + replied;
    }
    *n_done = i;
    return out;
}
