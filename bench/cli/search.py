"""``bench search SCENARIO --vary KEY=LO:HI ... [--requirement ID | --measurement NAME | --stl FORMULA]``:
the motion that minimises a requirement's margin, searched by CMA-ES on Dask (bench.apps.search)."""

from __future__ import annotations

import argparse
import json
import math
import os
import re
import shlex
import time
from pathlib import Path

from bench.apps import search as search_app
from bench.apps.section3 import REPORT_SECTION3
from bench.cli import checks
from bench.cli.progress import note
from bench.errors import BenchError, ScenarioError
from bench.model import scenario
from bench.output import report
from bench.paths import RUNS

#: What a measurement is called where --measurement names it (bench.judge.summary.measurements).
MEASUREMENTS = (
    "max_heading_error_deg",
    "max_tilt_error_deg",
    "max_drift_deg_h",
    "bias_error_deg_h",
    "bias_rate_error_deg_h2",
    "max_ortho_error",
    "missing_replies",
    "unit_clock_error_pct",
)


def vary(text: str) -> search_app.Vary:
    """KEY=LO:HI, a dotted key of the scenario document and the range its value may take."""
    key, eq, rng = text.partition("=")
    lo, colon, hi = rng.partition(":")
    try:
        a, b = float(lo), float(hi)
    except ValueError:
        a = b = math.nan
    if not eq or not colon or not key or not (math.isfinite(a) and math.isfinite(b)) or not a < b:
        raise argparse.ArgumentTypeError(
            f"expected KEY=LO:HI with LO < HI, e.g. motion.sine.0.amplitude_deg=0:20, but got {text!r}"
        )
    return search_app.Vary(key.strip(), a, b)


def tie(text: str) -> search_app.Tie:
    """KEY=OTHER[+C|-C]: KEY takes OTHER's value in each candidate (plus C)."""
    key, eq, rest = text.partition("=")
    m = re.fullmatch(r"\s*([A-Za-z0-9_.]+)\s*(?:([+-])\s*([0-9.eE+-]+))?\s*", rest)
    offset = math.nan
    if m is not None:
        try:
            offset = float(m.group(2) + m.group(3)) if m.group(2) else 0.0
        except ValueError:
            offset = math.nan
    if not eq or not key.strip() or m is None or not math.isfinite(offset):
        raise argparse.ArgumentTypeError(
            f"expected KEY=OTHER or KEY=OTHER+C, e.g. motion.sine.1.period_s=motion.sine.0.period_s, but got {text!r}"
        )
    return search_app.Tie(key.strip(), m.group(1), offset)


