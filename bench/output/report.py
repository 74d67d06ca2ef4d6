"""A run's summary for people and programs: the terminal text, the Markdown report, the JSON file.

Units as in :class:`~bench.judge.summary.RunSummary` (deg, deg/h, ms). JSON has
no NaN: a figure that could not be measured is ``null``.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable, Iterator, Mapping
from pathlib import Path
from typing import Any, NamedTuple

from bench.judge import allan, clocks
from bench.judge.summary import RunSummary
from bench.model.limits import Limits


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
        f"{s.max_abs_heading_error_deg:.4f} deg, slope {s.drift_deg_h:+.4f} deg/h (this run's fit)",
        f"  tilt error      final {s.final_tilt_error_deg:.4f} deg, max {s.max_tilt_error_deg:.4f} deg",
        f"  matrix          det(C)-1 = {s.det_minus_one:.3e}",
        f"  frames          sent {s.frames_sent}, replies {s.replies}, missing {s.missing_replies}, "
        f"bench rejected {sum(s.bench_rejected.values())} {s.bench_rejected or ''}"
        + (f", the bench's socket dropped {s.bench_rx_dropped}" if s.bench_rx_dropped else ""),
        "  unit counters   "
        + ", ".join(f"{k} {v}" for k, v in s.unit_counters.items() if v or k.startswith("s"))
        + (f" (reported {time.strftime('%H:%M:%S', time.localtime(s.counters_t_s))})" if s.counters_reports else ""),
        f"  reply latency   p50 {lat['p50']:.2f} ms, p95 {lat['p95']:.2f} ms, p99 {lat['p99']:.2f} ms, "
        f"max {lat['max']:.2f} ms" + ("" if s.pacing == "realtime" else f" (lockstep, window {s.window}: not judged)"),
    ]
    if s.pacing != "realtime" and s.service_ms:
        svc = s.service_ms
        lines.append(
            f"  unit service    p50 {svc['p50']:.2f} ms, p99 {svc['p99']:.2f} ms, max {svc['max']:.2f} ms "
            "(reply - the later of its send and the previous reply)"
        )
    if s.pacing == "realtime":
        jit = s.send_jitter_ms
        lines.append(
            f"  send jitter     p50 {jit['p50']:.3f} ms, p99 {jit['p99']:.3f} ms, max {jit['max']:.3f} ms, "
            f"late sends {s.late_sends}"
        )
    if s.bus:
        b = s.bus
        per_s = sum(v for v in b["bus_frames_per_s"].values() if math.isfinite(v))
        at_rate = b.get("bus_load_pct_at_sample_rate", math.nan)
        lines.append(
            f"  bus             load {b['bus_load_pct']:.1f} % of {b['bus_bitrate_bps'] / 1000:g} kbit/s"
            f"{'' if b['bus_bitrate_source'] == 'configured' else ' (nominal)'}, {per_s:.0f} frames/s"
            + (
                f" over the run's wall time (lockstep runs faster than real time; {at_rate:.1f} % at the sample rate)"
                if s.pacing != "realtime" and math.isfinite(at_rate)
                else ""
            )
            + f", error frames {b['bus_error_frames']}"
            + (f", state {b['bus_state']}" if b["bus_state"] else "")
        )
    if s.faults:
        injected = ", ".join(f"{k} {v}" for k, v in s.faults["injected"].items() if v) or "none counted"
        lines.append(f"  bench faults    {len(s.faults['events'])} injected; the unit should count: {injected}")
    if math.isfinite(s.throughput_samples_s):
        lines.append(f"  throughput      {s.throughput_samples_s:.0f} samples/s ({s.pacing})")
    lines += [_watchdog_line(s), _clock_line(s)]
    if s.allan:
        lines.append(allan.line(s.allan))
    if s.link_stalls or s.bench_stalls:
        lines.append(
            f"  bench stalls    {s.link_stalls} sends waited out; {len(s.bench_stalls)} pauses of the stream past "
            "the silence bound" + (" (LOCKSTEP: the unit counts by sequence)" if s.lockstep_stream else "")
        )
    lines.append(f"verdict: {s.verdict.upper()}")
    for label, items in (("", s.errors), ("", s.failures), ("inconclusive: ", s.inconclusive)):
        lines += [f"  - {label}{f}" for f in items]
    lines += [f"  diagnosis: {d}" for d in s.diagnoses]
    lines += _model_lines(s)
    return "\n".join(lines)


def _model_lines(s: RunSummary) -> list[str]:
    """The unit's identified error model (bench.judge.identify), where one was fitted."""
    m = s.identified
    if not m:
        return []
    head = (
        f"  error model     identified over {m['samples']} samples (the design's condition {m['condition']:.1f}; "
        f"rms {m['rms_deg']:.4g} deg from the counts' exact integration, {m['residual_rms_deg']:.4g} deg left)"
    )
    body = [f"    {t['text']}" for t in m["terms"]] + [f"    ambiguous: {a}" for a in m["ambiguous"]]
    return [head, *body, *([f"    {m['note']}"] if m.get("note") else [])]


