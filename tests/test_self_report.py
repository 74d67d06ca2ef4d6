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
from conftest import execute, load_scenario

DB = dbc.load()
MSG = {m.name: m for m in DB.messages}


class MisreportingUnit(DirectBus):
    """The core, but one of its status frames says something else: ``bug`` names which."""

    def __init__(self, bug: str) -> None:
        super().__init__()
        self.bug = bug
        self.healths = 0
        self.config_reports = 0
        self.configured = False

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self.configured = self.configured or msg.arbitration_id == MSG["HC_CONFIG"].frame_id
        super().send(msg, timeout)

    def recv(self, timeout: float | None = None) -> can.Message | None:
        msg = super().recv(timeout)
        if msg is None or msg.arbitration_id >= 0x800:
            return msg
        name = DB.get_message_by_frame_id(msg.arbitration_id).name
        if self.bug == "health_late" and name == "HC_HEALTH":
            self.healths += 1
            if self.healths % 5 == 0:  # one in five not sent: every 125 ms on average
                return self.recv(timeout)
        if self.bug == "flood":  # every heartbeat again and again, without a pause
            self._queue.append(msg)
        if self.bug == "health_stops" and name == "HC_HEALTH" and 8.0 < msg.timestamp - self.clock.epoch_s < 16.0:
            return self.recv(timeout)  # 8 s without HC_HEALTH, heartbeats going on
        if self.bug == "config_report_rare" and name == "HC_CONFIG_REPORT":
            self.config_reports += 1
            if self.config_reports % 4:  # three in four not sent: every 4 s
                return self.recv(timeout)
        changes: dict[str, float] = {}
        s = dbc.decode(MSG[name], bytes(msg.data))
        if self.bug == "power_on_period_zero" and name == "HC_CONFIG_REPORT" and not self.configured:
            return self.seal(msg, s | {"SAMPLE_PERIOD": 0})
        if self.bug == "config_error_unflagged" and name == "ATTITUDE":
            changes = {"CONFIG_ERROR": 0}
        if self.bug == "ortho_large" and name == "HC_HEALTH":
            changes = {"ORTHO_ERROR": 0.001}
        changes |= self.flag_bugs(name, s)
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

    def flag_bugs(self, name: str, s: dict[str, float]) -> dict[str, float]:
        """The bugs of the contract's flags, modes and counters."""
        if self.bug == "protocol_1" and name == "HC_HEARTBEAT":
            return {"PROTOCOL_VERSION": 1}
        if self.bug == "health_counter_skip" and name == "HC_HEALTH":
            return {"HEALTH_COUNTER": (2 * s["HEALTH_COUNTER"]) % 256}
        if self.bug == "health_mode_idle" and name == "HC_HEALTH":
            return {"MODE": 0}
        if name == "ATTITUDE":
            flags: dict[str, dict[str, float]] = {
                "valid_never": {"ATTITUDE_VALID": 0},
                "gap_never": {"GAP_BEFORE": 0},
                "gap_always": {"GAP_BEFORE": 1},
                "bias_applied_always": {"BIAS_APPLIED": 1},
                "bias_applied_never": {"BIAS_APPLIED": 0},
                "attitude_counter_stuck": {"ATTITUDE_COUNTER": 7},
            }
            return flags.get(self.bug, {})
        return {}

    @staticmethod
    def seal(msg: can.Message, s: dict[str, float]) -> can.Message:
        """The frame with signals ``s``, out of range or not (CRC sealed)."""
        m = MSG[DB.get_message_by_frame_id(msg.arbitration_id).name]
        data = bytearray(m.encode(s | {"CRC": 0}, strict=False, padding=False))
        data[7] = dbc.crc8(bytes(data[:7]))
        return can.Message(
            arbitration_id=msg.arbitration_id, data=bytes(data), is_extended_id=False, timestamp=msg.timestamp
        )

    def bias_rate_y_is_z(self, name: str) -> bool:
        return self.bug == "bias_rate_y_is_z" and name == "HC_BIAS_RATE"


