"""The report's LNDNAV program reproduced (SPEC 5's Section 3 "report's conditions"), and how the report
reads a heading error.

No pulse quantisation: the true and the computed matrices are updated, with the exact update, only
when a quantized step happens; the computed matrix takes the rotation its sensors reported since the
previous step (the step, bias times the elapsed time, the true earth rate seen through the true matrix;
the scale factor on all of it) less the earth rate through its own matrix. Angles in deg, times in s
(printouts in min); ``mat_nb`` maps body to NAV.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from bench.judge import measure
from bench.model import scenario
from bench.stimulus import motion, truth
from bench.stimulus.sensors import sense
from bench.units import DEG_PER_RAD, FloatArray, wrap_deg


@dataclass(frozen=True)
class Series:
    """Heading and tilt, true and computed, at samples k = 0..n (deg); t_s (n+1,)."""

    t_s: FloatArray
    truth_heading_deg: FloatArray
    truth_tilt_deg: FloatArray
    unit_heading_deg: FloatArray
    unit_tilt_deg: FloatArray

    @property
    def heading_error_deg(self) -> FloatArray:
        return wrap_deg(self.unit_heading_deg - self.truth_heading_deg)


def _phi(d: list[float]) -> list[list[float]]:
    """The exact transition matrix Phi = I + S W + Q W^2 of SPEC 2 (element form)."""
    dx, dy, dz = d
    b2 = dx * dx + dy * dy + dz * dz
    if b2 < 1e-16:
        s, q = 1.0 - b2 / 6.0, 0.5 - b2 / 24.0
    else:
        b = math.sqrt(b2)
        s, q = math.sin(b) / b, (1.0 - math.cos(b)) / b2
    return [
        [1.0 - q * (dy * dy + dz * dz), q * dx * dy - s * dz, q * dx * dz + s * dy],
        [q * dx * dy + s * dz, 1.0 - q * (dx * dx + dz * dz), q * dy * dz - s * dx],
        [q * dx * dz - s * dy, q * dy * dz + s * dx, 1.0 - q * (dx * dx + dy * dy)],
    ]


def lndnav(scn: scenario.Scenario, tr: truth.Truth | None = None) -> Series:
    """The report's conditions: the computed matrix of the report's LNDNAV program at every sample.

    The scenario's motion must be quantized (``[motion.quantized]``). Between steps the computed matrix
    holds; at a sample where any axis steps it takes, as the report's listing does, first what the sensors
    reported between the steps (bias x elapsed time, the earth rate through the true matrix, both scaled)
    less the earth rate through its own matrix, then the step scaled by the scale factors: two exact
    rotations, in that order (the one rotation of their sum differs by at most 0.005 deg in 3 hours).
    """
    if scn.quantize is None:
        raise ValueError(f"{scn.name}: the report's conditions need [motion.quantized]")
    tr = tr if tr is not None else truth.propagate(scn)
    sensed = sense(scn.sensors, tr.increment_rad, tr.t_s, tr.mat_nb)
    steps = truth.quantized_steps(motion.sine_angle_rad(scn, tr.t_s), scn.quantize.min_step_rad)
    update = np.any(steps != 0.0, axis=1)
    update[-1] = True
    omega = truth.earth_rate_n_rad_s(scn.latitude_deg).tolist()
    period = scn.sample_period_s
    c = tr.mat_nb[0].tolist()
    n = sensed.shape[0]
    heading = np.empty(n + 1)
    c33 = np.empty(n + 1)
    heading[0], c33[0] = math.atan2(c[1][0], c[0][0]), c[2][2]
    acc = [0.0, 0.0, 0.0]
    since = 0
    rows = sensed.tolist()
    flags = update.tolist()
    sf = [ax.scale_factor for ax in scn.sensors.axes]
    step_rows = steps.tolist()
    for k in range(n):
        r = rows[k]
        acc[0] += r[0]
        acc[1] += r[1]
        acc[2] += r[2]
        since += 1
        if flags[k]:
            # what the sensors saw between the steps (bias, earth rate, both scaled) less the earth rate
            # through the computer's own matrix, then the step, scaled: two exact rotations, in that order
            dt = since * period
            st = [sf[i] * step_rows[k][i] for i in range(3)]
            earth = [c[0][i] * omega[0] + c[1][i] * omega[1] + c[2][i] * omega[2] for i in range(3)]
            d = [acc[i] - st[i] - earth[i] * dt for i in range(3)]
            for rot in (d, st):
                if rot != [0.0, 0.0, 0.0]:
                    p = _phi(rot)
                    c = [[sum(c[i][m] * p[m][j] for m in range(3)) for j in range(3)] for i in range(3)]
            acc = [0.0, 0.0, 0.0]
            since = 0
        heading[k + 1] = math.atan2(c[1][0], c[0][0])
        c33[k + 1] = c[2][2]
    mat = tr.mat_nb
    return Series(
        t_s=tr.t_s,
        truth_heading_deg=measure.heading_deg(mat),
        truth_tilt_deg=measure.tilt_deg(mat),
        unit_heading_deg=heading * DEG_PER_RAD,
        unit_tilt_deg=np.degrees(np.arccos(np.clip(c33, -1.0, 1.0))),
    )


def reading_deg(series: Series, sf_error: float, k: int = -1) -> float:
    """The report's heading error at sample k: computed - true, less the heading excursion since the
    start times ``sf_error`` (the scale-factor error whose effect is just the excursion's)."""
    err = float(series.heading_error_deg[k])
    excursion = float(wrap_deg(np.array(series.truth_heading_deg[k] - series.truth_heading_deg[0])))
    return err - sf_error * excursion


def series_of_monitor(e: dict[str, FloatArray]) -> Series:
    return Series(
        t_s=e["t_s"],
        truth_heading_deg=e["truth_heading_deg"],
        truth_tilt_deg=e["truth_tilt_deg"],
        unit_heading_deg=e["unit_heading_deg"],
        unit_tilt_deg=e["unit_tilt_deg"],
    )


def printout(series: Series, sf_error: float, every: int) -> list[dict[str, float]]:
    """The Appendix F printout: every print interval, time, true and computed heading and tilt, error."""
    out = []
    for k in range(0, len(series.t_s), every):
        out.append(
            {
                "t_min": float(series.t_s[k] / 60.0),
                "truth_heading_deg": float(series.truth_heading_deg[k]),
                "unit_heading_deg": float(series.unit_heading_deg[k]),
                "truth_tilt_deg": float(series.truth_tilt_deg[k]),
                "unit_tilt_deg": float(series.unit_tilt_deg[k]),
                "heading_error_deg": float(series.heading_error_deg[k]),
                "printed_error_deg": reading_deg(series, sf_error, k),
            }
        )
    return out