def run_search(args: argparse.Namespace) -> int:
    text_path = args.scenario
    variant = None
    if ":" in Path(text_path).name:
        text_path, _, variant = text_path.rpartition(":")
    path = Path(text_path)
    if not path.is_file():
        raise ScenarioError(f"{path}: no such scenario file")
    base = search_app.load_base(path, variant)
    source = f"{path}" + (f" variant {variant}" if variant else "")
    if args.duration_s is not None:
        base.setdefault("mission", {})["duration_s"] = args.duration_s
    scn = scenario.check(scenario.parse(dict(base), source, path), source)  # the start must itself be a scenario
    varies = tuple(args.vary)
    for v in varies:
        try:
            search_app.get_key(base, v.key)
        except KeyError:
            raise ScenarioError(f"{source}: --vary {v.key}: the scenario has no such key") from None
        if not isinstance(search_app.get_key(base, v.key), int | float):
            raise ScenarioError(f"{source}: --vary {v.key}: not a number in the scenario")
    ties = tuple(args.tie or ())
    for t in ties:
        for k in (t.key, t.source):
            try:
                value = search_app.get_key(base, k)
            except KeyError:
                raise ScenarioError(f"{source}: --tie {t.label()}: the scenario has no key {k}") from None
            if not isinstance(value, int | float):
                raise ScenarioError(f"{source}: --tie {t.label()}: {k} is not a number in the scenario")
        if t.key in {v.key for v in varies}:
            raise ScenarioError(f"{source}: --tie {t.label()}: {t.key} is varied too; tie it or vary it")
    objective = search_app.objective_for(scn, args.requirement or "", args.measurement or "", args.stl or "")
    if objective.measurement and objective.measurement not in MEASUREMENTS:
        raise BenchError(f"--measurement {objective.measurement}: expected one of {', '.join(MEASUREMENTS)}")
    core_lib = str(Path(args.core).resolve()) if args.core else None
    out = Path(args.out) if args.out else RUNS / f"search-{scn.name}-{time.strftime('%Y%m%d-%H%M%S')}"
    out.mkdir(parents=True, exist_ok=True)
    command = shlex.join(["bench", *args.argv])
    note(
        f"bench: searching {len(varies)} values of {source} for the least {objective.label()}: CMA-ES, at most "
        f"{args.evals} runs of {scn.duration_s:g} s"
        + (f" on {args.scheduler}" if args.scheduler else f" on {args.workers} workers")
        + (f", against the core {core_lib}" if core_lib else "")
    )

    def shown(i: int, row: dict[str, object]) -> None:
        values = " ".join(f"{k.rsplit('.', 2)[-2]}.{k.rsplit('.', 1)[-1]}={v:.4g}" for k, v in row["values"].items())  # type: ignore[attr-defined]
        note(f"  [{i}/{args.evals}] margin {row['margin']:+.4g}  {row['verdict']}  {values}")

    client = None
    if args.scheduler or args.workers > 1:
        from bench.apps.sweep import connect

        client = connect(args.scheduler, args.workers, None)
    try:
        evaluator = (
            search_app.on_dask(client, source, path, objective, core_lib)
            if client is not None
            else search_app.local(source, path, objective, core_lib)
        )
        found = search_app.search(
            base,
            source,
            path,
            varies,
            objective,
            evaluator,
            evals=args.evals,
            seed=args.seed,
            popsize=args.popsize,
            stop_at_failure=args.stop_at_failure,
            on_eval=shown,
            ties=ties,
        )
    finally:
        if client is not None:
            cluster = client.cluster
            client.close()
            if cluster is not None:
                cluster.close()
    doc = search_app.to_json(found)
    best = found.best
    print(
        f"search {scn.name}: {len(found.history)} evaluations in {found.wall_s:.0f} s ({found.redrawn} candidates "
        f"beyond the envelope drawn again); least {objective.label()}: {best['margin']:+.4g} at evaluation "
        f"{found.history.index(best) + 1}"
    )
    print("  " + ", ".join(f"{k} = {v:.4g}" for k, v in best["values"].items()))
    if objective.measurement == "max_heading_error_deg":
        case, worst = max(REPORT_SECTION3.items(), key=lambda kv: abs(kv[1]))
        value = float(best["measurement"]["value"])
        doc["report_worst"] = {"case": case, "heading_error_deg": worst, "found_deg": value}
        print(
            f"  heading error {value:.3f} deg against the report's worst Section 3 case, {case}: {worst:.2f} deg "
            f"({'at least' if value >= abs(worst) else 'below'} it)"
        )
    if found.failed:
        first = found.first_failure()
        sh = found.shrunk
        found_path = out / "found.toml"
        found_path.write_text(search_app.scenario_text(sh["doc"], found, command), encoding="utf-8")
        print(
            f"FAIL found: the first failing motion at evaluation {first}; shrunk to {sh['terms']} motion terms "
            f"({sh['evals']} runs), margin {sh['result']['margin']:+.4g}"
        )
        print(f"scenario: {found_path}   (bench run {found_path} --in-process)")
        doc["found"] = str(found_path)
    else:
        print(f"no failing motion in {len(found.history)} evaluations")
    search_app.figure(out / "search.png", found)
    report.write_json(out / "search.json", doc | {"command": command})
    print(f"plot:     {out / 'search.png'}")
    print(f"json:     {out / 'search.json'}")
    if args.json:
        Path(args.json).write_text(json.dumps(doc, indent=2, default=str), encoding="utf-8")
    return 1 if found.failed else 0


def add_parsers(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    s = sub.add_parser(
        "search",
        help="search a scenario's motion for the one that minimises a requirement's margin (CMA-ES on Dask)",
        description="Exit 1: a failing motion was found (written as OUT/found.toml); 0: none within --evals.",
    )
    s.add_argument("scenario", help="the scenario: its motion is the start")
    s.add_argument(
        "--vary",
        type=vary,
        action="append",
        required=True,
        metavar="KEY=LO:HI",
        help="a value of the scenario document and its range (e.g. motion.sine.0.period_s=0.5:10); repeatable",
    )
    s.add_argument(
        "--tie",
        type=tie,
        action="append",
        metavar="KEY=OTHER[+C]",
        help="KEY takes OTHER's value in each candidate, plus C (e.g. one period for two axes); repeatable",
    )
    what = s.add_mutually_exclusive_group()
    what.add_argument("--measurement", default=None, help="the measurement whose margin is minimised")
    what.add_argument(
        "--stl",
        default=None,
        help="an STL formula over heading_error_deg, tilt_error_deg, truth_tilt_deg at 1 s (rtamt)",
    )
    s.add_argument("--requirement", default=None, help="the requirement id (the measurement tracing to it)")
    s.add_argument("--evals", type=checks.whole(1, 100000), default=200, help="runs at most (default %(default)s)")
    s.add_argument("--popsize", type=checks.whole(2, 1000), default=None, help="CMA-ES population (its default)")
    s.add_argument("--seed", type=checks.whole(1), default=1)
    s.add_argument("--duration-s", type=checks.number(1e-3, 1e6), default=None, help="each run this long")
    s.add_argument("--stop-at-failure", action="store_true", help="stop the search at the first failing generation")
    s.add_argument("--core", type=checks.existing_file, default=None, help="another build of the core (.so)")
    s.add_argument("--workers", type=checks.whole(1, 256), default=os.cpu_count() or 1)
    s.add_argument("--scheduler", default=None, help="a Dask scheduler's address (default: a local cluster)")
    s.add_argument("--out", type=checks.writable_dir, default=None, help="its files (default runs/search-NAME-TIME)")
    s.add_argument("--json", type=checks.writable_file, default=None, help="the result here too")
    s.set_defaults(func=run_search)
