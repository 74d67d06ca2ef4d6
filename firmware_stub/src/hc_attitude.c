/*
 * hc_attitude.c: attitude update in every algorithm and arithmetic (see hc_attitude.h).
 */
#include "hc_attitude.h"

#include <math.h>
#include <string.h>

static const double k_earth_rate_rad_s = HC_EARTH_RATE_RAD_S;

/* ---------------------------------------------------------------- double and float */

/* (the functions by name, not <tgmath.h>: newlib's, on the target, lacks the complex ones it names) */
#define T        double
#define ST       d
#define FN(name) name##_d
#define FSIN     sin
#define FSQRT    sqrt
#include "hc_att_real.inc"
#undef T
#undef ST
#undef FN
#undef FSIN
#undef FSQRT

#define T        float
#define ST       f
#define FN(name) name##_f
#define FSIN     sinf
#define FSQRT    sqrtf
#include "hc_att_real.inc"
#undef T
#undef ST
#undef FN
#undef FSIN
#undef FSQRT

/* ---------------------------------------------------------------- fixed point
 *
 * Every value is an int64 holding a W-bit word (W = 32 or 24), saturated to W bits. Formats (fraction
 * bits): C, Phi - I, W, S, Q and constants fc = W - 2; increments dtheta, alpha, beta, phi fd = W + 4;
 * the earth step e fe (hc_attitude.h). Headroom: a product of two words is exact in int64
 * (|u v| <= 2^(2W-2) <= 2^62); sums of products and every shift's rounding go through q_add / q_mul,
 * which saturate and count instead of overflowing, so no input (however large a gap or however broken
 * a matrix) is undefined behaviour; in normal operation they never saturate (the bounds below).
 */

static int64_t q_add(hc_att_t *a, int64_t x, int64_t y)
{
    int64_t r;
    if (__builtin_add_overflow(x, y, &r)) {
        a->saturations++;
        return (x > 0) ? INT64_MAX : INT64_MIN;
    }
    return r;
}

static int64_t q_mul(hc_att_t *a, int64_t x, int64_t y)
{
    int64_t r;
    if (__builtin_mul_overflow(x, y, &r)) {
        a->saturations++;
        return ((x > 0) == (y > 0)) ? INT64_MAX : INT64_MIN;
    }
    return r;
}

/* floor(v / 2^s), or v / 2^s to nearest (ties up) when rounding; no shift of negative values. */
static int64_t q_shift(hc_att_t *a, int64_t v, int s)
{
    if (s <= 0) {
        return q_mul(a, v, (int64_t)1 << -s);
    }
    if (s > 62) {
        return (v < 0) ? -1 : 0;
    }
    if (a->cfg.rounding) {
        v = q_add(a, v, (int64_t)1 << (s - 1));
    }
    return (v >= 0) ? (v >> s) : ~((~v) >> s);
}

static int64_t q_sat(hc_att_t *a, int64_t v)
{
    const int64_t hi = ((int64_t)1 << (a->word_bits - 1u)) - 1;
    if (v > hi) {
        a->saturations++;
        return hi;
    }
    if (v < -hi - 1) {
        a->saturations++;
        return -hi - 1;
    }
    return v;
}

/* A value rounded once into the word: (v / 2^s) in W bits. */
static int64_t q_round(hc_att_t *a, int64_t v, int s)
{
    return q_sat(a, q_shift(a, v, s));
}

/* x y / 2^s in W bits: x with fx fraction bits times y with fy gives fout = fx + fy - s. */
static int64_t q_prod(hc_att_t *a, int64_t x, int64_t y, int s)
{
    return q_round(a, q_mul(a, x, y), s);
}

/* (u0 v0 + u1 v1 + u2 v2) / 2^s, rounded once. */
static int64_t q_dot3(hc_att_t *a, int64_t u0, int64_t v0, int64_t u1, int64_t v1, int64_t u2, int64_t v2, int s)
{
    return q_round(a, q_add(a, q_add(a, q_mul(a, u0, v0), q_mul(a, u1, v1)), q_mul(a, u2, v2)), s);
}

