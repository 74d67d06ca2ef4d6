"""Truth propagator against closed forms (SPEC 3) and the earth rate."""

from __future__ import annotations

import math

import numpy as np
import pytest

from bench.paths import SCENARIOS
from bench.stimulus import motion, truth
from bench.units import EARTH_RATE_RAD_S
from conftest import load_scenario

TOL_RAD = 1e-9


def test_closed_form_coning_400_s() -> None:
    scn = load_scenario("coning", duration_s=400.0)
    tr = truth.propagate(scn)
    t, pi = tr.t_s, math.pi
    c11 = 0.9 * np.cos(0.05 * pi * t) + 0.1 * np.cos(0.45 * pi * t)
    c21 = 0.36 * np.sin(0.2 * pi * t) - 0.08 * np.sin(0.45 * pi * t) - 0.72 * np.sin(0.05 * pi * t)
    c33 = 0.64 + 0.36 * np.cos(0.25 * pi * t)
    assert np.abs(tr.mat_nb[:, 0, 0] - c11).max() < TOL_RAD
    assert np.abs(tr.mat_nb[:, 1, 0] - c21).max() < TOL_RAD
    assert np.abs(tr.mat_nb[:, 2, 2] - c33).max() < TOL_RAD
    # SPEC 3: heading -90 deg at 10 s, 180 deg at 20 s
    heading = np.degrees(tr.heading_rad)
    assert abs(heading[1000] + 90.0) < 1e-6
    assert abs(abs(heading[2000]) - 180.0) < 1e-6


def test_full_matrix_matches_rotating_frame_solution() -> None:
    # C(t) = exp(t [(a - B e_z) x]) Rz(B t) with a = (0, A, 0): the general form behind SPEC 3.
    scn = load_scenario("coning", duration_s=40.0)
    tr = truth.propagate(scn)
    a_rad_s, b_rad_s = 0.15 * math.pi, 0.2 * math.pi
    axis = np.array([0.0, a_rad_s, -b_rad_s])
    rate = np.linalg.norm(axis)
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]]) / rate
    for i in range(0, 4001, 97):
        t = tr.t_s[i]
        f = np.eye(3) + math.sin(rate * t) * k + (1 - math.cos(rate * t)) * (k @ k)
        c, s = math.cos(b_rad_s * t), math.sin(b_rad_s * t)
        rz = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
        assert np.abs(tr.mat_nb[i] - f @ rz).max() < TOL_RAD


def test_stationary_unit_sees_exactly_the_earth_rate() -> None:
    scn = load_scenario("section4", duration_s=1.0, heading_deg=30.0, pitch_deg=5.0, roll_deg=-10.0)
    tr = truth.propagate(scn, n_samples=scn.n_align)
    lat = math.radians(scn.latitude_deg)
    omega_n = EARTH_RATE_RAD_S * np.array([math.cos(lat), 0.0, -math.sin(lat)])
    want = tr.mat_nb[0].T @ omega_n * scn.sample_period_s
    assert np.abs(tr.increment_rad - want).max() < 1e-15
    assert np.abs(tr.mat_nb - tr.mat_nb[0]).max() == 0.0


def test_increments_integrate_the_rates() -> None:
    scn = load_scenario("section4", duration_s=30.0)
    h = 1e-4
    t = np.arange(320001, dtype=np.float64) * h
    rate_mid = motion.body_rate_rad_s(scn, t[:-1] + h / 2)  # midpoint rule: exact across rate steps at grid points
    integral = np.concatenate((np.zeros((1, 3)), np.cumsum(rate_mid * h, axis=0)))
    assert np.abs(motion.body_angle_rad(scn, t) - integral).max() < 1e-7


def test_prefix_product_equals_sequential_product() -> None:
    rng = np.random.default_rng(5)
    dq = truth.rotvec_to_quat(rng.normal(0.0, 0.3, (1000, 3)))
    seq = [dq[0]]
    for q in dq[1:]:
        seq.append(truth.qmul(seq[-1], q))
    assert np.abs(truth.prefix_product(dq) - np.array(seq)).max() < 1e-13


def test_quantized_steps_wait_for_the_minimum_step() -> None:
    target = np.radians(np.array([[0.0, 0, 0], [0.4, 0, 0], [0.9, 0, 0], [1.2, 0, 0], [0.1, 0, 0]]))
    steps = np.degrees(truth.quantized_steps(target, np.radians(1.0)))
    assert np.allclose(steps[:, 0], [0.0, 0.0, 1.2, -1.1])


def test_quantized_truth_turns_only_by_its_steps() -> None:
    scn = load_scenario("section4", duration_s=1.0)
    from bench.model import scenario

    q = scenario.load(str(SCENARIOS / "report_3_4_2.toml"), "a")
    tr = truth.propagate(q, n_samples=600)
    lat = math.radians(q.latitude_deg)
    omega_n = EARTH_RATE_RAD_S * np.array([math.cos(lat), 0.0, -math.sin(lat)])
    earth = np.einsum("kij,i->kj", tr.mat_nb[:-1], omega_n) * q.sample_period_s
    steps = tr.increment_rad - earth
    moved = np.abs(steps).max(axis=1) > 0
    assert moved.any() and (~moved).any()
    assert np.abs(steps[moved]).max(axis=1).min() >= math.radians(1.0) - 1e-12  # only steps of a degree or more
    still = np.flatnonzero(~moved)
    assert np.abs(tr.mat_nb[still + 1] - tr.mat_nb[still]).max() < 1e-14  # roundoff of the prefix product
    _ = scn


