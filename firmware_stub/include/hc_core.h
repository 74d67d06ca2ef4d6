/*
 * hc_core.h: the pure core of the heading computer (report HDL-CR-80-384-1).
 *
 * The core never reads a clock or a socket, never prints and never allocates:
 * the caller passes time (monotonic microseconds) and frames in, and gets
 * frames out. Problems are reported through counters (hc_counter_id_t), never
 * by failing. Every input is safe: any bytes, any length, any time (a time
 * outside 0..HC_US_MAX is clamped into it; one going back is taken as no time),
 * and the work one call does is bounded (HC_MAX_UPDATES_PER_SAMPLE).
 *
 * Conventions, said once here:
 *   frames  body X, Y, Z = forward, right, down; NAV = north, east, down.
 *   mat_nb  the direction-cosine matrix C of SPEC 2, body -> NAV:
 *           v_n = mat_nb * v_b; heading = atan2(C21, C11).
 *   angles  radians inside the core; degrees only where dbc/heading.dbc says so.
 *   time    navigation time is counted in samples (a sequence gap of n stands
 *           for n sample periods). now_us schedules the periodic frames and,
 *           for gaps past what the 8-bit sequence can tell (more than 128
 *           samples), says how many samples a silence held.
 *
 * Two ways to drive it:
 *   - frames:  hc_handle_frame() for every received frame, hc_poll() often;
 *              both write reply frames into a caller array of HC_TX_MAX.
 *   - numbers: hc_configure(), hc_set_entry(), hc_command(), hc_ingest_counts()
 *              and hc_run_counts() (a batch, for in-process studies).
 */
#ifndef HC_CORE_H
#define HC_CORE_H

#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

typedef int64_t hc_us_t; /* monotonic microseconds */

typedef enum {
    HC_ALG_FIRST_ORDER = 0,
    HC_ALG_SECOND_ORDER = 1,
    HC_ALG_EXACT = 2,
    HC_ALG_CONING_1_12 = 3,
    HC_ALG_CONING_TWO_PREVIOUS = 4,
    HC_ALG_INERTIAL_APPENDIX_B = 5,
    HC_ALG_COUNT = 6
} hc_algorithm_t;

typedef enum {
    HC_ARITH_DOUBLE = 0,
    HC_ARITH_FLOAT = 1,
    HC_ARITH_FIXED32 = 2,
    HC_ARITH_FIXED24 = 3,
    HC_ARITH_COUNT = 4
} hc_arithmetic_t;

typedef struct {
    uint32_t sample_period_us;
    double lsb_rad;           /* angle of one count */
    uint8_t algorithm;        /* hc_algorithm_t */
    uint8_t arithmetic;       /* hc_arithmetic_t */
    uint8_t rounding;         /* 0 truncate, 1 nearest (fixed point) */
    uint8_t orthonormalize;   /* 1: C <- C - (C C^T - I) C / 2 after each update */
    uint8_t update_divider;   /* 1..8 */
    uint8_t count_correction; /* 1: each axis's counts read 1/2 LSB ahead in the direction of its last pulse */
} hc_config_t;

#define HC_PROTOCOL_VERSION 2u
#define HC_HEALTH_FRAMES    3u     /* HC_HEALTH, HC_BIAS, HC_BIAS_RATE */
#define HC_TX_MAX           24u    /* reply frames one call can produce, at most */
#define HC_UNIT_IDS_FIRST   0x200u /* the unit's own standard ids (0x200 - 0x3FF): ignored if handed back, */
#define HC_UNIT_IDS_LAST    0x3FFu /* never counted as UNKNOWN_ID (docs/CONTRACT.md, the bus) */

#define HC_HEALTH_PERIOD_US       100000             /* HC_HEALTH, HC_BIAS, HC_BIAS_RATE */
#define HC_COUNTERS_PERIOD_US     1000000            /* all HC_COUNTERS */
#define HC_MAX_RATE_DEG_S         1000.0             /* counts moving faster than this are a corrupted frame */
#define HC_US_MAX                 ((hc_us_t)1 << 62) /* the latest time the core takes (146,000 years) */
#define HC_MAX_GAP_SAMPLES        (1u << 24)         /* a silence counts as at most this many samples (46 h at 10 ms) */
#define HC_MAX_UPDATES_PER_SAMPLE 256u               /* a gap is spread over at most this many matrix updates */
#define HC_HEARTBEAT_PERIOD_US    500000
#define HC_EARTH_RATE_RAD_S       7.292115e-5 /* SPEC 2: the earth's rotation */
#define HC_CONFIG_PERIOD_US       1000000

