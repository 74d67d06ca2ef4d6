"""Pulse-rebalanced integrators: no angle lost, counters wrap."""

from __future__ import annotations

import math

import numpy as np

from bench import integrator
from conftest import load_scenario

LSB_RAD = math.radians(0.06)


def test_counts_track_the_integral_within_one_lsb_across_wraps() -> None:
    rng = np.random.default_rng(11)
    inc = rng.normal(5e-4, 2e-3, (200_000, 3))  # drifts through several 16-bit wraps
    counts = integrator.pulse_counts(inc, LSB_RAD)
    integral = np.vstack((np.zeros(3), np.cumsum(inc, axis=0)))
    assert np.abs(integral - counts * LSB_RAD).max() < LSB_RAD
    assert np.abs(counts).max() > 65536
    readings = integrator.wrap16(counts)
    deltas = np.mod(np.diff(readings.astype(np.int64), axis=0) + 32768, 65536) - 32768
    assert np.array_equal(deltas, np.diff(counts, axis=0))


def test_rebalance_is_symmetric_and_keeps_the_residual() -> None:
    inc = np.array([[0.6, -0.6, 0.0], [0.6, -0.6, 0.0], [-0.3, 0.3, 0.0], [-0.9, 0.9, 0.0]]) * LSB_RAD
    counts = integrator.pulse_counts(inc, LSB_RAD)
    assert counts[:, 0].tolist() == [0, 0, 1, 1, 0]
    assert counts[:, 1].tolist() == [0, 0, -1, -1, 0]


def test_bias_and_scale_factor() -> None:
    scn = load_scenario("section4", duration_s=1.0)
    scn2 = load_scenario("section4", duration_s=1.0)
    from bench.scenario import SensorErrors

    scn2 = type(scn)(**{**scn.__dict__, "sensors": (SensorErrors(bias_deg_h=3600.0, scale_factor=1.02),) * 3})
    inc = np.full((10, 3), 1e-3)
    out = integrator.apply_sensor_errors(scn2, inc)
    assert np.allclose(out, 1.02e-3 + math.radians(1.0) * scn.sample_period_s)
