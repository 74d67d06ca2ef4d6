"""One run of a scenario against a unit, and its files; and the offline replay of a run's trace.

A run leaves, side by side under one stem (``runs/<scenario>-<time>`` by default):

    STEM.rrd            the Rerun recording (written as the run goes)
    STEM.log  STEM.asc  the trace: every frame both ways, timestamped (candump log, and Vector ASC)
    STEM.json STEM.md   the summary and verdict, with the pass/fail criteria
    STEM.manifest.json  what ``bench replay`` needs to rebuild the run's truth

Timestamps are epoch seconds as the trace records them (to the microsecond, never
going back), so that ``bench replay STEM.log`` gives the live summary again.
A run that fails or is interrupted still closes its trace and recording, and
commands the unit to IDLE.
"""

from __future__ import annotations

import dataclasses
import io
import json
import math
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import can
from can.io.canutils import CanutilsLogReader

from bench import heap
from bench.contract import dbc
from bench.errors import BenchError, LinkError, UnitError
from bench.judge.monitor import Monitor
from bench.judge.summary import RunFacts, RunSummary, summarize
from bench.loop.bus_stats import BusStats
from bench.loop.clock import Clock
from bench.loop.faults import Injector
from bench.loop.link import CanLink
from bench.loop.runner import Runner, Timeouts
from bench.model import scenario
from bench.model.faults import FaultEvent, FaultPlan
from bench.output import report
from bench.output.trace import Trace
from bench.stimulus import emulator
from bench.unit.direct import exchange_for

if TYPE_CHECKING:
    from bench.output import viz


@dataclass
class Options:
    stem: Path | None  # None: no files at all
    pacing: str = "lockstep"
    reply_timeout_s: float = 1.0
    silence_timeout_s: float = 2.0
    trace: bool = True
    rrd: bool = True
    spawn: bool = False
    connect_url: str | None = None
    channel: str = ""
    interface: str = ""
    blocks: bool = True  # the per-sample phase in blocks where the bus has an exchange (False: frame by frame)
    window: int = 16  # lockstep: samples in flight
    bitrate: int | None = None  # the bus's configured bitrate (the load is given against it; None: nominal)
    samples: bool = False  # STEM.npz (the per-sample series) also without a recording


