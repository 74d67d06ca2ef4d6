"""``bench review FILE.rrd [--web]``: a recording in the Rerun viewer (native, or web on 127.0.0.1)."""

from __future__ import annotations

import argparse
import shutil
import subprocess
import sys
from pathlib import Path

from bench.errors import BenchError


def review(args: argparse.Namespace) -> int:
    path = Path(args.file)
    if not path.is_file():
        raise BenchError(f"{path}: no such recording")
    exe = shutil.which("rerun") or str(Path(sys.executable).parent / "rerun")
    cmd = [exe, str(path)]
    if args.web:
        cmd = [exe, "--serve-web", "--bind", "127.0.0.1", str(path)]
    print(" ".join(cmd), file=sys.stderr)
    return subprocess.call(cmd)


def add_parsers(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    v = sub.add_parser("review", help="open a recording in the Rerun viewer")
    v.add_argument("file")
    v.add_argument("--web", action="store_true", help="serve the web viewer on 127.0.0.1 instead")
    v.set_defaults(func=review)
