"""``bench campaign CAMPAIGN.toml``: a list of scenarios run against one unit, each judged, with evidence.

Words, said once here:

* a **case** is one ``[[case]]`` of the campaign file: a scenario (``FILE.toml`` or ``FILE.toml:VARIANT``,
  relative to the campaign file); ``set``, tables over it (as a variant's); ``unset``, dotted keys of it
  taken out; ``faults`` (``KIND@AT_S[xCOUNT]`` as ``--fault``); ``limits`` and ``requirements`` (as the
  scenario's ``[limits]`` and ``[limits.requirements]``); and ``expect``, the verdict a correct unit earns
  (``pass``, or ``fail`` where the case makes the unit fail on purpose: a restart, a rate beyond its
  fixed-point words), with ``expect_failures``: what each of its failures must say (one text each, all
  found: a unit that fails otherwise, or not on one of them, fails the case).
  ``quick``, tables over all that in ``--quick`` (a shorter mission, say), or ``false``: not in ``--quick``.
* a case **passes** when its run's verdict is the one expected; a verdict of FAIL where PASS was expected is
  a **failure**, ERROR an **error**, INCONCLUSIVE **skipped** (the bench could not hold a condition: no
  verdict about the unit), in JUnit's words (:mod:`bench.output.evidence`).
* a campaign is the list in file order; in-process its cases run on Dask (one process per core), over a
  bus one after another on that bus.
"""

from __future__ import annotations

import hashlib
import re
import shlex
import time
import warnings
from collections.abc import Callable, Iterator
from contextlib import AbstractContextManager
from dataclasses import dataclass, field
from datetime import datetime
from pathlib import Path
from typing import Any

from bench.apps import replay as replay_mod
from bench.apps import session
from bench.errors import BenchError, ScenarioError
from bench.judge import coverage
from bench.judge.verdict import Outcome
from bench.model import faults as faults_mod
from bench.model import files, inputs
from bench.model import scenario as scenario_mod
from bench.model.scenario import Scenario
from bench.paths import ROOT
from bench.stimulus import emulator
from bench.unit.direct import Loop, in_process

SERIES_POINTS = 600  # each case's error plot: at most this many points (min and max of each bin kept)


@dataclass(frozen=True)
class Case:
    id: str
    scenario: str  # as written (FILE.toml or FILE.toml:VARIANT), relative to the campaign file
    description: str
    overrides: dict[str, Any]
    unset: tuple[str, ...]  # dotted keys of the scenario taken out (after ``set``)
    faults: tuple[str, ...]
    limits: dict[str, float]
    requirements: dict[str, str]
    expect: str
    expect_failures: tuple[str, ...]
    source: str  # "CAMPAIGN.toml case ID": where the messages point


@dataclass(frozen=True)
class Campaign:
    name: str
    path: Path
    description: str
    cases: tuple[Case, ...]
    quick: bool
    total: int = 0  # cases in the file (a --quick run may leave some out; --case picks some)
    only: tuple[str, ...] = ()  # the --case ids asked for (empty: all)


def _case(c: inputs.Case, path: Path, quick: bool) -> Case | None:
    where = f"{path} case {c.id}"
    limits = c.limits.model_dump(exclude_none=True)
    reqs = c.requirements.model_dump(exclude_none=True)
    # the case's limits as the scenario's own [limits], its set over them, and in --quick its quick over all
    overrides = scenario_mod.merge({"limits": {**limits, "requirements": reqs}}, c.set)
    if quick:
        if c.quick is False:
            return None
        overrides = scenario_mod.merge(overrides, c.quick if isinstance(c.quick, dict) else {})
    return Case(
        c.id,
        c.scenario,
        c.description,
        overrides,
        tuple(c.unset),
        tuple(c.faults),
        {k: float(v) for k, v in limits.items()},
        dict(reqs),
        c.expect,
        tuple(c.expect_failures),
        where,
    )


