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
    chunk = 1 << 16  # python lists of a chunk at a time: a long run's memory stays bounded
    for axis in range(3):
        r = 0.0
        c = 0
        for k0 in range(0, n, chunk):
            inc = (increment_rad[k0 : k0 + chunk, axis] / lsb_rad).tolist()  # in LSB; a python loop is fastest
            col = [0] * len(inc)
            for k, x in enumerate(inc):
                r += x
                if r >= 1.0 or r <= -1.0:
                    p = math.trunc(r)
                    c += p
                    r -= p
                col[k] = c
            counts[k0 + 1 : k0 + 1 + len(col), axis] = col
    return counts


def wrap16(counts: npt.NDArray[np.int64]) -> npt.NDArray[np.uint16]:
    """Free-running 16-bit counter readings of unwrapped counts."""
    return np.asarray(np.mod(counts, COUNTER_MODULUS), dtype=np.uint16)


def counts_for(scn: Scenario, tr: Truth) -> npt.NDArray[np.int64]:
    """Unwrapped cumulative counts of a scenario's sensors (bench.sensors) for its truth."""
    accel = motion.accel_n_g(scn, 0.5 * (tr.t_s[1:] + tr.t_s[:-1])) if scn.accel else None
    needs_attitude = any(any(ax.g_sensitivity_deg_h_g) for ax in scn.sensors.axes)
    sensed = sensors.sense(scn.sensors, tr.increment_rad, tr.t_s, tr.mat_nb if needs_attitude else None, accel)
    return pulse_counts(sensed, scn.lsb_deg * RAD_PER_DEG)


def unwrap16(readings: npt.NDArray[np.uint16]) -> npt.NDArray[np.int64]:
    """Unwrapped counts (from 0) of 16-bit readings whose steps are within half the counter's range."""
    step = np.diff(readings.astype(np.int64), axis=0)
    step = np.mod(step + COUNTER_MODULUS // 2, COUNTER_MODULUS) - COUNTER_MODULUS // 2
    out = np.zeros(readings.shape, dtype=np.int64)
    np.cumsum(step, axis=0, out=out[1:])
    return out
