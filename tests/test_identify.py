"""The unit's error model identified (bench.judge.identify, bench.judge.diagnose): the C core made faulty in
one way at a time, as its arithmetic would read the counts it is sent, or its replies held back a sample.
On scenarios/identify.toml each fault is named with its parameter within its stated interval; on the
Section 4 motion, which cannot tell a Z bias from the vertical earth rate, the finding is ambiguous, never a
wrong name; a correct unit's attitude follows its counts and gets no model."""

from __future__ import annotations

import math
import re
import xml.etree.ElementTree as ET
from typing import Any

import can
import numpy as np
import pytest

from bench.apps import session
from bench.contract import dbc
from bench.judge import identify
from bench.judge.summary import RunSummary
from bench.output import report
from bench.stimulus.truth import attitude_angles, euler_matrix, quat_to_mat, rotvec_to_quat
from bench.unit.direct import DirectBus
from conftest import execute, load_scenario

DB = dbc.load()
MSG = {m.name: m for m in DB.messages}
LSB_DEG = 0.06


def _recode(name: str, data: bytes, **changes: float) -> bytes:
    s = dbc.decode(MSG[name], data)
    s.update(changes)
    s.pop("CRC", None)
    return dbc.encode(MSG[name], s)


def _rot(v: np.ndarray) -> np.ndarray:
    return np.asarray(quat_to_mat(rotvec_to_quat(v[None]))[0])


class FaultyUnit(DirectBus):
    """The core reading its counts as ``(I + E)`` counts + ``bias`` counts a sample in NAVIGATE (its faulty
    processing, emulated on the way in), or answering each sample with the attitude of the one before, or
    integrating a body rate ``rate_bias_rad_s`` more than its counts say (emulated on the way out, exactly:
    its matrix is the correct one's times D, D_k = R(-dtheta_k) D_k-1 R(dtheta_k + b T))."""

    def __init__(
        self, matrix: Any = None, bias: Any = (0.0, 0.0, 0.0), lag: bool = False, rate_bias_rad_s: Any = None
    ) -> None:
        super().__init__()
        self.rate_bias = None if rate_bias_rad_s is None else np.asarray(rate_bias_rad_s, dtype=float)
        self._d = np.eye(3)
        self._stash: list[can.Message] = []
        self.m = np.eye(3) if matrix is None else np.asarray(matrix, dtype=float)
        self.b = np.asarray(bias, dtype=float)
        self.lag = lag
        self._prev: np.ndarray | None = None
        self._acc = np.zeros(3)
        self._nav = False
        self._held: dict[str, bytes] = {}

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        data = bytes(msg.data)
        name = DB.get_message_by_frame_id(msg.arbitration_id).name if msg.arbitration_id < 0x800 else ""
        if name == "HC_COMMAND":
            self._nav = int(dbc.decode(MSG[name], data)["MODE_REQUEST"]) == 2
        if name == "INTEG_COUNTS" and len(data) == 8:
            s = dbc.decode(MSG[name], data)
            c = np.array([int(s["COUNT_X"]), int(s["COUNT_Y"]), int(s["COUNT_Z"])])
            if self._prev is None:
                self._acc = c.astype(float)
            else:
                d = (c - self._prev + 32768) % 65536 - 32768
                self._acc = self._acc + (self.m @ d + self.b if self._nav else d)
                if self.rate_bias is not None and self._nav:
                    dth = np.radians(d * LSB_DEG)
                    self._d = _rot(-dth) @ self._d @ _rot(dth + self.rate_bias * 0.01)
            self._prev = c
            r = np.round(self._acc).astype(np.int64) % 65536
            data = _recode(name, data, COUNT_X=int(r[0]), COUNT_Y=int(r[1]), COUNT_Z=int(r[2]))
        super().send(can.Message(arbitration_id=msg.arbitration_id, data=data, is_extended_id=False), timeout)

    def recv(self, timeout: float | None = None) -> can.Message | None:
        if self._stash:
            return self._stash.pop(0)
        msg = super().recv(timeout)
        ids = (MSG["ATTITUDE"].frame_id, MSG["ATTITUDE_TILT"].frame_id)
        if msg is None or msg.arbitration_id not in ids:
            return msg
        name = "ATTITUDE" if msg.arbitration_id == ids[0] else "ATTITUDE_TILT"
        if self.rate_bias is not None:
            return self._biased(msg, name)
        if not self.lag:
            return msg
        data, prev = bytes(msg.data), self._held.get(name)
        self._held[name] = data
        if prev is not None:
            keep = ("HEADING",) if name == "ATTITUDE" else ("PITCH", "ROLL")
            p = dbc.decode(MSG[name], prev)
            data = _recode(name, data, **{k: p[k] for k in keep})
        return can.Message(arbitration_id=msg.arbitration_id, data=data, is_extended_id=False, timestamp=msg.timestamp)

    def _biased(self, msg: can.Message, name: str) -> can.Message:
        """The reply of a unit whose matrix is the correct one's times D: ATTITUDE and the ATTITUDE_TILT right
        behind it taken together, heading, pitch and roll re-encoded."""
        if name != "ATTITUDE":
            return msg
        tilt = super().recv(0.0)
        assert tilt is not None and tilt.arbitration_id == MSG["ATTITUDE_TILT"].frame_id
        a, t = dbc.decode(MSG["ATTITUDE"], bytes(msg.data)), dbc.decode(MSG["ATTITUDE_TILT"], bytes(tilt.data))
        c = euler_matrix(np.radians(a["HEADING"]), np.radians(t["PITCH"]), np.radians(t["ROLL"]))
        h, p, r = (math.degrees(float(x)) for x in attitude_angles(c @ self._d))
        self._stash.append(
            can.Message(
                arbitration_id=tilt.arbitration_id,
                data=_recode("ATTITUDE_TILT", bytes(tilt.data), PITCH=p, ROLL=r),
                is_extended_id=False,
                timestamp=tilt.timestamp,
            )
        )
        data = _recode("ATTITUDE", bytes(msg.data), HEADING=h % 360.0)
        return can.Message(arbitration_id=msg.arbitration_id, data=data, is_extended_id=False, timestamp=msg.timestamp)


