"""Rate-sensor error models: true inertial increments -> the increments the sensors report.

Per body axis, composable (SPEC 4): bias and its drift, scale factor,
asymmetry (different scale factors for positive and negative rates),
nonlinearity, hysteresis, cross-axis sensitivity and misalignment,
g-sensitivity, angle random walk; and per scenario a two-axis quadrature
vibration that the sensors see but the vehicle does not make (pseudo-coning).

Units: rates deg/s or deg/h as named, increments rad. The nonlinear errors act
on each sample's mean rate (increment / T): exact for the linear ones, and for
the others as long as a rate does not change sign many times within a sample.
Specific force (for g-sensitivity) is in g, in body axes: f_b = C^T (a_n - g_n)
with g_n = (0, 0, 1 g) in NAV (down), so a level vehicle at rest feels
(0, 0, -1 g).
"""

from __future__ import annotations

import math

import numpy as np

from bench.model.sensors import SensorModel
from bench.units import RAD_PER_DEG, FloatArray

G_N = np.array([0.0, 0.0, 1.0])  # gravity in NAV, g


def play(rate: FloatArray, width: float) -> FloatArray:
    """Hysteresis as a play (backlash) operator of the given width on a rate series, starting centred."""
    out = np.empty_like(rate)
    y = float(rate[0]) if len(rate) else 0.0
    half = 0.5 * width
    for k, x in enumerate(rate.tolist()):
        y = min(max(y, x - half), x + half)
        out[k] = y
    return out


def sense(
    model: SensorModel,
    increment_rad: FloatArray,
    t_s: FloatArray,
    mat_nb: FloatArray | None = None,
    accel_n_g: FloatArray | None = None,
) -> FloatArray:
    """Reported increments (n, 3) for true inertial increments (n, 3) over samples ending at ``t_s[1:]``.

    ``t_s`` (n+1,) are the sample times; ``mat_nb`` (n+1, 3, 3) the true attitude and ``accel_n_g``
    (n, 3) the vehicle's acceleration in NAV at mid-sample, in g, are needed for g-sensitivity only.
    """
    n = increment_rad.shape[0]
    if model.perfect:
        return increment_rad
    dt = np.diff(t_s)
    t_mid = 0.5 * (t_s[1:] + t_s[:-1])
    rate = increment_rad / dt[:, None]  # rad/s, each sample's mean
    m = np.eye(3)
    for i, ax in enumerate(model.axes):
        for j in range(3):
            if j != i:
                m[i, j] = ax.cross_axis[j]
    rate = rate @ m.T
    out = np.empty_like(rate)
    rng = np.random.default_rng(model.seed)
    f_b = None
    if any(any(ax.g_sensitivity_deg_h_g) for ax in model.axes):
        if mat_nb is None:
            raise ValueError("g-sensitivity needs the true attitude")
        f_n = -G_N if accel_n_g is None else np.asarray(accel_n_g) - G_N
        f_b = np.einsum("kij,ki->kj", mat_nb[:-1], np.broadcast_to(f_n, (n, 3)))  # level at rest: (0, 0, -1)
    for i, ax in enumerate(model.axes):
        r = rate[:, i]
        if ax.hysteresis_deg_s:
            r = play(r, ax.hysteresis_deg_s * RAD_PER_DEG)
        sf = ax.scale_factor * (1.0 + 0.5 * ax.asymmetry * np.sign(r))
        if ax.nonlinearity:
            sf = sf * (1.0 + ax.nonlinearity * np.abs(r) / (ax.full_scale_deg_s * RAD_PER_DEG))
        bias = (ax.bias_deg_h + ax.bias_drift_deg_h_h * t_mid / 3600.0) * RAD_PER_DEG / 3600.0
        if f_b is not None:
            bias = bias + (f_b @ np.asarray(ax.g_sensitivity_deg_h_g)) * RAD_PER_DEG / 3600.0
        out[:, i] = (sf * r + bias) * dt
        if ax.arw_deg_rt_h:
            sigma = ax.arw_deg_rt_h * RAD_PER_DEG / 60.0  # rad per sqrt(s)
            out[:, i] += rng.normal(0.0, 1.0, n) * sigma * np.sqrt(dt)
    v = model.vibration
    if v.amplitude_deg:
        a, w = v.amplitude_deg * RAD_PER_DEG, 2.0 * math.pi * v.frequency_hz
        out[:, v.axes[0]] += a * np.diff(np.sin(w * t_s))
        out[:, v.axes[1]] += a * np.diff(np.cos(w * t_s))
    return np.asarray(out, dtype=np.float64)