/* out = x y / 2^s for row-major 3 x 3 matrices (out must not be x or y). */
static void q_matmul(hc_att_t *a, int64_t out[9], const int64_t x[9], const int64_t y[9], int s)
{
    for (int i = 0; i < 3; i++) {
        for (int j = 0; j < 3; j++) {
            out[3 * i + j] = q_dot3(a, x[3 * i], y[j], x[3 * i + 1], y[3 + j], x[3 * i + 2], y[6 + j], s);
        }
    }
}

/* out = u x v / 2^s. */
static void q_cross(hc_att_t *a, int64_t out[3], const int64_t u[3], const int64_t v[3], int s)
{
    out[0] = q_round(a, q_add(a, q_mul(a, u[1], v[2]), -q_mul(a, u[2], v[1])), s);
    out[1] = q_round(a, q_add(a, q_mul(a, u[2], v[0]), -q_mul(a, u[0], v[2])), s);
    out[2] = q_round(a, q_add(a, q_mul(a, u[0], v[1]), -q_mul(a, u[1], v[0])), s);
}

static int fc_of(const hc_att_t *a)
{
    return (int)a->word_bits - 2;
}

static int fd_of(const hc_att_t *a)
{
    return (int)a->word_bits + 4;
}

static int64_t q_from(hc_att_t *a, double x, int frac_bits)
{
    const double v = x * ldexp(1.0, frac_bits);
    if (!(v > -0x1p62 && v < 0x1p62)) { /* also NaN */
        a->saturations++;
        return q_sat(a, (v > 0.0) ? INT64_MAX : INT64_MIN);
    }
    return q_sat(a, (int64_t)llround(v));
}

static void init_q(hc_att_t *a, const double mat_nb[9])
{
    memset(&a->q, 0, sizeof a->q);
    const int fc = fc_of(a);
    double e_max = 0.0;
    for (int i = 0; i < 3; i++) {
        const double e = fabs(a->earth_rate_n_rad_s[i] * a->period_s);
        e_max = (e > e_max) ? e : e_max;
    }
    int fe = 0; /* the most fraction bits with |e| < 2^fc, i.e. |Omega T| < 2^(fc - fe) */
    while (fe < 60 && e_max * ldexp(1.0, fe + 1) < ldexp(1.0, fc)) {
        fe++;
    }
    a->fe = (uint8_t)fe;
    for (int k = 0; k < 9; k++) {
        a->q.c[k] = q_from(a, mat_nb[k], fc);
    }
    for (int i = 0; i < 3; i++) {
        a->q.e[i] = q_from(a, a->earth_rate_n_rad_s[i] * a->period_s, fe);
    }
}

/* One sample into the sums: alpha += d and, for the coning algorithms, beta += coning terms (all fd). */
static void accumulate_q(hc_att_t *a, const double dtheta_rad[3], uint32_t gap)
{
    const uint8_t alg = a->cfg.algorithm;
    const int fc = fc_of(a), fd = fd_of(a);
    const int64_t d_max = (int64_t)1 << (a->word_bits - 3u); /* +-2^-7 rad: |alpha| <= 8 d_max = 2^-4 rad */
    int64_t d[3];
    for (int i = 0; i < 3; i++) {
        const int64_t v = q_from(a, dtheta_rad[i], fd);
        if (v > d_max || v < -d_max) {
            a->saturations++;
        }
        d[i] = (v > d_max) ? d_max : (v < -d_max) ? -d_max : v;
    }
    if (alg == HC_ALG_CONING_1_12 || alg == HC_ALG_CONING_TWO_PREVIOUS) {
        int64_t t[3];
        if (a->have_prev >= 1u) { /* k1 p1 x d: k1 (fc) x cross (fd) -> fd */
            const int64_t k1 = (int64_t)llround(ldexp((alg == HC_ALG_CONING_1_12) ? 1.0 / 12.0 : 7.0 / 60.0, fc));
            q_cross(a, t, a->q.p1, d, fd);
            for (int i = 0; i < 3; i++) {
                a->q.beta[i] = q_add(a, a->q.beta[i], q_prod(a, k1, t[i], fc));
            }
        }
        if (alg == HC_ALG_CONING_TWO_PREVIOUS && a->have_prev >= 2u) {
            const int64_t k2 = (int64_t)llround(ldexp(1.0 / 60.0, fc));
            q_cross(a, t, a->q.p2, d, fd);
            for (int i = 0; i < 3; i++) {
                a->q.beta[i] = q_add(a, a->q.beta[i], -q_prod(a, k2, t[i], fc));
            }
        }
        q_cross(a, t, a->q.alpha, d, fd + 1); /* alpha x d / 2 */
        for (int i = 0; i < 3; i++) {
            a->q.beta[i] = q_add(a, a->q.beta[i], t[i]);
            a->q.p2[i] = a->q.p1[i];
            a->q.p1[i] = d[i];
        }
        a->have_prev = (uint8_t)((a->have_prev < 2u) ? a->have_prev + 1u : 2u);
    }
    for (int i = 0; i < 3; i++) {
        a->q.alpha[i] = q_add(a, a->q.alpha[i], d[i]);
    }
    a->minor_gaps += gap;
    a->minor_count++;
}

