"""``bench mutate``: the share of the unit core's bugs a campaign catches (its mutation score).

Words, said once here:

* a **mutant** is the C core (``firmware_stub/src``) with one small change that universalmutator makes
  (its C rules: an operator or constant replaced, a condition negated, a statement deleted ...); its id is
  ``FILE:LINE:HASH`` (the hash of the changed line), stable across runs and tool versions that make it.
* from every mutant the tool makes, ``n`` are drawn: those whose SHA-256 of ``SEED:ID`` is smallest, so a
  mutant's draw depends on its own id alone (an edit elsewhere in the core, which adds or removes other
  mutants, leaves it drawn or not as it was): the score of a sample of mutants, each built as the
  in-process core (``HC_CORE_LIB``), the campaign then run against it in a process of its own (a
  mutant may crash or loop) until its first case does not pass. A case is first replayed: the mutant
  given every call the reference core was given in that case (its **transcript**, recorded in the
  reference run: bench.unit.transcript); one it answers call for call as the core did is passed with the
  core's frames (in-process the bench is a function of those answers alone), any other is run in full.
* **killed**: a case did not earn its expected verdict (which case and why is kept); **survived**: every
  case passed and the unit's frames differ from the core's; **timeout**: not done within ``TIMEOUT_FACTOR``
  x the reference core's time (+ 30 s); **not built**: the compiler refused it; **equivalent**, shown, never
  taken on trust: the mutant compiles to the core's own assembly (``same code``), or over every case of the
  campaign its unit emits the frames the core emits, byte for byte at the same times (``same frames``: the
  hash of each case's emitted frames, :attr:`bench.unit.direct.DirectBus.emitted`), or its frames differ and
  ``CAMPAIGN.equivalent.toml`` states why that is no bug together with the test that checks the reason
  (``[[mutant]] id``, ``why``, ``test``). An entry of that file is run like every mutant: where its frames
  differ and it names no test it is a survivor (``argued`` in the row says so).
* **unreached**: built, on a line the campaign never executes (gcov, bench.apps.ccov) in a block of lines
  ``ccov.UNEXECUTED`` says no frame reaches, with its reason: not run (nothing would run it), out of the
  score and counted beside it (``score_strict`` counts them survivors); a mutant on any other line the
  campaign never executes is a survivor, not run either.
* score = killed / (mutants - equivalent - not built - unreached), per seed: ``--seeds 2,3,4`` draws each seed's
  ``n`` (a mutant drawn by two seeds is checked once) and scores each draw, and their mean.
"""

from __future__ import annotations

import difflib
import hashlib
import json
import os
import re
import select
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from bench.apps import campaign as campaign_mod
from bench.apps import ccov
from bench.errors import BenchError
from bench.model import files, inputs
from bench.paths import BUILD, ROOT
from bench.unit import core, transcript
from bench.unit.direct import Loop, in_process

FW = ROOT / "firmware_stub"
SRC = FW / "src"
#: What is mutated: the core's logic (its other headers declare; the generated codec is cantools').
SOURCES = tuple(
    SRC / f for f in ("hc_core.c", "hc_frames.c", "hc_attitude.c", "hc_att_real.inc", "hc_wrap.h", "hc_state.h")
)
UNITS = ("hc_core.c", "hc_frames.c", "hc_attitude.c")  # the translation units
INCLUDED_BY = {"hc_att_real.inc": ("hc_attitude.c",), "hc_wrap.h": UNITS, "hc_state.h": UNITS}
#: Lines never mutated (universalmutator's --ignore): compile-time checks, whose mutants are either refused
#: by the compiler or the same object code (equivalent by construction).
IGNORE = ROOT / "campaigns" / "mutation.ignore"
#: The project's warnings (the Makefile's WARN, written by make) with -Werror, at the project's -O2 (where
#: GCC's array-bounds warnings work): what they refuse is never built by the project either. UBSan aborts
#: at undefined behaviour (an index out of its array, an overflow), as in the C tests; a stack protector
#: at a write past a local array.
CFLAGS_FILE = BUILD / "core_cflags.txt"
SANITIZE = ("-O2", "-fPIC", "-fsanitize=undefined", "-fno-sanitize-recover=all", "-fstack-protector-all")
#: A survivor is built again with its mutated units under AddressSanitizer too and given every case's
#: transcript (bench.apps.mutate.check_asan).
ASAN = ("-fsanitize=address", "-fno-omit-frame-pointer")
ASAN_EXIT = 86
TIMEOUT_FACTOR = 5.0