def test_stops_freeze_the_motion_clock() -> None:
    import dataclasses

    from bench.model.scenario import Stop

    scn = dataclasses.replace(load_scenario("section4", duration_s=10.0), stops=(Stop(start_s=3.0, duration_s=2.0),))
    t = np.array([2.0 + 3.0, 2.0 + 4.0, 2.0 + 5.0, 2.0 + 6.0])
    assert np.allclose(motion.motion_time_s(scn, t), [3.0, 3.0, 3.0, 4.0])
    assert np.abs(motion.body_rate_rad_s(scn, t[1:2])).max() == 0.0
    tr = truth.propagate(scn)
    k0, k1 = round(5.0 / 0.01), round(7.0 / 0.01)
    assert np.abs(tr.mat_nb[k0:k1] - tr.mat_nb[k0]).max() < 1e-15


def test_rate_table_increments_integrate_to_the_closed_form_attitude() -> None:
    from bench.model import scenario
    from bench.unit import core

    scn = scenario.load(SCENARIOS / "rate_table.toml")
    tr = truth.propagate(scn)
    c = core.Core()
    core.setup_for(c, scn)  # coning_two_previous, double: its own error over 60 s is ~1e-8
    assert c.command("NAVIGATE")
    mats = c.run_angles(tr.increment_rad)
    assert np.abs(mats - tr.mat_nb[1:]).max() < 1e-7
    heading = np.degrees(tr.heading_rad)
    assert heading[0] == pytest.approx(30.0)
    lat = math.radians(scn.latitude_deg)
    omega_n = EARTH_RATE_RAD_S * np.array([math.cos(lat), 0.0, -math.sin(lat)])
    k = scn.n_align  # at rest during ALIGN: only the earth rate
    assert np.abs(tr.increment_rad[:k] - tr.mat_nb[0].T @ omega_n * scn.sample_period_s).max() < 1e-17


def test_rate_table_angles_cannot_jump(tmp_path: object) -> None:
    from pathlib import Path

    from bench.errors import ScenarioError
    from bench.model import scenario

    p = Path(str(tmp_path)) / "g.toml"
    p.write_text(
        'name = "g"\n[mission]\nduration_s = 10.0\n[[motion.gimbal]]\naxis = "outer"\n'
        "amplitude_deg = 10.0\nperiod_s = 4.0\nend_s = 3.0\n"
    )
    with pytest.raises(ScenarioError, match=r"motion.gimbal\[0\]: a gimbal angle cannot jump"):
        scenario.load(p)


def test_rows_of_the_matrix_are_those_of_the_whole_matrix_bit_for_bit() -> None:
    """quat_to_mat_rows (the errors' heading and vertical, without the rest of the matrix) gives the very
    numbers of quat_to_mat's rows."""
    rng = np.random.default_rng(5)
    q = rng.normal(size=(1000, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    whole = truth.quat_to_mat(q)
    for rows in ((0, 1), (2,), (0, 1, 2), (1,)):
        assert np.array_equal(truth.quat_to_mat_rows(q, rows), whole[:, rows, :])
    tr = truth.Truth(t_s=np.zeros(1000), increment_rad=np.empty((0, 3)), quat_nb=q)
    held = truth.Truth(t_s=np.zeros(1000), increment_rad=np.empty((0, 3)), mats=whole)
    sl = slice(10, 500)
    assert np.array_equal(tr.mat_nb_rows_at(sl, (2,)), held.mat_nb_rows_at(sl, (2,)))


def test_a_matrix_s_quaternion_is_the_one_it_came_from_whichever_component_is_largest() -> None:
    """mat_to_quat(quat_to_mat(q)) = +-q (w >= 0), about each axis by every angle and at random; what the
    recording's 3D view is given (as Rerun's x, y, z, w) is the same rotation as the matrices before."""
    rng = np.random.default_rng(11)
    q = rng.normal(size=(2000, 4))
    angles = np.linspace(-math.pi, math.pi, 9)  # a half turn about one axis: that component is 1, the rest 0
    for axis in range(3):
        v = np.zeros((angles.size, 3))
        v[:, axis] = angles
        q = np.concatenate((q, truth.rotvec_to_quat(v)))
    q /= np.linalg.norm(q, axis=-1, keepdims=True)
    back = truth.mat_to_quat(truth.quat_to_mat(q))
    assert np.all(back[:, 0] >= 0)
    same = np.where(q[:, :1] < 0, -q, q)
    w0 = np.abs(q[:, 0]) < 1e-12  # w = 0: q and -q both have w >= 0
    assert np.allclose(back[~w0], same[~w0], atol=1e-12)
    assert np.allclose(truth.quat_to_mat(back), truth.quat_to_mat(q), atol=1e-12)
    mats = truth.quat_to_mat(q[:3])
    t = truth.Truth(t_s=np.arange(3.0), increment_rad=np.zeros((0, 3)), mats=mats)
    assert np.allclose(truth.quat_to_mat(t.quat_nb_at(slice(None))), mats, atol=1e-12)
