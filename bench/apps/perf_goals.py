"""The speed figures users wait on, each beside its goal (issue "speed where users wait"), and a comparison
of two such measurements run against run.

``bench perf goals`` measures, each in a process of its own: a 3-hour 100 Hz in-process traced run (wall
time and peak memory, from ``wait4``'s rusage), the full acceptance campaign in-process, and reads the vcan
figures ``bench perf vcan`` left in ``runs/perf-vcan.json`` (lockstep against the raw C<->C exchange of the
same VM boot) and the mutation score's time in ``runs/mutation.json``. Each figure: value, unit, goal, which
way is better, and the ratio value / goal (<= 1 meets a goal to stay under, >= 1 one to reach).
``bench perf compare OLD.json NEW.json`` prints each figure of both with new / old.
"""

from __future__ import annotations

import json
import math
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from bench.errors import BenchError
from bench.paths import ROOT, RUNS, SCENARIOS

#: name -> (unit, goal, better): "lower" is a goal to stay under, "higher" one to reach.
GOALS: dict[str, tuple[str, float, str]] = {
    "run_3h_traced_wall_s": ("s", 15.0, "lower"),
    "run_3h_traced_peak_mb": ("MB", 300.0, "lower"),
    "campaign_full_wall_s": ("s", 40.0, "lower"),
    "mutate_420_wall_s": ("s", 300.0, "lower"),
    "vcan_lockstep_ratio": ("of raw", 0.5, "higher"),
    "vcan_lockstep_strict_ratio": ("of raw strict", 0.7, "higher"),
}


def _hwm_kb(pid: int) -> float:
    """The process's peak resident memory so far (VmHWM of /proc/PID/status, KB; 0 once it is gone)."""
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmHWM:"):
                return float(line.split()[1])
    except OSError:
        pass
    return 0.0


def _timed(argv: list[str], poll_s: float = 0.05) -> tuple[float, float, int]:
    """(wall s, peak resident MB, exit status) of ``argv`` run as a child of its own. The peak is the child's
    own address space's (VmHWM, read as it runs): getrusage's ru_maxrss would count the parent's pages the
    fork copied before the exec."""
    t0 = time.perf_counter()
    proc = subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, cwd=ROOT)
    peak = 0.0
    while proc.poll() is None:
        peak = max(peak, _hwm_kb(proc.pid))
        time.sleep(poll_s)
    return time.perf_counter() - t0, peak / 1024.0, int(proc.returncode)


def _runs(note: str, values: list[float], unit: str) -> str:
    return f"{note}; median of {len(values)}: " + ", ".join(f"{v:.4g}" for v in values) + f" {unit}"


def figure(name: str, value: float, note: str = "") -> dict[str, Any]:
    unit, goal, better = GOALS[name]
    ratio = value / goal if math.isfinite(value) else math.nan
    met = (ratio <= 1.0) if better == "lower" else (ratio >= 1.0)
    return {
        "name": name,
        "value": value,
        "unit": unit,
        "goal": goal,
        "better": better,
        "ratio": ratio,
        "met": met,
        "note": note,
    }


def measure(work: Path | None = None, *, campaign: bool = True, repeat: int = 3) -> list[dict[str, Any]]:
    """The figures measured now, each the median of ``repeat`` runs (the host's speed moves by half within
    minutes; every run's value is in the note); the vcan and mutation ones read from what ``make bench``
    wrote before."""
    bench = [sys.executable, "-m", "bench.cli"]
    out: list[dict[str, Any]] = []
    with tempfile.TemporaryDirectory(dir=work) as tmp:
        run = [*bench, "run", str(SCENARIOS / "section4.toml"), "--in-process", "--duration-s", "10800", "--trace"]
        run += ["--stem", f"{tmp}/run3h", "--limit", "max_heading_error_deg=1", "--limit", "max_tilt_error_deg=1"]
        walls, peaks = [], []
        for _ in range(repeat):
            wall, peak, code = _timed(run)
            if code != 0:
                raise BenchError(f"the 3-hour run ended with status {code}")
            walls.append(wall)
            peaks.append(peak)
        note = "bench run --in-process --duration-s 10800 --trace (the recording on)"
        out += [
            figure("run_3h_traced_wall_s", statistics.median(walls), _runs(note, walls, "s")),
            figure("run_3h_traced_peak_mb", statistics.median(peaks), _runs(note, peaks, "MB")),
        ]
        if campaign:
            walls = [_timed([*bench, "campaign", "--out", f"{tmp}/campaign"])[0] for _ in range(repeat)]
            note = "bench campaign (in-process, BLF and MF4 traces)"
            out.append(figure("campaign_full_wall_s", statistics.median(walls), _runs(note, walls, "s")))
    mutation = RUNS / "mutation.json"
    if mutation.is_file():
        m = json.loads(mutation.read_text())
        if m.get("wall_s") and m.get("mutants"):  # scaled to 420 drawn: the time divides by the mutants
            out.append(figure("mutate_420_wall_s", float(m["wall_s"]) * 420.0 / float(m["mutants"]), str(mutation)))
    vcan = RUNS / "perf-vcan.json"
    if vcan.is_file():
        v = json.loads(vcan.read_text())
        out.append(figure("vcan_lockstep_ratio", float(v["lockstep_ratio"]), f"window {v.get('window')}, {vcan}"))
        out.append(figure("vcan_lockstep_strict_ratio", float(v["lockstep_strict_ratio"]), str(vcan)))
    return out


def table(rows: list[dict[str, Any]]) -> str:
    lines = ["| figure | value | goal | ratio | met |", "| --- | --- | --- | --- | --- |"]
    for r in rows:
        way = "<=" if r["better"] == "lower" else ">="
        lines.append(
            f"| {r['name']} | {r['value']:.4g} {r['unit']} | {way} {r['goal']:g} {r['unit']} | {r['ratio']:.2f} | "
            f"{'yes' if r['met'] else 'NO'} |"
        )
    return "\n".join(lines)


def _figures(path: Path) -> dict[str, dict[str, Any]]:
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise BenchError(f"{path}: not a bench figures file ({exc})") from None
    rows = doc.get("figures") if isinstance(doc, dict) else None
    if not isinstance(rows, list) or not all(isinstance(r, dict) and "name" in r and "value" in r for r in rows):
        raise BenchError(f'{path}: expected {{"figures": [{{"name": ..., "value": ...}}, ...]}} (bench perf goals)')
    return {str(r["name"]): r for r in rows}


def compare(old_path: Path, new_path: Path) -> str:
    """Each figure of either file: old, new, new / old, and whether the change is the better way."""
    old, new = _figures(old_path), _figures(new_path)
    lines = ["| figure | old | new | new / old | |", "| --- | --- | --- | --- | --- |"]
    for name in [*old, *(n for n in new if n not in old)]:
        a, b = old.get(name), new.get(name)
        va = float(a["value"]) if a else math.nan
        vb = float(b["value"]) if b else math.nan
        unit = (b or a or {}).get("unit", "")
        better = (b or a or {}).get("better", "lower")
        ratio = vb / va if va and math.isfinite(va) and math.isfinite(vb) else math.nan
        word = "" if not math.isfinite(ratio) else "better" if (ratio < 1) == (better == "lower") else "worse"
        word = "same" if ratio == 1.0 else word
        lines.append(f"| {name} | {va:.4g} {unit} | {vb:.4g} {unit} | {ratio:.3f} | {word} |")
    return "\n".join(lines)
