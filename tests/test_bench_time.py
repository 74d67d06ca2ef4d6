"""The bench's time and the unit's (bench.loop.watchdog, bench.judge.clocks): a stall of the bench is never the
unit's failure, a unit that falls silent while the bench is awake is, and the unit's clock is a domain of its
own. In-process, on the simulated clock: the bench, the unit or both frozen for 3 s (as SIGSTOP freezes a
process); the same over vcan is tests/test_hil_vcan.py."""

from __future__ import annotations

import dataclasses
import itertools
import json
import os
import re
from pathlib import Path

import can
import pytest

from bench.apps import replay, session
from bench.errors import UnitError
from bench.judge import clocks
from bench.judge.monitor import Monitor
from bench.judge.summary import RunSummary
from bench.loop.clock import SimClock
from bench.loop.exchange import MAX_WAITING_FRAMES
from bench.loop.link import CanLink
from bench.loop.runner import Runner
from bench.loop.unit_status import UnitStatus
from bench.loop.watchdog import HostWatchdog, Record, Stall, UnitWaits, merged, overlap_s, within
from bench.output import report
from bench.stimulus import emulator
from bench.unit.direct import DirectBus
from conftest import execute, load_scenario

FREEZE_S = 3.0


def frozen(tmp_path: Path, *, bench: bool, unit: bool, at: int = 1500) -> RunSummary:
    """Section 4's motion for 30 s with bench, unit or both frozen for 3 s before sample ``at``."""
    scn = load_scenario("section4", duration_s=30.0)
    bus = DirectBus()
    bus.freeze(at, FREEZE_S, bench=bench, unit=unit)
    opts = session.Options(stem=tmp_path / "run", channel="test", rrd=False)
    manifest = replay.manifest_for(str(scn.path), None, 30.0, scn)
    return execute(scn, bus, opts, manifest=manifest)


def test_a_stall_of_the_bench_and_the_unit_together_is_inconclusive_naming_the_stall(tmp_path: Path) -> None:
    s = frozen(tmp_path, bench=True, unit=True)
    assert s.verdict == "inconclusive", (s.failures, s.inconclusive)
    assert not s.failures
    assert any("the bench itself was not scheduled for 3.0 s" in x for x in s.inconclusive), s.inconclusive
    assert any(re.search(r"HC_HEALTH gap of 3\.[01] s is not judged", x) for x in s.inconclusive), s.inconclusive
    assert s.bench_watchdog["count"] == 1 and s.bench_watchdog["longest_s"] == pytest.approx(FREEZE_S)
    assert "bench time      simulated clock: frozen 1 times, 3.0 s in all" in report.text(s)


def test_a_unit_frozen_while_the_bench_is_awake_fails_as_silent(tmp_path: Path) -> None:
    s = frozen(tmp_path, bench=False, unit=True)
    assert s.verdict == "fail"
    assert any(x.startswith("the unit was silent 3.0 s") for x in s.failures), s.failures
    assert any(re.match(r"HC_HEALTH stopped for 3\.[01] s", x) for x in s.failures), s.failures
    assert s.bench_watchdog["count"] == 0


def test_a_stall_of_the_bench_alone_passes_its_frames_stamped_on_time(tmp_path: Path) -> None:
    s = frozen(tmp_path, bench=True, unit=False)
    assert s.verdict == "pass", (s.failures, s.inconclusive)
    assert s.bench_watchdog["count"] == 1
    assert s.longest_gap_s["HC_HEALTH"] < 0.2  # the unit's periodic frames kept coming through the stall
    line = next(x for x in report.text(s).splitlines() if x.startswith("  unit clock"))
    m = re.fullmatch(r"  unit clock      simulated, rate 1\.0000\d against the bus's time over (\d+\.\d) s", line)
    assert m and 30.0 <= float(m[1]) <= 30.0 + FREEZE_S, line  # the 30 s run, and its frozen 3 s
    # a lockstep run over a bus that took 2 s of wall time: too short a clock to measure, and said why
    short = dataclasses.replace(s, unit_clock=clocks.clock([500.0, 2494.0], [100.0, 101.994], "own"))
    assert "  unit clock      its own, rate not measured: 2.0 s between its first and last heartbeat (10 s needed)" in (
        report.text(short)
    )
    # read back from the summary's JSON, where NaN is null
    read_back = dataclasses.replace(s, unit_clock=json.loads(json.dumps(short.unit_clock).replace("NaN", "null")))
    assert report.text(read_back) == report.text(short)
    none = dataclasses.replace(s, unit_clock=clocks.clock([], [], "own"))
    assert "  unit clock      its own, rate not measured (fewer than two heartbeats)" in report.text(none)


