"""``bench campaign`` and ``bench mutate``: an acceptance campaign against one unit, with its evidence; and
the share of the unit core's bugs the campaign catches.

bench campaign [CAMPAIGN.toml] [--out DIR] [--quick] [--case ID ...] [--workers N]
               [--in-process | -i IFACE -c CHANNEL [--unit EXE] | --pil ELF]
bench mutate [CAMPAIGN.toml] [--json FILE] [--mutants N] [--workers N] [--seed S]
"""

from __future__ import annotations

import argparse
import os
import shlex
import sys
import time
from collections.abc import Callable
from contextlib import AbstractContextManager
from pathlib import Path
from typing import Any

from bench.cli import bus as buses
from bench.cli import checks
from bench.cli.progress import note
from bench.judge.verdict import exit_code, outcome_of
from bench.output.trace import FORMATS
from bench.paths import BUILD, ROOT, RUNS

DEFAULT_CAMPAIGN = ROOT / "campaigns" / "acceptance.toml"


def run_campaign(args: argparse.Namespace) -> int:
    from bench.apps import campaign

    buses.check_unit_arguments(args)
    over_bus = bool(buses.given(args) or args.bus_config or args.unit)
    camp = campaign.load(args.campaign, quick=args.quick, only=tuple(args.case))
    out = Path(args.out) if args.out else RUNS / f"campaign-{camp.name}-{time.strftime('%Y%m%d-%H%M%S')}"
    loop: Callable[[], AbstractContextManager[buses.Loop]] | None = None
    opts: dict[str, Any] = {"pacing": args.pacing}
    if args.pil:
        elf = Path(args.pil)
        loop, unit = (lambda: buses.pil(elf)), {"kind": "firmware in QEMU (slcan)", "path": str(elf.resolve())}
        opts |= {"interface": "slcan", "channel": f"QEMU {elf.name}"}
    elif over_bus:
        config = buses.resolve(args, "vcan0")
        loop = lambda: buses.python_can(config, args.unit)  # noqa: E731
        opts |= {"interface": str(config.get("interface")), "channel": str(config.get("channel"))}
        unit = {"kind": "process on the bus" if args.unit else "a unit on the bus", "path": args.unit or ""}
        unit["bus"] = f"{opts['interface']} {opts['channel']}"
    else:
        from bench.unit import core

        unit = {"kind": "the C core in-process", "path": str(core.LIB_PATH)}
    workers = 1 if loop is not None else args.workers
    out.mkdir(parents=True, exist_ok=True)  # after every check: a refused campaign leaves nothing behind
    note(
        f"bench: campaign {camp.name}: {len(camp.cases)} cases{' (quick)' if camp.quick else ''} "
        f"against {unit['kind']}, {workers} worker{'s' if workers > 1 else ''}; files in {out}"
    )

    def show(r: campaign.Result) -> None:
        note(f"  {r.id:<26} {r.verdict.upper():<12} {r.outcome:<8} {r.wall_s:6.1f} s  {r.message[:90]}")

    opts |= {"trace": args.trace, "trace_formats": args.trace_formats}
    started_s, t0 = time.time(), time.perf_counter()
    results = campaign.run(camp, out, loop=loop, opts=opts, workers=workers, on_result=show)
    run = {"command": shlex.join(["bench", *args.argv]), "started_s": started_s}
    paths = campaign.write(camp, results, out, unit, run | {"duration_s": time.perf_counter() - t0})
    failed = [r.id for r in results if r.outcome == "failure"]
    errors = [r.id for r in results if r.outcome == "error"]
    skipped = [r.id for r in results if r.outcome == "skipped"]
    verdict = outcome_of(errors, failed, skipped)
    print(
        f"campaign {camp.name}: {len(results)} cases, {len(results) - len(failed) - len(errors) - len(skipped)} "
        f"passed, {len(failed)} failed, {len(errors)} errors, {len(skipped)} inconclusive: {verdict.name}"
    )
    for label, path in paths.items():
        print(f"{label + ':':<10}{path}")
    return exit_code(verdict.value)


def run_mutate(args: argparse.Namespace) -> int:
    from bench.apps import campaign, mutate

    camp = campaign.load(args.campaign, quick=not args.full)
    note(
        f"bench: mutants of {', '.join(p.name for p in mutate.SOURCES)} by universalmutator, against "
        f"campaign {camp.name}{'' if args.full else ' (quick)'} on {args.workers} workers"
    )
    result = mutate.run(
        camp,
        n_mutants=args.mutants,
        seeds=args.seeds or (args.seed,),
        workers=args.workers,
        work=Path(args.work) if args.work else BUILD / "mutants",
        equivalent_file=Path(args.equivalent) if args.equivalent else mutate.equivalents_path(camp),
        only=frozenset(args.id),
        on_done=lambda i, n, m: note(f"  [{i}/{n}] {m['id']:<34} {m['status']:<10} {m.get('killed_by', '')}"),
    )
    if args.json:  # first: what took minutes is kept, whatever the printing does
        from bench.output import report

        report.write_json(Path(args.json), result)
    print(mutate.text(result))
    if args.json:
        print(f"json:     {args.json}")
    low = [s for s in result["per_seed"] if not s["score"] >= (args.min_score or 0.0)]
    if args.min_score is not None and low:
        said = ", ".join(f"seed {s['seed']} {s['score']:.3f}" for s in low)
        print(f"error: mutation score below --min-score {args.min_score:g}: {said}", file=sys.stderr)
        return 1
    return 0