@dataclass(frozen=True)
class Mutant:
    id: str
    file: str  # relative to the repository
    line: int
    original: str
    mutated: str
    operator: str  # what changed, in words: "'<' -> '<='", "statement deleted"


def _tool() -> Path:
    exe = Path(sys.executable).parent / "mutate"
    if not exe.is_file():
        raise BenchError(f"{exe}: universalmutator's mutate is not installed (make installs .venv from pyproject)")
    return exe


def operator(original: str, mutated: str) -> str:
    """The change in words: the tokens replaced, or a statement commented out."""
    a, b = original.strip(), mutated.strip()
    if b.startswith("/*") and b.endswith("*/"):
        return "statement deleted"
    sm = difflib.SequenceMatcher(None, a, b)
    for tag, i1, i2, j1, j2 in sm.get_opcodes():
        if tag != "equal":
            return f"{a[i1:i2].strip() or '(nothing)'!r} -> {b[j1:j2].strip() or '(nothing)'!r}"
    return "no change"


def generate(work: Path) -> list[Mutant]:
    """Every mutant universalmutator makes of SOURCES, by id (duplicates of one change made once)."""
    out: dict[str, Mutant] = {}
    for src in SOURCES:
        d = work / "generated" / src.name
        shutil.rmtree(d, ignore_errors=True)
        d.mkdir(parents=True)
        cmd = [str(_tool()), str(src), "c", "--noCheck", "--mutantDir", str(d), "--ignore", str(IGNORE)]
        subprocess.run(cmd, cwd=d, check=True, capture_output=True, timeout=600)
        base = src.read_text(encoding="utf-8").splitlines()
        for f in sorted(d.glob("*.mutant.*")):
            lines = f.read_text(encoding="utf-8", errors="replace").splitlines()
            if len(lines) != len(base):
                continue  # a change across lines: not one of the line rules
            diff = [i for i, (x, y) in enumerate(zip(base, lines, strict=True)) if x != y]
            if len(diff) != 1:
                continue
            i = diff[0]
            rel = str(src.relative_to(ROOT))
            mid = f"{rel}:{i + 1}:{hashlib.sha1(lines[i].encode()).hexdigest()[:8]}"
            out.setdefault(mid, Mutant(mid, rel, i + 1, base[i], lines[i], operator(base[i], lines[i])))
    return [out[k] for k in sorted(out)]


def draw(mutants: list[Mutant], n: int, seed: int) -> list[Mutant]:
    """The ``n`` mutants of smallest SHA-256(``SEED:ID``), in id order."""
    if n >= len(mutants):
        return list(mutants)
    ranked = sorted(mutants, key=lambda m: hashlib.sha256(f"{seed}:{m.id}".encode()).digest())
    return sorted(ranked[:n], key=lambda m: m.id)


def objects(work: Path) -> dict[str, Path]:
    """The reference core's translation units compiled once, as each mutant's unchanged parts (and their
    assembly, which a mutant's is compared with)."""
    d = work / "reference"
    d.mkdir(parents=True, exist_ok=True)
    out = {}
    for unit in UNITS:
        o = d / (unit + ".o")
        _cc(["-c", "-o", str(o), str(SRC / unit)], SRC)
        out[unit] = o
        (d / (unit + ".s")).write_text(assembly(SRC, unit), encoding="utf-8")
    return out


#: What an assembly listing says of where it came from, not of the program: the source file's name, the compiler.
_NOT_PROGRAM = re.compile(r"^\s*\.(file|ident)\b.*$", re.MULTILINE)


def assembly(src_dir: Path, unit: str) -> str:
    """The translation unit ``unit`` of ``src_dir`` as the assembly the project's flags make of it (-O2, no
    sanitizer, no debug information), less what names its file: two sources with the same listing are one
    program."""
    cc = os.environ.get("CC", "cc")
    inc = [f"-I{src_dir}", f"-I{FW / 'include'}", f"-I{SRC}", f"-I{BUILD / 'gen'}"]
    r = subprocess.run(
        [cc, *_cflags(), "-O2", "-fPIC", "-g0", "-S", "-o", "-", *inc, unit],
        cwd=src_dir,
        check=True,
        capture_output=True,
        text=True,
        timeout=300,
    )
    return _NOT_PROGRAM.sub("", r.stdout)


