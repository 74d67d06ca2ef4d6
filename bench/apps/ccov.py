"""The C core's line and branch coverage over a campaign (gcov): which lines of ``firmware_stub/src`` the
campaign's cases execute, and which they never do.

The core is built once more with ``--coverage`` (at -O0, so that each line's count is its own), the campaign
run against it in-process in a Python process of its own (gcov writes its counts as that process exits),
and gcov's JSON read back. Lines are those gcov counts (code, not comments or declarations); branches are
gcov's, each arm of a condition. ``bench mutate`` takes the executed lines from here: a mutant on a line
the campaign never executes emits the core's frames because nothing ran it, which shows nothing.
"""

from __future__ import annotations

import gzip
import json
import os
import shutil
import subprocess
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from bench.apps import campaign as campaign_mod
from bench.errors import BenchError
from bench.paths import BUILD, ROOT

FW = ROOT / "firmware_stub"
SRC = FW / "src"
UNITS = ("hc_core.c", "hc_frames.c", "hc_attitude.c")

#: Why each function with lines the acceptance campaign never executes has them ((file, function) -> why);
#: tests/test_ccov.py holds the list to gcov's: every unexecuted line's function is here, and nothing else is.
UNEXECUTED: dict[tuple[str, str], str] = {
    ("firmware_stub/src/hc_attitude.c", "q_add"): "int64 overflow of a sum: the fixed-point values stay within "
    "2^(W+5) (hc_attitude.c's bounds), far from 2^63; defensive, saturating instead of undefined behaviour",
    ("firmware_stub/src/hc_attitude.c", "q_mul"): "int64 overflow of a product: as q_add",
    ("firmware_stub/src/hc_attitude.c", "q_shift"): "a shift by <= 0 or > 62 bits: no call makes one (the "
    "fraction bits of each product are fixed by the word length); defensive",
    ("firmware_stub/src/hc_attitude.c", "q_from"): "a double beyond 2^62 (or NaN) into fixed point: the entry "
    "and the increments are bounded before (ALIGN_ENTRY's ranges, the unit's plausible rate); defensive",
    ("firmware_stub/src/hc_attitude.c", "update_q"): "an update's angle beyond the word: only a gap of more "
    "than the word holds, and gaps are spread over 256 updates first (HC_MAX_UPDATES_PER_SAMPLE); the increments' "
    "own clamp (the fixed32-beyond-increment cases) acts before it",
    ("firmware_stub/src/hc_core.c", "finish_observation"): "an observation that saw no increment (obs_time_s 0) "
    "while OBSERVING: ALIGN needs its minimum samples (MIN_ALIGN_SAMPLES) and a stop lasts whole samples, so the "
    "bench never makes one",
    ("firmware_stub/src/hc_core.c", "hc_ingest_counts"): "the studies' API (no frame, no time): "
    "tests/test_vectors.py and the C tests",
    ("firmware_stub/src/hc_core.c", "hc_ingest_angles"): "the studies' API (angles, not counts): the C tests",
    ("firmware_stub/src/hc_core.c", "hc_run_angles"): "the studies' API: bench perf, the C tests",
    ("firmware_stub/src/hc_core.c", "hc_run_counts"): "the studies' API: bench perf, the C tests",
    ("firmware_stub/src/hc_core.c", "hc_counter"): "the shell's accessor (hc_unit's status line): the C tests",
    ("firmware_stub/src/hc_core.c", "hc_counter_name"): "the shell's accessor: the C tests",
    ("firmware_stub/src/hc_core.c", "hc_note_rx_dropped"): "told by the SocketCAN shell (SO_RXQ_OVFL): "
    "tests/test_hil_vcan.py::test_a_flood_is_counted_frame_for_frame",
    ("firmware_stub/src/hc_core.c", "hc_note_remote_frame"): "told by a shell of a remote frame: tests/test_pil.py",
    ("firmware_stub/src/hc_core.c", "hc_note_link_error"): "told by the SLCAN shell: tests/test_pil.py",
    ("firmware_stub/src/hc_frames.c", "emit"): "a caller's reply array too small: no shell hands one; "
    "firmware_stub/test/test_hc_core.c test_periodic",
}

_CHILD = (
    "import sys\n"
    "from pathlib import Path\n"
    "from bench.apps import campaign\n"
    "from bench.unit import core\n"
    "core.use(Path(sys.argv[1]))\n"
    "camp = campaign.load(sys.argv[2], quick=sys.argv[3] == '1')\n"
    "bad = [r.id for r in campaign.run(camp, None) if r.outcome != 'passed']\n"
    "print(','.join(bad))\n"
)


@dataclass
class FileCoverage:
    path: str  # relative to the repository
    lines: dict[int, int] = field(default_factory=dict)  # line -> times executed (gcov's lines only)
    branches: int = 0
    branches_taken: int = 0

    @property
    def executed(self) -> set[int]:
        return {n for n, c in self.lines.items() if c > 0}

    @property
    def unexecuted(self) -> list[int]:
        return sorted(n for n, c in self.lines.items() if c == 0)


def _cflags() -> list[str]:
    try:
        return (BUILD / "core_cflags.txt").read_text().split()
    except OSError:
        raise BenchError(f"{BUILD / 'core_cflags.txt'}: missing (make builds it with the core)") from None


