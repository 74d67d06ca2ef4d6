"""``bench search``: the motion that breaks a unit, searched for instead of thought of.

The report's Section 3 was a search by hand for the motion that hurts the algorithm most; this is that
search made by the bench. A scenario file is the start and the space: ``--vary KEY=LO:HI`` names values
of its document (dotted keys, a list's entries by index: ``motion.sine.0.amplitude_deg``) and the
range each may take. Each candidate is the scenario with those values, checked as any scenario is (the
vehicle's envelope: what the unit takes as plausible, what a 16-bit counter tells; a candidate beyond
it is drawn again, never run), then run through the loop against the in-process C core (or another
build of it, ``core_lib``: a mutant, a hand-written bug) on the simulated clock.

What is minimised is the requirement's **margin**: the measurement's own (limit - value, the summary's
``measurements``) or, for a requirement written as a signal temporal logic formula, its robustness at
the run's start (rtamt, over the run's series at 1 s: ``heading_error_deg``, ``tilt_error_deg``, the
errors unit minus truth in deg, and ``truth_tilt_deg``). Below zero the candidate fails. The optimiser
is CMA-ES (``cma``) over the varied values scaled to [0, 1], each generation's candidates evaluated in
parallel on Dask. The motion found is then **shrunk**: each motion term (an entry of ``motion.sine`` or
``motion.gimbal``) is taken out in turn, smallest amplitude first, and left out where the run still fails;
the result is a scenario file ready to be a campaign case, and the margin over the search a plot.

Times in s, angles in deg as the scenario file gives them.
"""

from __future__ import annotations

import copy
import math
import textwrap
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from bench.apps import session
from bench.errors import BenchError, ScenarioError
from bench.judge.monitor import Monitor
from bench.model import files, scenario
from bench.unit import core
from bench.unit.direct import in_process

#: The series an STL formula may name (per second of the run, from its first reply): the errors, and the
#: true tilt (a heading is no measure of a vehicle standing on its nose: ``(truth_tilt_deg < 60.0) -> ...``).
STL_SIGNALS = ("heading_error_deg", "tilt_error_deg", "truth_tilt_deg")
#: The lists of motion terms the shrinking takes out one by one.
TERMS = ("motion.sine", "motion.gimbal")
#: Times a candidate beyond the envelope is drawn again before the search gives up on the generation.
REDRAWS = 50


@dataclass(frozen=True)
class Vary:
    key: str  # a dotted key of the scenario document; a list's entries by index
    lo: float
    hi: float


@dataclass(frozen=True)
class Tie:
    """``key`` takes the value ``source`` has in each candidate, plus ``offset``: a space with one period
    for two axes (``motion.sine.1.period_s=motion.sine.0.period_s``), as coning needs (SPEC 3)."""

    key: str
    source: str
    offset: float = 0.0

    def label(self) -> str:
        return self.key + "=" + self.source + (f"{self.offset:+g}" if self.offset else "")


@dataclass(frozen=True)
class Objective:
    """What is minimised: a measurement's margin (``measurement``), or an STL formula's robustness (``stl``)."""

    measurement: str = ""
    stl: str = ""
    requirement: str = ""

    def label(self) -> str:
        what = f"robustness of {self.stl!r}" if self.stl else f"margin of {self.measurement}"
        return what + (f" ({self.requirement})" if self.requirement else "")


def _parts(key: str) -> list[str | int]:
    return [int(p) if p.isdigit() else p for p in key.split(".")]


def get_key(doc: dict[str, Any], key: str) -> Any:
    node: Any = doc
    for part in _parts(key):
        try:
            node = node[part]
        except (KeyError, IndexError, TypeError):
            raise KeyError(key) from None
    return node


def set_key(doc: dict[str, Any], key: str, value: Any) -> None:
    *parents, last = _parts(key)
    node: Any = doc
    for part in parents:
        node = node[part]
    node[last] = value


def load_base(path: Path, variant: str | None) -> dict[str, Any]:
    """The scenario's document (its variant merged), as the search varies it."""
    data = files.read_toml(path, "a scenario file (TOML)")
    table = data.pop("variant", {})
    if variant:
        if not isinstance(table, dict) or variant not in table:
            raise ScenarioError(f"{path}: no variant {variant!r}")
        data = scenario.merge(data, table[variant])
    return data