def run_coverage(args: argparse.Namespace) -> int:
    from bench.apps import campaign, ccov

    camp = campaign.load(args.campaign, quick=args.quick)
    note(f"bench: the C core built with gcov, campaign {camp.name}{' (quick)' if args.quick else ''} against it")
    cov = ccov.measure(camp, Path(args.work) if args.work else BUILD / "gcov")
    print(ccov.text(cov))
    if args.json:
        from bench.output import report

        report.write_json(Path(args.json), ccov.to_json(cov))
        print(f"json:     {args.json}")
    missing, _ = ccov.unexplained(cov)
    return 1 if missing else 0


def add_parsers(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    c = sub.add_parser("campaign", help="run a campaign of scenarios against one unit: JUnit XML, HTML, evidence")
    c.add_argument("campaign", nargs="?", default=str(DEFAULT_CAMPAIGN), help="campaign TOML (default: %(default)s)")
    c.add_argument(
        "--out",
        type=checks.writable_dir,
        default=None,
        metavar="DIR",
        help="directory of its files (default: runs/campaign-<name>-<time>)",
    )
    c.add_argument("--quick", action="store_true", help="each case in its quick form (the campaign file's quick)")
    c.add_argument("--case", action="append", default=[], metavar="ID", help="run only this case; repeatable")
    c.add_argument(
        "--workers",
        type=checks.whole(1, 256),
        default=os.cpu_count() or 1,
        help="in-process: cases in parallel on Dask's LocalCluster (default: one per core, %(default)s)",
    )
    c.add_argument("--pacing", choices=("lockstep", "realtime"), default="lockstep")
    c.add_argument(
        "--trace",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="each case's trace in DIR/cases, hashed in the evidence",
    )
    c.add_argument(
        "--trace-formats",
        type=checks.formats(FORMATS),
        default=("blf", "mf4"),
        metavar="LIST",
        help="which of the trace's files, of log (candump), asc, blf, mf4 (default: blf,mf4; bench replay reads "
        "log, blf and mf4)",
    )
    buses.add_unit_arguments(c, "each case")
    c.set_defaults(func=run_campaign)

    m = sub.add_parser("mutate", help="mutants of the unit's C core against a campaign: the mutation score")
    m.add_argument("campaign", nargs="?", default=str(DEFAULT_CAMPAIGN), help="campaign TOML (default: %(default)s)")
    m.add_argument("--json", type=checks.writable_file, default=None, help="write the result here")
    m.add_argument(
        "--mutants",
        type=checks.whole(1, 100000),
        default=420,
        help="mutants drawn from all universalmutator makes (default %(default)s: about half build)",
    )
    m.add_argument("--seed", type=checks.whole(0), default=1, help="the draw's seed (default %(default)s)")
    m.add_argument(
        "--seeds",
        type=checks.seeds,
        default=(),
        metavar="LIST",
        help="several draws, each scored (e.g. 2,3,4: draws the campaign was not improved against); a mutant "
        "two draws share is checked once",
    )
    m.add_argument("--workers", type=checks.whole(1, 256), default=os.cpu_count() or 1)
    m.add_argument("--full", action="store_true", help="each mutant against the full campaign, not its quick form")
    m.add_argument(
        "--id",
        action="append",
        type=checks.mutant_id,
        default=[],
        metavar="ID",
        help="check only this drawn mutant (FILE:LINE:HASH, e.g. a survivor of an earlier run; repeatable)",
    )
    m.add_argument("--work", default=None, help="where mutants are built (default build/mutants)")
    m.add_argument(
        "--equivalent",
        type=checks.existing_file,
        default=None,
        metavar="TOML",
        help="the mutants argued equivalent (default: CAMPAIGN.equivalent.toml beside the campaign)",
    )
    m.add_argument("--min-score", type=checks.number(0.0, 1.0), default=None, help="exit 1 below this score")
    m.set_defaults(func=run_mutate)

    v = sub.add_parser("coverage", help="the C core's line and branch coverage over a campaign (gcov)")
    v.add_argument("campaign", nargs="?", default=str(DEFAULT_CAMPAIGN), help="campaign TOML (default: %(default)s)")
    v.add_argument("--quick", action="store_true", help="each case in its quick form")
    v.add_argument("--json", type=checks.writable_file, default=None, help="write the figures here")
    v.add_argument("--work", default=None, help="where the core is built with gcov (default build/gcov)")
    v.set_defaults(func=run_coverage)