/* Phi - I (fc) of the rotation vector w (fc, |w| <= 2^-4 rad), in the configured algorithm. */
static void transition_q(hc_att_t *a, int64_t p[9], const int64_t w[3])
{
    const int fc = fc_of(a);
    const int64_t one = (int64_t)1 << fc;
    const int64_t wm[9] = {0, -w[2], w[1], w[2], 0, -w[0], -w[1], w[0], 0};
    const int64_t xx = w[0] * w[0], yy = w[1] * w[1], zz = w[2] * w[2]; /* <= 2^(2 fc - 8): exact */
    const int64_t w2[9] = {-(yy + zz),  w[0] * w[1], w[0] * w[2], w[0] * w[1], -(xx + zz),
                           w[1] * w[2], w[0] * w[2], w[1] * w[2], -(xx + yy)}; /* W^2, 2 fc fraction bits */
    const uint8_t alg = a->cfg.algorithm;
    if (alg == HC_ALG_FIRST_ORDER) {
        memcpy(p, wm, sizeof wm);
    } else if (alg == HC_ALG_SECOND_ORDER || alg == HC_ALG_INERTIAL_APPENDIX_B) {
        for (int k = 0; k < 9; k++) {
            p[k] = wm[k] + q_round(a, w2[k], fc + 1);
        }
    } else { /* exact: S and Q by their series in b^2 (|b| <= 2^-4 here) */
        const int64_t b2 = q_round(a, xx + yy + zz, fc);
        const int64_t b4 = q_prod(a, b2, b2, fc);
        const int64_t c6 = llround(ldexp(1.0 / 6.0, fc)), c120 = llround(ldexp(1.0 / 120.0, fc));
        const int64_t c24 = llround(ldexp(1.0 / 24.0, fc)), c720 = llround(ldexp(1.0 / 720.0, fc));
        const int64_t s = one - q_prod(a, b2, c6, fc) + q_prod(a, b4, c120, fc);
        const int64_t q = one / 2 - q_prod(a, b2, c24, fc) + q_prod(a, b4, c720, fc);
        for (int k = 0; k < 9; k++) {
            p[k] = q_prod(a, s, wm[k], fc) + q_prod(a, q, q_round(a, w2[k], fc), fc);
        }
    }
}

/* The matrix update of the summed samples: C <- C Phi (less earth rate), then NAV's own turn for the
 * coning algorithms, then orthonormalisation if configured. */