/* Values of the DBC's enumerations (VAL_ tables of dbc/heading.dbc). */
typedef enum { HC_MODE_IDLE = 0, HC_MODE_ALIGN = 1, HC_MODE_NAVIGATE = 2, HC_MODE_STOP = 3 } hc_mode_t;

typedef enum { HC_BIAS_EST_NONE = 0, HC_BIAS_EST_BIAS = 1, HC_BIAS_EST_BIAS_AND_RATE = 2 } hc_bias_est_t;

typedef enum { HC_BIAS_STATE_NONE = 0, HC_BIAS_STATE_OBSERVING = 1, HC_BIAS_STATE_VALID = 2 } hc_bias_state_t;

typedef enum {
    HC_CNT_SAMPLES_ACCEPTED = 0,
    HC_CNT_REJECTED_CHECKSUM = 1,     /* any frame whose CRC failed */
    HC_CNT_REJECTED_LENGTH = 2,       /* any known frame whose DLC is not 8 */
    HC_CNT_REJECTED_STALE = 3,        /* INTEG_COUNTS older than the last */
    HC_CNT_SAMPLES_LOST = 4,          /* samples missing in sequence gaps, total */
    HC_CNT_GAP_EVENTS = 5,            /* sequence gaps */
    HC_CNT_UNKNOWN_ID = 6,            /* frames with an id the unit does not receive */
    HC_CNT_COMMANDS_REFUSED = 7,      /* mode requests not allowed from the mode in force */
    HC_CNT_CONFIGS_REFUSED = 8,       /* HC_CONFIG outside IDLE or asking for what is not built */
    HC_CNT_ENTRIES_REJECTED = 9,      /* ALIGN_ENTRY items out of range */
    HC_CNT_TX_OVERFLOW = 10,          /* reply frames that did not fit the caller's array */
    HC_CNT_REJECTED_IMPLAUSIBLE = 11, /* INTEG_COUNTS whose counts moved faster than HC_MAX_RATE_DEG_S */
    HC_CNT_REJECTED_DUPLICATE = 12,   /* INTEG_COUNTS repeating the last sequence number */
    HC_CNT_SATURATIONS = 13,          /* fixed-point values clamped to their word (the matrix, an increment) */
    HC_CNT_GAPS_BOUNDED = 14,         /* gaps longer than HC_MAX_UPDATES_PER_SAMPLE updates, spread over fewer */
    HC_CNT_RX_OVERFLOW = 15,          /* frames the shell's receive queue dropped (SO_RXQ_OVFL), told by the shell */
    HC_CNT_REJECTED_REMOTE = 16,      /* remote (RTR) and error frames, told by the shell */
    HC_CNT_LINK_ERRORS = 17,          /* malformed lines on a serial link (SLCAN), told by the shell */
    HC_CNT_COUNT = 18
} hc_counter_id_t;

typedef struct {
    uint32_t id;
    uint8_t len;
    uint8_t data[8];
} hc_frame_t;

/* The unit's state. Opaque: the caller gives it memory of HC_STATE_BYTES, suitably aligned
 * (hc_state_storage_t), and touches it only through the functions below. */
typedef struct hc_state hc_state_t;
#define HC_STATE_BYTES 1024u
typedef union {
    max_align_t align;
    unsigned char bytes[HC_STATE_BYTES];
} hc_state_storage_t;

typedef struct {
    double heading_rad; /* atan2(C21, C11), -pi..pi */
    double pitch_rad;   /* asin(-C31) */
    double roll_rad;    /* atan2(C32, C33) */
    uint32_t heading_bam;
    double det_minus_one;
    double ortho_error; /* max |(C^T C - I)ij| */
} hc_attitude_t;

/* Start (or restart) the unit: IDLE, default configuration (10 ms, 0.06 deg,
 * second order, double), all counters zero, RESTARTED set. */
void hc_init(hc_state_t *s, hc_us_t now_us);
size_t hc_state_size(void);
/* Sizes of the public structs, for bindings to check their layouts against (bench/unit/core.py). */
size_t hc_config_size(void);
size_t hc_attitude_size(void);
size_t hc_frame_size(void);