def build(work: Path) -> Path:
    """The core as a shared library with gcov's counters."""
    shutil.rmtree(work, ignore_errors=True)
    work.mkdir(parents=True)
    cc = os.environ.get("CC", "cc")
    inc = [f"-I{SRC}", f"-I{FW / 'include'}", f"-I{BUILD / 'gen'}"]
    objs = []
    for unit in UNITS:
        o = work / (Path(unit).stem + ".o")  # gcov finds STEM.gcno beside it
        subprocess.run(
            [cc, *_cflags(), "-O0", "-fPIC", "--coverage", *inc, "-c", "-o", str(o), str(SRC / unit)],
            check=True,
            capture_output=True,
            cwd=work,
            timeout=300,
        )
        objs.append(str(o))
    lib = work / "libhc_core.so"
    subprocess.run(
        [cc, "-shared", "--coverage", "-o", str(lib), *objs, str(BUILD / "hc_can.o"), "-lm"],
        check=True,
        capture_output=True,
        timeout=300,
    )
    return lib


def measure(camp: campaign_mod.Campaign, work: Path) -> dict[str, FileCoverage]:
    """Run ``camp`` against the core built with coverage; each source file's lines and branches."""
    lib = build(work)
    r = subprocess.run(
        [sys.executable, "-c", _CHILD, str(lib), str(camp.path), "1" if camp.quick else "0"],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=3600,
        env=os.environ | {"GCOV_PREFIX_STRIP": "0"},
    )
    if r.returncode != 0:
        raise BenchError(f"the campaign against the core with coverage failed: {r.stderr.strip()[-300:]}")
    if r.stdout.strip():
        raise BenchError(f"{camp.path}: cases not passed by the core with coverage: {r.stdout.strip()}")
    out: dict[str, FileCoverage] = {}
    for unit in UNITS:
        gcda = work / (Path(unit).stem + ".gcda")
        if not gcda.exists():
            raise BenchError(f"{gcda}: gcov wrote no counts")
        subprocess.run(
            ["gcov", "--json-format", "--branch-probabilities", "-o", str(work), str(SRC / unit)],
            check=True,
            capture_output=True,
            cwd=work,
            timeout=300,
        )
        with gzip.open(work / (Path(unit).stem + ".gcov.json.gz"), "rt") as f:
            doc: dict[str, Any] = json.load(f)
        for fdoc in doc["files"]:
            path = Path(fdoc["file"])
            path = path if path.is_absolute() else (work / path)
            try:
                rel = str(path.resolve().relative_to(ROOT))
            except ValueError:
                continue  # the generated codec, system headers: not the core's
            if not rel.startswith("firmware_stub/src/"):
                continue
            fc = out.setdefault(rel, FileCoverage(rel))
            for line in fdoc["lines"]:
                n = int(line["line_number"])
                fc.lines[n] = max(fc.lines.get(n, 0), int(line["count"]))
                if unit == UNITS[0] or rel.endswith(".c"):  # a header's branches once, from its first unit
                    for b in line.get("branches", []):
                        fc.branches += 1
                        fc.branches_taken += int(b["count"] > 0)
    return out


def unexecuted(cov: dict[str, FileCoverage]) -> set[tuple[str, int]]:
    """(file, line) of every line gcov counts that the campaign never executed."""
    return {(f, n) for f, fc in cov.items() for n in fc.unexecuted}


def function_of(src: list[str], line: int) -> str:
    """The function a line of C is in: the nearest definition above it (a line at column 0 naming one)."""
    for text in reversed(src[:line]):
        if text and not text[0].isspace() and "(" in text and not text.startswith(("#", "/*", " *", "}")):
            return text.split("(")[0].split()[-1].lstrip("*")
    return "?"


def to_json(cov: dict[str, FileCoverage]) -> dict[str, Any]:
    return {
        f: {
            "lines": len(fc.lines),
            "executed": len(fc.executed),
            "branches": fc.branches,
            "branches_taken": fc.branches_taken,
            "unexecuted": fc.unexecuted,
        }
        for f, fc in sorted(cov.items())
    }


def unexplained(cov: dict[str, FileCoverage]) -> tuple[list[str], list[tuple[str, str]]]:
    """Unexecuted lines whose function :data:`UNEXECUTED` does not explain, and explanations of functions
    whose every line ran (stale)."""
    seen: set[tuple[str, str]] = set()
    missing = []
    for f, fc in sorted(cov.items()):
        src = (ROOT / f).read_text(encoding="utf-8").splitlines()
        for n in fc.unexecuted:
            key = (f, function_of(src, n))
            seen.add(key)
            if key not in UNEXECUTED:
                missing.append(f"{f}:{n} ({key[1]}): {src[n - 1].strip()}")
    return missing, sorted(set(UNEXECUTED) - seen)


def text(cov: dict[str, FileCoverage]) -> str:
    rows = ["| file | lines | executed | branches taken |", "| --- | --- | --- | --- |"]
    tl = te = tb = tt = 0
    for f, fc in sorted(cov.items()):
        n, e = len(fc.lines), len(fc.executed)
        tl, te, tb, tt = tl + n, te + e, tb + fc.branches, tt + fc.branches_taken
        pct = f"{100.0 * fc.branches_taken / fc.branches:.1f} %" if fc.branches else "-"
        rows.append(f"| `{f}` | {n} | {e} ({100.0 * e / n:.1f} %) | {fc.branches_taken} of {fc.branches} ({pct}) |")
    rows.append(f"| all | {tl} | {te} ({100.0 * te / tl:.1f} %) | {tt} of {tb} ({100.0 * tt / max(tb, 1):.1f} %) |")
    lines = [*rows, "", "Lines never executed, by function, and why:", ""]
    for f, fc in sorted(cov.items()):
        src = (ROOT / f).read_text(encoding="utf-8").splitlines()
        by: dict[str, list[int]] = {}
        for n in fc.unexecuted:
            by.setdefault(function_of(src, n), []).append(n)
        for fn, ns in by.items():
            why = UNEXECUTED.get((f, fn), "**not explained**")
            lines.append(f"* `{f}` `{fn}` (lines {', '.join(map(str, ns))}): {why}")
    return "\n".join(lines)