def objective_for(scn: scenario.Scenario, requirement: str, measurement: str, stl: str) -> Objective:
    """The objective the options name: ``--requirement`` is the measurement the scenario traces to that id
    (or, with ``--stl``, the formula's label)."""
    if stl:
        check_stl(stl)
        return Objective(stl=stl, requirement=requirement)
    if requirement:
        names = [k for k, v in scn.limits.requirements if v == requirement]
        if not names:
            traced = ", ".join(f"{k} -> {v}" for k, v in scn.limits.requirements) or "none"
            raise ScenarioError(
                f"{scn.path}: --requirement {requirement}: no measurement of the scenario traces to it "
                f"([limits.requirements]: {traced}); name one with --measurement, or give --stl"
            )
        return Objective(measurement=names[0], requirement=requirement)
    return Objective(measurement=measurement or "max_heading_error_deg")


def _stl(formula: str) -> Any:
    import rtamt

    spec = rtamt.StlDiscreteTimeSpecification()
    for name in STL_SIGNALS:
        spec.declare_var(name, "float")
    spec.spec = formula
    spec.parse()
    return spec


def check_stl(formula: str) -> None:
    """BenchError naming the formula unless rtamt parses it over :data:`STL_SIGNALS`."""
    try:
        _stl(formula)
    except Exception as exc:  # rtamt's parse errors are of several kinds (antlr's, its own)
        raise BenchError(f"--stl {formula!r}: not a formula over {', '.join(STL_SIGNALS)} ({exc})") from None


def robustness(formula: str, series: dict[str, np.ndarray[Any, Any]]) -> float:
    """The formula's robustness at the first instant over ``series`` (per second; NaN, no reply, as a huge
    error)."""
    spec = _stl(formula)
    n = len(next(iter(series.values())))
    data: dict[str, Any] = {"time": list(range(n))}
    for name in STL_SIGNALS:
        data[name] = np.nan_to_num(series[name], nan=1e9).tolist()
    return float(spec.evaluate(data)[0][1])


def candidate(
    base: dict[str, Any], varies: tuple[Vary, ...], x01: np.ndarray[Any, Any], ties: tuple[Tie, ...] = ()
) -> dict[str, Any]:
    doc = copy.deepcopy(base)
    for v, u in zip(varies, np.clip(x01, 0.0, 1.0), strict=True):
        set_key(doc, v.key, float(v.lo + (v.hi - v.lo) * u))
    for t in ties:
        set_key(doc, t.key, float(get_key(doc, t.source)) + t.offset)
    return doc


def feasible(doc: dict[str, Any], source: str, path: Path | None) -> str:
    """'' where the candidate is a scenario the unit can be given; else why not."""
    try:
        scenario.check(scenario.parse(copy.deepcopy(doc), source, path), source)
    except ScenarioError as exc:
        return str(exc)
    return ""


_LOADED: list[str] = []


def evaluate(
    doc: dict[str, Any], source: str, path: Path | None, objective: Objective, core_lib: str | None
) -> dict[str, Any]:
    """One candidate run in-process (in a Dask worker or here): its margin and what it measured."""
    t0 = time.perf_counter()
    if core_lib is not None and [core_lib] != _LOADED:
        core.use(Path(core_lib))
        _LOADED[:] = [core_lib]
    scn = scenario.check(scenario.parse(copy.deepcopy(doc), source, path), source)
    opts = session.Options(
        stem=None, rrd=False, trace=False, samples=False, diagnose=False, interface="in-process", channel="in-process"
    )
    series: dict[str, np.ndarray[Any, Any]] = {}

    def keep(mon: Monitor) -> None:
        if objective.stl:
            step = max(1, round(1.0 / scn.sample_period_s))
            first = int(np.argmax(~np.isnan(mon.heading_deg))) if np.any(~np.isnan(mon.heading_deg)) else 0
            for name in STL_SIGNALS:
                series[name] = mon.column(name)[first::step]

    with in_process() as (bus, clock, restart, alive):
        s = session.execute(scn, bus, opts, clock=clock, restart_unit=restart, unit_alive=alive, inspect=keep)
    meas = {m["name"]: m for m in s.measurements}
    if objective.stl:
        value = robustness(objective.stl, series)
        shown = {"name": "stl", "value": value}
    else:
        m = meas[objective.measurement]
        value = float(m["margin"]) if math.isfinite(m["margin"]) else math.inf
        shown = {k: m[k] for k in ("name", "value", "unit", "limit", "outcome")}
    if math.isnan(value):
        value = -math.inf  # nothing to measure: the unit gave no answer, the worst there is
    return {"margin": value, "verdict": s.verdict, "measurement": shown, "wall_s": time.perf_counter() - t0}