def fly(name: str = "identify", **fault: Any) -> RunSummary:
    """A run with the unit's error model identified whatever the verdict (bench run --identify)."""
    return execute(load_scenario(name), FaultyUnit(**fault), session.Options(stem=None, channel="test", identify=True))


def _value(s: RunSummary, term: str) -> tuple[float, float]:
    found = {t["name"]: t for t in s.identified["terms"]}
    assert term in found, (s.diagnoses, s.identified["terms"])
    return found[term]["value"], identify.Z_INTERVAL * found[term]["se"]


def test_the_identify_motion_separates_every_candidate() -> None:
    s = fly(lag=True)
    assert s.identified["condition"] < 20.0  # every candidate's column, scaled: well conditioned
    assert s.identified["ambiguous"] == []


def test_a_correct_unit_follows_its_counts_and_gets_no_model() -> None:
    """It passes identify.toml (its integrators' quantization over 28-57 deg/s turns, 0.17 deg, is the sensors'
    limit), and its identified model says its attitude follows its counts: no fault named."""
    s = fly()
    assert s.verdict == "pass", s.failures
    assert s.identified["terms"] == [] and "follows the counts it was sent" in s.identified["note"]
    assert s.identified["rms_deg"] < identify.FLOOR_DEG
    assert s.diagnoses == []


MISALIGNED_Y_Z = np.eye(3)
MISALIGNED_Y_Z[1, 2] = math.radians(0.1)  # axis Y sees 0.1 deg's share of Z's rate


