/*
 * hc_attitude.h: the attitude computation of the heading computer, in every
 * update algorithm and arithmetic, chosen at run time by hc_config_t.
 *
 * Pure like the core: no I/O, no clock, no allocation. Frames as in
 * hc_core.h: mat_nb maps body (X fwd, Y right, Z down) to NAV (north, east,
 * down); increments are body-axis angles in rad; the earth rate is in NAV.
 *
 * Algorithms (hc_algorithm_t), Phi = I + S W + Q W^2 with W = [phi x]:
 *   FIRST_ORDER   S = 1, Q = 0             phi = dtheta - C^T Omega T  (report, SPEC 2)
 *   SECOND_ORDER  S = 1, Q = 1/2           (the report's choice)
 *   EXACT         S = sin b / b, Q = (1 - cos b) / b^2, b = |phi|
 *   CONING_1_12   phi = dtheta_k + 1/12 dtheta_{k-1} x dtheta_k, exact Phi;
 *                 earth rate as a rotation of NAV: C <- (I - [eps x] + [eps x]^2/2) C
 *   CONING_TWO_PREVIOUS
 *                 phi = dtheta_k + (7/60 dtheta_{k-1} - 1/60 dtheta_{k-2}) x dtheta_k.
 *                 Derivation: under coning at frequency w the exact coning term over one
 *                 sample h is (theta^2/2)(x - sin x), x = w h, while dtheta_{k-j} x dtheta_k
 *                 = 4 theta^2 sin^2(x/2) sin(j x). Matching the x^3 and x^5 terms of
 *                 sum_j k_j 4 sin^2(x/2) sin(jx) = (x - sin x)/2 gives k1 + 2 k2 = 1/12 and
 *                 k1/4 + 3 k2/2 = 1/240, so k1 = 7/60, k2 = -1/60; the error is then O(x^7)
 *                 (for the one-previous form, k1 = 1/12, it is x^5 theta^2/60 per sample).
 *   INERTIAL_APPENDIX_B
 *                 the report's Appendix B: C relative to inertial space, second order, no
 *                 earth-rate correction per sample; rotated into NAV only on output by
 *                 +L about Y, +Omega t about the new X, -L about the new Y.
 * Two-speed (update_divider N > 1): increments and coning terms are summed every
 * sample (alpha += dtheta, beta += (alpha/2 + coning) x dtheta), the matrix is
 * updated every N samples with phi = alpha + beta; between updates the
 * matrix of the last update is reported.
 *
 * Arithmetic (hc_arithmetic_t): DOUBLE, FLOAT, and fixed point in W = 32 or 24
 * bit words, emulated exactly on int64 with every product rounded once (a
 * double-length accumulator), by truncation (floor, as a 1980 processor would)
 * or to nearest, and saturated to W bits (saturations are counted):
 *   matrix C, Phi - I, S, Q, constants   Q1.(W-2)   (range [-2, 2))
 *   increments dtheta, phi               2^-(W+4) rad; dtheta clamped to +-2^-7 rad (45 deg/s at
 *                                        10 ms), phi to +-2^-4 rad (8 samples summed); clamps counted
 *   earth step per sample Omega_n T       2^-F_e rad, F_e the largest with |Omega T| < 2^(W-2-F_e)
 *                                         (F_e = 50 for W = 32 at 10 ms, 42 for W = 24)
 */
#ifndef HC_ATTITUDE_H
#define HC_ATTITUDE_H

#include <stdbool.h>
#include <stdint.h>

#include "hc_core.h" /* hc_config_t, hc_algorithm_t, hc_arithmetic_t */

typedef struct {
    double c[9], e[3], p1[3], p2[3], alpha[3], beta[3];
} hc_att_double_t;

typedef struct {
    float c[9], e[3], p1[3], p2[3], alpha[3], beta[3];
} hc_att_float_t;

typedef struct {
    int64_t c[9], e[3], p1[3], p2[3], alpha[3], beta[3];
} hc_att_fixed_t;

typedef struct {
    hc_config_t cfg;
    double period_s;
    double earth_rate_n_rad_s[3];
    double lat_rad;
    double t_nav_s;      /* time since the matrix was built (Appendix B output rotation) */
    uint32_t minor_gaps; /* sample periods summed since the last matrix update */
    uint8_t minor_count; /* samples summed since the last matrix update */
    uint8_t have_prev;   /* previous increments known: 0, 1 or 2 */
    uint8_t word_bits;   /* fixed point: 32 or 24 */
    uint8_t fe;          /* fixed point: fraction bits of the earth step */
    uint32_t saturations;
    hc_att_double_t d;
    hc_att_float_t f;
    hc_att_fixed_t q;
} hc_att_t;

/* Whether the configuration asks for something built (and representable). */
bool hc_att_supported(const hc_config_t *cfg);
/* Build the matrix (row-major body -> NAV) and earth rate for a new alignment. */
void hc_att_init(hc_att_t *a, const hc_config_t *cfg, const double mat_nb[9], const double earth_rate_n_rad_s[3],
                 double lat_rad);
/* One sample's sensed increment, already corrected for bias, standing for gap sample periods. */
void hc_att_step(hc_att_t *a, const double dtheta_rad[3], uint32_t gap);
/* The attitude body -> NAV in double, row-major (Appendix B: rotated into the local frame). */
void hc_att_matrix(const hc_att_t *a, double mat_nb[9]);

#endif /* HC_ATTITUDE_H */