def _watchdog_line(s: RunSummary) -> str:
    """The bench's own scheduling over the run (always said: no stall is a finding too)."""
    w = s.bench_watchdog
    if not w or w.get("source") == "none":
        return "  bench time      not watched (build/libhcx.so missing: run make)"
    if w["source"] == "simulated":
        head = "  bench time      simulated clock"
        return head + (f": frozen {w['count']} times, {w['total_s']:.1f} s in all" if w["count"] else ": no stalls")
    every = f"(woke every {w['period_s'] * 1e3:g} ms; a stall is a wake-up {w['threshold_s'] * 1e3:g} ms late or more)"
    waits = w.get("unit_waits", [])
    if waits:
        longest = max(b - a for a, b in waits)
        every += f"; the unit process waited for a CPU {len(waits)} times, longest {longest:.2f} s"
    if not w["count"]:
        return f"  bench time      no stalls {every}"
    at = w["longest_at_s"] - s.started_s if math.isfinite(s.started_s) and w["longest_at_s"] is not None else math.nan
    return (
        f"  bench time      {w['count']} stalls of the bench itself, longest {w['longest_s']:.2f} s "
        f"at {at:+.1f} s (from sample 0), {w['total_s']:.2f} s in all {every}"
    )


def _finite(x: Any) -> bool:
    """A number and finite (a summary read back from JSON has null where it had NaN)."""
    return isinstance(x, (int, float)) and math.isfinite(x)


def _clock_line(s: RunSummary) -> str:
    c = s.unit_clock
    if not c:
        return "  unit clock      -"
    domain = {"own": "its own", "emulated": "emulated (QEMU): not the unit's", "simulated": "simulated"}
    head = f"  unit clock      {domain.get(c['domain'], c['domain'])}"
    if not _finite(c.get("elapsed_s")):
        return f"{head}, rate not measured (fewer than two heartbeats)"
    if not _finite(c.get("rate")):
        return (
            f"{head}, rate not measured: {c['elapsed_s']:.1f} s between its first and last heartbeat "
            f"({clocks.CLOCK_MIN_S:g} s needed)"
        )
    return f"{head}, rate {c['rate']:.5f} against the bus's time over {c['elapsed_s']:.1f} s"


def markdown(s: RunSummary, lim: Limits) -> str:
    """The report of a run: its outcome, each measurement against its limit (with its requirement and
    margin), what the bench could not hold, the diagnosis, and the summary."""
    lines = [f"# Run of {s.scenario}: {s.verdict.upper()}", ""]
    if s.aborted:
        lines += [f"Aborted: {s.aborted}. Unit left in IDLE: {s.unit_left_in_idle}.", ""]
    lines += [
        "| measurement | value | limit | margin | requirement | outcome |",
        "| --- | --- | --- | --- | --- | --- |",
    ]
    for m in s.measurements:
        limit = f"<= {m['limit']:g} {m['unit']}" if math.isfinite(m["limit"]) else "-"
        margin = f"{m['margin']:.4g}" if math.isfinite(m["margin"]) else "-"
        outcome = m["outcome"].upper() + (f" ({m['note']})" if m["note"] else "")
        value = f"{m['value']:.4g} {m['unit']}"
        lines.append(f"| {m['name']} | {value} | {limit} | {margin} | {m['requirement'] or '-'} | {outcome} |")
    for title, items in (
        ("Errors of the bench, the bus or the link", s.errors),
        ("Failures of the unit", s.failures),
        ("Inconclusive: conditions the bench did not hold", s.inconclusive),
        ("Diagnosis", s.diagnoses),
    ):
        if items:
            lines += ["", f"**{title}**", ""] + [f"- {x}" for x in items]
    if s.allan:
        lines += ["", "**Allan deviation** of the errors over NAVIGATE (deg/h; the integrators' quantization floor"]
        lines += ["LSB / (2 tau) beside)", "", "| tau s | heading | tilt | floor |", "| --- | --- | --- | --- |"]
        lines += [
            f"| {t:g} | {h:.4g} | {ti:.4g} | {f:.4g} |"
            for t, h, ti, f in zip(
                s.allan["tau_s"], s.allan["heading_deg_h"], s.allan["tilt_deg_h"], s.allan["floor_deg_h"], strict=True
            )
        ]
    lines += ["", "```", text(s), "```", ""]
    return "\n".join(lines)


