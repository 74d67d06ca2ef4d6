"""``bench perf [coning|loop|truth|all] [--json FILE]``: the benchmarks (``make bench``);
``bench perf vcan [--channel vcan0] [--unit build/hc_unit]``: the speed over a SocketCAN bus (in the VM);
``bench perf sweep [--missions N] [--no-goals]``: the Monte Carlo sweep on Dask, 1 worker against 2;
``bench perf pil``: instructions and cycles of one update on Cortex-M0+, M3 and M4F (build/perf_*.elf);
``bench perf goals [--json runs/bench.json] [--repeat N]``: the figures users wait on beside their goals, each the
median of N runs;
``bench perf compare OLD.json NEW.json``: two of those, figure by figure."""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from bench.apps import perf as perf_app
from bench.cli import checks
from bench.errors import BenchError
from bench.output import report
from bench.paths import BUILD


def perf(args: argparse.Namespace) -> int:
    if args.what == "compare":
        from bench.apps import perf_goals

        if len(args.files) != 2:
            raise BenchError("perf compare: expected OLD.json NEW.json (two bench perf goals files)")
        print(perf_goals.compare(Path(args.files[0]), Path(args.files[1])))
        return 0
    if args.files:
        raise BenchError(f"perf {args.what}: takes no files (bench perf compare OLD.json NEW.json does)")
    if args.what == "goals":
        from bench.apps import perf_goals

        rows = perf_goals.measure(campaign=not args.no_campaign, repeat=args.repeat)
        print(perf_goals.table(rows))
        if args.json:
            report.write_json(Path(args.json), {"created": time.strftime("%FT%T%z"), "figures": rows})
        return 0
    if args.what == "pil":
        from bench.apps import perf_pil

        rs = perf_pil.rows()
        print(perf_pil.table(rs))
        if args.json:
            report.write_json(Path(args.json), rs)
        return 0
    if args.what == "sweep":
        from bench.apps import perf_sweep

        r = perf_sweep.rows(args.missions, goals=not args.no_goals)
        print(perf_sweep.table(r))
        if args.json:
            report.write_json(Path(args.json), r)
        return 0
    if args.what == "vcan":
        from bench.apps import perf_vcan

        row = perf_vcan.rows(args.channel, Path(args.unit), args.duration_s, args.realtime_s, args.repeat)
        print(perf_vcan.table(row))
        if args.json:
            report.write_json(Path(args.json), row)
        return 0
    text, rows = perf_app.report(args.what)
    print(text)
    if args.json:
        report.write_json(Path(args.json), rows)
    return 0


def add_parsers(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    f = sub.add_parser("perf", help="benchmarks")
    f.add_argument(
        "what",
        choices=("coning", "loop", "truth", "all", "vcan", "sweep", "pil", "goals", "compare"),
        nargs="?",
        default="all",
    )
    f.add_argument("files", nargs="*", metavar="OLD.json NEW.json", help="compare: two bench perf goals files")
    f.add_argument("--json", type=checks.writable_file, default=None)
    f.add_argument("--no-campaign", action="store_true", help="goals: leave the full campaign out")
    f.add_argument(
        "--repeat", type=checks.whole(1, 20), default=3, help="goals, vcan: runs of each figure, the median kept"
    )
    f.add_argument("--channel", default="vcan0", help="vcan: the SocketCAN channel (default vcan0)")
    f.add_argument("--unit", default=str(BUILD / "hc_unit"), help="vcan: the unit binary (default build/hc_unit)")
    f.add_argument("--duration-s", type=checks.number(1.0, 3600.0), default=60.0, help="vcan: lockstep runs' length")
    f.add_argument("--realtime-s", type=checks.number(1.0, 3600.0), default=30.0, help="vcan: the real-time run")
    f.add_argument("--missions", type=checks.whole(10), default=1500, help="sweep: missions of the scaling runs")
    f.add_argument("--no-goals", action="store_true", help="sweep: the scaling only, not the 10,000 and 1,000 runs")
    f.set_defaults(func=perf)