def execute(
    scn: scenario.Scenario,
    bus: can.BusABC,
    opts: Options,
    *,
    clock: Clock,
    manifest: dict[str, Any] | None = None,
    extra_frames: dict[int, list[can.Message]] | None = None,
    injected: dict[str, int] | None = None,
    on_progress: Callable[[int], None] | None = None,
    unit_alive: Callable[[], bool] | None = None,
    faults: FaultPlan | None = None,
    restart_unit: Callable[[], None] | None = None,
    stim: emulator.Stimulus | None = None,
) -> RunSummary:
    """Run ``scn`` over ``bus`` on ``clock``: the procedure, supervision, faults, trace, recording, files.

    ``stim``: the scenario's stimulus, computed before the bus was opened (else here). The recorder
    (Rerun) is imported only for a run that records (the caller imports it before opening the bus:
    seconds of a slow host's imports with the bus open are frames piling up unread)."""
    stim = stim if stim is not None else emulator.stimulus(scn)
    rec = None
    recorder: viz.Recorder | None = None
    if records(opts):
        from bench.output import viz

        rrd_path = opts.stem.with_suffix(".rrd") if (opts.rrd and opts.stem is not None) else None
        rec = viz.open_recording(
            opts.stem.name if opts.stem else scn.name, rrd_path, spawn=opts.spawn, connect_url=opts.connect_url
        )
        recorder = viz.Recorder(rec, scn.sample_period_s)
    trace = Trace(opts.stem, trace_channel(opts.channel)) if (opts.trace and opts.stem is not None) else None
    if opts.stem is not None and manifest is not None:
        report.write_json(opts.stem.with_suffix(".manifest.json"), manifest)
    stamps = timestamp_source(bus)
    if trace is not None:
        trace.describe(f"timestamps: received frames {stamps['rx']}; sent frames {stamps['tx']}")
    link = CanLink(bus, clock)
    bus_stats = BusStats(opts.bitrate)
    link.tracers.append(bus_stats)
    if trace is not None:
        link.tracers.append(trace)
        link.annotators.append(trace.note)
    monitor = Monitor(stim)

    def progress(k: int) -> None:
        if on_progress is not None:
            on_progress(k)
        if recorder is not None:
            recorder.keep_up(monitor, k)

    plan = faults if faults is not None else scn.faults
    injector = None if plan.empty else Injector(plan, stim, restart_unit)
    exchange, threaded = exchange_for(bus) if opts.blocks else (None, False)
    runner = Runner(
        stim,
        link,
        monitor,
        clock,
        pacing=opts.pacing,
        timeouts=Timeouts(reply_s=opts.reply_timeout_s, silence_s=opts.silence_timeout_s),
        on_progress=progress,
        extra_frames=extra_frames,
        injector=injector,
        max_replies_behind=max(50, round(opts.silence_timeout_s / scn.sample_period_s)),
        exchange=exchange,
        threaded_exchange=threaded,
        window=opts.window,
    )
    facts = RunFacts(
        pacing=opts.pacing,
        channel=opts.channel,
        interface=opts.interface,
        sample_period_s=scn.sample_period_s,
        window=opts.window if opts.pacing == "lockstep" else 0,
        lockstep_stream=runner.lockstep_stream,
    )
    try:
        try:
            stats = runner.run()
            facts.wall_s = stats.wall_s
        except KeyboardInterrupt:
            facts.aborted, facts.abort_kind = "interrupted by the operator", "operator"
        except UnitError as exc:
            facts.aborted, facts.abort_kind = str(exc), "unit"
        except LinkError as exc:
            facts.aborted, facts.abort_kind = str(exc), "link"
        if facts.aborted is not None:
            facts.unit_left_in_idle = runner.abort_to_idle()
        heap.trim()  # what the run's blocks left, before the summary's series
        facts.late_sends = runner.stats.late_sends
        facts.phase_s = runner.stats.phase_s
        facts.path = "blocks" if runner.exchange is not None and injector is None and not extra_frames else "frames"
        facts.send_interval_s = runner.stats.send_interval_s
        facts.unit_exited = unit_alive is not None and not unit_alive()
        facts.link_stalls = link.stalls
        facts.bench_dropped = runner.stats.bench_dropped
        if injector is not None:
            injected = {
                **(injected or {}),
                **injector.expected,
                **injector.books(),
                # a planned delay holds back the samples after it too: late, by the plan, not the bench
                "planned_late_sends": sum(
                    math.ceil(ev.delay_s / scn.sample_period_s) + 1 for ev in plan.events if ev.kind == "delay"
                ),
            }
        summary = summarize(
            monitor,
            bus=bus_stats.summary(bus_state(bus)) | {"timestamps": stamps},
            bench_rejected=dict(link.rejected),
            injected=injected,
            no_reply=injector.no_reply if injector is not None else None,
            facts=facts,
            faults=injector.summary() if injector is not None else None,
        )
    finally:
        if trace is not None:
            trace.stop()
    heap.trim()  # the summary's series
    text = report.text(summary)
    if recorder is not None:
        recorder.finish(monitor, summary, text)
        recorder.rec.flush()
        recorder.rec.disconnect()
    if opts.stem is not None:
        files = {"summary": str(opts.stem.with_suffix(".json")), "report": str(opts.stem.with_suffix(".md"))}
        if (rec is not None and opts.rrd) or opts.samples:
            report.write_samples(opts.stem.with_suffix(".npz"), _sample_columns(monitor))
            files["samples"] = str(opts.stem.with_suffix(".npz"))
        if rec is not None and opts.rrd:
            files["recording"] = str(opts.stem.with_suffix(".rrd"))
        if trace is not None:
            files["trace"] = str(trace.paths[0])
            files["trace_asc"] = str(trace.paths[1])
            files["trace_blf"] = str(trace.paths[2])
            files["trace_mf4"] = str(trace.paths[3])
        summary.files = files
        report.write_json(opts.stem.with_suffix(".json"), summary.to_dict())
        opts.stem.with_suffix(".md").write_text(report.markdown(summary, scn.limits))
    return summary


def timestamp_source(bus: can.BusABC) -> dict[str, str]:
    """Where the frames' timestamps come from, for the trace's header and the summary."""
    from bench.unit.direct import DirectBus

    if isinstance(bus, DirectBus):
        return {"rx": "the simulated clock (in-process)", "tx": "the simulated clock (in-process)"}
    kind = type(bus).__name__
    if kind == "SocketcanBus":
        return {"rx": "the kernel's receive stamps (SO_TIMESTAMPNS)", "tx": "the bench's clock at write(2)"}
    return {"rx": f"python-can's {kind} (the host's clock when read)", "tx": "the bench's clock at send"}


def bus_state(bus: can.BusABC) -> str:
    """The bus state where the interface reports one (python-can's ``BusState``), else ""."""
    try:
        return str(bus.state.name)
    except (NotImplementedError, AttributeError, can.CanError, OSError):
        return ""


def records(opts: Options) -> bool:
    """Whether a run with these options makes a Rerun recording (to a file or a viewer)."""
    return (opts.rrd and opts.stem is not None) or opts.spawn or opts.connect_url is not None


def _sample_columns(monitor: Monitor) -> dict[str, Callable[[], Any]]:
    """The columns of STEM.npz, each made when it is written (bench.output.report.write_samples)."""

    def series(name: str) -> Callable[[], Any]:
        return lambda: monitor.column(name)

    return {"mode": lambda: monitor.mode, "flags": lambda: monitor.flags} | {n: series(n) for n in monitor.COLUMNS}


def trace_channel(channel: str) -> str:
    """The channel name the trace gives every frame: the bus's (``inproc`` for the core in-process)."""
    name = "inproc" if channel in ("", "in-process") else channel
    return name if name.replace("_", "").replace("-", "").replace(".", "").isalnum() and len(name) < 16 else "can0"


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


