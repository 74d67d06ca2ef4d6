"""Pulse-rebalanced integrators: no angle lost, counters wrap."""

from __future__ import annotations

import math

import numpy as np

from bench.paths import SCENARIOS
from bench.stimulus import integrator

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


def test_three_hour_scenario_counts_within_one_lsb_across_wraps() -> None:
    import dataclasses

    from bench.model import scenario
    from bench.model.sensors import SensorErrors, SensorModel
    from bench.stimulus import emulator, sensors

    base = scenario.load(SCENARIOS / "report_3_4_4.toml")
    scn = dataclasses.replace(
        base,
        lsb_deg=0.06,
        sensors=SensorModel(axes=(SensorErrors(bias_deg_h=-1500.0), SensorErrors(), SensorErrors(bias_deg_h=2000.0))),
    )
    stim = emulator.stimulus(scn)
    assert stim.truth.t_s[-1] == 10800.0
    sensed = sensors.sense(scn.sensors, stim.truth.increment_rad, stim.truth.t_s)
    integral = np.vstack((np.zeros(3), np.cumsum(sensed, axis=0)))
    lsb = math.radians(0.06)
    assert np.abs(integral - stim.counts * lsb).max() < lsb
    assert stim.counts[:, 2].max() > 65536 and stim.counts[:, 0].min() < -65536  # wrapped both ways
