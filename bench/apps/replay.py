"""A run's manifest (what a replay needs to rebuild its truth) and the offline replay of its trace.

The replay reads the candump log into blocks of records, as the live run's link took them, and
feeds the same monitor and summary: its measurements are the live run's (``MEASURED``).
Timestamps are epoch seconds as the trace records them.
"""

from __future__ import annotations

import dataclasses
import io
import math
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import can
from can.io.canutils import CanutilsLogReader

from bench.contract import dbc
from bench.errors import BenchError, ScenarioError
from bench.judge.monitor import Monitor
from bench.judge.summarize import summarize
from bench.judge.summary import RunFacts, RunSummary
from bench.loop import exchange as ex
from bench.loop.faults import Injector
from bench.loop.link import CanLink
from bench.loop.watchdog import Record
from bench.model import files, inputs, scenario
from bench.model.faults import FaultEvent, FaultPlan
from bench.model.limits import LIMIT_NAMES
from bench.output import report
from bench.stimulus import emulator


def manifest_for(
    path: str,
    variant: str | None,
    duration_s: float | None,
    scn: scenario.Scenario,
    faults: FaultPlan | None = None,
    *,
    pacing: str = "lockstep",
) -> dict[str, Any]:
    """What a replay needs to rebuild and judge the run: the scenario file, variant and duration, the
    limits it was judged by, the pacing, and the fault plan the bench applied (when it is not the
    scenario's own)."""
    plan = faults if faults is not None else scn.faults
    return {
        "pacing": pacing,
        "lockstep_stream": pacing == "lockstep" and not any(ev.kind == "silence" for ev in plan.events),
        "scenario": str(Path(path).resolve()),
        "variant": variant or scn.variant or None,
        "duration_s": duration_s,
        "sample_period_s": scn.sample_period_s,
        "faults": dataclasses.asdict(faults) if faults is not None else None,
        "limits": dataclasses.asdict(scn.limits),  # as the run judged them (--limit included); null: none
        "created": time.strftime("%FT%T%z"),
    }


TRACE_SUFFIXES = (".log", ".blf", ".mf4")  # what a replay reads (ASC: convert it with python-can's can.logconvert)


class _NoBus:
    """The injector's view of a replay: it only keeps its books (what the unit should count)."""

    def send_frame(self, frame: can.Message) -> float:
        return 0.0

    def sent(self, k: int, t_s: float) -> None:
        pass

    def idle(self, seconds: float) -> None:
        pass

    def fault(self, k: int, text: str) -> None:
        pass

    def send_config(self, signals: dict[str, float]) -> None:
        pass


def expected_of(plan: FaultPlan, stim: emulator.Stimulus, last_sample: int) -> tuple[dict[str, int], set[int]]:
    """What the plan's faults made the unit count, and the samples they left unanswered, for a run that
    sent samples 0..last_sample: the injector's own books, kept without a bus."""
    if plan.empty:
        return {}, set()
    injector = Injector(plan, stim, restart_unit=lambda: None)
    books = _NoBus()
    for k in range(last_sample + 1):
        injector.send(k, can.Message(arbitration_id=0, data=bytes(8), is_extended_id=False), books)
    return {**injector.expected, **injector.books()}, injector.no_reply


def read_trace(path: Path, bad: list[int], repeated: list[int] | None = None) -> Iterator[can.Message]:
    """The frames of a trace: a candump log read as it goes (python-can's reader, line by line; the numbers of
    the lines it could not read go to ``bad``: a damaged line is counted, never the end of the replay), or a
    BLF or MF4 file by python-can's reader (a damaged one ends with its frames so far, counted in ``bad``)."""
    if path.suffix in (".blf", ".mf4"):
        yield from _binary_trace(path, bad)
        return
    try:
        f = path.open(encoding="utf-8", errors="replace")
    except OSError as exc:
        raise BenchError(f"{path}: cannot read: {exc.strerror}") from exc
    with f:
        last = ""
        for n, line in enumerate(f, 1):
            if not line.strip():
                continue
            if line == last and repeated is not None:  # the same frame at the same time again
                repeated.append(n)
            last = line
            try:
                yield from CanutilsLogReader(io.StringIO(line if line.endswith("\n") else line + "\n"))
            except (ValueError, IndexError, KeyError):
                bad.append(n)


def _binary_trace(path: Path, bad: list[int]) -> Iterator[can.Message]:
    reader: Any = can.BLFReader if path.suffix == ".blf" else can.MF4Reader
    n = 0
    try:
        for msg in reader(str(path)):
            n += 1
            yield msg
    except Exception:  # any reader's failure is the file's: counted, the frames so far kept
        bad.append(n + 1)