def test_frames_set_aside_before_a_check_keep_the_unit_s_cadence(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """What was on the bus before HC_CONFIG is set aside (the configuration's drain: nothing sent before may
    answer it), here 30 s of the unit's frames that piled up while the bench was busy, awake (a loaded
    host's VM took 48 s so): they came on time, so no gap, no silence, no slow cadence of the unit's."""
    scn = load_scenario("section4", duration_s=30.0)
    bus = DirectBus()
    configure, drain = Runner.configure, Runner.drain
    drained: list[int] = []

    def busy_then_configure(self: Runner) -> None:
        bus.clock.sleep(30.0)  # the bench busy, not stalled: its watchdog sees nothing
        configure(self)

    def counted_drain(self: Runner) -> int:
        drained.append(drain(self))
        return drained[-1]

    monkeypatch.setattr(Runner, "configure", busy_then_configure)
    monkeypatch.setattr(Runner, "drain", counted_drain)
    s = execute(scn, bus, session.Options(stem=tmp_path / "run", channel="test", rrd=False))
    assert max(drained) > 1400  # 30 s of the unit's 51 status frames a second, set aside
    assert s.verdict == "pass", (s.failures, s.inconclusive)
    assert s.bench_watchdog["count"] == 0 and not s.unit_silences
    assert s.longest_gap_s["HC_HEALTH"] < 0.11 and s.longest_gap_s["HC_HEARTBEAT"] < 0.51  # as sent: 100, 500 ms
    assert s.cadence_ms["HC_HEALTH"] == pytest.approx(100.0, rel=0.01)
    assert s.cadence_ms["HC_COUNTERS"] == pytest.approx(1000.0, rel=0.05)


def test_the_replay_judges_the_stall_as_the_run_did(tmp_path: Path) -> None:
    live = frozen(tmp_path, bench=True, unit=True)
    manifest = json.loads((tmp_path / "run.manifest.json").read_text())
    assert manifest["watchdog"]["count"] == 1 and manifest["unit_clock"] == "simulated"
    again = replay.replay(tmp_path / "run.log")
    assert again.verdict == live.verdict == "inconclusive"
    assert again.inconclusive == live.inconclusive
    assert not again.differences(live.to_dict())


def test_gaps_are_judged_for_the_time_the_bench_was_awake() -> None:
    stall = [Stall(10.0, 17.0)]
    limits = {"HC_HEALTH": 2.0}
    # a 7.1 s gap that the bench slept through all but 0.1 s of: not judged; one it was awake for: failed
    fail, doubt = clocks.gap_findings({"HC_HEALTH": [[9.95, 17.05, 7.1]]}, limits, stall, "own", 0.0)
    assert fail == [] and doubt == [
        "the bench itself was not scheduled for 7.0 s at +10.0 s: the unit's HC_HEALTH gap of 7.1 s is not judged"
    ]
    fail, doubt = clocks.gap_findings({"HC_HEALTH": [[20.0, 27.1, 7.1]]}, limits, stall, "own", 0.0)
    assert fail and fail[0].startswith("HC_HEALTH stopped for 7.1 s") and not doubt
    # half of it in a stall, the half awake still past the limit: the unit's
    fail, _ = clocks.gap_findings({"HC_HEALTH": [[14.0, 21.0, 7.0]]}, limits, stall, "own", 0.0)
    assert fail
    # an emulated unit whose own clock advanced 0.4 s over a 2.3 s gap of the bus: its clock lost the ticks
    fail, doubt = clocks.gap_findings({"HC_HEALTH": [[30.0, 32.3, 0.4]]}, limits, [], "emulated", 0.0)
    assert fail == [] == doubt
    fail, _ = clocks.gap_findings({"HC_HEALTH": [[30.0, 32.3, 2.3]]}, limits, [], "emulated", 0.0)
    assert fail and "of the unit's own clock" in fail[0]


def test_a_whole_vm_held_up_is_one_stall_of_its_vcpus() -> None:
    both = merged([Stall(10.0, 12.0), Stall(10.1, 12.05), Stall(20.0, 20.2)])
    assert both == [Stall(10.0, 12.05), Stall(20.0, 20.2)]


def test_stall_arithmetic() -> None:
    st = [Stall(1.0, 2.0), Stall(5.0, 8.0)]
    assert overlap_s(st, 0.0, 10.0) == pytest.approx(4.0)
    assert overlap_s(st, 1.5, 6.0) == pytest.approx(1.5)
    assert within(st, 4.0, 6.0) == st[1] and within(st, 2.5, 4.5) is None


def test_the_unit_s_time_between_heartbeats_is_piecewise_linear() -> None:
    # the unit's clock stood still between 10 s and 12 s of the bus's time (an emulator not scheduled)
    points = [(10.0, 5000.0), (12.0, 5100.0), (13.0, 6100.0)]
    t = clocks.unit_time_s(points, [9.0, 11.0, 12.5, 14.0])
    assert list(t) == pytest.approx([4.0, 5.05, 5.6, 7.1])


def test_an_emulated_unit_s_clock_is_not_judged_and_its_cadence_is_its_own() -> None:
    # the firmware's UPTIME advanced 25.5 s while 43.5 s passed: QEMU lost its ticks, the unit kept its cadence
    c = clocks.clock([1000.0, 26499.0], [100.0, 143.482], "emulated")
    assert c["rate"] == pytest.approx(0.5864, abs=1e-4)
    assert clocks.clock_note(c)[0] == "not judged"
    u = UnitStatus()
    u.status_span_t_s = (100.0, 143.482)
    u.cadence = {"HC_HEALTH": 256, "HC_HEARTBEAT": 52, "HC_CONFIG_REPORT": 26}
    on_the_bus = session_cadence(u, 1.0)
    assert on_the_bus["HC_HEALTH"] == pytest.approx(170.5, abs=0.1)  # what the bench's clock says
    own = session_cadence(u, c["rate"])
    assert own["HC_HEALTH"] == pytest.approx(100.0, abs=0.1) and own["HC_HEARTBEAT"] == pytest.approx(500.0, abs=1)
    own_clock = clocks.clock([1000.0, 26499.0], [100.0, 143.482], "own")
    assert own_clock["error_pct"] > 35 and clocks.clock_note(own_clock)[0] == ""


def session_cadence(u: UnitStatus, rate: float) -> dict[str, float]:
    from bench.judge import self_report

    return self_report.cadences(u, rate)


def test_the_host_watchdog_keeps_its_books() -> None:
    """The C watchdog thread starts, stops and says what it saw, consistently (that it sees a process held up
    is tests/test_hil_vcan.py's, with SIGSTOP; no test here waits on the wall clock for it)."""
    dog = HostWatchdog(period_s=1e-6, threshold_s=0.0)  # every wake-up is late by something: all recorded
    dog.start()
    with pytest.raises(Exception, match="could not start"):
        HostWatchdog().start()  # one per process
    dog.stop()
    rec = dog.record()
    assert rec.source == "host" and rec.count == len(rec.stalls) and rec.wakes >= rec.count
    starts = [x.start_s for x in rec.stalls]
    assert starts == sorted(starts) and all(a.end_s < b.start_s for a, b in itertools.pairwise(rec.stalls))
    assert all(x.end_s >= x.start_s for x in rec.stalls)  # one timeline: every CPU's stalls, overlaps made one
    assert rec.total_s >= sum(x.length_s for x in rec.stalls) - 1e-6 * (rec.count + 1)
    assert dog.stalled_s() == pytest.approx(rec.total_s, rel=1e-6, abs=1e-6 * (rec.count + 1))


def test_a_unit_process_that_waited_for_a_cpu_is_the_machines_not_the_units() -> None:
    """The unit process's own wait on a run queue (/proc/PID/schedstat, sampled while a run goes): a silence it
    explains is not judged, said as the machine's."""
    assert isinstance(UnitWaits.waited_ns(os.getpid()), int)
    assert UnitWaits.waited_ns(2**22 + 12345) is None  # no such process
    waited = [Stall(30.0, 32.2, "unit")]
    fail, doubt = clocks.silence_findings([[29.9, 32.3]], 2.0, waited, 0.0)
    assert fail == [] and doubt and doubt[0].startswith("the unit process waited 2.2 s for a CPU of this machine")
    fail, _ = clocks.silence_findings([[29.9, 32.3]], 2.0, [], 0.0)
    assert fail and fail[0].startswith("the unit was silent 2.4 s")
    rec = Record.from_dict({"source": "host", "stalls": [[1.0, 2.0]], "unit_waits": [[30.0, 32.2]]})
    assert [x.what for x in rec.judged()] == ["bench", "unit"]


class TalkingBus:
    """A bus the unit keeps talking on while the bench reads: each read brings the unit's next heartbeat,
    ``period_s`` after the last (stamped by the unit's side), on top of ``backlog`` frames already waiting."""

    channel_info = "talking"

    def __init__(self, clock: SimClock, period_s: float, backlog: list[float], talk: bool = True) -> None:
        self.clock, self.period_s, self.talk = clock, period_s, talk
        self._link = CanLink(None)
        self.waiting = [self._heartbeat(t) for t in backlog]
        self._next_s = backlog[-1] + period_s if backlog else clock.wall()
        self.reads = 0

    def _heartbeat(self, t_s: float) -> can.Message:
        self._beats = getattr(self, "_beats", 0) + 1
        signals = {"UPTIME": round((t_s - 900.0) * 1000), "HEARTBEAT_COUNTER": self._beats % 256}
        frame = self._link.frame("HC_HEARTBEAT", MODE=0, RESTARTED=0, SATURATED=0, PROTOCOL_VERSION=2, **signals)
        frame.timestamp = t_s
        return frame

    def recv(self, timeout: float | None = None) -> can.Message | None:
        """The next frame the unit had sent by now (waiting ``timeout`` on the simulated clock for one)."""
        self.reads += 1
        if self.waiting and self.waiting[0].timestamp > self.clock.wall():
            self.clock.sleep(timeout or 0.0)
            if self.waiting[0].timestamp > self.clock.wall():
                return None
        if self.talk:  # the unit said one more while the bench read
            self.waiting.append(self._heartbeat(self._next_s))
            self._next_s += self.period_s
            self.clock.catch_up(self._next_s - self.clock.epoch_s)
        return self.waiting.pop(0) if self.waiting else None

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        pass


def _runner(bus: TalkingBus, clock: SimClock) -> tuple[Runner, Monitor]:
    stim = emulator.stimulus(load_scenario("section4", duration_s=1.0), increments=False)
    monitor = Monitor(stim)
    return Runner(stim, CanLink(bus, clock), monitor, clock), monitor  # type: ignore[arg-type]


def test_a_drain_ends_at_what_was_waiting_when_it_began_however_the_unit_keeps_talking() -> None:
    """A bench slower than the unit's frames (each read here lets the unit say one more) once drained until
    the socket was empty: 285 s on a loaded host's VM, then "the unit floods the bus" past 20,000 frames. It
    now sets aside what was stamped before it began; the first frame after is the next read's."""
    clock = SimClock(epoch_s=1000.0)
    clock.sleep(39.999)
    backlog = [1000.0 + 0.002 * i for i in range(20_000)]  # 40 s of frames at 500 a second, waiting
    bus = TalkingBus(clock, 0.002, backlog)
    runner, monitor = _runner(bus, clock)
    assert runner.drain() == 20_000  # the backlog, however many: no flood
    assert runner.link.holds_frame and monitor.unit.heartbeats == 0  # set aside, none taken
    runner.pump(0.0)  # what came after the drain began is read, and taken
    assert monitor.unit.heartbeats > 0


def test_frames_more_than_the_limit_within_one_second_are_a_flood() -> None:
    clock = SimClock(epoch_s=1000.0)
    clock.sleep(2.0)
    bus = TalkingBus(clock, 0.0, [1000.0 + 1e-5 * i for i in range(MAX_WAITING_FRAMES + 10)], talk=False)
    runner, _ = _runner(bus, clock)
    with pytest.raises(UnitError, match="floods the bus"):
        runner.drain()


def test_a_wait_whose_deadline_passed_while_the_bench_was_not_scheduled_reads_what_came_in_time() -> None:
    """The answer came 0.2 s into a 2 s wait; the bench was not run until 5 s later: the unit answered in time."""
    clock = SimClock(epoch_s=1000.0)
    bus = TalkingBus(clock, 0.0, [], talk=False)
    runner, monitor = _runner(bus, clock)

    def late_bench() -> bool:
        if clock.now() < 5.0:  # the first look at the answer is 5 s late; it was stamped at 0.2 s
            clock.sleep(5.0)
            bus.waiting.append(bus._heartbeat(1000.2))
        return monitor.unit.heartbeats > 0

    assert runner.wait_for(late_bench, 2.0)
    # one stamped 0.5 s after its deadline does not answer it, though the late bench sees it there; it is
    # read by what comes next
    beats, t0 = monitor.unit.heartbeats, clock.wall()
    bus.waiting.append(bus._heartbeat(t0 + 2.5))

    def later_bench() -> bool:
        if clock.wall() < t0 + 3.0:
            clock.sleep(3.0)
        return monitor.unit.heartbeats > beats

    assert not runner.wait_for(later_bench, 2.0)
    assert runner.link.holds_frame
    runner.pump(0.0)
    assert monitor.unit.heartbeats == beats + 1
