"""The operator's run: supervision stops a misbehaving run safely, with verdict, reason, the unit in IDLE,
and the trace and recording intact; a replay of the trace gives the live summary exactly."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import can
import pytest
from rerun.chunk import RrdReader

from bench.apps import replay as replay_mod
from bench.apps import session
from bench.contract import dbc
from bench.judge.summary import RunSummary
from bench.loop.clock import SimClock
from bench.paths import SCENARIOS
from bench.unit.direct import DirectBus
from conftest import SilentBus, execute, load_scenario

INTEG_COUNTS_ID = dbc.load().get_message_by_name("INTEG_COUNTS").frame_id


class ForgetfulUnit(DirectBus):
    """Drops HC_CONFIG (stays in its default configuration)."""

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        if msg.arbitration_id != dbc.load().get_message_by_name("HC_CONFIG").frame_id:
            super().send(msg, timeout)


class HangingUnit(DirectBus):
    """Stops answering samples after ``after`` of them (commands still work)."""

    def __init__(self, after: int) -> None:
        super().__init__()
        self.after, self.samples = after, 0

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        if msg.arbitration_id == INTEG_COUNTS_ID:
            self.samples += 1
            if self.samples > self.after:
                return
        super().send(msg, timeout)


def check_files(stem: Path) -> list[can.Message]:
    """The trace (both formats), recording, summary and report of a run are there and readable; the frames."""
    frames = list(can.LogReader(str(stem.with_suffix(".log"))))
    asc = list(can.LogReader(str(stem.with_suffix(".asc"))))
    assert len(asc) == len(frames)
    chunks = list(RrdReader(str(stem.with_suffix(".rrd"))).stream())
    assert chunks
    summary = json.loads(stem.with_suffix(".json").read_text())
    assert stem.with_suffix(".md").read_text().startswith(f"# Run of {summary['scenario']}")
    # every key of the summary, whatever ended the run (a reader never meets a KeyError)
    assert set(summary) == {f.name for f in dataclasses.fields(RunSummary)}
    assert set(summary["send_jitter_ms"]) == {"p50", "p99", "max"} and set(summary["latency_ms"]) >= {"p99"}
    return frames


def opts(tmp_path: Path, pacing: str = "realtime") -> session.Options:
    return session.Options(stem=tmp_path / "run", pacing=pacing, silence_timeout_s=1.0, channel="test")


def test_silent_unit(tmp_path: Path) -> None:
    s = execute(load_scenario("section4", duration_s=2.0), SilentBus(SimClock()), opts(tmp_path))
    assert s.verdict == "fail" and "no HC_HEARTBEAT" in str(s.aborted)
    assert s.unit_left_in_idle is False  # nobody to confirm it
    frames = check_files(tmp_path / "run")
    assert [m for m in frames if not m.is_rx]  # the IDLE command the bench sent is in the trace


def test_unit_with_the_wrong_configuration(tmp_path: Path) -> None:
    scn = load_scenario("section4", duration_s=2.0, algorithm="exact")
    bus = ForgetfulUnit()
    s = execute(scn, bus, opts(tmp_path))
    assert s.verdict == "fail" and "not set up for this scenario: ALGORITHM 1.0 (want 2)" in str(s.aborted)
    assert s.unit_left_in_idle is True and s.frames_sent == 0
    check_files(tmp_path / "run")


def test_unit_that_stops_replying_mid_run(tmp_path: Path) -> None:
    bus = HangingUnit(after=400)
    s = execute(load_scenario("section4", duration_s=10.0), bus, opts(tmp_path))
    assert s.verdict == "fail" and "reply sequence out of step" in str(s.aborted)
    assert s.unit_left_in_idle is True
    assert 400 <= s.replies < s.frames_sent
    frames = check_files(tmp_path / "run")
    assert sum(1 for m in frames if not m.is_rx and m.arbitration_id == INTEG_COUNTS_ID) == s.frames_sent


def test_operator_interrupt(tmp_path: Path) -> None:
    """Ctrl-C between blocks of the exchange: the run stops there (progress is reported once a
    block), the unit is left in IDLE, and the trace holds every sample sent."""
    from bench.loop.pacing import BLOCK_SAMPLES

    def interrupt(k: int) -> None:
        if k >= 500:
            raise KeyboardInterrupt

    s = execute(
        load_scenario("section4", duration_s=60.0), DirectBus(), opts(tmp_path, "lockstep"), on_progress=interrupt
    )
    assert s.verdict == "inconclusive" and s.aborted == "interrupted by the operator"
    assert s.inconclusive == ["aborted: interrupted by the operator"] and not s.failures
    assert s.unit_left_in_idle is True and 500 < s.frames_sent <= 201 + BLOCK_SAMPLES < 6201
    frames = check_files(tmp_path / "run")
    assert sum(1 for m in frames if not m.is_rx and m.arbitration_id == INTEG_COUNTS_ID) == s.frames_sent


def test_abort_limit(tmp_path: Path) -> None:
    import dataclasses

    from bench.model.limits import Limits
    from bench.model.sensors import SensorErrors, SensorModel

    scn = load_scenario("section4", duration_s=20.0)
    scn = dataclasses.replace(
        scn,
        limits=Limits(abort_heading_error_deg=0.5),
        sensors=SensorModel(axes=(SensorErrors(), SensorErrors(), SensorErrors(bias_deg_h=3600.0))),
    )
    s = execute(scn, DirectBus(), opts(tmp_path, "lockstep"))
    assert "beyond the abort limit 0.5 deg" in str(s.aborted) and s.unit_left_in_idle is True


def test_replay_reproduces_the_live_summary(tmp_path: Path) -> None:
    scn = load_scenario("section4", duration_s=5.0)
    manifest = replay_mod.manifest_for(str(SCENARIOS / "section4.toml"), None, 5.0, scn)
    live = execute(scn, DirectBus(), opts(tmp_path, "lockstep"), manifest=manifest)
    assert live.verdict == "pass", live.failures
    again = replay_mod.replay(tmp_path / "run.log", tmp_path / "replay.rrd")
    saved = json.loads((tmp_path / "run.json").read_text())
    assert again.differences(saved) == []
    assert list(RrdReader(str(tmp_path / "replay.rrd")).stream())


def test_replay_needs_its_manifest(tmp_path: Path) -> None:
    from bench.errors import BenchError

    (tmp_path / "x.log").write_text("")
    with pytest.raises(BenchError, match="no manifest beside the trace"):
        replay_mod.replay(tmp_path / "x.log")


def test_a_unit_process_that_exited_fails_the_run(tmp_path: Path) -> None:
    s = execute(
        load_scenario("section4", duration_s=2.0), DirectBus(), opts(tmp_path, "lockstep"), unit_alive=lambda: False
    )
    assert s.verdict == "fail" and "the unit process exited" in s.failures


def test_replay_judges_by_the_limits_the_run_was_judged_by(tmp_path: Path) -> None:
    from bench.model import scenario

    scn = scenario.with_limits(load_scenario("section4", duration_s=5.0), ["max_heading_error_deg=0.0001"])
    manifest = replay_mod.manifest_for(str(SCENARIOS / "section4.toml"), None, 5.0, scn)
    live = execute(scn, DirectBus(), opts(tmp_path, "lockstep"), manifest=manifest)
    again = replay_mod.replay(tmp_path / "run.log")
    assert live.verdict == again.verdict == "fail" and live.failures == again.failures