def fly(bug: str, name: str, duration_s: float, **unit: object) -> RunSummary:
    over: dict[str, object] = {"mission": {"duration_s": duration_s}}
    if unit:
        over["unit"] = unit
    if name == "bias_estimation" and bug == "bias_rate_y_is_z":
        over |= {"align": {"bias_estimation": "bias_and_rate"}, "sensor": {"z": {"bias_drift_deg_h_h": 60.0}}}
    if bug.startswith("config_error"):  # an HC_CONFIG in NAVIGATE, which the unit must refuse and flag
        over["faults"] = {"event": [{"kind": "config", "at_s": 5.0}]}
    if bug.startswith("gap"):  # three samples dropped: the next reply must say GAP_BEFORE
        over["faults"] = {"event": [{"kind": "drop", "at_s": 5.0, "count": 3}]}
    scn = scenario.load(SCENARIOS / f"{name}.toml", overrides=over)
    lim = dataclasses.replace(scn.limits, max_heading_error_deg=1.0, max_ortho_error=5e-4)
    scn = dataclasses.replace(scn, limits=lim)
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
        ("config_report_rare", "section4", 40.0, {}, "HC_CONFIG_REPORT every "),
        ("power_on_period_zero", "section4", 5.0, {}, "HC_CONFIG_REPORT.SAMPLE_PERIOD = 0, outside its range"),
        ("config_error_none", "section4", 20.0, {}, None),
        ("config_error_unflagged", "section4", 20.0, {}, "did not flag CONFIG_ERROR in"),
        ("ortho_large", "section4", 5.0, {}, "max_ortho_error 0.001"),
        ("flood", "section4", 5.0, {}, "aborted: the unit floods the bus"),
        ("health_stops", "section4", 20.0, {}, "HC_HEALTH stopped for 8."),
        ("protocol_1", "section4", 5.0, {}, "the unit speaks version 1 of the contract"),
        ("health_counter_skip", "section4", 5.0, {}, "HC_HEALTH.HEALTH_COUNTER went from"),
        ("health_mode_idle", "section4", 5.0, {}, "HC_HEALTH said IDLE after the unit had taken"),
        ("valid_never", "section4", 5.0, {}, "replies did not say ATTITUDE_VALID"),
        ("gap_none", "section4", 20.0, {}, None),
        ("gap_never", "section4", 20.0, {}, "1 replies after lost samples did not say GAP_BEFORE"),
        ("gap_always", "section4", 20.0, {}, "replies said GAP_BEFORE where no sample was lost"),
        ("bias_applied_always", "section4", 5.0, {}, "replies said BIAS_APPLIED = 1 where no estimate is held"),
        ("bias_applied_never", "bias_estimation", 10.0, {}, "replies said BIAS_APPLIED = 0 where an estimate is held"),
        ("attitude_counter_stuck", "section4", 5.0, {}, "ATTITUDE.ATTITUDE_COUNTER went from 7 to 7"),
        ("bias_x_off", "bias_estimation", 10.0, {}, None),
        ("bias_rate_y_is_z", "bias_estimation", 10.0, {}, None),
    ],
)
def test_a_unit_whose_self_report_does_not_hold_together_fails(
    bug: str, name: str, duration_s: float, unit: dict[str, object], says: str | None
) -> None:
    s = fly(bug, name, duration_s, **unit)
    judged = {m["name"]: m for m in s.measurements}
    if bug in ("none", "config_error_none", "gap_none"):
        assert s.verdict == "pass", s.failures
        if bug == "config_error_none":  # refused, counted, and flagged from then on
            assert s.unit_counters["configs_refused"] == 1 and s.faults["config_refused_at"] > 0
    elif bug == "bias_x_off":  # X 0.05 deg/h off by itself (Z 0.28); 0.95 is past the 0.72 ALIGN resolves
        m = judged["bias_error_deg_h"]
        assert m["outcome"] == "fail" and m["limit"] == pytest.approx(0.72) and m["value"] > 0.9
    elif bug == "bias_rate_y_is_z":  # Y's drift said to be Z's 60 deg/h/h: past the 34.6 of 16 LSB / T^2
        m = judged["bias_rate_error_deg_h2"]
        assert m["outcome"] == "fail" and m["value"] > 50.0 and m["limit"] == pytest.approx(34.56)
    else:
        assert says is not None and s.verdict == "fail" and any(says in f for f in s.failures), s.failures


def test_a_refused_configuration_is_reported_as_refused_never_as_a_change() -> None:
    """A unit that does not implement what the scenario asks (here every HC_CONFIG reaches it with a sample
    period below its 100 us, so it refuses each) answers with its power-on report: the run stops on it, and
    the finding says refused, naming the field, not 'changed during the run'."""
    config = dbc.load().get_message_by_name("HC_CONFIG")

    class Refusing(DirectBus):
        def send(self, msg: can.Message, timeout: float | None = None) -> None:
            if msg.arbitration_id == config.frame_id:
                s = dbc.decode(config, bytes(msg.data))
                s.pop("CRC", None)
                s["SAMPLE_PERIOD"] = 50  # us: what this unit reads of a configuration it has not got: refused
                msg = can.Message(arbitration_id=msg.arbitration_id, data=dbc.encode(config, s), is_extended_id=False)
            super().send(msg, timeout)

    scn = load_scenario("rate_table", duration_s=5.0, arithmetic="fixed32")
    s = execute(scn, Refusing(), session.Options(stem=None, channel="test"))
    assert s.verdict == "fail" and "not set up for this scenario" in (s.aborted or "")
    assert not any("changed during the run" in f for f in s.failures), s.failures
    assert any(f.startswith("the unit refused the scenario's configuration") and "ARITHMETIC" in f for f in s.failures)


def test_numeric_fault_said_with_a_determinant_never_reported_off_is_the_units_failure() -> None:
    import numpy as np

    from bench.contract.names import AttitudeFlags
    from bench.judge import self_report

    flags = np.zeros(10, dtype=np.uint8)
    flags[7] = int(AttitudeFlags.NUMERIC_FAULT)
    replied = np.ones(10, dtype=bool)
    said = self_report.numeric_fault_unsaid(flags, replied, 0.0)
    assert "never said |DET_MINUS_ONE| beyond 0" in said and "sample 7" in said
    assert self_report.numeric_fault_unsaid(flags, replied, 0.09) == ""  # it said the determinant was going
    assert self_report.numeric_fault_unsaid(flags, replied, float("nan")) == ""  # no HC_HEALTH: nothing to hold
    assert self_report.numeric_fault_unsaid(np.zeros(10, dtype=np.uint8), replied, 0.0) == ""
