"""``bench vectors [DIR]``: write the test vectors the C and the Python tests share."""

from __future__ import annotations

import argparse
from pathlib import Path

from bench.apps import vectors as vectors_app
from bench.paths import ROOT


def vectors(args: argparse.Namespace) -> int:
    for p in vectors_app.write(Path(args.dir)):
        print(p)
    return 0


def add_parsers(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    g = sub.add_parser("vectors", help="write the shared test vectors")
    g.add_argument("dir", nargs="?", default=str(ROOT / "tests" / "vectors"))
    g.set_defaults(func=vectors)
