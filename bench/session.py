"""One run of a scenario against a unit, and its files; and the offline replay of a run's trace.

A run leaves, side by side under one stem (``runs/<scenario>-<time>`` by default):

    STEM.rrd            the Rerun recording (written as the run goes)
    STEM.log  STEM.asc  the trace: every frame both ways, timestamped (candump log, and Vector ASC)
    STEM.json STEM.md   the summary and verdict, with the pass/fail criteria
    STEM.manifest.json  what ``bench replay`` needs to rebuild the run's truth

Timestamps are wall-clock seconds as the trace records them (to the microsecond,
never going back), so that ``bench replay STEM.log`` gives the live summary exactly.
A run that fails or is interrupted still closes its trace and recording, and
commands the unit to IDLE.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import can
import numpy as np

from bench import dbc, emulator, scenario
from bench.errors import BenchError, LinkError, UnitError
from bench.faults import FaultPlan, Injector
from bench.monitor import Monitor, format_summary
from bench.runner import Runner
from bench.transport import CanLink

#: Keys of the summary that come from the monitor alone, and so must come out of a replay unchanged.
MONITOR_KEYS = (
    "scenario",
    "samples",
    "simulated_s",
    "frames_sent",
    "replies",
    "missing_replies",
    "duplicate_replies",
    "unpaired_replies",
    "bench_rejected",
    "unit_counters",
    "final_heading_error_deg",
    "max_abs_heading_error_deg",
    "final_tilt_error_deg",
    "max_tilt_error_deg",
    "drift_deg_h",
    "det_minus_one",
    "bias_deg_h",
    "bias_rate_deg_h2",
    "latency_ms",
)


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


def clean(o: Any) -> Any:
    if isinstance(o, float):
        return o if math.isfinite(o) else None
    if isinstance(o, dict):
        return {k: clean(v) for k, v in o.items()}
    if isinstance(o, list | tuple):
        return [clean(v) for v in o]
    return o


def write_json(path: Path, data: Any) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(clean(data), indent=2) + "\n")


class Trace(can.Listener):
    """Writes every frame to a candump log and an ASC file; closed whatever happens to the run."""

    def __init__(self, stem: Path) -> None:
        stem.parent.mkdir(parents=True, exist_ok=True)
        self.paths = [stem.with_suffix(".log"), stem.with_suffix(".asc")]
        self.writers = [can.CanutilsLogWriter(str(self.paths[0]), channel="can0"), can.ASCWriter(str(self.paths[1]))]
        self.frames = 0

    def on_message_received(self, msg: can.Message) -> None:
        self.frames += 1
        for w in self.writers:
            w.on_message_received(msg)
        if self.frames % 2000 == 0:
            for w in self.writers:
                w.file.flush()

    def note(self, text: str, t_s: float) -> None:
        """An event in the trace (the ASC file's comments; a candump log has none)."""
        writer = self.writers[1]
        assert isinstance(writer, can.ASCWriter)
        writer.log_event(text, t_s)

    def stop(self) -> None:
        for w in self.writers:
            w.stop()


def jitter_ms(intervals_s: list[float] | None, period_s: float) -> dict[str, float] | None:
    if not intervals_s:
        return None
    dev = np.abs(np.asarray(intervals_s) - period_s) * 1e3
    return {"p50": float(np.percentile(dev, 50)), "p99": float(np.percentile(dev, 99)), "max": float(dev.max())}


def report_markdown(s: dict[str, Any], scn: scenario.Scenario) -> str:
    lim = scn.limits
    rows = [
        ("max abs heading error, deg", s["max_abs_heading_error_deg"], f"<= {lim.max_heading_error_deg}"),
        ("max tilt error, deg", s["max_tilt_error_deg"], f"<= {lim.max_tilt_error_deg}"),
        (
            "heading drift, deg/h",
            s["drift_deg_h"],
            f"<= {lim.max_drift_deg_h}" if math.isfinite(lim.max_drift_deg_h) else "(not judged)",
        ),
        ("reply latency p99, ms", s["latency_ms"]["p99"], f"<= {lim.max_latency_ms}"),
        ("samples without reply", s["missing_replies"], "0"),
    ]
    lines = [f"# Run of {s['scenario']}: {s['verdict'].upper()}", ""]
    if s.get("aborted"):
        lines += [f"Aborted: {s['aborted']}. Unit left in IDLE: {s.get('unit_left_in_idle')}.", ""]
    lines += ["| criterion | measured | limit |", "| --- | --- | --- |"]
    lines += [
        f"| {name} | {value if isinstance(value, int) else f'{value:.4g}'} | {limit} |" for name, value, limit in rows
    ]
    lines += ["", "```", format_summary(s), "```", ""]
    return "\n".join(lines)


def execute(
    scn: scenario.Scenario,
    bus: can.BusABC,
    opts: Options,
    *,
    manifest: dict[str, Any] | None = None,
    extra_frames: dict[int, list[can.Message]] | None = None,
    injected: dict[str, int] | None = None,
    on_progress: Callable[[int], None] | None = None,
    unit_alive: Callable[[], bool] | None = None,
    faults: FaultPlan | None = None,
    restart_unit: Callable[[], None] | None = None,
) -> dict[str, Any]:
    """Run ``scn`` over ``bus``: the procedure, supervision, faults, trace, recording and summary files."""
    from bench import viz

    stim = emulator.stimulus(scn)
    rec = None
    if (opts.rrd and opts.stem is not None) or opts.spawn or opts.connect_url is not None:
        rrd_path = opts.stem.with_suffix(".rrd") if (opts.rrd and opts.stem is not None) else None
        rec = viz.open_recording(
            opts.stem.name if opts.stem else scn.name, rrd_path, spawn=opts.spawn, connect_url=opts.connect_url
        )
    trace = Trace(opts.stem) if (opts.trace and opts.stem is not None) else None
    if opts.stem is not None and manifest is not None:
        write_json(opts.stem.with_suffix(".manifest.json"), manifest)
    link = CanLink(bus)
    if trace is not None:
        link.tracers.append(trace)
    monitor = Monitor(stim, link)
    recorder = viz.Recorder(rec) if rec is not None else None

    def progress(k: int) -> None:
        if on_progress is not None:
            on_progress(k)
        if recorder is not None and k % 100 == 0:
            recorder.log_samples(monitor, k)
            if k % 2000 == 0:
                recorder.rec.flush()

    plan = faults if faults is not None else scn.faults
    if restart_unit is None:
        restart_unit = getattr(bus, "restart", None)
    injector = None if plan.empty else Injector(plan, stim, restart_unit)
    runner = Runner(
        stim,
        link,
        monitor,
        pacing=opts.pacing,
        reply_timeout_s=opts.reply_timeout_s,
        on_progress=progress,
        extra_frames=extra_frames,
        silence_timeout_s=opts.silence_timeout_s,
        injector=injector,
    )
    aborted: str | None = None
    left_idle: bool | None = None
    try:
        stats = runner.run()
    except KeyboardInterrupt:
        aborted = "interrupted by the operator"
    except (UnitError, LinkError) as exc:
        aborted = str(exc)
    try:
        if aborted is not None:
            left_idle = runner.abort_to_idle()
        if injector is not None:
            injected = {**(injected or {}), **injector.expected, "unit_restarted": int(injector.restarted)}
        summary = monitor.summary(injected, injector.no_reply if injector is not None else None)
        if injector is not None:
            summary["faults"] = injector.summary()
    finally:
        if trace is not None:
            trace.stop()
    summary.update(pacing=opts.pacing, channel=opts.channel, aborted=aborted, unit_left_in_idle=left_idle)
    if aborted is None:
        summary["wall_s"] = stats.wall_s
        summary["throughput_samples_s"] = (stim.n + 1) / stats.wall_s if stats.wall_s > 0 else math.nan
        summary["late_sends"] = stats.late_sends
        summary["send_jitter_ms"] = jitter_ms(stats.send_interval_s, scn.sample_period_s)
    else:
        summary["failures"].insert(0, f"aborted: {aborted}")
        summary["verdict"] = "fail"
    if unit_alive is not None and not unit_alive():
        summary["failures"].append("the unit process exited")
        summary["verdict"] = "fail"
    text = format_summary(summary)
    if recorder is not None:
        recorder.finish(monitor, summary, text)
        recorder.rec.flush()
        recorder.rec.disconnect()
    if opts.stem is not None:
        files = {"summary": str(opts.stem.with_suffix(".json")), "report": str(opts.stem.with_suffix(".md"))}
        if rec is not None and opts.rrd:
            files["recording"] = str(opts.stem.with_suffix(".rrd"))
        if trace is not None:
            files["trace"] = str(trace.paths[0])
            files["trace_asc"] = str(trace.paths[1])
        summary["files"] = files
        write_json(opts.stem.with_suffix(".json"), summary)
        opts.stem.with_suffix(".md").write_text(report_markdown(summary, scn))
    return summary


def manifest_for(path: str, variant: str | None, duration_s: float | None, scn: scenario.Scenario) -> dict[str, Any]:
    return {
        "scenario": str(Path(path).resolve()),
        "variant": variant or scn.variant or None,
        "duration_s": duration_s,
        "sample_period_s": scn.sample_period_s,
        "created": time.strftime("%FT%T%z"),
    }


def replay(trace_path: Path, rrd_path: Path | None = None) -> dict[str, Any]:
    """Re-run the monitor offline on a run's trace; the summary is the live run's (MONITOR_KEYS)."""
    if not trace_path.is_file():
        raise BenchError(f"{trace_path}: no such trace")
    manifest_path = trace_path.with_suffix(".manifest.json")
    if not manifest_path.is_file():
        raise BenchError(f"{manifest_path}: no manifest beside the trace (it names the scenario to rebuild truth)")
    m = json.loads(manifest_path.read_text())
    scn = scenario.load(m["scenario"], m.get("variant"))
    if m.get("duration_s") is not None:
        scn = scenario.with_duration(scn, float(m["duration_s"]))
    stim = emulator.stimulus(scn)
    link = CanLink(None)
    monitor = Monitor(stim, link)
    counts = dbc.load().get_message_by_name("INTEG_COUNTS")
    k, last_seq = -1, -1
    for msg in can.LogReader(str(trace_path)):
        if msg.is_rx:
            monitor.on_message_received(msg)
        elif msg.arbitration_id == counts.frame_id and not msg.is_extended_id:
            try:
                seq = int(dbc.decode(counts, bytes(msg.data))["SEQUENCE"])
            except dbc.FrameError:
                continue  # a frame the bench injected, not a sample
            if last_seq < 0 or seq == (last_seq + 1) % 256:
                k, last_seq = k + 1, seq
                if k <= stim.n:
                    monitor.note_sent(k, float(msg.timestamp))
    summary = monitor.summary()
    if rrd_path is not None:
        from bench import viz

        rec = viz.open_recording(rrd_path.stem, rrd_path)
        recorder = viz.Recorder(rec)
        recorder.finish(monitor, summary, format_summary(summary))
        rec.flush()
        rec.disconnect()
    return summary
