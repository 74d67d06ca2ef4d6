"""One run of a scenario against a unit, and its files (the replay of its trace: :mod:`bench.apps.replay`).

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

import concurrent.futures
import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import can

from bench import heap
from bench.errors import LinkError, UnitError
from bench.judge.coverage import Coverage
from bench.judge.monitor import Monitor
from bench.judge.summarize import summarize
from bench.judge.summary import RunFacts, RunSummary
from bench.loop.bus_stats import BusStats
from bench.loop.clock import Clock
from bench.loop.faults import Injector
from bench.loop.link import CanLink
from bench.loop.runner import Runner, Timeouts
from bench.loop.watchdog import HostWatchdog, UnitWaits, Watchdog, merged
from bench.model import scenario
from bench.model.faults import FaultPlan
from bench.output import report
from bench.output.trace import FORMATS, Trace
from bench.stimulus import emulator
from bench.unit import process
from bench.unit.direct import DirectBus, exchange_for

if TYPE_CHECKING:
    from bench.output import viz


@dataclass
class Options:
    stem: Path | None  # None: no files at all
    pacing: str = "lockstep"
    reply_timeout_s: float = 1.0
    silence_timeout_s: float = 2.0
    trace: bool = True
    trace_formats: tuple[str, ...] = FORMATS  # which of the trace's files (bench.output.trace.FORMATS)
    rrd: bool = True
    spawn: bool = False
    connect_url: str | None = None
    channel: str = ""
    interface: str = ""
    blocks: bool = True  # the per-sample phase in blocks where the bus has an exchange (False: frame by frame)
    window: int = 16  # lockstep: samples in flight
    bitrate: int | None = None  # the bus's configured bitrate (the load is given against it; None: nominal)
    samples: bool = False  # STEM.npz (the per-sample series) also without a recording
    plots: bool = True  # STEM.adev.svg (a campaign's cases leave it out: their summaries hold the deviation)
    unit_clock: str = "own"  # the unit's clock's domain (bench.judge.clocks): "emulated" for firmware in QEMU
    identify: bool = False  # the unit's error model identified whatever the verdict (a failed run's always is)
    diagnose: bool = True  # a failed run's diagnosis (False: a mutant's run, whose verdict alone counts)


class _Outputs:
    """Where a run's frames and findings go: the link's tracers (bus statistics, the trace), the recorder."""

    def __init__(self, scn: scenario.Scenario, bus: can.BusABC, opts: Options, clock: Clock) -> None:
        self.rec: Any = None
        self.recorder: viz.Recorder | None = None
        if records(opts):
            from bench.output import viz

            rrd_path = opts.stem.with_suffix(".rrd") if (opts.rrd and opts.stem is not None) else None
            name = opts.stem.name if opts.stem else scn.name
            self.rec = viz.open_recording(name, rrd_path, spawn=opts.spawn, connect_url=opts.connect_url)
            self.recorder = viz.Recorder(self.rec, scn.sample_period_s)
        self.trace = (
            Trace(opts.stem, trace_channel(opts.channel), opts.trace_formats)
            if (opts.trace and opts.stem is not None)
            else None
        )
        self.stamps = timestamp_source(bus)
        if self.trace is not None:
            self.trace.describe(f"timestamps: received frames {self.stamps['rx']}; sent frames {self.stamps['tx']}")
        self.link = CanLink(bus, clock)
        self.bus_stats = BusStats(opts.bitrate)
        self.link.tracers.append(self.bus_stats)
        self.coverage = Coverage()
        self.link.tracers.append(self.coverage)
        if self.trace is not None:
            self.link.tracers.append(self.trace)
            self.link.annotators.append(self.trace.note)
        self._writer: concurrent.futures.ThreadPoolExecutor | None = None
        self._samples: concurrent.futures.Future[None] | None = None

    def samples_soon(self, opts: Options, monitor: Monitor) -> None:
        """STEM.npz begun on a thread of its own once every sample is in (its deflate lets go of the GIL):
        written while the summary is made; :meth:`files` waits for it."""
        if opts.stem is None or not ((self.rec is not None and opts.rrd) or opts.samples) or self._writer is not None:
            return
        self._writer = concurrent.futures.ThreadPoolExecutor(1, thread_name_prefix="samples")
        self._samples = self._writer.submit(
            report.write_samples, opts.stem.with_suffix(".npz"), _sample_columns(monitor)
        )

    def progress(self, monitor: Monitor, on_progress: Callable[[int], None] | None) -> Callable[[int], None]:
        """What the runner calls as samples go: the caller's progress, and the live recording kept up."""

        def progress(k: int) -> None:
            if on_progress is not None:
                on_progress(k)
            if self.recorder is not None:
                self.recorder.keep_up(monitor, k)

        return progress

    def files(self, opts: Options, monitor: Monitor, summary: RunSummary, scn: scenario.Scenario) -> None:
        """The recording finished; the summary, report and series written beside the trace."""
        text = report.text(summary)
        if self.recorder is not None:
            self.recorder.finish(monitor, summary, text)
            self.rec.flush()
            self.rec.disconnect()
        if opts.stem is None:
            return
        files = {"summary": str(opts.stem.with_suffix(".json")), "report": str(opts.stem.with_suffix(".md"))}
        self.samples_soon(opts, monitor)  # (begun already, as the sample phase ended)
        if self._samples is not None:
            files["samples"] = str(opts.stem.with_suffix(".npz"))
        try:
            self._reports(opts, summary, scn, files)
        finally:
            if self._writer is not None:
                self._writer.shutdown(wait=True)
        if self._samples is not None:
            self._samples.result()  # its error, if any, raised here

    def _reports(self, opts: Options, summary: RunSummary, scn: scenario.Scenario, files: dict[str, str]) -> None:
        assert opts.stem is not None
        if self.rec is not None and opts.rrd:
            files["recording"] = str(opts.stem.with_suffix(".rrd"))
        if self.trace is not None:
            labels = {"log": "trace", "asc": "trace_asc", "blf": "trace_blf", "mf4": "trace_mf4"}
            for fmt, path in zip(self.trace.formats, self.trace.paths, strict=True):
                files[labels[fmt]] = str(path)
        if summary.allan and opts.plots:
            report.write_allan_svg(opts.stem.with_suffix(".adev.svg"), summary.allan, scn.name)
            files["allan"] = str(opts.stem.with_suffix(".adev.svg"))
        summary.files = files
        report.write_json(opts.stem.with_suffix(".json"), summary.to_dict())
        opts.stem.with_suffix(".md").write_text(report.markdown(summary, scn.limits))


