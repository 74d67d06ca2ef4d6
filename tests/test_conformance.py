"""The conformance scenarios (docs/CONTRACT.md): the C core passes each, and a unit that lacks the
behaviour a scenario checks fails it on the requirement it names."""

from __future__ import annotations

import can
import pytest

from bench.apps import session
from bench.contract import dbc
from bench.judge.summary import RunSummary
from bench.unit.direct import DirectBus
from conftest import load_scenario

pytestmark = pytest.mark.slow

DB = dbc.load()
COMMAND = DB.get_message_by_name("HC_COMMAND")
COUNTERS = DB.get_message_by_name("HC_COUNTERS")
MODED = {
    DB.get_message_by_name(n).frame_id: DB.get_message_by_name(n) for n in ("ATTITUDE", "HC_HEALTH", "HC_HEARTBEAT")
}


class Lacking(DirectBus):
    """The core behind a filter on HC_COMMAND: ``no_bias`` never estimates bias (BIAS_ESTIMATION read as
    NONE); ``no_stop`` navigates through a stop (STOP read as NAVIGATE) while saying STOP;
    ``no_counters`` sends no HC_COUNTERS (an optional frame)."""

    def __init__(self, lack: str) -> None:
        super().__init__()
        self.lack = lack
        self.in_stop = False

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        if msg.arbitration_id == COMMAND.frame_id:
            s = dbc.decode(COMMAND, bytes(msg.data))
            s.pop("CRC")
            if self.lack == "no_bias":
                s["BIAS_ESTIMATION"] = 0
            self.in_stop = s["MODE_REQUEST"] == 3
            if self.lack == "no_stop" and self.in_stop:
                s["MODE_REQUEST"] = 2
            msg = can.Message(arbitration_id=msg.arbitration_id, data=dbc.encode(COMMAND, s), is_extended_id=False)
        super().send(msg, timeout)

    def recv(self, timeout: float | None = None) -> can.Message | None:
        msg = super().recv(timeout)
        while msg is not None and self.lack == "no_counters" and msg.arbitration_id == COUNTERS.frame_id:
            msg = super().recv(timeout)
        if msg is not None and self.lack == "no_stop" and self.in_stop and msg.arbitration_id in MODED:
            frame = MODED[msg.arbitration_id]
            s = dbc.decode(frame, bytes(msg.data))
            s.pop("CRC")
            s["MODE"] = 3  # it says STOP
            msg = can.Message(arbitration_id=msg.arbitration_id, data=dbc.encode(frame, s), is_extended_id=False)
        return msg


def fly(name: str, bus: DirectBus) -> RunSummary:
    try:
        return session.execute(load_scenario(name), bus, session.Options(stem=None), clock=bus.clock)
    finally:
        bus.shutdown()


@pytest.mark.parametrize("name", ["bias_estimation", "vehicle_stop"])
def test_the_unit_passes_the_conformance_scenario(name: str) -> None:
    s = fly(name, DirectBus())
    assert s.verdict == "pass", s.failures
    assert s.unit_counters["samples_lost"] == 0 and s.missing_replies == 0


@pytest.mark.parametrize(
    "name,lack,requirement",
    [("bias_estimation", "no_bias", "SPEC-1-ALIGN-bias"), ("vehicle_stop", "no_stop", "SPEC-1-STOP-bias")],
)
def test_a_unit_without_the_behaviour_fails_its_requirement(name: str, lack: str, requirement: str) -> None:
    s = fly(name, Lacking(lack))
    assert s.verdict == "fail"
    failed = {m["requirement"] for m in s.measurements if m["outcome"] == "fail"}
    assert requirement in failed, s.failures


def test_a_unit_without_the_optional_counters_passes_with_them_not_available() -> None:
    scn = load_scenario("section4", duration_s=5.0)
    bus = Lacking("no_counters")
    try:
        s = session.execute(scn, bus, session.Options(stem=None), clock=bus.clock)
    finally:
        bus.shutdown()
    assert s.verdict == "pass", s.failures
    (counters,) = (m for m in s.measurements if m["name"] == "unit_counters")
    assert counters["outcome"] == "not available" and s.counters_reports == 0