/* Numeric API. Each returns false, counting the reason, when refused. */
bool hc_configure(hc_state_t *s, const hc_config_t *cfg);
bool hc_set_entry(hc_state_t *s, uint8_t item, double value_rad);
/* An accepted command also resets the time reference of the silence rule below: the first sample after
 * it is counted by its sequence distance alone (the bench may pause around a command). */
bool hc_command(hc_state_t *s, uint8_t mode, uint8_t bias_est);
/* HC_COMMAND's LOCKSTEP: true while the bench sends each sample when it is ready rather than on the
 * sample clock; lost samples are then counted by the sequence alone (the silence rule is off). */
void hc_set_lockstep(hc_state_t *s, bool lockstep);
/* One sample of the three counters. Returns false if rejected (stale, implausible). */
bool hc_ingest_counts(hc_state_t *s, const uint16_t count[3], uint8_t seq);
/* The same, with the time it arrived: unless in lockstep, a sequence gap of more than 128 samples (a
 * silence of the bus) is then told from that time (gap = the sequence distance plus the multiple of 256 the elapsed
 * time says), where the bare sequence number could not tell it. */
bool hc_ingest_counts_at(hc_state_t *s, hc_us_t now_us, const uint16_t count[3], uint8_t seq);
/* Exact angle increments (rad, body axes, as sensed: earth rate included) standing for gap
 * samples, bypassing the counters (benchmarks, studies). NAVIGATE only; false otherwise. */
bool hc_ingest_angles(hc_state_t *s, const double dtheta_rad[3], uint32_t gap);
/* Batch of n exact increments (n x 3), one sample each; mat_nb (n x 9 or NULL) receives the
 * matrix after each. Returns how many were taken (stops at the first refused). */
size_t hc_run_angles(hc_state_t *s, size_t n, const double *dtheta_rad, double *mat_nb);
void hc_attitude(const hc_state_t *s, hc_attitude_t *out);
/* Value of one cumulative counter (0 for an unknown id), and its name as the DBC's COUNTER_ID table
 * gives it ("?" for an unknown id). */
uint32_t hc_counter(const hc_state_t *s, uint8_t id);
const char *hc_counter_name(uint8_t id);
/* What the shell saw below the frame API: frames its receive queue dropped (n more), and a remote or
 * error frame it did not hand in. Counted (RX_OVERFLOW, REJECTED_REMOTE) like every other loss. */
void hc_note_rx_dropped(hc_state_t *s, uint32_t n);
void hc_note_remote_frame(hc_state_t *s);
/* A shell on a serial link (firmware_stub/target: SLCAN) that dropped a malformed line: LINK_ERRORS. */
void hc_note_link_error(hc_state_t *s);

/* Batch: n samples; counts is n x 3, seq n. heading_bam (n) and mat_nb
 * (n x 9, row-major) receive the state after each sample (either may be NULL;
 * a rejected sample repeats the previous output). Returns samples accepted. */
size_t hc_run_counts(hc_state_t *s, size_t n, const uint16_t *counts, const uint8_t *seq, uint32_t *heading_bam,
                     double *mat_nb);

/* Frame API. id is the frame's id, with HC_ID_EXTENDED set for a 29-bit one (the core answers 11-bit ids
 * only: an extended frame is an unknown id). data holds len bytes (len <= 64). Writes at most tx_max reply
 * frames into tx and returns how many; frames beyond tx_max are counted in
 * HC_CNT_TX_OVERFLOW and dropped. */
#define HC_ID_EXTENDED 0x80000000u
size_t hc_handle_frame(hc_state_t *s, hc_us_t now_us, uint32_t id, const uint8_t *data, size_t len, hc_frame_t *tx,
                       size_t tx_max);
size_t hc_poll(hc_state_t *s, hc_us_t now_us, hc_frame_t *tx, size_t tx_max);
/* Batch of the frame API for a host loop (in-process runs): n frames of 8 bytes (data n x 8), frame i at
 * now_us[i]; for each, what falls due (hc_poll) and then the frame (hc_handle_frame). Replies go to tx in
 * order, src[j] = the index of the frame before or by which tx[j] was sent. Stops early rather than
 * drop a reply when tx runs short; *n_done = frames taken. Returns the replies written. */
size_t hc_handle_frames(hc_state_t *s, size_t n, const hc_us_t *now_us, const uint32_t *id, const uint8_t *data,
                        hc_frame_t *tx, uint32_t *src, size_t tx_max, size_t *n_done);

#endif /* HC_CORE_H */
