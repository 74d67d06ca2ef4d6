"""Sensor error models against their analytic effects (SPEC 4, SPEC 5)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from bench.model.sensors import SensorErrors, SensorModel, Vibration
from bench.stimulus import emulator, sensors
from bench.unit import core
from conftest import load_scenario

DEG_H = math.radians(1.0) / 3600.0  # rad/s per deg/h


def model(**z: object) -> SensorModel:
    """Errors on the Z axis only."""
    return SensorModel(axes=(SensorErrors(), SensorErrors(), SensorErrors(**z)))  # type: ignore[arg-type]


def sine_increments(amplitude_deg: float, period_s: float, dt: float, n: int) -> tuple[np.ndarray, np.ndarray]:
    t = np.arange(n + 1, dtype=np.float64) * dt
    angle = math.radians(amplitude_deg) * np.sin(2 * math.pi * t / period_s)
    inc = np.zeros((n, 3))
    inc[:, 2] = np.diff(angle)
    return inc, t


def mean_error_deg_h(m: SensorModel, inc: np.ndarray, t: np.ndarray) -> float:
    out = sensors.sense(m, inc, t)
    return float((out[:, 2].sum() - inc[:, 2].sum()) / (t[-1] - t[0]) / DEG_H)


def test_asymmetry_acts_like_145_deg_h() -> None:
    # SPEC 4: 1 % mismatch under 6 deg peak-to-peak sine motion of 1.5 s acts like a 145 deg/h bias
    inc, t = sine_increments(3.0, 1.5, 0.001, 150000)
    err = mean_error_deg_h(model(asymmetry=0.01), inc, t)
    analytic = 0.005 * math.radians(3.0) * (2 * math.pi / 1.5) * (2 / math.pi) / DEG_H  # (a/2) mean |rate|
    assert err == pytest.approx(analytic, rel=1e-3)
    assert err == pytest.approx(145.0, rel=0.01)


def test_nonlinearity_under_slow_drift_fast_correction() -> None:
    # SPEC 4: 5 deg every 5 s, slow drift and fast correction: 1 % nonlinearity acts like ~36 deg/h.
    # With the return at the 40 deg/s full scale: n (r_slow - r_fast) / full scale.
    dt, fast_s = 0.001, 5.0 / 40.0
    slow = np.full(round((5.0 - fast_s) / dt), math.radians(5.0 / (5.0 - fast_s)) * dt)
    fast = np.full(round(fast_s / dt), -math.radians(40.0) * dt)
    inc = np.zeros((0, 3))
    for _ in range(100):
        cycle = np.zeros((len(slow) + len(fast), 3))
        cycle[:, 2] = np.concatenate((slow, fast))
        inc = np.vstack((inc, cycle))
    t = np.arange(len(inc) + 1) * dt
    err = mean_error_deg_h(model(nonlinearity=0.01), inc, t)
    analytic = 0.01 * (5.0 / (5.0 - fast_s) - 40.0) / 40.0 * 3600.0
    assert err == pytest.approx(analytic, rel=1e-3)
    assert abs(err) == pytest.approx(36.0, rel=0.05)


def test_bias_drift_gives_4_5_deg_after_an_hour() -> None:
    inc, t = sine_increments(0.0, 1.0, 1.0, 3600)
    out = sensors.sense(model(bias_drift_deg_h_h=9.0), inc, t)
    assert math.degrees(out[:, 2].sum()) == pytest.approx(4.5, rel=1e-9)  # SPEC 4


def test_scale_factor_and_cross_axis() -> None:
    inc = np.zeros((100, 3))
    inc[:, 0] = math.radians(0.9)  # 90 deg about X in 100 samples
    t = np.arange(101, dtype=np.float64) * 0.01
    m = SensorModel(axes=(SensorErrors(scale_factor=1.02), SensorErrors(cross_axis=(0.001, 0.0, 0.0)), SensorErrors()))
    out = sensors.sense(m, inc, t)
    assert math.degrees(out[:, 0].sum()) == pytest.approx(91.8)
    assert math.degrees(out[:, 1].sum()) == pytest.approx(0.09)
    assert out[:, 2].sum() == 0.0


def test_g_sensitivity_at_rest_is_a_bias() -> None:
    scn = load_scenario("section4", duration_s=1.0, pitch_deg=30.0)
    stim = emulator.stimulus(scn)
    tr = stim.truth
    m = SensorModel(
        axes=(
            SensorErrors(g_sensitivity_deg_h_g=(10.0, 0.0, 0.0)),
            SensorErrors(),
            SensorErrors(g_sensitivity_deg_h_g=(0.0, 0.0, 10.0)),
        )
    )
    n = scn.n_align  # at rest
    out = sensors.sense(m, tr.increment_rad[:n], tr.t_s[: n + 1], tr.mat_nb[: n + 1])
    err = (out - tr.increment_rad[:n]).sum(axis=0) / (n * scn.sample_period_s) / DEG_H
    # nose up 30 deg at rest: specific force (sin 30, 0, -cos 30) g in body axes
    assert err[0] == pytest.approx(10.0 * math.sin(math.radians(30.0)))
    assert err[2] == pytest.approx(-10.0 * math.cos(math.radians(30.0)))


def test_hysteresis_is_a_play_on_the_rate() -> None:
    rate = np.concatenate((np.full(10, -1.0), np.full(10, 1.0), np.full(10, 0.2)))
    out = sensors.play(rate, 0.5)
    assert out[15] == pytest.approx(0.75) and out[25] == pytest.approx(0.45)


def test_angle_random_walk_grows_as_the_root_of_time() -> None:
    n, dt = 3600, 1.0
    inc = np.zeros((n, 3))
    t = np.arange(n + 1, dtype=np.float64) * dt
    finals = [
        math.degrees(sensors.sense(dataclasses.replace(model(arw_deg_rt_h=0.5), seed=s), inc, t)[:, 2].sum())
        for s in range(400)
    ]
    assert float(np.std(finals)) == pytest.approx(0.5, rel=0.1)  # 0.5 deg/rt(h) over 1 h


def test_quadrature_vibration_is_pseudo_coning_for_the_unit() -> None:
    # Sensors see a sin(wt), a cos(wt) about X and Y that the vehicle never made: a unit following
    # its sensors (and compensating coning) turns at the coning rate a^2 w / 2 about Z.
    scn = load_scenario("section4", duration_s=60.0, align_s=0.0, algorithm="coning_two_previous")
    scn = dataclasses.replace(scn, terms=(), sensors=SensorModel(vibration=Vibration(0.5, 5.0)))
    stim = emulator.stimulus(scn)
    inc = sensors.sense(scn.sensors, stim.truth.increment_rad, stim.truth.t_s)
    c = core.Core()
    core.setup_for(c, scn)
    assert c.command("NAVIGATE")
    mats = c.run_angles(inc)
    heading_deg = math.degrees(math.atan2(mats[-1, 1, 0], mats[-1, 0, 0]))
    a, w = math.radians(0.5), 2 * math.pi * 5.0
    expected_deg = math.degrees(0.5 * a * a * w * 60.0)
    assert abs(heading_deg) == pytest.approx(expected_deg, rel=0.02)


def test_g_sensitivity_follows_the_acceleration_profile(tmp_path: object) -> None:
    from pathlib import Path

    from bench.model import scenario
    from bench.stimulus import integrator

    p = Path(str(tmp_path)) / "a.toml"
    p.write_text(
        'name = "a"\n[mission]\nduration_s = 10.0\n[align]\nduration_s = 0.0\n'
        "[sensor.x]\ng_sensitivity_deg_h_g = [100.0, 0.0, 0.0]\n"
        '[[motion.accel]]\naxis = "north"\namplitude_m_s2 = 4.903325\nperiod_s = 40.0\n'  # 0.5 g peak
    )
    scn = scenario.load(p)
    stim = emulator.stimulus(scn)
    sensed = sensors.sense(
        scn.sensors,
        stim.truth.increment_rad,
        stim.truth.t_s,
        stim.truth.mat_nb,
        np.column_stack(
            (0.5 * np.sin(2 * np.pi * (stim.truth.t_s[1:] - 0.005) / 40.0), np.zeros(1000), np.zeros(1000))
        ),
    )
    err_deg_h = (sensed[:, 0] - stim.truth.increment_rad[:, 0]) / 0.01 / DEG_H
    t_mid = stim.truth.t_s[1:] - 0.005
    assert np.allclose(err_deg_h, 100.0 * 0.5 * np.sin(2 * np.pi * t_mid / 40.0), atol=1e-9)
    counts = integrator.counts_for(scn, stim.truth)  # the emulator's own path takes the profile
    assert math.degrees(counts[-1, 0] * math.radians(0.06)) == pytest.approx(math.degrees(sensed[:, 0].sum()), abs=0.06)
