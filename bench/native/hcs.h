/* The bench's rate sensors and pulse-rebalanced integrators in one pass (the emulator's fast path).
 *
 * The same arithmetic, operation for operation, as bench/stimulus/sensors.py `sense` (bias and its drift,
 * scale factor, asymmetry, nonlinearity) followed by bench/stimulus/integrator.py `pulse_counts`, so the
 * counter readings are identical to the bit (tests/test_integrator.py checks it on random models). Models
 * with other errors (cross-axis, hysteresis, g-sensitivity, random walk, vibration) take the Python path.
 *
 * Units: increments rad, times s, biases deg/h, drifts deg/h/h, rates rad/s. Arrays row-major, 3 per row.
 * Pure: no allocation, no I/O; the caller owns every buffer. This is the bench's code, not the unit's. */
#ifndef HCS_H
#define HCS_H

#include <stddef.h>
#include <stdint.h>

typedef struct {
    double scale_factor;     /* 1.02 = 2 % high */
    double asymmetry;        /* positive rates x (1 + a/2), negative x (1 - a/2) */
    double nonlinearity;     /* scale factor x (1 + n |rate| / full scale) */
    double full_scale_rad_s; /* the full scale the nonlinearity is relative to */
    double bias_deg_h;       /* at t = 0 */
    double bias_drift_deg_h_h;
    int32_t has_nonlinearity; /* nonzero: apply the nonlinearity (the Python model skips it at 0) */
    int32_t reserved;
} hcs_axis_t;

/* The pulse-rebalanced integrator: a pulse whenever the residual reaches +-threshold_lsb (the report's
 * design: 1, a residual in (-1, 1) LSB whose sign follows the rate; 0.5: rounding), starting from
 * residual0_lsb per axis (a unit switched on mid-motion finds its integrators anywhere in the band). */
typedef struct {
    double threshold_lsb;
    double residual0_lsb[3];
} hcs_integrator_t;

size_t hcs_axis_size(void);
size_t hcs_integrator_size(void);

/* Readings (n+1) x 3 of free-running 16-bit counters (row 0 all 0) for true increments (n x 3) over samples
 * ending at t_s[1..n] (t_s has n+1 entries). `axes` NULL: perfect sensors (the increments as they are). */
void hcs_readings(size_t n, const double *increment_rad, const double *t_s, const hcs_axis_t *axes, double rad_per_deg,
                  double lsb_rad, const hcs_integrator_t *integ, uint16_t *readings);

#endif
