"""Sensor errors and pulse-rebalanced integrators: sensed increments -> free-running 16-bit counts.

Per axis (SPEC 1): the integrator holds angle; whenever it reaches +LSB or
-LSB a rebalance pulse removes exactly one LSB and the counter counts +1 or
-1. What is below one LSB stays in the integrator (the residual), so the
counts times LSB never differ from the true integral by one LSB or more. The
counter is read once per sample and wraps at 65536. Angles in rad.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from bench.model.scenario import Scenario
from bench.stimulus import motion, sensors
from bench.stimulus.truth import Truth
from bench.units import RAD_PER_DEG, FloatArray

COUNTER_MODULUS = 1 << 16


def pulse_counts(increment_rad: FloatArray, lsb_rad: float) -> npt.NDArray[np.int64]:
    """Cumulative pulse counts (n+1, 3), unwrapped, starting at 0, for increments (n, 3).

    The residual r = integral - count * LSB stays in (-LSB, LSB); a sample whose
    increment carries r past a threshold emits as many pulses as bring it back.
    """
    n = increment_rad.shape[0]
    counts = np.zeros((n + 1, 3), dtype=np.int64)
    for axis in range(3):
        inc = (increment_rad[:, axis] / lsb_rad).tolist()  # in LSB; a python loop over floats is fastest here
        r = 0.0
        c = 0
        col = [0] * (n + 1)
        for k in range(n):
            r += inc[k]
            if r >= 1.0 or r <= -1.0:
                p = math.trunc(r)
                c += p
                r -= p
            col[k + 1] = c
        counts[:, axis] = col
    return counts


def wrap16(counts: npt.NDArray[np.int64]) -> npt.NDArray[np.uint16]:
    """Free-running 16-bit counter readings of unwrapped counts."""
    return np.asarray(np.mod(counts, COUNTER_MODULUS), dtype=np.uint16)


def counts_for(scn: Scenario, tr: Truth) -> npt.NDArray[np.int64]:
    """Unwrapped cumulative counts of a scenario's sensors (bench.sensors) for its truth."""
    accel = motion.accel_n_g(scn, 0.5 * (tr.t_s[1:] + tr.t_s[:-1])) if scn.accel else None
    sensed = sensors.sense(scn.sensors, tr.increment_rad, tr.t_s, tr.mat_nb, accel)
    return pulse_counts(sensed, scn.lsb_deg * RAD_PER_DEG)