def same_code(m: Mutant, d: Path, work: Path) -> bool:
    """Whether every unit the mutant's file goes into compiles to the reference's assembly (False where the
    compiler refuses it)."""
    name = Path(m.file).name
    ref = work / "reference"
    try:
        return all(
            assembly(d, unit) == (ref / (unit + ".s")).read_text(encoding="utf-8")
            for unit in INCLUDED_BY.get(name, (name,))
        )
    except subprocess.CalledProcessError:
        return False


def _cflags() -> list[str]:
    try:
        return CFLAGS_FILE.read_text().split()
    except OSError:
        raise BenchError(f"{CFLAGS_FILE}: missing (make builds it with the core)") from None


def _cc(args: list[str], src_dir: Path) -> None:
    cc = os.environ.get("CC", "cc")
    subprocess.run(
        [cc, *_cflags(), *SANITIZE, f"-I{src_dir}", f"-I{FW / 'include'}", f"-I{SRC}", f"-I{BUILD / 'gen'}", *args],
        check=True,
        capture_output=True,
        timeout=300,
    )


def tree(m: Mutant, work: Path, tag: str = "") -> Path:
    """The core's source folder with the mutant's line (a quoted #include looks beside its includer first)."""
    d = work / "m" / (hashlib.sha1(m.id.encode()).hexdigest()[:12] + tag)
    d.mkdir(parents=True, exist_ok=True)
    for f in SRC.iterdir():
        if f.is_file():
            shutil.copy2(f, d / f.name)
    lines = (ROOT / m.file).read_text(encoding="utf-8").splitlines()
    lines[m.line - 1] = m.mutated
    (d / Path(m.file).name).write_text("\n".join(lines) + "\n", encoding="utf-8")
    return d


def build(m: Mutant, work: Path, ref: dict[str, Path], extra: tuple[str, ...] = ()) -> Path | None:
    """The mutant as a shared library (the in-process core), its mutated units with ``extra`` flags too;
    None: the compiler refused it."""
    d = tree(m, work, "-asan" if extra else "")
    name = Path(m.file).name
    objs = dict(ref)
    try:
        for unit in INCLUDED_BY.get(name, (name,)):
            o = d / (unit + ".o")
            _cc([*extra, "-c", "-o", str(o), str(d / unit)], d)
            objs[unit] = o
        lib = d / "libhc_core.so"
        _cc([*extra, "-shared", "-o", str(lib), *map(str, objs.values()), str(BUILD / "hc_can.o"), "-lm"], d)
    except subprocess.CalledProcessError:
        return None
    return lib


def check(
    camp: campaign_mod.Campaign,
    lib: Path | None,
    timeout_s: float,
    *,
    record: Path | None = None,
    transcripts: Path | None = None,
) -> dict[str, Any]:
    """The campaign against the core ``lib`` (None: the reference) in a child of this process (forked: the
    bench's imports are not paid again), until its first case that does not pass (``record``,
    ``transcripts``: :func:`first_not_passed`'s). A child that crashes (a mutant's segfault, the bench's
    exception) has killed the mutant; one past ``timeout_s`` is killed."""
    t0 = time.perf_counter()
    r, w = os.pipe()
    pid = os.fork()
    if pid == 0:  # the child: the verdict as one JSON document on the pipe, then out without cleanup
        os.close(r)
        code = 0
        try:
            if lib is not None:
                core.use(lib)
            data = json.dumps(first_not_passed(camp, record=record, transcripts=transcripts))
        except BaseException as exc:  # everything: the parent reads the child's end as the mutant's doing
            data, code = json.dumps({"case": "(the run crashed)", "why": f"{type(exc).__name__}: {exc}"[:300]}), 0
        os.write(w, data.encode())
        os._exit(code)
    os.close(w)
    try:
        ready, _, _ = select.select([r], [], [], timeout_s)
        if not ready:
            os.kill(pid, signal.SIGKILL)
            return {"status": "timeout", "wall_s": time.perf_counter() - t0}
        with os.fdopen(r, "rb", closefd=False) as f:
            text = f.read().decode()
    finally:
        os.close(r)
        _, status = os.waitpid(pid, 0)
    wall = time.perf_counter() - t0
    if not text:  # it died before it could say (a signal: the mutant's crash)
        return {"status": "killed", "killed_by": "(the core crashed)", "why": f"wait status {status}", "wall_s": wall}
    res = json.loads(text)
    if res["case"] is None:
        return {"status": "survived", "wall_s": wall, "digests": res["digests"]}
    return {"status": "killed", "killed_by": res["case"], "why": res["why"], "wall_s": wall}