def load_manifest(path: Path) -> tuple[scenario.Scenario, FaultPlan, RunFacts, int | None]:
    """The scenario a run's manifest (an :class:`~bench.model.inputs.Manifest`) names, with its variant,
    duration and limits, the fault plan the run applied and how it was paced, each checked as a live run's
    are; BenchError naming the file."""
    if not path.is_file():
        raise BenchError(f"{path}: no manifest beside the trace (it names the scenario to rebuild truth)")
    m = files.validate(inputs.Manifest, files.read_json(path, "a run's manifest (JSON)"), str(path))
    try:
        by = f"case {m.campaign.case} of {m.campaign.file}" if m.campaign is not None else "the manifest"
        scn = scenario.load(m.scenario, m.variant, m.overrides or None, by=by, unset=tuple(m.unset))
        if m.duration_s is not None:
            scn = scenario.with_duration(scn, m.duration_s)
    except ScenarioError as exc:
        raise ScenarioError(files.bounded(f"{path}: scenario: {exc}")) from None
    if m.limits is not None:
        given: dict[str, Any] = {
            k: math.inf if v is None else float(v) for k, v in m.limits.model_dump().items() if k in LIMIT_NAMES
        }
        given["requirements"] = tuple(tuple(r) for r in m.limits.requirements)
        scn = dataclasses.replace(scn, limits=dataclasses.replace(scn.limits, **given))
    plan = scn.faults
    if m.faults is not None:
        events = tuple(FaultEvent(e.kind, e.at_s, e.count, e.delay_s) for e in m.faults.events)
        plan = FaultPlan(drop_rate=m.faults.drop_rate, seed=m.faults.seed, events=events)
        scenario.check_faults(scn, plan, f"{path}: faults")
    facts = RunFacts(
        pacing=m.pacing,
        lockstep_stream=m.lockstep_stream,
        watchdog=Record.from_dict(m.watchdog.model_dump()) if m.watchdog is not None else None,
        unit_clock=m.unit_clock,
        reply_timeout_s=m.reply_timeout_s,
        silence_timeout_s=m.silence_timeout_s,
        aborted=m.aborted,
        abort_kind=m.abort_kind,
    )
    return scn, plan, facts, m.samples_sent


def _feed(frames: Iterator[can.Message], monitor: Monitor, link: CanLink) -> int:
    """The trace's frames into ``monitor`` in blocks, broken at each HC_COMMAND (the run's counters are
    counted from the answer to the first); returns the last sample found."""
    db = dbc.load()
    counts, command = db.get_message_by_name("INTEG_COUNTS"), db.get_message_by_name("HC_COMMAND")
    config_id = db.get_message_by_name("HC_CONFIG").frame_id
    k, last_seq, n = -1, -1, monitor.stim.n
    rows: list[ex.Record] = []

    def take() -> None:  # the frames so far, as the live run's blocks were taken
        block = ex.records(rows)
        monitor.handle_block(block, link.take(block))
        rows.clear()

    for msg in frames:
        kind = (msg.arbitration_id, msg.is_extended_id, msg.is_rx)
        sample = ex.NO_SAMPLE
        if kind == (command.frame_id, False, False):
            take()
            try:
                monitor.note_command(int(dbc.decode(command, bytes(msg.data))["MODE_REQUEST"]))
            except dbc.FrameError:
                monitor.note_command()
        elif kind == (config_id, False, False):
            monitor.unit.note_config()
        elif kind == (counts.frame_id, False, False):
            try:
                seq = int(dbc.decode(counts, bytes(msg.data))["SEQUENCE"])
            except dbc.FrameError:
                seq = -1  # a frame the bench damaged on purpose, not a sample
            ahead = (seq - last_seq) % 256 if last_seq >= 0 else 1
            if seq >= 0 and 1 <= ahead <= 128:  # else a duplicate or an older sample sent late
                k, last_seq = k + ahead, seq
                sample = k if k <= n else ex.NO_SAMPLE
        rows.append(ex.message_record(msg, float(msg.timestamp), msg.is_rx, sample))
    take()
    return k


def replay(trace_path: Path, rrd_path: Path | None = None) -> RunSummary:
    """Re-run the monitor offline on a run's trace; its measurements are the live run's (``MEASURED``).

    Samples are paired by sequence number going forward (drops, duplicates and reorders as the unit
    saw them); a trace that holds fewer samples than the run, or damaged lines, fails the replay."""
    if not trace_path.is_file():
        raise BenchError(f"{trace_path}: no such trace")
    if trace_path.suffix not in TRACE_SUFFIXES:
        raise BenchError(f"{trace_path}: expected a trace: {', '.join('STEM' + s for s in TRACE_SUFFIXES)}")
    scn, plan, facts, sent = load_manifest(trace_path.with_suffix(".manifest.json"))
    bad: list[int] = []
    stim = emulator.stimulus(scn)
    link = CanLink(None)
    monitor = Monitor(stim)
    repeated: list[int] = []
    k = _feed(read_trace(trace_path, bad, repeated), monitor, link)
    injected, no_reply = expected_of(plan, stim, min(k, stim.n))
    summary = summarize(monitor, bench_rejected=dict(link.rejected), injected=injected, no_reply=no_reply, facts=facts)
    expected = stim.n + 1 if sent is None else min(sent, stim.n + 1)  # a run stopped early sent fewer
    if k + 1 < expected:
        summary.errors.insert(0, f"the trace is incomplete: it holds {k + 1} of the run's {expected} samples")
    if bad:
        summary.errors.insert(0, f"{len(bad)} lines of {trace_path} could not be read (first: line {bad[0]})")
    if len(repeated) > max(100, k // 10):  # a frame the bench sent twice has two times: this is the file's doing
        summary.errors.insert(
            0, f"{len(repeated)} lines of {trace_path} repeat the line before them (first: line {repeated[0]}): damaged"
        )
    summary.settle()
    if rrd_path is not None:
        from bench.output import viz

        rec = viz.open_recording(rrd_path.stem, rrd_path)
        recorder = viz.Recorder(rec, scn.sample_period_s)
        recorder.finish(monitor, summary, report.text(summary))
        rec.flush()
        rec.disconnect()
    return summary