def _runner(
    scn: scenario.Scenario,
    stim: emulator.Stimulus,
    bus: can.BusABC,
    link: CanLink,
    monitor: Monitor,
    clock: Clock,
    opts: Options,
    progress: Callable[[int], None],
    extra_frames: dict[int, list[can.Message]] | None,
    injector: Injector | None,
) -> Runner:
    """The runner for ``bus``, with the exchange that bus has (python-can frame by frame where none)."""
    exchange, threaded = exchange_for(bus) if opts.blocks else (None, False)
    return Runner(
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
        watchdog=watchdog_for(bus),
    )


def watchdog_for(bus: can.BusABC) -> Watchdog | None:
    """The watchdog of the bench's own scheduling: the in-process core's on its simulated clock, the bench's
    C thread on any real bus (None where ``build/libhcx.so`` is not built: the summary then says so)."""
    if isinstance(bus, DirectBus):
        return bus.watchdog
    try:
        return HostWatchdog()
    except LinkError:
        return None


def _drive(runner: Runner, facts: RunFacts) -> None:
    """The run, its end said in ``facts`` (the unit's, the link's or the operator's abort, each caught), the
    bench's watchdog on throughout."""
    dog = runner.watchdog
    waits = UnitWaits(process.pids) if not isinstance(runner.link.bus, DirectBus) else None
    try:
        if dog is not None:
            dog.start()
        if waits is not None:
            waits.start()
        facts.wall_s = runner.run().wall_s
    except KeyboardInterrupt:
        facts.aborted, facts.abort_kind = "interrupted by the operator", "operator"
    except UnitError as exc:
        facts.aborted, facts.abort_kind = str(exc), "unit"
    except LinkError as exc:
        facts.aborted, facts.abort_kind = str(exc), "link"
    finally:
        if dog is not None:
            dog.stop()
        if waits is not None:
            waits.stop()
    if facts.aborted is not None:
        facts.unit_left_in_idle = runner.abort_to_idle()
    facts.watchdog = dog.record() if dog is not None else None
    if facts.watchdog is not None and waits is not None:
        facts.watchdog.unit_waits = merged(waits.waits)
    st = runner.stats
    facts.late_sends, facts.phase_s, facts.send_interval_s = st.late_sends, st.phase_s, st.send_interval_s
    facts.path = type(runner.exchange).__name__
    facts.link_stalls = runner.link.stalls
    facts.bench_dropped = st.bench_dropped