static void update_q(hc_att_t *a)
{
    const uint8_t alg = a->cfg.algorithm;
    const bool coning = alg == HC_ALG_CONING_1_12 || alg == HC_ALG_CONING_TWO_PREVIOUS;
    const int fc = fc_of(a), fd = fd_of(a), fe = (int)a->fe;
    const int64_t one = (int64_t)1 << fc;
    const int64_t g = (int64_t)a->minor_gaps; /* sample periods summed: <= 8 HC_MAX_GAP_SAMPLES / 256 */
    int64_t *c = a->q.c;
    const int64_t phi_max = (int64_t)1 << (fd - 4); /* +-2^-4 rad: 8 samples of at most 2^-7 rad */
    int64_t phi[3], w[3];
    for (int i = 0; i < 3; i++) {
        phi[i] = q_add(a, a->q.alpha[i], coning ? a->q.beta[i] : 0);
    }
    if (!coning && alg != HC_ALG_INERTIAL_APPENDIX_B) { /* less C^T e g: C (fc) x e (fe) -> fd */
        for (int i = 0; i < 3; i++) {
            const int64_t eb = q_dot3(a, c[i], a->q.e[0], c[3 + i], a->q.e[1], c[6 + i], a->q.e[2], fc + fe - fd);
            phi[i] = q_add(a, phi[i], -q_mul(a, eb, g));
        }
    }
    for (int i = 0; i < 3; i++) {
        if (phi[i] > phi_max || phi[i] < -phi_max) { /* only a gap of more than the word can hold */
            a->saturations++;
            phi[i] = (phi[i] > phi_max) ? phi_max : -phi_max;
        }
        w[i] = q_round(a, phi[i], fd - fc);
    }
    int64_t p[9], t[9];
    transition_q(a, p, w);
    q_matmul(a, t, c, p, fc); /* C (Phi - I) */
    for (int k = 0; k < 9; k++) {
        c[k] = q_sat(a, c[k] + t[k]);
    }
    if (coning) { /* NAV turns by eps = e g: C <- C + M C g + M^2 C g^2 / 2, M = -[e x] */
        const int64_t *e = a->q.e;
        const int64_t m[9] = {0, e[2], -e[1], -e[2], 0, e[0], e[1], -e[0], 0};
        int64_t t1[9], t2[9];
        q_matmul(a, t1, m, c, fe);      /* e (fe) x C (fc) -> fc */
        q_matmul(a, t2, m, t1, fe + 1); /* and / 2 */
        for (int k = 0; k < 9; k++) {
            c[k] = q_sat(a, q_add(a, q_add(a, c[k], q_mul(a, g, t1[k])), q_mul(a, q_mul(a, g, g), t2[k])));
        }
    }
    if (a->cfg.orthonormalize) { /* C <- C - (C C^T - I) C / 2 */
        int64_t e[9];
        for (int i = 0; i < 3; i++) {
            for (int j = 0; j < 3; j++) {
                e[3 * i + j] =
                    q_dot3(a, c[3 * i], c[3 * j], c[3 * i + 1], c[3 * j + 1], c[3 * i + 2], c[3 * j + 2], fc) -
                    ((i == j) ? one : 0);
            }
        }
        q_matmul(a, t, e, c, fc + 1);
        for (int k = 0; k < 9; k++) {
            c[k] = q_sat(a, c[k] - t[k]);
        }
    }
}

static void step_q(hc_att_t *a, const double dtheta_rad[3], uint32_t gap)
{
    accumulate_q(a, dtheta_rad, gap);
    if (a->minor_count < a->cfg.update_divider) {
        return;
    }
    update_q(a);
    memset(a->q.alpha, 0, sizeof a->q.alpha);
    memset(a->q.beta, 0, sizeof a->q.beta);
    a->minor_gaps = 0u;
    a->minor_count = 0u;
}

static void matrix_q(const hc_att_t *a, double mat_nb[9])
{
    for (int k = 0; k < 9; k++) {
        mat_nb[k] = ldexp((double)a->q.c[k], -fc_of(a));
    }
}

/* ---------------------------------------------------------------- dispatch */

bool hc_att_supported(const hc_config_t *cfg)
{
    return cfg->algorithm < HC_ALG_COUNT && cfg->arithmetic < HC_ARITH_COUNT && cfg->rounding <= 1u &&
           cfg->orthonormalize <= 1u && cfg->update_divider >= 1u && cfg->update_divider <= 8u &&
           cfg->count_correction <= 1u && cfg->sample_period_us >= 100u && cfg->sample_period_us <= 1000000u &&
           cfg->lsb_rad > 0.0;
}

