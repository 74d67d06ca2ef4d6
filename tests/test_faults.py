"""Fault injection, in-process: each fault class is counted by the unit, tolerated by the monitor when the bench
injected it, logged in the trace and the summary; lost frames lose no angle."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import can
import pytest

from bench.apps import session
from bench.errors import ScenarioError
from bench.judge.summary import RunSummary
from bench.loop.clock import SimClock
from bench.loop.unit_status import UnitStatus
from bench.model import faults
from bench.paths import SCENARIOS
from bench.unit.direct import DirectBus
from conftest import execute, load_scenario


def run(
    tmp_path: Path, plan: faults.FaultPlan, duration_s: float = 10.0, pacing: str = "lockstep", name: str = "run"
) -> RunSummary:
    scn = load_scenario("section4", duration_s=duration_s)
    opts = session.Options(stem=tmp_path / name, pacing=pacing, channel="test", rrd=False)
    return execute(scn, DirectBus(), opts, faults=plan)


def event(kind: str, at_s: float = 5.0, count: int = 1) -> faults.FaultPlan:
    return faults.FaultPlan(events=(faults.FaultEvent(kind, at_s, count),))


@pytest.mark.parametrize(
    "kind,counter,value",
    [
        ("drop", "samples_lost", 3),
        ("duplicate", "rejected_duplicate", 3),
        ("reorder", "rejected_stale", 1),
        ("corrupt", "rejected_checksum", 3),
        ("corrupt_valid_crc", "rejected_implausible", 3),
        ("truncate", "rejected_length", 3),
        ("unknown_id", "unknown_id", 3),
    ],
)
def test_each_fault_is_counted_and_tolerated(tmp_path: Path, kind: str, counter: str, value: int) -> None:
    s = run(tmp_path, event(kind, count=3))
    assert s.unit_counters[counter] == value, s.unit_counters
    assert s.verdict == "pass", s.failures
    assert s.max_abs_heading_error_deg <= 0.1
    assert any(kind in e["fault"] for e in s.faults["events"])
    asc = (tmp_path / "run.asc").read_text()
    assert f"bench fault: {kind}" in asc
    assert len(list(can.LogReader(str(tmp_path / "run.log")))) > 1000


def test_delay_is_a_late_reply_not_an_error(tmp_path: Path) -> None:
    plan = faults.FaultPlan(events=(faults.FaultEvent("delay", 5.0, delay_s=0.2),))
    s = run(tmp_path, plan, pacing="realtime", duration_s=8.0)  # a direct bus simulates the wait
    assert s.verdict == "pass", (s.failures, s.inconclusive)
    assert any("delay" in e["fault"] for e in s.faults["events"])
    assert sum(s.unit_counters.values()) == s.unit_counters["samples_accepted"]


def test_silence_beyond_the_sequence_wrap_loses_no_angle(tmp_path: Path) -> None:
    # 300 samples (3 s) of silence: more than the 8-bit sequence can tell; the unit's own clock does. Standing
    # still but for a slow turn, so that spreading the 3 s over one constant rate is exact (with oscillating
    # motion the path within a silence is lost, though no angle is).
    from bench.model.scenario import SineTerm

    scn = load_scenario("section4", duration_s=10.0)
    scn = dataclasses.replace(scn, terms=(SineTerm(axis=2, amplitude=0.5, period_s=200.0),))
    opts = session.Options(stem=tmp_path / "run", channel="test", rrd=False)
    s = execute(scn, DirectBus(), opts, faults=event("silence", at_s=5.0, count=300))
    assert s.unit_counters["samples_lost"] == 300
    assert s.verdict == "pass", s.failures
    assert s.max_abs_heading_error_deg <= 0.1


def test_restart_ends_the_run_with_the_reason(tmp_path: Path) -> None:
    s = run(tmp_path, event("restart", at_s=5.0))
    assert s.verdict == "fail"
    assert "the unit restarted" in str(s.aborted)
    assert s.unit_left_in_idle is True
    assert s.faults["unit_restarted"] is True


def test_unexpected_losses_are_blamed_on_the_bus(tmp_path: Path) -> None:
    class LossyBus(DirectBus):
        def send(self, msg: can.Message, timeout: float | None = None) -> None:
            if msg.arbitration_id == 0x100 and msg.data[6] == 77:  # the bus eats every sample with sequence 77
                return
            super().send(msg, timeout)

    scn = load_scenario("section4", duration_s=10.0)
    s = execute(scn, LossyBus(), session.Options(stem=None, channel="test"))
    assert any(f.startswith("bus: ") and "the bench did not drop" in f for f in s.failures)
    assert not any(f.startswith("unit: ") for f in s.failures)


@pytest.mark.slow
def test_one_percent_drops_over_30_minutes_lose_no_angle(tmp_path: Path) -> None:
    clean = run(tmp_path, faults.FaultPlan(), duration_s=1800.0, name="clean")
    lossy = run(tmp_path, faults.FaultPlan(drop_rate=0.01, seed=3), duration_s=1800.0, name="lossy")
    dropped = lossy.faults["injected"]["samples_lost"]
    assert 1500 < dropped < 2100
    assert lossy.unit_counters["samples_lost"] == dropped
    assert abs(lossy.final_heading_error_deg - clean.final_heading_error_deg) <= 0.06
    assert lossy.verdict == "pass", lossy.failures


def test_faults_from_the_scenario_file(tmp_path: Path) -> None:
    p = tmp_path / "f.toml"
    base = (SCENARIOS / "section4.toml").read_text()
    p.write_text(base + '\n[faults]\nseed = 1\n[[faults.event]]\nkind = "duplicate"\nat_s = 4.0\ncount = 2\n')
    from bench.model import scenario

    scn = scenario.with_duration(scenario.load(p), 6.0)
    assert scn.faults.events[0].kind == "duplicate"
    s = execute(scn, DirectBus(), session.Options(stem=None, channel="test"))
    assert s.unit_counters["rejected_duplicate"] == 2 and s.verdict == "pass"
    _ = dataclasses


def test_cli_fault_spec() -> None:
    plan = faults.parse_cli(["drop@12.5x5", "restart@20"], 0.01)
    assert plan.events[0] == faults.FaultEvent("drop", 12.5, 5) and plan.drop_rate == 0.01
    with pytest.raises(ScenarioError, match="expected KIND@AT_S"):
        faults.parse_cli(["explode@3"], 0.0)


def test_a_silence_costs_any_unit_its_path_and_the_limits_say_how_much(tmp_path: Path) -> None:
    """3 s of silence in Section 4's motion: no unit can know the path its counts took (the contract has it
    spread a gap's counts evenly), so the heading and tilt limits are widened by what that costs a unit that
    does so, as the bench computes it from the counts; the project's unit then passes, and a unit whose error
    exceeds even that still fails."""
    plan = faults.FaultPlan(events=(faults.FaultEvent("silence", 60.0, 300),))
    s = run(tmp_path, plan, duration_s=180.0)
    assert s.verdict == "pass", (s.failures, s.inconclusive)
    heading, tilt = s.gap_allowance_deg
    assert 0.05 < heading < 1.0 and 0.05 < tilt < 1.0
    judged = {m["name"]: m for m in s.measurements}
    assert judged["max_heading_error_deg"]["limit"] == pytest.approx(0.1 + heading)
    assert "the lost samples' path costs" in judged["max_tilt_error_deg"]["note"]
    assert s.max_abs_heading_error_deg > 0.1  # past the plain limit: the gap's cost is real


@pytest.mark.parametrize("plan", ["none", "restart", "corrupt", "reset_counters", "config"])
def test_status_frames_taken_at_once_are_taken_as_one_by_one(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, plan: str
) -> None:
    """A block's HC_HEALTH and HC_COUNTERS frames taken at once (UnitStatus.health_at_once, counters_at_once)
    leave the unit's status, the det(C) series and the summary as taking each in turn does, through a
    restart, a mode change, counters reset and a configuration."""
    scn = load_scenario("section4", duration_s=10.0)
    fault = faults.FaultPlan() if plan == "none" else event(plan, at_s=5.0, count=3)
    taken: dict[str, list[bool]] = {"health_at_once": [], "counters_at_once": []}

    def counted(name: str) -> object:
        at_once = getattr(UnitStatus, name)

        def call(self: UnitStatus, *args: object) -> bool:
            taken[name].append(at_once(self, *args))
            return taken[name][-1]

        return call

    def once(label: str) -> tuple[dict[str, object], dict[str, object], list[list[float]]]:
        got: dict[str, object] = {}
        opts = session.Options(stem=tmp_path / label, channel="test", rrd=False, trace=False)

        def keep(m: object) -> None:
            got["unit"] = dataclasses.asdict(m.unit)  # type: ignore[attr-defined]
            got["det"] = m.det_series.tolist()  # type: ignore[attr-defined]

        s = execute(scn, DirectBus(clock=SimClock(epoch_s=1.8e9)), opts, faults=fault, inspect=keep)
        d = s.to_dict()
        for key in ("wall_s", "throughput_samples_s", "phase_samples_s", "files"):
            d.pop(key, None)
        return d, got["unit"], got["det"]  # type: ignore[return-value]

    for name in taken:
        monkeypatch.setattr(UnitStatus, name, counted(name))
    bulk = once("bulk")
    assert all(any(t) for t in taken.values()) and len(bulk[2]) > 50  # the paths were taken, on most blocks
    for name in taken:
        monkeypatch.setattr(UnitStatus, name, lambda self, *args: False)
    single = once("single")
    for a, b in zip(bulk, single, strict=True):  # (as JSON: a NaN is equal to itself there)
        assert json.dumps(a, sort_keys=True, default=str) == json.dumps(b, sort_keys=True, default=str)