@dataclass
class Found:
    objective: Objective
    varies: tuple[Vary, ...]
    ties: tuple[Tie, ...] = ()
    history: list[dict[str, Any]] = field(default_factory=list)  # every evaluation, in order
    best: dict[str, Any] = field(default_factory=dict)
    shrunk: dict[str, Any] = field(default_factory=dict)  # the document after shrinking, and its evaluation
    redrawn: int = 0  # candidates beyond the envelope, drawn again
    wall_s: float = 0.0

    @property
    def failed(self) -> bool:
        return bool(self.best) and self.best["margin"] < 0.0

    def first_failure(self) -> int | None:
        """The evaluation (1-based) of the first failing motion, or None."""
        return next((i + 1 for i, h in enumerate(self.history) if h["margin"] < 0.0), None)


Evaluator = Callable[[list[dict[str, Any]]], list[dict[str, Any]]]


def local(source: str, path: Path | None, objective: Objective, core_lib: str | None) -> Evaluator:
    return lambda docs: [evaluate(d, source, path, objective, core_lib) for d in docs]


def on_dask(client: Any, source: str, path: Path | None, objective: Objective, core_lib: str | None) -> Evaluator:
    def run(docs: list[dict[str, Any]]) -> list[dict[str, Any]]:
        futs = [client.submit(evaluate, d, source, path, objective, core_lib, pure=False) for d in docs]
        return list(client.gather(futs))

    return run


def start_of(base: dict[str, Any], varies: tuple[Vary, ...]) -> np.ndarray[Any, Any]:
    """The scenario's own values, scaled to [0, 1] (clipped): where the search starts."""
    x = []
    for v in varies:
        try:
            value = float(get_key(base, v.key))
        except (KeyError, TypeError, ValueError):
            value = 0.5 * (v.lo + v.hi)
        x.append((value - v.lo) / (v.hi - v.lo))
    out: np.ndarray[Any, Any] = np.clip(np.array(x), 0.0, 1.0)
    return out


def search(
    base: dict[str, Any],
    source: str,
    path: Path | None,
    varies: tuple[Vary, ...],
    objective: Objective,
    evaluator: Evaluator,
    *,
    evals: int,
    seed: int,
    popsize: int | None = None,
    sigma0: float = 0.3,
    stop_at_failure: bool = False,
    on_eval: Callable[[int, dict[str, Any]], None] | None = None,
    ties: tuple[Tie, ...] = (),
) -> Found:
    """CMA-ES over ``varies`` (``ties`` following them) for at most ``evals`` runs; then the best motion
    shrunk."""
    import cma

    t0 = time.perf_counter()
    found = Found(objective, varies, ties)
    opts: dict[str, Any] = {"bounds": [0.0, 1.0], "seed": seed, "verbose": -9}
    if popsize:
        opts["popsize"] = popsize
    # CMA-ES takes two dimensions at least: one varied value searches with a second that nothing reads
    x0 = [*start_of(base, varies).tolist(), *([0.5] if len(varies) == 1 else [])]
    es = cma.CMAEvolutionStrategy(x0, sigma0, opts)
    while len(found.history) < evals and not es.stop():
        xs, docs = [], []
        for x in es.ask():
            doc = candidate(base, varies, np.asarray(x)[: len(varies)], ties)
            for _ in range(REDRAWS):
                if not feasible(doc, source, path):
                    break
                found.redrawn += 1
                x = es.ask(1)[0]
                doc = candidate(base, varies, np.asarray(x)[: len(varies)], ties)
            else:
                raise BenchError(
                    f"{source}: {REDRAWS} candidates in a row beyond the envelope ({feasible(doc, source, path)})"
                )
            xs.append(x)
            docs.append(doc)
        left = evals - len(found.history)
        results = evaluator(docs[:left])
        for doc, r in zip(docs, results, strict=False):
            keys = [v.key for v in varies] + [t.key for t in ties]
            row = r | {"values": {k: get_key(doc, k) for k in keys}, "doc": doc}
            found.history.append(row)
            if on_eval is not None:
                on_eval(len(found.history), row)
        if len(results) == len(xs):
            es.tell(xs, [r["margin"] if math.isfinite(r["margin"]) else -1e12 for r in results])
        if stop_at_failure and any(r["margin"] < 0.0 for r in results):
            break
    found.best = min(found.history, key=lambda h: h["margin"])
    if found.failed:
        found.shrunk = shrink(found.best["doc"], evaluator)
    found.wall_s = time.perf_counter() - t0
    return found


