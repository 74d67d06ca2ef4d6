/*
 * hc_state.h: the heading computer's state and the helpers its source files share (private to src/;
 * the shell sees hc_state_t as opaque, the C tests read it white-box).
 */
#ifndef HC_STATE_H
#define HC_STATE_H

#include <stdbool.h>
#include <stdint.h>

#include "hc_attitude.h"
#include "hc_core.h"

struct hc_state {
    hc_config_t cfg;
    uint8_t mode;       /* hc_mode_t */
    uint8_t bias_est;   /* hc_bias_est_t, as last commanded */
    uint8_t bias_state; /* hc_bias_state_t */
    bool valid;         /* matrix built from an alignment entry */
    bool bias_applied;
    bool config_error;
    bool numeric_fault;
    bool gap_before;
    bool saturated; /* the fixed-point arithmetic saturated since the last ALIGN */
    bool restarted; /* true from hc_init until the first accepted command */

    hc_att_t att; /* the matrix, in the configured algorithm and arithmetic */
    double earth_rate_n_rad_s[3];
    double bias_rad_s[3];

    /* bias observation (ALIGN, STOP): A(t), the sensed angle net of the expected earth rate,
     * and the sums of the least-squares fit A(t) = b t + r t^2 / 2 */
    double obs_angle_rad[3];
    double obs_time_s;
    double obs_sum_t2, obs_sum_t3, obs_sum_t4;
    double obs_sum_at[3], obs_sum_at2[3];
    double bias_rate_rad_s2[3]; /* BIAS_AND_RATE: the bias changes by this per second */
    double since_obs_s;         /* time since the observation ended (NAVIGATE, and STOPs that estimate nothing) */

    /* alignment entry, radians: latitude, pitch, roll, heading */
    double entry_rad[4];
    uint8_t entry_have; /* bit i set: item i received */

    bool have_prev;
    int8_t last_pulse[3]; /* the direction of each axis's last count (+1, -1; 0: none since the baseline) */
    bool lockstep; /* the bench sends samples when it is ready, not on the sample clock: count by sequence alone */
    uint16_t count_prev[3];
    uint8_t seq_prev;
    hc_us_t prev_us; /* when the last sample was accepted, by the caller's clock (-1: not known) */
    uint8_t seq_last_accepted;

    uint32_t counters[HC_CNT_COUNT];

    hc_us_t boot_us;
    hc_us_t next_health_us;
    hc_us_t next_counters_us;
    hc_us_t next_heartbeat_us;
    hc_us_t next_config_us;
    uint8_t tx_counter[4]; /* rolling counters: attitude, health, counters, heartbeat */
};

_Static_assert(sizeof(struct hc_state) <= HC_STATE_BYTES, "HC_STATE_BYTES is too small for the state");
_Static_assert(_Alignof(struct hc_state) <= _Alignof(max_align_t), "the state needs more than max_align_t");

static const double k_pi = 3.14159265358979323846;
static const double k_rad_to_deg = 180.0 / 3.14159265358979323846;
static const double k_deg_per_raw_entry = 1e-7;               /* ALIGN_ENTRY, HC_CONFIG INTEG_LSB */
static const double k_deg_h_per_raw_bias = 0.001;             /* HC_BIAS */
static const double k_deg_per_raw_tilt = 360.0 / 536870912.0; /* 2^-29 turn */

/* now_us clamped into 0..HC_US_MAX: every time the core keeps is in that range, so no sum overflows. */
hc_us_t hc_clamp_time(hc_us_t t);

static inline void hc_count(hc_state_t *s, hc_counter_id_t id)
{
    if (s->counters[id] != UINT32_MAX) {
        s->counters[id]++;
    }
}

/* n more, saturating like hc_count (a counter never wraps) */
static inline void hc_count_by(hc_state_t *s, hc_counter_id_t id, uint32_t n)
{
    const uint64_t total = (uint64_t)s->counters[id] + n;
    s->counters[id] = (total > UINT32_MAX) ? UINT32_MAX : (uint32_t)total;
}

static inline int32_t hc_clamp_i32(long long v, int32_t lo, int32_t hi)
{
    return (v < lo) ? lo : (v > hi) ? hi : (int32_t)v;
}

#endif /* HC_STATE_H */