def read_trace(path: Path, bad: list[int]) -> Iterator[can.Message]:
    """The frames of a candump log, read as they go (python-can's reader, line by line); the numbers of
    the lines it could not read go to ``bad``: a damaged line is counted, never the end of the replay."""
    try:
        f = path.open(encoding="utf-8", errors="replace")
    except OSError as exc:
        raise BenchError(f"{path}: cannot read: {exc.strerror}") from exc
    with f:
        for n, line in enumerate(f, 1):
            if not line.strip():
                continue
            try:
                yield from CanutilsLogReader(io.StringIO(line if line.endswith("\n") else line + "\n"))
            except (ValueError, IndexError, KeyError):
                bad.append(n)


def load_manifest(path: Path) -> tuple[scenario.Scenario, FaultPlan, RunFacts]:
    """The scenario a run's manifest names (with its variant and duration), the fault plan the run
    applied and how it was paced; BenchError naming the file."""
    if not path.is_file():
        raise BenchError(f"{path}: no manifest beside the trace (it names the scenario to rebuild truth)")
    try:
        m = json.loads(path.read_text(encoding="utf-8"))
        scn = scenario.load(str(m["scenario"]), m.get("variant"))
        if m.get("duration_s") is not None:
            scn = scenario.with_duration(scn, float(m["duration_s"]))
        if m.get("limits") is not None:
            given: dict[str, Any] = {
                k: math.inf if v is None else float(v) for k, v in m["limits"].items() if k in scenario.LIMIT_NAMES
            }
            given["requirements"] = tuple(tuple(r) for r in m["limits"].get("requirements", ()))
            scn = dataclasses.replace(scn, limits=dataclasses.replace(scn.limits, **given))
        plan = scn.faults
        if m.get("faults") is not None:
            f = m["faults"]
            plan = FaultPlan(
                drop_rate=float(f["drop_rate"]),
                seed=int(f["seed"]),
                events=tuple(FaultEvent(**e) for e in f["events"]),
            )
        facts = RunFacts(pacing=str(m.get("pacing", "lockstep")), lockstep_stream=bool(m.get("lockstep_stream")))
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise BenchError(f"{path}: not a manifest (expected JSON: {exc})") from None
    except (KeyError, TypeError, ValueError) as exc:
        raise BenchError(f"{path}: expected the keys scenario, variant, duration_s, faults ({exc!r})") from None
    return scn, plan, facts


def replay(trace_path: Path, rrd_path: Path | None = None) -> RunSummary:
    """Re-run the monitor offline on a run's trace; its measurements are the live run's (``MEASURED``).

    Samples are paired by sequence number going forward (drops, duplicates and reorders as the unit
    saw them); a trace that holds fewer samples than the run, or damaged lines, fails the replay."""
    if not trace_path.is_file():
        raise BenchError(f"{trace_path}: no such trace")
    scn, plan, facts = load_manifest(trace_path.with_suffix(".manifest.json"))
    bad: list[int] = []
    stim = emulator.stimulus(scn)
    link = CanLink(None)
    monitor = Monitor(stim)
    counts = dbc.load().get_message_by_name("INTEG_COUNTS")
    command = dbc.load().get_message_by_name("HC_COMMAND")
    command_id = command.frame_id
    config_id = dbc.load().get_message_by_name("HC_CONFIG").frame_id
    k, last_seq = -1, -1
    for msg in read_trace(trace_path, bad):
        if msg.is_rx:
            decoded = link.receive(msg)
            if decoded is not None:
                monitor.handle(decoded)
        elif msg.arbitration_id == command_id and not msg.is_extended_id:
            try:
                monitor.note_command(int(dbc.decode(command, bytes(msg.data))["MODE_REQUEST"]))
            except dbc.FrameError:
                monitor.note_command()
        elif msg.arbitration_id == config_id and not msg.is_extended_id:
            monitor.unit.note_config()
        elif msg.arbitration_id == counts.frame_id and not msg.is_extended_id:
            try:
                seq = int(dbc.decode(counts, bytes(msg.data))["SEQUENCE"])
            except dbc.FrameError:
                continue  # a frame the bench damaged on purpose, not a sample
            ahead = (seq - last_seq) % 256 if last_seq >= 0 else 1
            if 1 <= ahead <= 128:  # else a duplicate or an older sample sent late
                k, last_seq = k + ahead, seq
                if k <= stim.n:
                    monitor.note_sent(k, float(msg.timestamp))
    injected, no_reply = expected_of(plan, stim, min(k, stim.n))
    summary = summarize(monitor, bench_rejected=dict(link.rejected), injected=injected, no_reply=no_reply, facts=facts)
    if k < stim.n:
        summary.errors.insert(0, f"the trace is incomplete: it holds {k + 1} of the run's {stim.n + 1} samples")
    if bad:
        summary.errors.insert(0, f"{len(bad)} lines of {trace_path} could not be read (first: line {bad[0]})")
    summary.settle()
    if rrd_path is not None:
        from bench.output import viz

        rec = viz.open_recording(rrd_path.stem, rrd_path)
        recorder = viz.Recorder(rec, scn.sample_period_s)
        recorder.finish(monitor, summary, report.text(summary))
        rec.flush()
        rec.disconnect()
    return summary