def asan_runtime() -> str | None:
    """The compiler's AddressSanitizer runtime (to preload), or None where it has none."""
    cc = os.environ.get("CC", "cc")
    try:
        out = subprocess.run([cc, "-print-file-name=libasan.so"], capture_output=True, text=True, timeout=30).stdout
    except (OSError, subprocess.SubprocessError):
        return None
    path = out.strip()
    return path if os.path.isabs(path) and Path(path).exists() else None


_ASAN_CHILD = (
    "import sys\n"
    "from pathlib import Path\n"
    "from bench.unit import core, transcript\n"
    "core.use(Path(sys.argv[1]))\n"
    "print(','.join(transcript.replay_all(Path(sys.argv[2]))))\n"
)


def check_asan(lib: Path, transcripts: Path, timeout_s: float) -> dict[str, Any]:
    """A survivor again with its mutated units under AddressSanitizer: in a new Python process with ASan's
    runtime preloaded (a fork of this one has none), every case's transcript given to it in full (each
    call the reference core was given in the campaign; bench.unit.transcript). An out-of-bounds access
    that changes nothing the campaign sees is still the mutant's bug, as the fuzz targets' ASan would
    have it."""
    t0 = time.perf_counter()
    runtime = asan_runtime()
    if runtime is None:
        return {"status": "survived", "wall_s": 0.0}
    env = os.environ | {"LD_PRELOAD": runtime, "ASAN_OPTIONS": f"detect_leaks=0:exitcode={ASAN_EXIT}"}
    args = [sys.executable, "-c", _ASAN_CHILD, str(lib), str(transcripts)]
    try:
        r = subprocess.run(args, capture_output=True, text=True, timeout=timeout_s + 60.0, env=env, cwd=ROOT)
    except subprocess.TimeoutExpired:
        return {"status": "timeout", "wall_s": time.perf_counter() - t0}
    wall = time.perf_counter() - t0
    report = next((line for line in r.stderr.splitlines() if "ERROR: AddressSanitizer" in line), "")
    if r.returncode == ASAN_EXIT or report:
        return {"status": "killed", "killed_by": "(AddressSanitizer)", "why": report.strip()[:300], "wall_s": wall}
    if r.returncode != 0:
        why = (r.stderr.strip().splitlines() or ["no output"])[-1][:300]
        return {"status": "killed", "killed_by": "(the core crashed)", "why": why, "wall_s": wall}
    return {"status": "survived", "wall_s": wall}


def _cost(camp: campaign_mod.Campaign, case: campaign_mod.Case) -> float:
    """A case's cost in frames: its samples and the unit's status frames (about 40 per simulated second)."""
    scn = campaign_mod.scenario_of(camp, case)[0]
    return scn.n_samples + 40.0 * scn.n_samples * scn.sample_period_s


