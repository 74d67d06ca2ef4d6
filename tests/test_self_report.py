"""What a unit says of itself must hold together (docs/CONTRACT.md, how a run is judged): the reported
HC_BIAS and HC_BIAS_RATE against the true sensor errors, HC_HEALTH's orthogonality against its
determinant, HC_HEARTBEAT's UPTIME against the frames' times, counters that only count up. Each bug is the
real core behind a DirectBus that changes one status frame on its way out; the correct unit passes."""

from __future__ import annotations

import dataclasses

import can
import pytest

from bench.apps import session
from bench.contract import dbc
from bench.judge.summary import RunSummary
from bench.model import scenario
from bench.paths import SCENARIOS
from bench.unit.direct import DirectBus

DB = dbc.load()
MSG = {m.name: m for m in DB.messages}


class MisreportingUnit(DirectBus):
    """The core, but one of its status frames says something else: ``bug`` names which."""

    def __init__(self, bug: str) -> None:
        super().__init__()
        self.bug = bug
        self.healths = 0

    def recv(self, timeout: float | None = None) -> can.Message | None:
        msg = super().recv(timeout)
        if msg is None or msg.arbitration_id >= 0x800:
            return msg
        name = DB.get_message_by_frame_id(msg.arbitration_id).name
        if self.bug == "health_late" and name == "HC_HEALTH":
            self.healths += 1
            if self.healths % 5 == 0:  # one in five not sent: every 125 ms on average
                return self.recv(timeout)
        changes: dict[str, float] = {}
        s = dbc.decode(MSG[name], bytes(msg.data))
        if self.bug == "ortho_zero" and name == "HC_HEALTH":
            changes = {"ORTHO_ERROR": 0.0}
        elif self.bug == "uptime_slow" and name == "HC_HEARTBEAT":
            changes = {"UPTIME": s["UPTIME"] // 2}
        elif self.bug == "counter_back" and name == "HC_COUNTERS" and s["COUNTER_ID"] == 0:
            changes = {"COUNTER_VALUE": max(0, 100000 - s["COUNTER_VALUE"])}
        elif self.bug == "bias_x_off" and name == "HC_BIAS":
            changes = {"BIAS_X": s["BIAS_X"] + 1.0}
        elif self.bias_rate_y_is_z(name):
            changes = {"RATE_Y": s["RATE_Z"]}
        if not changes:
            return msg
        s.update(changes)
        s.pop("CRC", None)
        data = dbc.encode(MSG[name], s)
        return can.Message(arbitration_id=msg.arbitration_id, data=data, is_extended_id=False, timestamp=msg.timestamp)

    def bias_rate_y_is_z(self, name: str) -> bool:
        return self.bug == "bias_rate_y_is_z" and name == "HC_BIAS_RATE"


def fly(bug: str, name: str, duration_s: float, **unit: object) -> RunSummary:
    over: dict[str, object] = {"mission": {"duration_s": duration_s}}
    if unit:
        over["unit"] = unit
    if name == "bias_estimation" and bug == "bias_rate_y_is_z":
        over |= {"align": {"bias_estimation": "bias_and_rate"}, "sensor": {"z": {"bias_drift_deg_h_h": 60.0}}}
    scn = scenario.load(SCENARIOS / f"{name}.toml", overrides=over)
    scn = dataclasses.replace(scn, limits=dataclasses.replace(scn.limits, max_heading_error_deg=1.0))
    bus = MisreportingUnit(bug)
    try:
        return session.execute(scn, bus, session.Options(stem=None), clock=bus.clock)
    finally:
        bus.shutdown()


@pytest.mark.parametrize(
    ("bug", "name", "duration_s", "unit", "says"),
    [
        ("none", "section4", 20.0, {"arithmetic": "fixed24"}, None),
        ("ortho_zero", "section4", 20.0, {"arithmetic": "fixed24"}, "HC_HEALTH is inconsistent: ORTHO_ERROR 0"),
        ("uptime_slow", "section4", 20.0, {}, "UPTIME advanced"),
        ("counter_back", "section4", 20.0, {}, "went back by"),
        ("health_late", "section4", 20.0, {}, "HC_HEALTH every 12"),
        ("bias_x_off", "bias_estimation", 10.0, {}, None),
        ("bias_rate_y_is_z", "bias_estimation", 10.0, {}, None),
    ],
)
def test_a_unit_whose_self_report_does_not_hold_together_fails(
    bug: str, name: str, duration_s: float, unit: dict[str, object], says: str | None
) -> None:
    s = fly(bug, name, duration_s, **unit)
    judged = {m["name"]: m for m in s.measurements}
    if bug == "none":
        assert s.verdict == "pass", s.failures
    elif bug == "bias_x_off":  # X 0.05 deg/h off by itself (Z 0.28); 0.95 is past the 0.72 ALIGN resolves
        m = judged["bias_error_deg_h"]
        assert m["outcome"] == "fail" and m["limit"] == pytest.approx(0.72) and m["value"] > 0.9
    elif bug == "bias_rate_y_is_z":  # Y's drift said to be Z's 60 deg/h/h: past the 34.6 of 16 LSB / T^2
        m = judged["bias_rate_error_deg_h2"]
        assert m["outcome"] == "fail" and m["value"] > 50.0 and m["limit"] == pytest.approx(34.56)
    else:
        assert says is not None and s.verdict == "fail" and any(says in f for f in s.failures), s.failures