def load(path: str | Path, *, quick: bool = False, only: tuple[str, ...] = ()) -> Campaign:
    """Read a campaign file (an :class:`~bench.model.inputs.CampaignFile`) and check every case's scenario
    (loaded, faults parsed) before anything runs."""
    p = Path(path)
    data = files.read_toml(p, "a campaign file (TOML)")
    raw = data.get("case")
    if not raw:
        raise ScenarioError(f"{p}: expected at least one [[case]]")
    for i, r in enumerate(raw if isinstance(raw, list) else []):  # each case's errors name the case
        cid = r.get("id") if isinstance(r, dict) else None
        named = isinstance(cid, str) and re.fullmatch(files.Named.PATTERN, cid) and len(cid) <= 64
        files.validate(inputs.Case, r, f"{p} case {cid if named else i + 1}")
    doc = files.validate(inputs.CampaignFile, data, str(p))
    seen: set[str] = set()
    for c in doc.case:
        if c.id in seen:
            raise ScenarioError(f"{p} case {c.id}: a second case of this id")
        seen.add(c.id)
    missing = [o for o in only if o not in seen]
    if missing:
        raise ScenarioError(
            files.bounded(f"{p}: --case {files.quoted(missing[0])}: no such case (it has: {', '.join(sorted(seen))})")
        )
    cases = [x for c in doc.case if (x := _case(c, p, quick)) is not None and (not only or x.id in only)]
    camp = Campaign(doc.name or p.stem, p, doc.description, tuple(cases), quick, len(doc.case), tuple(only))
    for case in camp.cases:
        scenario_of(camp, case)
    return camp


def scenario_of(camp: Campaign, case: Case) -> tuple[Scenario, faults_mod.FaultPlan | None]:
    """The case's scenario with its overrides and limits, and its fault plan (None: the scenario's)."""
    try:  # FILE.toml:VARIANT as scenario.load reads it, relative to the campaign file
        scn = scenario_mod.load(
            camp.path.parent / case.scenario, None, case.overrides, by=case.source, unset=case.unset
        )
    except ScenarioError as exc:
        if case.source in str(exc):
            raise
        raise ScenarioError(f"{case.source}: {exc}") from None
    plan = None
    if case.faults:
        try:
            plan = faults_mod.parse_cli(list(case.faults), 0.0)
        except BenchError as exc:
            raise ScenarioError(f"{case.source}: faults: {exc}") from None
        scenario_mod.check_faults(scn, plan, f"{case.source}: faults")
    return scn, plan


@dataclass
class Result:
    """One case's run as the campaign's reports need it (plain data: it crosses Dask's process boundary)."""

    id: str
    scenario: str
    description: str
    expect: str
    verdict: str  # verdict.Outcome's value
    outcome: str  # "passed" | "failure" | "error" | "skipped": the verdict against the expectation
    message: str  # why, where it is not "passed"
    wall_s: float
    summary: dict[str, Any] = field(default_factory=dict)  # the run's summary JSON
    series: dict[str, list[float]] = field(default_factory=dict)  # t_s, heading and tilt errors (bins' extremes)
    files: dict[str, str] = field(default_factory=dict)  # label -> path relative to the campaign's OUT
    command: str = ""  # the command that runs the case again
    replay: str = ""  # the command that replays its trace (none without a trace)
    marks: dict[str, Any] = field(default_factory=dict)  # its plot's: navigate_s, stops_s, faults_s (scenario time)
    started_s: float = 0.0  # epoch


def judged(case: Case, verdict: str, summary: dict[str, Any]) -> tuple[str, str]:
    """The case's JUnit outcome and message from the run's verdict and what was expected of it."""
    expect = case.expect
    why = "; ".join(summary.get("errors", []) + summary.get("failures", []) + summary.get("inconclusive", []))
    if verdict == Outcome.ERROR.value:
        return "error", why or "ERROR"
    if verdict == Outcome.INCONCLUSIVE.value:
        return "skipped", "INCONCLUSIVE: " + (why or "the bench could not hold a condition")
    if verdict == expect == Outcome.FAIL.value:
        failures = summary.get("failures", [])
        unexplained = [f for f in failures if not any(x in f for x in case.expect_failures)]
        unseen = [x for x in case.expect_failures if not any(x in f for f in failures)]
        if unexplained or unseen:
            return "failure", f"failed otherwise than expected: {'; '.join(unexplained)}" + (
                f"; not on: {'; '.join(unseen)}" if unseen else ""
            )
        return "passed", ""
    if verdict == expect:
        return "passed", ""
    if expect == Outcome.PASS.value:
        return "failure", why or "FAIL"
    return "failure", f"expected FAIL (the case injects what the unit must report), got {verdict.upper()}"