def first_not_passed(
    camp: campaign_mod.Campaign, *, record: Path | None = None, transcripts: Path | None = None
) -> dict[str, Any]:
    """The cheapest cases first (most mutants die in the first few), until one does not pass; with every case
    passed, the hash of each one's emitted frames (``digests``: case id -> hex). ``record``: each case's
    transcript written there (the reference core's run); ``transcripts``: a case whose transcript the core
    now loaded answers call for call as recorded has the recorded run's frames and verdict
    (bench.unit.transcript), and only the others are run."""
    digests: dict[str, str] = {}
    for case in sorted(camp.cases, key=lambda c: _cost(camp, c)):
        if transcripts is not None:
            given = _transcript(transcripts, case.id)
            if transcript.replay(given) is None:
                digests[case.id] = given.emitted
                continue
        h = hashlib.blake2b(digest_size=16)
        tr = transcript.Transcript() if record is not None else None

        @contextmanager
        def tapped(h: Any = h, tr: transcript.Transcript | None = tr) -> Iterator[Loop]:
            with in_process(h, tr) as loop:
                yield loop

        r = campaign_mod.run_case(camp, case, None, loop=tapped)
        if r.outcome != "passed":
            return {"case": r.id, "why": r.message[:300]}
        digests[case.id] = h.hexdigest()
        if record is not None and tr is not None:
            tr.emitted = digests[case.id]
            record.mkdir(parents=True, exist_ok=True)
            tr.save(transcript.path_for(record, case.id))
    return {"case": None, "why": "", "digests": digests}


_loaded: dict[Path, transcript.Transcript] = {}


def _transcript(folder: Path, case_id: str) -> transcript.Transcript:
    """A case's transcript, read once per process (a worker's forks share what it read)."""
    path = transcript.path_for(folder, case_id)
    if path not in _loaded:
        _loaded[path] = transcript.load(path)
    return _loaded[path]


def preload(camp: campaign_mod.Campaign, folder: Path) -> None:
    """Every case's transcript read into this process before it forks a mutant's check."""
    for case in camp.cases:
        _transcript(folder, case.id)


def differs(digests: dict[str, str], reference: dict[str, str]) -> str | None:
    """The first case (in the reference's order) whose emitted frames differ from the core's; None: none."""
    return next((case for case, h in reference.items() if digests.get(case) != h), None)


def equivalents_path(camp: campaign_mod.Campaign) -> Path:
    return camp.path.with_suffix(".equivalent.toml")


def equivalents(path: Path) -> dict[str, inputs.Mutant]:
    """The mutants argued equivalent (an :class:`~bench.model.inputs.EquivalentFile`), by id. No file: none."""
    if not path.exists():
        return {}
    doc = files.validate(inputs.EquivalentFile, files.read_toml(path, "a list of equivalent mutants"), str(path))
    return {m.id: m for m in doc.mutant}


def _evaluate(
    camp: campaign_mod.Campaign,
    m: Mutant,
    work: Path,
    ref: dict[str, Path],
    timeout_s: float,
    reference: dict[str, str] | None = None,
    argued: inputs.Mutant | None = None,
    unexecuted: dict[tuple[str, int], str | None] | None = None,
    transcripts: Path | None = None,
) -> dict[str, Any]:
    """One mutant's row: its status and why. ``reference``: the core's digests per case (None: frames not
    compared); ``argued``: its entry in the equivalence file; ``unexecuted``: the lines the campaign never
    executes (bench.apps.ccov), where a mutant that builds survives unrun: nothing the campaign does runs it."""
    t0 = time.perf_counter()
    row: dict[str, Any] = asdict(m) | ({"argued": argued.why} if argued is not None else {})
    d = tree(m, work, "-s")
    same = same_code(m, d, work)
    shutil.rmtree(d, ignore_errors=True)
    if same:
        why = "same code: it compiles to the core's own assembly"
        return row | {"status": "equivalent", "shown": "code", "why": why, "wall_s": time.perf_counter() - t0}
    lib = build(m, work, ref)
    if lib is None:
        return row | {"status": "not_built", "wall_s": time.perf_counter() - t0}
    if unexecuted is not None and (m.file, m.line) in unexecuted:
        shutil.rmtree(lib.parent, ignore_errors=True)
        reason = unexecuted[(m.file, m.line)]
        status = {"status": "unreached", "why": reason} if reason else {"status": "survived"}
        return row | status | {"unexecuted": True, "wall_s": time.perf_counter() - t0}
    if transcripts is not None:
        preload(camp, transcripts)
    res = check(camp, lib, timeout_s, transcripts=transcripts)
    shutil.rmtree(lib.parent, ignore_errors=True)
    digests = res.pop("digests", {})
    if res["status"] == "survived":  # and again with ASan: a memory error the campaign cannot see
        lib = build(m, work, ref, ASAN)
        if lib is not None and transcripts is not None:
            res = check_asan(lib, transcripts, timeout_s)
            shutil.rmtree(lib.parent, ignore_errors=True)
    if res["status"] == "survived" and reference is not None:
        case = differs(digests, reference)
        if case is None:
            why = f"same frames: byte-identical to the core's, at the same times, in all {len(reference)} cases"
            res = res | {"status": "equivalent", "shown": "frames", "why": why}
        elif argued is not None and argued.test:
            res = res | {"status": "equivalent", "shown": "argued", "why": f"{argued.why} (checked by {argued.test})"}
        else:
            res = res | {"differs_at": case}
    return row | res | {"wall_s": time.perf_counter() - t0}


