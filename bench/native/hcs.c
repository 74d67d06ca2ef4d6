/* See hcs.h. Each expression keeps the order of the numpy one it mirrors (named beside it): IEEE double
 * operations in the same order give the same bits, and the file is built with -ffp-contract=off. */
#include "hcs.h"

#include <math.h>

size_t hcs_axis_size(void)
{
    return sizeof(hcs_axis_t);
}

static double sign(double x)
{
    return (double)((x > 0.0) - (x < 0.0));
}

/* sensors.sense, one axis of one sample: (sf * r + bias) * dt */
static double sensed(const hcs_axis_t *ax, double inc, double dt, double t_mid, double rad_per_deg)
{
    double r = inc / dt;                                                    /* rate = increment / dt */
    double sf = ax->scale_factor * (1.0 + (0.5 * ax->asymmetry) * sign(r)); /* 0.5 * a * np.sign(r) */
    if (ax->has_nonlinearity) {
        sf = sf * (1.0 + ax->nonlinearity * fabs(r) / ax->full_scale_rad_s);
    }
    double bias = (ax->bias_deg_h + ax->bias_drift_deg_h_h * t_mid / 3600.0) * rad_per_deg / 3600.0;
    return (sf * r + bias) * dt;
}

size_t hcs_integrator_size(void)
{
    return sizeof(hcs_integrator_t);
}

void hcs_readings(size_t n, const double *increment_rad, const double *t_s, const hcs_axis_t *axes, double rad_per_deg,
                  double lsb_rad, const hcs_integrator_t *integ, uint16_t *readings)
{
    const double th = integ->threshold_lsb;
    double residual[3] = {integ->residual0_lsb[0], integ->residual0_lsb[1], integ->residual0_lsb[2]};
    int64_t count[3] = {0, 0, 0};
    readings[0] = readings[1] = readings[2] = 0;
    for (size_t k = 0; k < n; k++) {
        double dt = t_s[k + 1] - t_s[k];
        double t_mid = 0.5 * (t_s[k + 1] + t_s[k]);
        for (size_t i = 0; i < 3; i++) {
            double inc = increment_rad[3 * k + i];
            double x = (axes ? sensed(&axes[i], inc, dt, t_mid, rad_per_deg) : inc) / lsb_rad;
            residual[i] += x; /* integrator.pulse_counts: r += x; at +-th as many pulses as bring it back */
            double p = 0.0;
            if (residual[i] >= th) {
                p = floor(residual[i] - th) + 1.0;
            } else if (residual[i] <= -th) {
                p = -(floor(-residual[i] - th) + 1.0);
            }
            count[i] += (int64_t)p;
            residual[i] -= p;
            readings[3 * (k + 1) + i] = (uint16_t)((uint64_t)count[i] & 0xFFFFu);
        }
    }
}
