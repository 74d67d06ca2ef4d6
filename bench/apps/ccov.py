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

#: Why the acceptance campaign never executes each block of lines it does not: (file, function, the block's
#: first line) -> why. A block is a run of unexecuted lines within one function; tests/test_ccov.py holds
#: this list to gcov's (every block explained, no explanation without its block).
UNEXECUTED: dict[tuple[str, str, str], str] = {
    ("firmware_stub/src/hc_attitude.c", "q_add", "a->saturations++;"): "int64 overflow of a sum: the "
    "fixed-point values stay within 2^(W+5) (hc_attitude.c's bounds), far from 2^63; defensive, saturating "
    "instead of undefined behaviour",
    ("firmware_stub/src/hc_attitude.c", "q_mul", "a->saturations++;"): "int64 overflow of a product: as q_add",
    ("firmware_stub/src/hc_attitude.c", "q_shift", "return q_mul(a, v, (int64_t)1 << -s);"): "a shift by <= 0 "
    "bits: no call makes one (each product's fraction bits are fixed by the word length); defensive",
    ("firmware_stub/src/hc_attitude.c", "q_shift", "return (v < 0) ? -1 : 0;"): "a shift by more than 62 bits: "
    "as the one by <= 0",
    ("firmware_stub/src/hc_attitude.c", "q_from", "a->saturations++;"): "a double beyond 2^62 (or NaN) into "
    "fixed point: the entry and the increments are bounded before (ALIGN_ENTRY's ranges, the unit's plausible "
    "rate); defensive",
    ("firmware_stub/src/hc_attitude.c", "update_q", "a->saturations++;"): "an update's angle beyond the word: "
    "only a gap of more than the word holds, and gaps are spread over 256 updates first "
    "(HC_MAX_UPDATES_PER_SAMPLE); the increments' own clamp (the fixed32-beyond-increment cases) acts before",
    ("firmware_stub/src/hc_core.c", "finish_observation", "s->bias_state = HC_BIAS_STATE_NONE;"): "an "
    "observation that saw no increment while OBSERVING: ALIGN needs its minimum samples (MIN_ALIGN_SAMPLES) and a "
    "stop lasts whole samples, so the bench never makes one",
    (
        "firmware_stub/src/hc_core.c",
        "hc_ingest_counts",
        "bool hc_ingest_counts(hc_state_t *s, const uint16_t count_now[3], uint8_t seq)",
    ): "the studies' API (no frame, no time): the C tests",
    (
        "firmware_stub/src/hc_core.c",
        "hc_ingest_angles",
        "bool hc_ingest_angles(hc_state_t *s, const double dtheta_rad[3], uint32_t gap)",
    ): "the studies' API (angles, not counts): the C tests",
    (
        "firmware_stub/src/hc_core.c",
        "hc_run_angles",
        "size_t hc_run_angles(hc_state_t *s, size_t n, const double *dtheta_rad, double *mat_nb)",
    ): "the studies' API: bench perf, the C tests",
    (
        "firmware_stub/src/hc_core.c",
        "hc_run_counts",
        "size_t hc_run_counts(hc_state_t *s, size_t n, const "
        "uint16_t *counts, const uint8_t *seq, uint32_t *heading_bam,",
    ): "the studies' API: bench perf, the C tests",
    ("firmware_stub/src/hc_core.c", "hc_counter", "uint32_t hc_counter(const hc_state_t *s, uint8_t id)"): "the "
    "shell's accessor (hc_unit's status line): the C tests",
    ("firmware_stub/src/hc_core.c", "hc_counter_name", "const char *hc_counter_name(uint8_t id)"): "the shell's "
    "accessor: the C tests",
    ("firmware_stub/src/hc_core.c", "hc_note_rx_dropped", "void hc_note_rx_dropped(hc_state_t *s, uint32_t n)"): ""
    "told by the SocketCAN shell (SO_RXQ_OVFL): tests/test_hil_vcan.py::test_a_flood_is_counted_frame_for_frame",
    ("firmware_stub/src/hc_core.c", "hc_note_remote_frame", "void hc_note_remote_frame(hc_state_t *s)"): "told by "
    "a shell of a remote frame: tests/test_pil.py",
    ("firmware_stub/src/hc_core.c", "hc_note_link_error", "void hc_note_link_error(hc_state_t *s)"): "told by the "
    "SLCAN shell: tests/test_pil.py",
    ("firmware_stub/src/hc_frames.c", "emit", "hc_count(o->s, HC_CNT_TX_OVERFLOW);"): "a caller's reply array "
    "too small: no shell hands one; firmware_stub/test/test_hc_core.c test_periodic",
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
#: the same, from the campaign's transcripts (bench.unit.transcript): every call the reference core was given
_REPLAY_CHILD = (
    "import sys\n"
    "from pathlib import Path\n"
    "from bench.unit import core, transcript\n"
    "core.use(Path(sys.argv[1]))\n"
    "print(','.join(transcript.replay_all(Path(sys.argv[2]))))\n"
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


def start(camp: campaign_mod.Campaign, work: Path, transcripts: Path | None = None) -> subprocess.Popen[str]:
    """``camp`` against the core built with coverage, started in a process of its own (:func:`measure`
    waits for it). ``transcripts``: the campaign's calls to the reference core given to it instead of
    the campaign run again (``bench mutate``, which has just recorded them): the same calls, the same lines."""
    lib = build(work)
    child = [_CHILD, str(lib), str(camp.path), "1" if camp.quick else "0"]
    if transcripts is not None:
        child = [_REPLAY_CHILD, str(lib), str(transcripts)]
    return subprocess.Popen(
        [sys.executable, "-c", *child],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        cwd=ROOT,
        env=os.environ | {"GCOV_PREFIX_STRIP": "0"},
    )


def measure(
    camp: campaign_mod.Campaign, work: Path, started: subprocess.Popen[str] | None = None
) -> dict[str, FileCoverage]:
    """Run ``camp`` against the core built with coverage (or wait for the run :func:`start` began); each
    source file's lines and branches."""
    proc = started if started is not None else start(camp, work)
    try:
        stdout, stderr = proc.communicate(timeout=3600)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.communicate()
        raise BenchError("the campaign against the core with coverage took over an hour") from None
    if proc.returncode != 0:
        raise BenchError(f"the campaign against the core with coverage failed: {stderr.strip()[-300:]}")
    if stdout.strip():
        bad = stdout.strip()
        raise BenchError(f"{camp.path}: cases the core with coverage did not pass or answered otherwise: {bad}")
    out: dict[str, FileCoverage] = {}
    branches_from: dict[str, str] = {}  # a header's branches counted once, from the first unit that has it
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
                if branches_from.setdefault(rel, unit) == unit:
                    for b in line.get("branches", []):
                        fc.branches += 1
                        fc.branches_taken += int(b["count"] > 0)
    return out


def blocks(cov: dict[str, FileCoverage]) -> list[tuple[str, str, str, list[int]]]:
    """Each run of unexecuted lines within one function: (file, function, its first line's text, lines)."""
    out: list[tuple[str, str, str, list[int]]] = []
    for f, fc in sorted(cov.items()):
        src = (ROOT / f).read_text(encoding="utf-8").splitlines()
        run: list[int] = []
        for n in [*sorted(fc.lines), -1]:
            fn = function_of(src, n) if n > 0 else ""
            if run and (n < 0 or fc.lines[n] > 0 or fn != function_of(src, run[0])):
                out.append((f, function_of(src, run[0]), src[run[0] - 1].strip(), run))
                run = []
            if n > 0 and fc.lines[n] == 0:
                run.append(n)
    return out


def unexecuted(cov: dict[str, FileCoverage]) -> dict[tuple[str, int], str | None]:
    """(file, line) of every line gcov counts that the campaign never executed -> why (None: not explained)."""
    return {(f, n): UNEXECUTED.get((f, fn, first)) for f, fn, first, ns in blocks(cov) for n in ns}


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


def unexplained(cov: dict[str, FileCoverage]) -> tuple[list[str], list[tuple[str, str, str]]]:
    """Blocks of unexecuted lines :data:`UNEXECUTED` does not explain, and explanations without their block."""
    found = blocks(cov)
    missing = [f"{f}:{ns[0]} ({fn}): {first}" for f, fn, first, ns in found if (f, fn, first) not in UNEXECUTED]
    return missing, sorted(set(UNEXECUTED) - {(f, fn, first) for f, fn, first, _ in found})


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
    for f, fn, first, ns in blocks(cov):
        why = UNEXECUTED.get((f, fn, first), "**not explained**")
        lines.append(f"* `{f}` `{fn}` (lines {', '.join(map(str, ns))}): {why}")
    return "\n".join(lines)