def run(
    camp: campaign_mod.Campaign,
    *,
    n_mutants: int,
    seeds: tuple[int, ...],
    workers: int,
    work: Path,
    equivalent_file: Path,
    only: frozenset[str] = frozenset(),
    on_done: Callable[[int, int, dict[str, Any]], None] | None = None,
) -> dict[str, Any]:
    """Draw ``n_mutants`` for each seed, build and check each drawn mutant once (on Dask with ``workers`` > 1);
    the score of each seed's draw, their mean, and every row. ``only``: of the drawn mutants, just these ids
    (a previous run's survivors, checked again)."""
    t0 = time.perf_counter()
    argued = equivalents(equivalent_file)  # a bad list is refused before anything is made
    work.mkdir(parents=True, exist_ok=True)
    every = generate(work)
    draws = {seed: draw(every, n_mutants, seed) for seed in seeds}
    chosen = sorted({m.id: m for d in draws.values() for m in d}.values(), key=lambda m: m.id)
    if only:
        unknown = sorted(only - {m.id for m in chosen})
        if unknown:
            raise BenchError(f"--id {unknown[0]}: not among the {len(chosen)} mutants drawn with seeds {seeds}")
        chosen = [m for m in chosen if m.id in only]
    ref = objects(work)
    transcripts = work / "transcripts"  # every call the campaign makes to the core, case by case
    shutil.rmtree(transcripts, ignore_errors=True)
    base = check(camp, None, 3600.0, record=transcripts)
    if base["status"] != "survived":
        why = base.get("why", base)
        raise BenchError(f"{camp.path}: the reference core does not pass the campaign ({why})")
    gcov = ccov.start(camp, work / "gcov", transcripts)  # the lines those calls execute
    try:
        lines = ccov.measure(camp, work / "gcov", gcov)
    finally:
        if gcov.poll() is None:
            gcov.kill()
            gcov.communicate()
    reference: dict[str, str] = base["digests"]
    never = ccov.unexecuted(lines)
    timeout_s = TIMEOUT_FACTOR * base["wall_s"] + 30.0
    rows: list[dict[str, Any]] = []
    args = [(m, argued.get(m.id)) for m in chosen]
    if workers > 1 and len(args) > 1:
        from dask.distributed import as_completed

        from bench.apps.sweep import connect

        client = connect(None, workers, None)
        try:
            futs = [
                client.submit(_evaluate, camp, m, work, ref, timeout_s, reference, a, never, transcripts, pure=False)
                for m, a in args
            ]
            for fut in as_completed(futs):  # type: ignore[no-untyped-call]
                rows.append(fut.result())
                if on_done is not None:
                    on_done(len(rows), len(chosen), rows[-1])
        finally:
            client.close()
            client.cluster.close()
    else:
        for m, a in args:
            rows.append(_evaluate(camp, m, work, ref, timeout_s, reference, a, never, transcripts))
            if on_done is not None:
                on_done(len(rows), len(chosen), rows[-1])
    by_id = {r["id"]: r for r in rows}
    per_seed = [
        summary(camp, [by_id[m.id] for m in d if m.id in by_id], len(every), seed, base["wall_s"], 0.0, workers)
        for seed, d in draws.items()
    ]
    result = summary(camp, rows, len(every), seeds[0], base["wall_s"], time.perf_counter() - t0, workers)
    scores = [s["score"] for s in per_seed]
    return result | {
        "seeds": list(seeds),
        "per_seed": [{k: v for k, v in s.items() if k not in ("rows", "wall_s")} for s in per_seed],
        "mean_score": sum(scores) / len(scores),
        "min_score": min(scores),
        "reference_cases": len(reference),
        "c_coverage": ccov.to_json(lines),
    }


