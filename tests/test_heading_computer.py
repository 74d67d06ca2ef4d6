"""The heading computer through its counters: ALIGN bias estimation and the report's Section 4 findings.

The emulator's truth and integrator counts (0.06 deg LSB, 10 ms) go into the C
core in-process. Bias bound: the integrator keeps its residual below one LSB,
so over an observation of T seconds the counted angle errs by less than one
LSB at each end, and the estimate b = A(T)/T by less than 2 LSB / T per axis.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from bench.contract import dbc
from bench.judge import measure
from bench.model import scenario
from bench.model.sensors import SensorErrors, SensorModel
from bench.paths import SCENARIOS
from bench.stimulus import emulator
from bench.unit import core
from bench.unit.direct import DirectBus
from conftest import load_scenario

BIASES_DEG_H = (3.0, -7.0, 10.0)


def run(scn: scenario.Scenario, stim: emulator.Stimulus) -> tuple[core.Core, np.ndarray]:
    """ALIGN over the scenario's alignment samples, NAVIGATE over the rest; the matrices of NAVIGATE."""
    c = core.Core()
    core.setup_for(c, scn)
    na = scn.n_align
    c.run_counts(stim.readings[: na + 1], np.arange(na + 1))
    assert c.command("NAVIGATE", scn.bias_estimation)
    _, _, mats = c.run_counts(stim.readings[na + 1 :], np.arange(na + 1, stim.n + 1), with_matrices=True)
    assert mats is not None
    return c, mats


def reported_bias_deg_h(c: core.Core) -> np.ndarray:
    msg = dbc.load().get_message_by_name("HC_COMMAND")
    frame = dbc.encode(
        msg,
        {
            "MODE_REQUEST": 2,
            "BIAS_ESTIMATION": 1,
            "REPORT_REQUEST": 1,
            "RESET_COUNTERS": 0,
            "LOCKSTEP": 0,
            "COMMAND_COUNTER": 1,
        },
    )
    for frame_id, data in c.handle_frame(0, msg.frame_id, frame):
        reply = dbc.load().get_message_by_frame_id(frame_id)
        if reply.name == "HC_BIAS":
            s = dbc.decode(reply, data)
            assert s["BIAS_STATE"] == 2
            return np.array([s["BIAS_X"], s["BIAS_Y"], s["BIAS_Z"]])
    raise AssertionError("no HC_BIAS in the report")


def biased(name: str, align_s: float, duration_s: float, estimation: str = "bias") -> scenario.Scenario:
    return load_scenario(
        name,
        duration_s=duration_s,
        align_s=align_s,
        bias_estimation=estimation,
        sensors=SensorModel(axes=tuple(SensorErrors(bias_deg_h=b) for b in BIASES_DEG_H)),  # type: ignore[arg-type]
    )


@pytest.mark.parametrize("observation_s", [300.0, 1800.0])
def test_align_bias_estimate_within_quantisation_bound(observation_s: float) -> None:
    scn = biased("section4", observation_s, 1.0)
    c, _ = run(scn, emulator.stimulus(scn))
    got = reported_bias_deg_h(c)
    bound_deg_h = 2.0 * scn.lsb_deg / observation_s * 3600.0 + 0.0005  # + the frame's resolution
    assert np.abs(got - BIASES_DEG_H).max() < bound_deg_h, (got, bound_deg_h)


def test_bias_and_rate_estimate_tracks_a_drifting_bias() -> None:
    # SPEC 4: the bias drifts by 9 deg/h per hour; observed for 30 min, then NAVIGATE corrects bias + rate * t.
    drifting = SensorModel(
        axes=(
            SensorErrors(bias_deg_h=BIASES_DEG_H[0]),
            SensorErrors(bias_deg_h=BIASES_DEG_H[1]),
            SensorErrors(bias_deg_h=BIASES_DEG_H[2], bias_drift_deg_h_h=9.0),
        )
    )
    scn = dataclasses.replace(biased("section4", 1800.0, 1.0, "bias_and_rate"), sensors=drifting)
    c, _ = run(scn, emulator.stimulus(scn))
    got = reported_bias_deg_h(c)
    assert got[2] == pytest.approx(BIASES_DEG_H[2] + 9.0 * 0.5, abs=0.3)  # the bias at the end of ALIGN
    assert got[0] == pytest.approx(BIASES_DEG_H[0], abs=0.3)


def test_section4_heading_with_estimated_biases_is_perfect_plus_residual() -> None:
    perfect = load_scenario("section4", duration_s=1800.0, align_s=600.0)
    scn = biased("section4", 600.0, 1800.0)
    errs = []
    for s in (perfect, scn):
        stim = emulator.stimulus(s)
        c, mats = run(s, stim)
        truth_heading = np.degrees(stim.truth.heading_rad[s.n_align + 1 :])
        errs.append(measure.heading_error_deg(measure.heading_deg(mats), truth_heading))
    residual_deg_h = np.abs(reported_bias_deg_h(c) - BIASES_DEG_H)
    allowed = np.linalg.norm(residual_deg_h) * 0.5 + 0.06  # residual over 30 min, plus one LSB
    assert abs(errs[1][-1]) <= abs(errs[0][-1]) + allowed, (errs[1][-1], errs[0][-1], allowed)