/* Each arithmetic's init, step and matrix (fixed point: one set for both word lengths). */
typedef struct {
    void (*init)(hc_att_t *a, const double mat_nb[9]);
    void (*step)(hc_att_t *a, const double dtheta_rad[3], uint32_t gap);
    void (*matrix)(const hc_att_t *a, double mat_nb[9]);
} arith_ops_t;

static const arith_ops_t k_arith[HC_ARITH_COUNT] = {
    [HC_ARITH_DOUBLE] = {init_d, step_d, matrix_d},
    [HC_ARITH_FLOAT] = {init_f, step_f, matrix_f},
    [HC_ARITH_FIXED32] = {init_q, step_q, matrix_q},
    [HC_ARITH_FIXED24] = {init_q, step_q, matrix_q},
};

static const arith_ops_t *arith_of(const hc_att_t *a)
{
    return &k_arith[(a->cfg.arithmetic < HC_ARITH_COUNT) ? a->cfg.arithmetic : HC_ARITH_DOUBLE];
}

void hc_att_init(hc_att_t *a, const hc_config_t *cfg, const double mat_nb[9], const double earth_rate_n_rad_s[3],
                 double lat_rad)
{
    memset(a, 0, sizeof *a);
    a->cfg = *cfg;
    a->period_s = (double)cfg->sample_period_us * 1e-6;
    memcpy(a->earth_rate_n_rad_s, earth_rate_n_rad_s, sizeof a->earth_rate_n_rad_s);
    a->lat_rad = lat_rad;
    a->word_bits = (cfg->arithmetic == HC_ARITH_FIXED24) ? 24u : 32u;
    arith_of(a)->init(a, mat_nb);
}

void hc_att_step(hc_att_t *a, const double dtheta_rad[3], uint32_t gap)
{
    a->t_nav_s += (double)gap * a->period_s;
    arith_of(a)->step(a, dtheta_rad, gap);
}

/* out = x y for row-major 3 x 3 matrices of doubles (out must not be x or y). */
static void mat_mul(double out[9], const double x[9], const double y[9])
{
    for (int i = 0; i < 3; i++) {
        for (int j = 0; j < 3; j++) {
            out[3 * i + j] = x[3 * i] * y[j] + x[3 * i + 1] * y[3 + j] + x[3 * i + 2] * y[6 + j];
        }
    }
}

/* Appendix B: NAV at time t relative to the inertial frame NAV was at t = 0: the report's
 * +L about Y, +Omega t about the new X, -L about the new Y, composed as R = Ry(L) Rx(-Omega t) Ry(-L)
 * (a rotation by -Omega t about the earth's axis, which is Ry(L) e_x in NAV). */
static void inertial_to_nav(const hc_att_t *a, double r[9])
{
    const double cl = cos(a->lat_rad), sl = sin(a->lat_rad);
    const double w = -k_earth_rate_rad_s * a->t_nav_s;
    const double cw = cos(w), sw = sin(w);
    const double ry[9] = {cl, 0.0, sl, 0.0, 1.0, 0.0, -sl, 0.0, cl};
    const double rx[9] = {1.0, 0.0, 0.0, 0.0, cw, -sw, 0.0, sw, cw};
    const double ryt[9] = {cl, 0.0, -sl, 0.0, 1.0, 0.0, sl, 0.0, cl};
    double t[9];
    mat_mul(t, ry, rx);
    mat_mul(r, t, ryt);
}

void hc_att_matrix(const hc_att_t *a, double mat_nb[9])
{
    arith_of(a)->matrix(a, mat_nb);
    if (a->cfg.algorithm == HC_ALG_INERTIAL_APPENDIX_B) {
        double r[9], m[9];
        inertial_to_nav(a, r);
        memcpy(m, mat_nb, sizeof m);
        mat_mul(mat_nb, r, m);
    }
}
