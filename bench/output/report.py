"""A run's summary for people and programs: the terminal text, the Markdown report, the JSON file.

Units as in :class:`~bench.judge.summary.RunSummary` (deg, deg/h, ms). JSON has
no NaN: a figure that could not be measured is ``null``.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

from bench.judge.summary import RunSummary
from bench.model.scenario import Limits


def clean(o: Any) -> Any:
    """``o`` with every non-finite float as None (JSON has no NaN)."""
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


def text(s: RunSummary) -> str:
    """The end-of-run summary, for a terminal."""
    lat = s.latency_ms
    lines = [
        f"scenario {s.scenario}: {s.samples} samples, {s.simulated_s:.1f} s simulated",
        f"  heading error   final {s.final_heading_error_deg:+.4f} deg, max |.| "
        f"{s.max_abs_heading_error_deg:.4f} deg, drift {s.drift_deg_h:+.4f} deg/h",
        f"  tilt error      final {s.final_tilt_error_deg:.4f} deg, max {s.max_tilt_error_deg:.4f} deg",
        f"  matrix          det(C)-1 = {s.det_minus_one:.3e}",
        f"  frames          sent {s.frames_sent}, replies {s.replies}, missing {s.missing_replies}, "
        f"bench rejected {sum(s.bench_rejected.values())} {s.bench_rejected or ''}",
        "  unit counters   "
        + ", ".join(f"{k} {v}" for k, v in s.unit_counters.items() if v or k.startswith("s"))
        + (f" (reported {time.strftime('%H:%M:%S', time.localtime(s.counters_t_s))})" if s.counters_reports else ""),
        f"  reply latency   p50 {lat['p50']:.2f} ms, p95 {lat['p95']:.2f} ms, p99 {lat['p99']:.2f} ms, "
        f"max {lat['max']:.2f} ms",
    ]
    if s.pacing == "realtime":
        jit = s.send_jitter_ms
        lines.append(
            f"  send jitter     p50 {jit['p50']:.3f} ms, p99 {jit['p99']:.3f} ms, max {jit['max']:.3f} ms, "
            f"late sends {s.late_sends}"
        )
    if s.faults:
        injected = ", ".join(f"{k} {v}" for k, v in s.faults["injected"].items() if v) or "none counted"
        lines.append(f"  bench faults    {len(s.faults['events'])} injected; the unit should count: {injected}")
    if math.isfinite(s.throughput_samples_s):
        lines.append(f"  throughput      {s.throughput_samples_s:.0f} samples/s ({s.pacing})")
    lines.append(f"verdict: {s.verdict.upper()}" + "".join(f"\n  - {f}" for f in s.failures))
    return "\n".join(lines)


def markdown(s: RunSummary, lim: Limits) -> str:
    """The report of a run: its verdict, each criterion against its limit, and the summary."""
    rows: list[tuple[str, float, str]] = [
        ("max abs heading error, deg", s.max_abs_heading_error_deg, f"<= {lim.max_heading_error_deg}"),
        ("max tilt error, deg", s.max_tilt_error_deg, f"<= {lim.max_tilt_error_deg}"),
        (
            "heading drift, deg/h",
            s.drift_deg_h,
            f"<= {lim.max_drift_deg_h}" if math.isfinite(lim.max_drift_deg_h) else "(not judged)",
        ),
        ("reply latency p99, ms", s.latency_ms["p99"], f"<= {lim.max_latency_ms}"),
        ("samples without reply", s.missing_replies, "0"),
    ]
    lines = [f"# Run of {s.scenario}: {s.verdict.upper()}", ""]
    if s.aborted:
        lines += [f"Aborted: {s.aborted}. Unit left in IDLE: {s.unit_left_in_idle}.", ""]
    lines += ["| criterion | measured | limit |", "| --- | --- | --- |"]
    lines += [
        f"| {name} | {value if isinstance(value, int) else f'{value:.4g}'} | {limit} |" for name, value, limit in rows
    ]
    lines += ["", "```", text(s), "```", ""]
    return "\n".join(lines)


def write_samples(path: Path, columns: Mapping[str, Callable[[], Any]]) -> None:
    """Every sample of the run, column by column (``numpy.load``; the layout of ``numpy.savez_compressed``):
    the monitor's series (deg, ms; NaN where no reply), the unit's mode and flags. Each column is made and
    written in turn, so a 3-hour run holds one at a time. The recording's plots are decimated; this file
    is not."""
    import zipfile

    import numpy as np

    path.parent.mkdir(parents=True, exist_ok=True)
    with zipfile.ZipFile(path, mode="w", compression=zipfile.ZIP_DEFLATED, allowZip64=True) as zf:
        for name, make in columns.items():
            with zf.open(f"{name}.npy", "w", force_zip64=True) as f:
                np.lib.format.write_array(f, np.asarray(make()), allow_pickle=False)
