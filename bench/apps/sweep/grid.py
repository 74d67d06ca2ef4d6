"""The grid of error budgets: its keys, the nominal sigmas, parsing ``--grid KEY=V1,V2``, its points
and their keys (the words are those of :mod:`bench.apps.sweep`).
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Mapping, Sequence

from bench.contract.names import ALGORITHM, ARITHMETIC
from bench.errors import BenchError

#: One-sigma sensor errors of the nominal specification (report Sections 4, 6), per axis.
NOMINAL_SIGMA: dict[str, float] = {
    "bias_deg_h": 1.0,
    "scale_factor": 0.005,  # 0.5 %: the drawn scale factor is 1 + N(0, sigma)
    "asymmetry": 0.0002,  # 0.02 % (SPEC 4: the matching needed)
    "nonlinearity": 0.0001,  # 0.01 % (SPEC 4: realistic)
    "bias_drift_deg_h_h": 0.1,
}


#: Grid keys: the sigmas, their common multiplier, and the unit's settings.
NUMERIC_KEYS = (*NOMINAL_SIGMA, "scale")


CHOICE_KEYS: dict[str, tuple[str, ...]] = {
    "algorithm": tuple(ALGORITHM.names()),
    "arithmetic": tuple(ARITHMETIC.names()),
}


GRID_KEYS = (*NUMERIC_KEYS, *CHOICE_KEYS)


DEFAULT_GRID: dict[str, tuple[float | str, ...]] = {"scale": (0.1, 0.25, 0.5, 1.0, 2.0)}


#: The errors drawn per mission, in the order they are drawn: axis X's five, then Y's, then Z's.
DRAWN = tuple(f"{axis}_{key}" for axis in "xyz" for key in NOMINAL_SIGMA)


Point = dict[str, float | str]


def parse_grid(items: Sequence[str]) -> dict[str, tuple[float | str, ...]]:
    """``KEY=V1,V2,...`` items -> {key: values}; BenchError naming the item for anything wrong."""
    grid: dict[str, tuple[float | str, ...]] = {}
    for item in items:
        key, eq, text = item.partition("=")
        key = key.strip()
        where = f"--grid {item!r}"
        if not eq:
            raise BenchError(f"{where}: expected KEY=V1,V2,... (keys: {', '.join(GRID_KEYS)})")
        if key not in GRID_KEYS:
            raise BenchError(f"{where}: unknown key {key!r} (keys: {', '.join(GRID_KEYS)})")
        if key in grid:
            raise BenchError(f"{where}: {key} given twice")
        words = [w.strip() for w in text.split(",")]
        if not text.strip() or any(not w for w in words):
            raise BenchError(f"{where}: an empty value (give {key}=V1,V2,...)")
        values: list[float | str] = []
        for w in words:
            if key in CHOICE_KEYS:
                if w not in CHOICE_KEYS[key]:
                    raise BenchError(f"{where}: no {key} {w!r} (one of {', '.join(CHOICE_KEYS[key])})")
                values.append(w)
                continue
            try:
                v = float(w)
            except ValueError:
                raise BenchError(f"{where}: {w!r} is not a number") from None
            if not math.isfinite(v) or v < 0 or (key == "scale" and v == 0):
                raise BenchError(f"{where}: {w!r}: a {key} must be {'> 0' if key == 'scale' else '>= 0'} and finite")
            values.append(v)
        if len(set(values)) != len(values):
            raise BenchError(f"{where}: a value given twice")
        grid[key] = tuple(values)
    return grid or dict(DEFAULT_GRID)


def points(grid: Mapping[str, Sequence[float | str]]) -> list[Point]:
    """Every combination, the first key slowest."""
    keys = list(grid)
    return [dict(zip(keys, combo, strict=True)) for combo in itertools.product(*(grid[k] for k in keys))]


def point_key(point: Point) -> str:
    """A point's canonical name (keys sorted, numbers by repr): its seeds and part files hang on it."""
    return ",".join(f"{k}={v!r}" if isinstance(v, float) else f"{k}={v}" for k, v in sorted(point.items()))


def sigmas(point: Point) -> dict[str, float]:
    """The point's one-sigma per error, per axis."""
    scale = float(point.get("scale", 1.0))
    return {k: float(point.get(k, nominal)) * scale for k, nominal in NOMINAL_SIGMA.items()}


def point_key_grid(grid: Mapping[str, Sequence[float | str]]) -> list[str]:
    return [point_key(p) for p in points(grid)]