@pytest.fixture(scope="module")
def section4_30_min() -> tuple[scenario.Scenario, emulator.Stimulus]:
    scn = load_scenario("section4", duration_s=1800.0)
    return scn, emulator.stimulus(scn)


def findings(base: tuple[scenario.Scenario, emulator.Stimulus], **unit: str) -> dict[str, float]:
    scn, stim = base
    _, mats = run(scn.with_unit(**unit), stim)
    tr = stim.truth.mat_nb[scn.n_align + 1 :]
    heading_err = measure.heading_error_deg(measure.heading_deg(mats), measure.heading_deg(tr))
    down = mats[:, 2, :] / np.linalg.norm(mats[:, 2, :], axis=1, keepdims=True)
    tilt_err = np.degrees(np.arccos(np.clip(np.einsum("kj,kj->k", down, tr[:, 2, :]), -1.0, 1.0)))
    det = np.linalg.det(mats) - 1.0
    i10 = round(600.0 / scn.sample_period_s) - 1
    return {
        "h10": heading_err[i10],
        "h30": heading_err[-1],
        "hmax": float(np.abs(heading_err).max()),
        "t10": tilt_err[i10],
        "t30": tilt_err[-1],
        "d10": det[i10],
        "d30": det[-1],
    }


def test_report_32_bit_second_order_is_adequate(section4_30_min: tuple[scenario.Scenario, emulator.Stimulus]) -> None:
    f = findings(section4_30_min, algorithm="second_order", arithmetic="fixed32", rounding="truncate")
    assert f["hmax"] < 0.2  # no long-term heading error trend
    assert abs(f["h30"] - f["h10"]) < 0.1
    assert f["t10"] < f["t30"] < 0.2  # tilt error grows slowly over 30 minutes (0.053 -> 0.060 deg measured)
    assert abs(f["d30"]) < 1e-3


def test_report_24_bit_deteriorates_badly(section4_30_min: tuple[scenario.Scenario, emulator.Stimulus]) -> None:
    f = findings(section4_30_min, algorithm="second_order", arithmetic="fixed24", rounding="truncate")
    assert abs(f["h30"]) > 1.0 and abs(f["h30"]) > abs(f["h10"])  # heading error accumulates
    assert f["t30"] > 2.0 and f["t30"] > 2 * f["t10"]  # large, growing tilt error (3.1 deg measured)
    assert abs(f["d30"]) > 0.05  # determinant far from 1


def test_report_first_order_determinant_far_from_1_within_10_min(
    section4_30_min: tuple[scenario.Scenario, emulator.Stimulus],
) -> None:
    f = findings(section4_30_min, algorithm="first_order", arithmetic="fixed32", rounding="truncate")
    assert abs(f["d10"]) > 0.1


def test_modern_variants_hold_where_the_report_failed(
    section4_30_min: tuple[scenario.Scenario, emulator.Stimulus],
) -> None:
    f = findings(section4_30_min, algorithm="coning_two_previous", arithmetic="fixed24", rounding="nearest")
    assert f["hmax"] < 0.5 and f["t30"] < 0.5
    g = findings(section4_30_min, algorithm="coning_two_previous", arithmetic="double")
    assert g["hmax"] < 0.1 and abs(g["d30"]) < 1e-12
    _ = math


def test_single_axis_z_bias_at_the_pole_gives_3_deg_in_3_hours() -> None:
    scn = scenario.load(str(SCENARIOS / "report_3_4_1.toml"), "d")  # SPEC 5: 3.00 deg
    stim = emulator.stimulus(scn)
    _, mats = run(scn, stim)
    err = measure.heading_error_deg(measure.heading_deg(mats[-1]), np.degrees(stim.truth.heading_rad[-1]))
    assert err == pytest.approx(3.00, abs=0.005)


def test_vehicle_stop_in_a_scenario_refreshes_the_bias(direct: DirectBus) -> None:
    from bench.judge.monitor import Monitor
    from bench.judge.summarize import summarize
    from bench.loop.link import CanLink
    from bench.loop.runner import Runner
    from bench.model.scenario import Stop

    scn = dataclasses.replace(
        load_scenario("section4", duration_s=20.0, align_s=2.0),
        stops=(Stop(start_s=5.0, duration_s=60.0),),
        bias_estimation="bias",
        sensors=SensorModel(axes=(SensorErrors(), SensorErrors(), SensorErrors(bias_deg_h=90.0))),
    )
    stim = emulator.stimulus(scn)
    assert [p[0] for p in stim.phases()] == ["ALIGN", "NAVIGATE", "STOP", "NAVIGATE"]
    mon = Monitor(stim)
    Runner(stim, CanLink(direct, direct.clock), mon, direct.clock).run()
    # ALIGN's 2 s could not see a 90 deg/h bias to better than 2 LSB / 2 s; the 60 s stop sees it to 7.2 deg/h
    assert abs(mon.unit.bias_deg_h[2] - 90.0) < 2 * 0.06 / 60.0 * 3600.0
    assert summarize(mon).replies == stim.n + 1
