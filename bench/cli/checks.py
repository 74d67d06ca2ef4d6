"""Checks of command-line values, as argparse types: a bad value is refused before anything is done,
with argparse's one-line error (exit 2) naming the option."""

from __future__ import annotations

import argparse
import math
import os
import re
import tempfile
from collections.abc import Callable
from pathlib import Path

from bench.model import inputs


def number(
    lo: float = -math.inf, hi: float = math.inf, *, lo_open: bool = False, hi_open: bool = False
) -> Callable[[str], float]:
    """A finite number in [lo, hi] (an open end with ``lo_open`` / ``hi_open``)."""

    def parse(text: str) -> float:
        try:
            x = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a number, but got {text!r}") from None
        ok = math.isfinite(x) and (x > lo if lo_open else x >= lo) and (x < hi if hi_open else x <= hi)
        if not ok:
            left, right = "(" if lo_open else "[", ")" if hi_open else "]"
            raise argparse.ArgumentTypeError(f"expected a number in {left}{lo:g}, {hi:g}{right}, but got {text!r}")
        return x

    return parse


def whole(lo: int = 1, hi: int = 2**31 - 1) -> Callable[[str], int]:
    def parse(text: str) -> int:
        try:
            v = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a whole number, but got {text!r}") from None
        if not lo <= v <= hi:
            raise argparse.ArgumentTypeError(f"expected a whole number in [{lo}, {hi}], but got {text!r}")
        return v

    return parse


POSITIVE = number(0.0, lo_open=True)


def formats(known: tuple[str, ...]) -> Callable[[str], tuple[str, ...]]:
    """A comma-separated list of some of ``known`` (at least one, none twice)."""

    def parse(text: str) -> tuple[str, ...]:
        items = tuple(x.strip() for x in text.split(",") if x.strip())
        bad = [x for x in items if x not in known]
        if not items or bad or len(set(items)) != len(items):
            shown = text if len(text) <= 60 else text[:57] + "..."
            raise argparse.ArgumentTypeError(f"expected a list of {', '.join(known)} (e.g. blf,mf4), but got {shown!r}")
        return items

    return parse


def writable_file(text: str) -> str:
    """A path a file can be written to, found by trying (``os.access`` says yes to root for a read-only mount):
    not a folder, in a folder that exists (or can be made). Nothing is left behind."""
    p = Path(text)
    if p.is_dir():
        raise argparse.ArgumentTypeError(f"{text}: is a folder, expected a file name")
    parent = p.parent
    while not parent.exists() and parent != parent.parent:
        parent = parent.parent
    if not parent.is_dir():
        raise argparse.ArgumentTypeError(f"{text}: cannot write there ({parent} is not a folder)")
    try:
        with tempfile.NamedTemporaryFile(dir=parent, prefix=".bench-write-test-"):
            pass
    except OSError as exc:
        raise argparse.ArgumentTypeError(f"{text}: cannot write there ({parent}: {exc.strerror})") from None
    return text


def writable_dir(text: str) -> str:
    """A folder the run can write its files to (made if missing, found by trying); nothing is left behind."""
    p = Path(text)
    if p.exists() and not p.is_dir():
        raise argparse.ArgumentTypeError(f"{text}: not a folder")
    writable_file(str(p / "x"))
    return text


def mutant_id(text: str) -> str:
    """A mutant's id as bench mutate names it: FILE:LINE:HASH."""
    if not re.fullmatch(inputs.MUTANT_ID, text):
        shown = text if len(text) <= 60 else text[:57] + "..."
        raise argparse.ArgumentTypeError(
            f"expected FILE:LINE:HASH, e.g. firmware_stub/src/hc_core.c:120:3fa2c1d0, but got {shown!r}"
        )
    return text


def seeds(text: str) -> tuple[int, ...]:
    """Draws' seeds: whole numbers, comma-separated, each once (``2,3,4``)."""
    parts = [p.strip() for p in text.split(",")]
    if not parts or not all(re.fullmatch(r"[0-9]{1,9}", p) for p in parts):
        raise argparse.ArgumentTypeError(f"expected whole numbers separated by commas, e.g. 2,3,4, but got {text!r}")
    out = tuple(int(p) for p in parts)
    if len(set(out)) != len(out):
        raise argparse.ArgumentTypeError(f"a seed given twice in {text!r}")
    return out


def executable(text: str) -> str:
    p = Path(text)
    if not p.is_file():
        raise argparse.ArgumentTypeError(f"{text}: no such file (run make to build the unit)")
    if not os.access(p, os.X_OK):
        raise argparse.ArgumentTypeError(f"{text}: not executable")
    return text


def existing_file(text: str) -> str:
    if not Path(text).is_file():
        raise argparse.ArgumentTypeError(f"{text}: no such file")
    return text


def rerun_url(text: str) -> str:
    """A Rerun viewer's gRPC address, e.g. rerun+http://127.0.0.1:9876/proxy (empty: the default)."""
    if text and not (
        text.startswith(("rerun://", "rerun+http://", "rerun+https://")) and ":" in text.split("//", 1)[1]
    ):
        raise argparse.ArgumentTypeError(
            f"expected a Rerun URL like rerun+http://127.0.0.1:9876/proxy, but got {text!r}"
        )
    return text