@pytest.mark.parametrize(
    "fault,term,truth",
    [
        ({"matrix": np.diag([1.0, 1.0, 1.01])}, "scale_z", 0.01),
        ({"rate_bias_rad_s": (math.radians(54.0) / 3600.0, 0.0, 0.0)}, "bias_x", math.radians(54.0) / 3600.0),
        ({"matrix": MISALIGNED_Y_Z}, "misalign_y_z", math.radians(0.1)),
        ({"lag": True}, "lag", 1.0),
    ],
    ids=["z_scale_1.01", "x_bias_54_deg_h", "y_about_z_0.1_deg", "late_by_one"],
)
def test_each_fault_is_named_with_its_parameter_within_its_interval(fault: Any, term: str, truth: float) -> None:
    s = fly(**fault)
    value, interval = _value(s, term)
    assert abs(value - truth) <= interval, (value, interval, truth)
    assert [t["name"] for t in s.identified["terms"]] == [term] and s.identified["ambiguous"] == []
    if s.verdict == "fail":  # the diagnosis is the model's one term
        assert s.diagnoses == ["identified: " + identify.say(identify.Term(term, value, interval / 2))], s.diagnoses


def test_x_and_y_counts_swapped_are_named() -> None:
    s = fly(matrix=np.eye(3)[[1, 0, 2]])
    assert len(s.diagnoses) == 1 and s.diagnoses[0].startswith("the counts of X and Y swapped: "), s.diagnoses


def test_a_bias_estimated_in_align_but_never_removed_is_the_units_own_estimate() -> None:
    """bias_estimation.toml: ALIGN observes 20 / -15 / 30 deg/h; the unit reports them in HC_BIAS and then
    does not subtract them (emulated: the estimate added back to the counts it reads in NAVIGATE)."""
    back = np.array([20.0, -15.0, 30.0]) / 3600.0 * 0.01 / LSB_DEG
    s = fly("bias_estimation", bias=back)
    assert s.verdict == "fail"
    for axis, deg_h in zip("xy", (20.0, -15.0), strict=True):
        value, interval = _value(s, f"bias_{axis}")
        assert abs(math.degrees(value) * 3600.0 - deg_h) < max(math.degrees(interval) * 3600.0, 0.5)
    own = [d for d in s.diagnoses if "not removed in NAVIGATE" in d]
    assert len(own) >= 2, s.diagnoses  # X and Y; Z's is one with the vertical earth rate on this level motion
    assert any("bias about body Z +29.9" in d or "bias about body Z +30.0" in d for d in s.diagnoses), s.diagnoses


def test_on_the_section4_motion_a_z_scale_factor_is_ambiguous_not_a_bias() -> None:
    """In Section 4's first minute the vehicle turns steadily, so the angle turned grows with time: a Z scale
    factor and a Z bias (the "+43.6 deg/h" once named) are one to this motion. Said so, with both readings
    and the scenario that can tell them apart."""
    scn = load_scenario("section4", duration_s=60.0)
    s = execute(scn, FaultyUnit(matrix=np.diag([1.0, 1.0, 1.01])), session.Options(stem=None, channel="test"))
    assert s.verdict == "fail" and s.diagnoses, s.failures
    assert all(d.startswith("ambiguous: ") for d in s.diagnoses), s.diagnoses
    assert any("Z scale factor" in d and "cannot tell them apart" in d and "identify.toml" in d for d in s.diagnoses)
    assert not any(re.match(r"identified: a bias", d) for d in s.diagnoses)