def write_allan_svg(path: Path, a: dict[str, Any], title: str) -> None:
    """The Allan deviation of the heading and tilt errors against tau, log-log, with the quantization floor
    (SVG: :mod:`bench.output.loglog`)."""
    from bench.output import loglog

    tau = a["tau_s"]
    lines = [
        loglog.Line(tau, a["heading_deg_h"], "heading error", "#1f77b4"),
        loglog.Line(tau, a["tilt_deg_h"], "tilt error", "#ff7f0e"),
        loglog.Line(tau, a["floor_deg_h"], "quantization floor, LSB / (2 tau)", "black", dash="6 4", markers=False),
    ]
    text = loglog.svg(
        lines, title=f"{title}: {a['samples']} samples of NAVIGATE", xlabel="tau, s", ylabel="Allan deviation, deg/h"
    )
    path.write_text(text, encoding="utf-8")


class Parts(NamedTuple):
    """A float64 series of ``length`` given a chunk at a time, in order (written without being made whole)."""

    length: int
    parts: Iterator[Any]


#: A column whose first chunk deflates to more than this share of itself is stored (a series of noise's
#: mantissas: a 3-hour run's tilt errors 8.2 of 8.6 MB, a quarter of a second's deflate each)
STORED_ABOVE = 0.9


def write_samples(path: Path, columns: Mapping[str, Callable[[], Any]]) -> None:
    """Every sample of the run, column by column (``numpy.load``; the layout of ``numpy.savez_compressed``,
    but for the columns deflate would not shrink, stored: :data:`STORED_ABOVE`): the monitor's series (deg,
    ms; NaN where no reply), the unit's mode and flags. Each column is made and written in turn, an array
    or :class:`Parts` a chunk at a time, so a 3-hour run holds a chunk of one (the bytes of
    ``numpy.lib.format.write_array``'s). The recording's plots are decimated; this file is not."""
    import itertools
    import zipfile
    import zlib

    import numpy as np

    def member(zf: zipfile.ZipFile, name: str, first: bytes) -> str:
        """The member's name, the file set to deflate it or, if its first chunk does not shrink, store it."""
        small = not first or len(zlib.compress(first, 1)) <= STORED_ABOVE * len(first)
        zf.compression = zipfile.ZIP_DEFLATED if small else zipfile.ZIP_STORED
        return f"{name}.npy"

    path.parent.mkdir(parents=True, exist_ok=True)
    with zipfile.ZipFile(path, mode="w", compression=zipfile.ZIP_DEFLATED, compresslevel=1, allowZip64=True) as zf:
        for name, make in columns.items():
            made = make()
            if not isinstance(made, Parts):
                array = np.asarray(made)
                with zf.open(member(zf, name, array.reshape(-1)[: 1 << 16].tobytes()), "w", force_zip64=True) as f:
                    np.lib.format.write_array(f, array, allow_pickle=False)
                continue
            parts = iter(made.parts)
            first = [np.ascontiguousarray(p, dtype=np.float64) for p in itertools.islice(parts, 1)]
            with zf.open(member(zf, name, first[0].tobytes() if first else b""), "w", force_zip64=True) as f:
                header = {"descr": np.lib.format.dtype_to_descr(np.dtype(np.float64)), "fortran_order": False}
                np.lib.format.write_array_header_1_0(f, header | {"shape": (made.length,)})
                written = 0
                for part in itertools.chain(first, parts):
                    f.write(np.ascontiguousarray(part, dtype=np.float64).tobytes())
                    written += part.shape[0]
            if written != made.length:
                raise ValueError(f"{path}: column {name}: {written} values, not {made.length}")