def _amplitude(term: dict[str, Any]) -> float:
    return abs(float(term.get("amplitude_deg", math.degrees(float(term.get("amplitude_rad", 0.0))))))


def shrink(doc: dict[str, Any], evaluator: Evaluator) -> dict[str, Any]:
    """``doc`` with each motion term taken out where the run fails without it (smallest amplitude first):
    the fewest terms that still fail, their run's result, and the evaluations it took."""
    doc = copy.deepcopy(doc)
    tried = 0
    last: dict[str, Any] = {}
    for key in TERMS:
        try:
            terms = list(get_key(doc, key))
        except KeyError:
            continue
        for term in sorted(terms, key=_amplitude):
            rest = [t for t in get_key(doc, key) if t is not term]
            trial = copy.deepcopy(doc)
            set_key(trial, key, rest)
            r = evaluator([trial])[0]
            tried += 1
            if r["margin"] < 0.0:
                doc, last = trial, r
    if not last:
        last = evaluator([doc])[0]
        tried += 1
    kept = sum(len(get_key(doc, k)) for k in TERMS if _has(doc, k))
    return {"doc": doc, "result": last, "evals": tried, "terms": kept}


def _has(doc: dict[str, Any], key: str) -> bool:
    try:
        get_key(doc, key)
    except KeyError:
        return False
    return True


def scenario_text(doc: dict[str, Any], found: Found, command: str) -> str:
    """The shrunk motion as a scenario file (with its schema line), saying how it was found."""
    import tomli_w

    doc = copy.deepcopy(doc)
    doc["name"] = f"{doc.get('name', 'scenario')}_found"[:64]
    r = found.shrunk["result"]
    doc["description"] = (
        f"found by bench search: {found.objective.label()} {r['margin']:.4g} (fails below 0), "
        f"{len(found.history)} evaluations"
    )[:2000]
    head = f"#:schema ../schemas/scenario.schema.json\n# {command}\n"
    return head + tomli_w.dumps(doc)


def figure(path: Path, found: Found) -> None:
    """The margin of each evaluation and the least so far, over the search."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    m = np.array([h["margin"] for h in found.history], dtype=float)
    fig, ax = plt.subplots(figsize=(8, 4))
    n = np.arange(1, m.size + 1)
    ax.plot(n, m, ".", color="tab:blue", alpha=0.6, label="each evaluation")
    ax.plot(n, np.minimum.accumulate(m), "-", color="tab:red", label="least so far")
    ax.axhline(0.0, color="black", lw=0.8)
    ax.set_xlabel("evaluation")
    ax.set_ylabel(textwrap.fill(found.objective.label(), 48), fontsize=8)
    ax.set_title("bench search: below 0 the motion fails the requirement")
    ax.legend(loc="best")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def to_json(found: Found) -> dict[str, Any]:
    def row(h: dict[str, Any]) -> dict[str, Any]:
        return {k: v for k, v in h.items() if k != "doc"}

    return {
        "objective": found.objective.label(),
        "varies": [{"key": v.key, "lo": v.lo, "hi": v.hi} for v in found.varies],
        "ties": [{"key": t.key, "source": t.source, "offset": t.offset} for t in found.ties],
        "evaluations": len(found.history),
        "first_failure": found.first_failure(),
        "redrawn": found.redrawn,
        "wall_s": found.wall_s,
        "best": row(found.best),
        "shrunk": {k: v for k, v in found.shrunk.items() if k != "doc"} if found.shrunk else {},
        "history": [row(h) for h in found.history],
    }
