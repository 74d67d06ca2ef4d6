"""``bench perf [coning|loop|truth|all] [--json FILE]``: the benchmarks (``make bench``)."""

from __future__ import annotations

import argparse
from pathlib import Path

from bench.apps import perf as perf_app
from bench.output import report


def perf(args: argparse.Namespace) -> int:
    text, rows = perf_app.report(args.what)
    print(text)
    if args.json:
        report.write_json(Path(args.json), rows)
    return 0


def add_parsers(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    f = sub.add_parser("perf", help="benchmarks")
    f.add_argument("what", choices=("coning", "loop", "truth", "all"), nargs="?", default="all")
    f.add_argument("--json", default=None)
    f.set_defaults(func=perf)
