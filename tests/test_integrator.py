"""Pulse-rebalanced integrators: no angle lost, counters wrap."""

from __future__ import annotations

import math

import numpy as np

from bench.model.sensors import SensorModel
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


def test_the_threshold_sets_the_band_the_residual_keeps() -> None:
    """At +-1 LSB (the report's) the residual stays in (-1, 1) LSB; at +-1/2 it rounds: (-1/2, 1/2). Any
    start in the band; never an angle lost."""
    rng = np.random.default_rng(3)
    inc = rng.normal(0.0, 0.7, (50_000, 3)) * LSB_RAD
    integral = np.vstack((np.zeros(3), np.cumsum(inc, axis=0))) / LSB_RAD
    for th, r0 in ((1.0, (0.0, 0.0, 0.0)), (0.5, (0.0, 0.0, 0.0)), (1.0, (0.9, -0.4, 0.1)), (0.5, (-0.49, 0.2, 0.4))):
        counts = integrator.pulse_counts(inc, LSB_RAD, th, r0)
        residual = integral + np.asarray(r0) - counts
        assert residual.max() < th and residual.min() > -th, th
        assert residual.max() > 0.95 * th and residual.min() < -0.95 * th  # it fills its band
    # rounding against the report's: the report's counts lag the angle (a sign that follows the rate)
    ramp = np.full((400, 3), 0.013) * LSB_RAD
    lag = np.cumsum(ramp, axis=0)[-1] / LSB_RAD - integrator.pulse_counts(ramp, LSB_RAD, 1.0)[-1]
    rounded = np.cumsum(ramp, axis=0)[-1] / LSB_RAD - integrator.pulse_counts(ramp, LSB_RAD, 0.5)[-1]
    assert np.all(lag > 0.0) and np.all(np.abs(rounded) <= 0.5)


def test_three_hour_scenario_counts_within_one_lsb_across_wraps() -> None:
    import dataclasses

    from bench.model import scenario
    from bench.model.sensors import SensorErrors, SensorModel
    from bench.stimulus import emulator, sensors

    base = scenario.load(SCENARIOS / "report_3_4_4.toml")
    scn = dataclasses.replace(
        base.with_unit(lsb_deg=0.06),
        sensors=SensorModel(axes=(SensorErrors(bias_deg_h=-1500.0), SensorErrors(), SensorErrors(bias_deg_h=2000.0))),
    )
    stim = emulator.stimulus(scn)
    assert stim.truth.t_s[-1] == 10800.0
    sensed = sensors.sense(scn.sensors, stim.truth.increment_rad, stim.truth.t_s)
    integral = np.vstack((np.zeros(3), np.cumsum(sensed, axis=0)))
    lsb = math.radians(0.06)
    assert np.abs(integral - stim.counts * lsb).max() < lsb
    assert stim.counts[:, 2].max() > 65536 and stim.counts[:, 0].min() < -65536  # wrapped both ways


def _random_model(rng: np.random.Generator, scale: float) -> SensorModel:
    from bench.model.sensors import SensorErrors

    def axis() -> SensorErrors:
        return SensorErrors(
            bias_deg_h=float(rng.normal(0, 1.0 * scale)),
            bias_drift_deg_h_h=float(rng.normal(0, 0.1 * scale)),
            scale_factor=float(1.0 + rng.normal(0, 0.005 * scale)),
            asymmetry=float(rng.normal(0, 0.0002 * scale)),
            nonlinearity=float(rng.normal(0, 0.0001 * scale)) if rng.random() < 0.7 else 0.0,
        )

    return SensorModel(axes=(axis(), axis(), axis()))


def test_native_readings_are_the_python_models_to_the_bit() -> None:
    """build/libhcs.so (sense + pulse_counts in one C pass) against the numpy model, on the scenarios'
    motions and random sensor errors from none to 100 times the sweep's nominal ones."""
    import dataclasses

    from bench.model import scenario
    from bench.stimulus import truth

    assert integrator._library() is not None, "build/libhcs.so: run make"
    rng = np.random.default_rng(7)
    for name in ("section4", "report_3_4_4", "coning", "rate_table", "report_3_4_1"):
        scn = scenario.with_duration(scenario.load(SCENARIOS / f"{name}.toml"), 300.0)
        tr = truth.propagate(scn)
        for scale in (0.0, 1.0, 30.0, 100.0):
            run = dataclasses.replace(scn, sensors=_random_model(rng, scale)) if scale else scn
            if scale == 30.0:  # the integrator's design too: rounding, from a residual anywhere in its band
                run = dataclasses.replace(run, threshold_lsb=0.5, residual0_lsb=(0.3, -0.45, 0.1))
            assert integrator._native_axes(run.sensors) is not None
            got = integrator.readings_for(run, tr)
            want = integrator.wrap16(integrator.counts_for(run, tr))
            assert np.array_equal(got, want), (name, scale)
            buf = np.full((tr.t_s.shape[0] + 5, 3), 7, dtype=np.uint16)  # into a larger reused buffer
            assert np.array_equal(integrator.readings_for(run, tr, out=buf), want)


def test_models_c_lacks_take_the_python_path() -> None:
    import dataclasses

    from bench.model import scenario
    from bench.model.sensors import SensorErrors, Vibration
    from bench.stimulus import truth

    scn = scenario.with_duration(scenario.load(SCENARIOS / "section4.toml"), 60.0)
    tr = truth.propagate(scn)
    for model in (
        SensorModel(axes=(SensorErrors(hysteresis_deg_s=0.01), SensorErrors(), SensorErrors())),
        SensorModel(axes=(SensorErrors(), SensorErrors(cross_axis=(1e-3, 0.0, 0.0)), SensorErrors())),
        SensorModel(axes=(SensorErrors(), SensorErrors(), SensorErrors(arw_deg_rt_h=0.1)), seed=3),
        SensorModel(vibration=Vibration(amplitude_deg=0.1, frequency_hz=5.0)),
    ):
        run = dataclasses.replace(scn, sensors=model)
        assert integrator._native_axes(model) is None
        assert np.array_equal(integrator.readings_for(run, tr), integrator.wrap16(integrator.counts_for(run, tr)))