def _books(injector: Injector | None, injected: dict[str, int] | None, scn: scenario.Scenario) -> dict[str, int]:
    """What the unit's counters should show: the caller's, and the injector's books."""
    if injector is None:
        return dict(injected or {})
    delays = (ev.delay_s for ev in injector.plan.events if ev.kind == "delay")
    return {
        **(injected or {}),
        **injector.expected,
        **injector.books(),
        # a planned delay holds back the samples after it too: late, by the plan, not the bench
        "planned_late_sends": sum(math.ceil(d / scn.sample_period_s) + 1 for d in delays),
    }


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
    inspect: Callable[[Monitor], None] | None = None,
) -> RunSummary:
    """Run ``scn`` over ``bus`` on ``clock``: the procedure, supervision, faults, trace, recording, files.
    ``inspect``: given the monitor once the run is summarized (bench search reads its series).

    ``stim``: the scenario's stimulus, computed before the bus was opened (else here). The recorder
    (Rerun) is imported only for a run that records (the caller imports it before opening the bus:
    seconds of a slow host's imports with the bus open are frames piling up unread)."""
    stim = stim if stim is not None else emulator.stimulus(scn)
    out = _Outputs(scn, bus, opts, clock)
    if opts.stem is not None and manifest is not None:
        report.write_json(opts.stem.with_suffix(".manifest.json"), manifest)
    monitor = Monitor(stim)

    progress = out.progress(monitor, on_progress)
    plan = faults if faults is not None else scn.faults
    injector = None if plan.empty else Injector(plan, stim, restart_unit)
    runner = _runner(scn, stim, bus, out.link, monitor, clock, opts, progress, extra_frames, injector)
    facts = RunFacts(
        pacing=opts.pacing,
        channel=opts.channel,
        interface=opts.interface,
        sample_period_s=scn.sample_period_s,
        window=opts.window if opts.pacing == "lockstep" else 0,
        lockstep_stream=runner.lockstep_stream,
        unit_clock="simulated" if isinstance(bus, DirectBus) else opts.unit_clock,
        reply_timeout_s=opts.reply_timeout_s,
        silence_timeout_s=opts.silence_timeout_s,
        identify=opts.identify,
        diagnose=opts.diagnose,
    )
    try:
        _drive(runner, facts)
        if out.trace is not None:
            out.trace.stop_soon()  # no frame comes after: its files close while the summary is made
        out.samples_soon(opts, monitor)  # nor a sample: STEM.npz too
        heap.trim()  # what the run's blocks left, before the summary's series
        heap.large_blocks_mapped()  # and the summary's, each handed back as it goes
        facts.unit_exited = unit_alive is not None and not unit_alive()
        summary = summarize(
            monitor,
            bus=out.bus_stats.summary(bus_state(bus)) | {"timestamps": out.stamps},
            bench_rejected=dict(out.link.rejected),
            injected=_books(injector, injected, scn) if injector is not None or injected else None,
            no_reply=injector.no_reply if injector is not None else None,
            facts=facts,
            faults=injector.summary() if injector is not None else None,
        )
        summary.contract_coverage = out.coverage.summary()
    finally:
        if out.trace is not None:
            out.trace.stop()
        if opts.stem is not None and manifest is not None:  # what a replay needs of the bench's own time
            ended = {"samples_sent": monitor.last_sent + 1}  # a run stopped early: its trace is whole with fewer
            report.write_json(opts.stem.with_suffix(".manifest.json"), manifest | facts_of_time(facts) | ended)
    heap.trim()  # the summary's series
    out.files(opts, monitor, summary, scn)
    heap.large_blocks_pooled()
    if inspect is not None:
        inspect(monitor)
    return summary


def facts_of_time(facts: RunFacts) -> dict[str, Any]:
    """The manifest's record of the bench's own time: its watchdog's stalls, the unit's clock domain and the
    timeouts the run kept (a replay judges them as the run did)."""
    return {
        "watchdog": facts.watchdog.to_dict() if facts.watchdog is not None else None,
        "unit_clock": facts.unit_clock,
        "reply_timeout_s": facts.reply_timeout_s,
        "aborted": facts.aborted,
        "abort_kind": facts.abort_kind,
        "silence_timeout_s": facts.silence_timeout_s,
    }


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
        return lambda: report.Parts(monitor.stim.n + 1, monitor.column_parts(name))

    return {"mode": lambda: monitor.mode, "flags": lambda: monitor.flags} | {n: series(n) for n in monitor.COLUMNS}


def trace_channel(channel: str) -> str:
    """The channel name the trace gives every frame: the bus's (``inproc`` for the core in-process)."""
    name = "inproc" if channel in ("", "in-process") else channel
    return name if name.replace("_", "").replace("-", "").replace(".", "").isalnum() and len(name) < 16 else "can0"