def _series(stem: Path) -> dict[str, list[float]]:
    """The run's heading and tilt errors for a plot: per bin of samples its min and max (no spike lost)."""
    import numpy as np

    try:
        d = np.load(stem.with_suffix(".npz"))
    except OSError:
        return {}
    t, he, te = d["t_s"], d["heading_error_deg"], d["tilt_error_deg"]
    n = t.shape[0]
    bins = max(1, -(-n // (SERIES_POINTS // 2)))
    m = n - n % bins
    if m == 0:
        return {}

    def ext(a: Any) -> list[float]:
        b = a[:m].reshape(-1, bins)
        with warnings.catch_warnings():  # a bin with no reply (a gap, an abort) is NaN: left out of the plot
            warnings.simplefilter("ignore", RuntimeWarning)
            lo, hi = np.nanmin(b, axis=1), np.nanmax(b, axis=1)
        return [float(x) for x in np.column_stack((lo, hi)).ravel()]

    tb = t[:m].reshape(-1, bins)
    return {
        "t_s": [float(x) for x in np.column_stack((tb[:, 0], tb[:, -1])).ravel()],
        "heading_error_deg": ext(he),
        "tilt_error_deg": ext(te),
    }


def run_case(
    camp: Campaign,
    case: Case,
    out: Path | None,
    loop: Callable[[], AbstractContextManager[Loop]] = in_process,
    opts: dict[str, Any] | None = None,
) -> Result:
    """Run one case against the unit ``loop`` opens (default: the C core in-process); ``out`` None: no files
    (a mutant's run). ``opts``: session.Options fields (interface, channel, pacing ...)."""
    scn, plan = scenario_of(camp, case)
    # no dot in a stem: the run's files are STEM.json, STEM.log ... (Path.with_suffix)
    stem = out / "cases" / case.id.replace(".", "_") if out is not None else None
    if stem is not None:
        stem.parent.mkdir(parents=True, exist_ok=True)
    given = dict(opts or {})
    trace = bool(given.pop("trace", True)) and stem is not None
    # a run without files is a mutant's: its verdict counts, a diagnosis would only cost its time
    o = session.Options(
        stem=stem, rrd=False, trace=trace, samples=stem is not None, diagnose=stem is not None, plots=False, **given
    )
    if o.interface == "":
        o.interface, o.channel = "in-process", "in-process"
    manifest = case_manifest(camp, case, scn, plan, o.pacing)
    t0, started_s = time.perf_counter(), time.time()
    stim = emulator.stimulus(scn, increments=False)
    with loop() as (bus, clock, restart, alive):
        s = session.execute(
            scn, bus, o, clock=clock, manifest=manifest, faults=plan, restart_unit=restart, unit_alive=alive, stim=stim
        )
    summary = s.to_dict()
    outcome, message = judged(case, s.verdict, summary)
    files = {k: str(Path(v).relative_to(out)) for k, v in s.files.items()} if out is not None else {}
    trace_file = next((files[k] for k in ("trace_blf", "trace", "trace_mf4") if k in files), "")
    return Result(
        case.id,
        case.scenario,
        case.description,
        case.expect,
        s.verdict,
        outcome,
        message,
        time.perf_counter() - t0,
        summary,
        _series(stem) if stem is not None else {},
        files,
        rerun_command(camp, case),
        shlex.join(["bench", "replay", str(out / trace_file)]) if trace_file and out is not None else "",
        _marks(scn, summary),
        started_s,
    )


def _marks(scn: Scenario, summary: dict[str, Any]) -> dict[str, Any]:
    """Where the plot marks a mode change, a vehicle stop and an injected fault, in scenario time (t = 0: ALIGN
    begins; a stop's start_s is motion time, the motion standing still in the stops before it)."""
    stops, before = [], 0.0
    for st in scn.stops:
        a = scn.align_s + st.start_s + before
        stops.append([a, a + st.duration_s])
        before += st.duration_s
    faults = sorted({float(e["t_s"]) for e in summary.get("faults", {}).get("events", []) if "t_s" in e})
    return {"navigate_s": scn.align_s, "stops_s": stops, "faults_s": faults[:200]}


def rerun_command(camp: Campaign, case: Case) -> str:
    """The command that runs ``case`` again, as the campaign ran it."""
    return shlex.join(["bench", "campaign", str(camp.path), "--case", case.id, *(["--quick"] if camp.quick else [])])


def case_manifest(
    camp: Campaign, case: Case, scn: Scenario, plan: faults_mod.FaultPlan | None, pacing: str
) -> dict[str, Any]:
    """The case's own manifest: its scenario file and variant with the campaign's overrides (and the keys it
    unset), the limits and faults it was judged by, and where it came from (campaign file, case, quick), so
    that ``bench replay`` rebuilds it alone."""
    text_path, variant = case.scenario, None
    if ":" in Path(text_path).name:
        text_path, _, variant = text_path.rpartition(":")
    path = camp.path.parent / text_path
    m = replay_mod.manifest_for(str(path), variant, None, scn, plan, pacing=pacing)
    return m | {
        "overrides": case.overrides,
        "unset": list(case.unset),
        "campaign": {
            "file": str(camp.path.resolve()),
            "sha256": sha256(camp.path),
            "case": case.id,
            "quick": camp.quick,
            "command": rerun_command(camp, case),
        },
    }


def _run_in_worker(camp_path: str, quick: bool, case_id: str, out: str | None, opts: dict[str, Any]) -> Result:
    camp = load(camp_path, quick=quick, only=(case_id,))
    return run_case(camp, camp.cases[0], Path(out) if out is not None else None, in_process, opts)


def run(
    camp: Campaign,
    out: Path | None,
    *,
    loop: Callable[[], AbstractContextManager[Loop]] | None = None,
    opts: dict[str, Any] | None = None,
    workers: int = 1,
    stop_at_first: bool = False,
    on_result: Callable[[Result], None] | None = None,
) -> list[Result]:
    """Every case, in file order of the results: on Dask's LocalCluster with ``workers`` > 1 (in-process
    only: ``loop`` None), else one after another. ``stop_at_first``: stop at the first case not passed
    (a mutant is killed by one)."""
    results: list[Result] = []
    if loop is None and workers > 1 and len(camp.cases) > 1:
        results = list(_on_dask(camp, out, workers, opts or {}, on_result))
    else:
        for case in camp.cases:
            r = run_case(camp, case, out, loop or in_process, opts)
            results.append(r)
            if on_result is not None:
                on_result(r)
            if stop_at_first and r.outcome != "passed":
                break
    order = {c.id: i for i, c in enumerate(camp.cases)}
    return sorted(results, key=lambda r: order[r.id])


def _on_dask(
    camp: Campaign, out: Path | None, workers: int, opts: dict[str, Any], on_result: Callable[[Result], None] | None
) -> Iterator[Result]:
    from dask.distributed import as_completed

    from bench.apps.sweep import connect

    client = connect(None, workers, None)
    try:
        # the longest cases first: the last to finish is then a short one
        by_length = sorted(camp.cases, key=lambda c: -scenario_of(camp, c)[0].n_samples)
        futures = [
            client.submit(
                _run_in_worker,
                str(camp.path),
                camp.quick,
                c.id,
                str(out) if out else None,
                opts,
                key=f"case-{c.id}",
                pure=False,
            )
            for c in by_length
        ]
        for fut in as_completed(futures):  # type: ignore[no-untyped-call]
            r: Result = fut.result()
            if on_result is not None:
                on_result(r)
            yield r
    finally:
        client.close()
        client.cluster.close()


def sha256(path: Path) -> str:
    h = hashlib.sha256()
    with path.open("rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


PACKAGES = (
    "python-can",
    "cantools",
    "numpy",
    "rerun-sdk",
    "dask",
    "asammdf",
    "universalmutator",
    "pydantic",
    "junitparser",
)


def _git(*args: str) -> str:
    import subprocess

    try:
        return subprocess.run(
            ["git", "-C", str(ROOT), *args], capture_output=True, text=True, check=True, timeout=30
        ).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return ""


def provenance(path: Path) -> str:
    """Whether the campaign file is the repository's as committed ("": it is), "edited" or "outside the
    repository" (a file of the user's own): a campaign so run says so in its title."""
    rel = _git("ls-files", "--full-name", "--", str(path.resolve()))
    if not rel:
        return "outside the repository"
    return "edited" if _git("status", "--porcelain", "--", str(path.resolve())) else ""


def manifest(
    camp: Campaign,
    results: list[Result],
    out: Path,
    unit: dict[str, Any],
    run: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """The evidence: what was run (the campaign file, its SHA-256 and whether it is the repository's, quick or
    full, the cases run of the file's, the command, start and duration: ``run``), the bench's code (git commit,
    dirty), the unit (its kind, image and SHA-256, the configuration it reported and its protocol version),
    package versions, the host, and the SHA-256 of every file each case wrote."""
    import importlib.metadata
    import os
    import platform

    def version(name: str) -> str:
        try:
            return importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            return ""

    reported = next((r.summary for r in results if r.summary.get("protocol_version") is not None), {})
    image = unit.get("path")
    run = run or {}
    started_s = float(run.get("started_s", time.time()))
    return {
        "campaign": camp.name,
        "campaign_file": str(camp.path.resolve()),
        "campaign_sha256": sha256(camp.path),
        "provenance": provenance(camp.path),
        "quick": camp.quick,
        "subset": list(camp.only),
        "cases_run": len(results),
        "cases_total": camp.total,
        "command": str(run.get("command", "")),
        "started_s": started_s,
        "started": datetime.fromtimestamp(started_s).astimezone().isoformat(timespec="seconds"),
        "duration_s": float(run.get("duration_s", 0.0)),
        "created": time.strftime("%FT%T%z"),
        "git": {
            "commit": _git("rev-parse", "HEAD"),
            "dirty": bool(_git("status", "--porcelain", "--untracked-files=no")),
        },
        "unit": {
            **unit,
            "sha256": sha256(Path(image)) if image and Path(image).is_file() else "",
            "protocol_version": reported.get("protocol_version"),
            "config_report": reported.get("unit_config", {}),
        },
        "packages": {p: version(p) for p in PACKAGES},
        "host": {
            "name": platform.node(),
            "platform": platform.platform(),
            "python": platform.python_version(),
            "cpus": os.cpu_count(),
        },
        "files": {
            r.id: {label: {"path": rel, "sha256": sha256(out / rel)} for label, rel in r.files.items()} for r in results
        },
    }


def catalogue(camp: Campaign) -> dict[str, dict[str, str]]:
    """The requirement catalogue: ``requirements.toml`` beside the campaign file, else the repository's."""
    path = camp.path.parent / "requirements.toml"
    path = path if path.is_file() else ROOT / "campaigns" / "requirements.toml"
    doc = files.validate(inputs.RequirementsFile, files.read_toml(path, "a requirement catalogue"), str(path))
    return {k: {"text": v.text, "source": v.source} for k, v in doc.requirement.items()}


def write(
    camp: Campaign, results: list[Result], out: Path, unit: dict[str, Any], run: dict[str, Any] | None = None
) -> dict[str, Path]:
    """campaign.xml (JUnit), campaign.html, campaign.json (the results, what was run and the requirements
    rolled up) and evidence.json (the manifest). ``run``: command, started_s, duration_s."""
    import dataclasses

    from bench.output import evidence, report

    ev = manifest(camp, results, out, unit, run)
    reqs = catalogue(camp)
    plain = [dataclasses.asdict(r) for r in results]
    paths = {k: out / f"campaign.{k}" for k in ("xml", "html", "json")} | {"evidence": out / "evidence.json"}
    paths["coverage"] = out / "coverage.md"
    universe = coverage.features()
    covered = coverage.table(((r.id, r.summary.get("contract_coverage", [])) for r in results), universe)
    paths["coverage"].write_text(coverage.markdown(covered, universe), encoding="utf-8")
    clean = report.clean(plain)
    paths["xml"].write_text(evidence.junit(clean, ev), encoding="utf-8")
    paths["html"].write_text(evidence.page(clean, ev, reqs), encoding="utf-8")
    totals = evidence.totals(plain)
    what = {k: ev[k] for k in ("campaign_file", "campaign_sha256", "provenance", "quick", "subset", "cases_run")}
    what |= {k: ev[k] for k in ("cases_total", "command", "started", "duration_s")}
    report.write_json(
        paths["json"],
        {
            "campaign": camp.name,
            "title": evidence.title(ev),
            "verdict": evidence.verdict(clean),
            "run": what,
            "totals": totals,
            "requirements": evidence.rollup(clean, reqs),
            "coverage": covered,
            "results": plain,
        },
    )
    report.write_json(paths["evidence"], ev)
    return paths