def test_a_correct_unit_s_allan_deviation_sits_on_the_quantization_floor(tmp_path: Any) -> None:
    """Section 4's 180 s in-process: the heading and tilt errors' Allan deviation is the integrators' LSB / (2 tau)
    to 10 % from one sample to 10 s (a unit limited by its sensors), and the run's files hold the plot."""
    scn = load_scenario("section4")
    s = execute(scn, DirectBus(), session.Options(stem=tmp_path / "run", channel="test", rrd=False))
    a = s.allan
    assert a["samples"] == 18000 and a["tau_s"][0] == pytest.approx(0.01)
    for tau, h, t, floor in zip(a["tau_s"], a["heading_deg_h"], a["tilt_deg_h"], a["floor_deg_h"], strict=True):
        assert floor == pytest.approx(LSB_DEG * 3600.0 / (2.0 * tau))
        if 0.02 <= tau <= 10.0:
            assert h == pytest.approx(floor, rel=0.1) and t == pytest.approx(floor, rel=0.1), (tau, h, t, floor)
    plot = ET.parse(tmp_path / "run.adev.svg").getroot()  # the plot: the three series, every tau of each
    series = plot.findall("{http://www.w3.org/2000/svg}g")
    assert [g.get("data-name") for g in series] == ["heading error", "tilt error", "quantization floor, LSB / (2 tau)"]
    assert all(len(g[0].get("points", "").split()) == len(a["tau_s"]) for g in series)
    assert s.files["allan"] == str(tmp_path / "run.adev.svg")
    assert "allan dev       deg/h at 0.01 s: heading" in report.text(s)


class StopThrough(DirectBus):
    """A unit that says STOP but navigates on through each stop: the bench's STOP reaches it as NAVIGATE, and
    its frames say STOP until the bench's next NAVIGATE."""

    stopped = False

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        data = bytes(msg.data)
        if msg.arbitration_id == MSG["HC_COMMAND"].frame_id:
            mode = int(dbc.decode(MSG["HC_COMMAND"], data)["MODE_REQUEST"])
            self.stopped = mode == 3
            if mode == 3:
                data = _recode("HC_COMMAND", data, MODE_REQUEST=2)
        super().send(can.Message(arbitration_id=msg.arbitration_id, data=data, is_extended_id=False), timeout)

    def recv(self, timeout: float | None = None) -> can.Message | None:
        msg = super().recv(timeout)
        if msg is None or not self.stopped:
            return msg
        for name in ("ATTITUDE", "HC_HEALTH", "HC_HEARTBEAT"):
            if msg.arbitration_id == MSG[name].frame_id and int(dbc.decode(MSG[name], bytes(msg.data))["MODE"]) == 2:
                data = _recode(name, bytes(msg.data), MODE=3)
                return can.Message(
                    arbitration_id=msg.arbitration_id, data=data, is_extended_id=False, timestamp=msg.timestamp
                )
        return msg


def test_a_unit_that_navigates_through_its_stops_is_named() -> None:
    """vehicle_stop.toml: a drifting 20 deg/h Z bias, two 300-s stops. A unit that keeps integrating in STOP
    moves its attitude there at the Z bias less its ALIGN estimate; named so, with its rate."""
    s = execute(load_scenario("vehicle_stop"), StopThrough(), session.Options(stem=None, channel="test"))
    assert s.verdict == "fail"
    assert len(s.diagnoses) == 1 and s.diagnoses[0].startswith(
        "identified: the attitude moving about body Z in STOP +"
    ), s.diagnoses
    assert "navigated through the stop" in s.diagnoses[0]
    value, _ = _value(s, "stop_bias_z")
    assert 10.0 < math.degrees(value) * 3600.0 < 30.0


def test_bench_run_identify_prints_the_model_of_a_passing_unit(
    tmp_path: Any, capsys: pytest.CaptureFixture[str]
) -> None:
    from bench import cli
    from bench.paths import SCENARIOS

    stem = tmp_path / "id"
    args = ["run", str(SCENARIOS / "identify.toml"), "--in-process", "--identify", "--no-rrd", "--stem", str(stem)]
    assert cli.main(args) == 0
    out = capsys.readouterr().out
    assert "error model     identified over 14000 samples (the design's condition 12." in out
    assert "follows the counts it was sent" in out