def summary(
    camp: campaign_mod.Campaign,
    rows: list[dict[str, Any]],
    made: int,
    seed: int,
    ref_s: float,
    wall_s: float,
    workers: int,
) -> dict[str, Any]:
    rows = sorted(rows, key=lambda r: str(r["id"]))
    count = {
        s: sum(r["status"] == s for r in rows)
        for s in ("killed", "survived", "timeout", "not_built", "equivalent", "unreached")
    }
    shown = {k: sum(r.get("shown") == k for r in rows) for k in ("code", "frames", "argued")}
    judged = len(rows) - count["equivalent"] - count["not_built"] - count["unreached"]
    killers: dict[str, int] = {}
    for r in rows:
        if r["status"] == "killed":
            killers[r["killed_by"]] = killers.get(r["killed_by"], 0) + 1
    return {
        "campaign": camp.name,
        "quick": camp.quick,
        "tool": "universalmutator " + _version("universalmutator"),
        "made": made,
        "seed": seed,
        "mutants": len(rows),
        **count,
        "equivalent_shown": shown,
        "argued_but_differ": sorted(r["id"] for r in rows if r["status"] == "survived" and "argued" in r),
        "score": count["killed"] / judged if judged else float("nan"),
        # the unreached counted as survivors
        "score_strict": count["killed"] / (judged + count["unreached"]) if judged else float("nan"),
        "reference_s": ref_s,
        "wall_s": wall_s,
        "workers": workers,
        "killed_by_case": dict(sorted(killers.items(), key=lambda kv: -kv[1])),
        "survivors": [
            {k: r[k] for k in ("id", "file", "line", "operator", "original", "mutated")}
            | {k: r[k] for k in ("differs_at", "argued", "unexecuted") if k in r}
            for r in rows
            if r["status"] == "survived"
        ],
        "rows": rows,
    }


def _version(name: str) -> str:
    import importlib.metadata

    try:
        return importlib.metadata.version(name)
    except importlib.metadata.PackageNotFoundError:
        return "?"


def _line(r: dict[str, Any]) -> str:
    e = r["equivalent_shown"]
    return (
        f"mutation score {r['score']:.3f}: {r['killed']} killed of {r['mutants']} mutants "
        f"({r['survived']} survived, {r['timeout']} timed out, {r['not_built']} not built, "
        f"{r['equivalent']} equivalent: {e['code']} same code, {e['frames']} same frames, {e['argued']} argued "
        f"with a test; {r['unreached']} on lines no frame reaches: {r['score_strict']:.3f} counting them survivors)"
    )


def text(result: dict[str, Any]) -> str:
    r = result
    lines = [f"seed {s['seed']}: {_line(s)}" for s in r["per_seed"]]
    if len(r["per_seed"]) > 1:
        lines.append(f"mean score {r['mean_score']:.3f}, lowest {r['min_score']:.3f}; all draws: {_line(r)}")
    lines.append(
        f"drawn from {r['made']} ({r['tool']}), campaign {r['campaign']}{' (quick)' if r['quick'] else ''}, "
        f"{r['mutants']} mutants in {r['wall_s']:.0f} s on {r['workers']} workers (the reference core's "
        f"campaign: {r['reference_s']:.1f} s)"
    )
    cov = r.get("c_coverage", {})
    if cov:
        n, e = sum(f["lines"] for f in cov.values()), sum(f["executed"] for f in cov.values())
        b, t = sum(f["branches"] for f in cov.values()), sum(f["branches_taken"] for f in cov.values())
        lines.append(
            f"the campaign executes {e} of the core's {n} lines ({100.0 * e / n:.1f} %), {t} of {b} branches "
            f"({100.0 * t / max(b, 1):.1f} %): a mutant on a line it never executes survives unrun"
        )
    for s in r["survivors"]:
        said = f"  (argued equivalent; its frames differ from case {s.get('differs_at')})" if "argued" in s else ""
        said += "  (a line the campaign never executes)" if s.get("unexecuted") else ""
        lines.append(f"  survived {s['id']}  {s['operator']}{said}")
    return "\n".join(lines)
