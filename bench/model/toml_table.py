"""One TOML table of a scenario file being read and checked, key by key: what was used is remembered (a key
nobody asked for is an error), and every error names the file and the key (with a near miss suggested).
Angles may be given in deg or rad (``NAME_deg`` / ``NAME_rad``); numbers are checked against their ranges.
"""

from __future__ import annotations

import difflib
import math
from typing import Any

from bench.errors import ScenarioError


class Table:
    """One TOML table being read: remembers which keys were used, names the file and key in errors."""

    def __init__(self, data: Any, where: str, source: str) -> None:
        if not isinstance(data, dict):
            raise ScenarioError(f"{source}: {where}: expected a table, but got {type(data).__name__}")
        self.data: dict[str, Any] = data
        self.where = where
        self.source = source
        self.used: set[str] = set()

    def _key(self, key: str) -> str:
        return f"{self.where}.{key}" if self.where else key

    def error(self, key: str, message: str) -> ScenarioError:
        return ScenarioError(f"{self.source}: {self._key(key)}: {message}")

    def has(self, key: str) -> bool:
        return key in self.data

    def number(
        self,
        key: str,
        default: float | None = None,
        *,
        positive: bool = False,
        lo: float = -math.inf,
        hi: float = math.inf,
    ) -> float:
        self.used.add(key)
        if key not in self.data:
            if default is None:
                stem = key.rsplit("_", 1)[0]
                other = [k for k in self.data if k.startswith(stem + "_") or k == stem]
                other += difflib.get_close_matches(key, [k for k in self.data if k not in other], n=1)
                hint = (
                    f"; the table has an unknown key {other[0]!r}: the unit is part of the name, expected {key}"
                    if other
                    else ""
                )
                raise self.error(key, f"missing (expected a number){hint}")
            return default
        v = self.data[key]
        if isinstance(v, bool) or not isinstance(v, int | float):
            raise self.error(key, f"expected a number, but got {v!r}")
        x = float(v)
        if not math.isfinite(x):
            raise self.error(key, f"expected a finite number, but got {v!r}")
        if positive and x <= 0:
            raise self.error(key, f"expected a positive number, but got {v!r}")
        if not lo <= x <= hi:
            raise self.error(key, f"expected a number in [{lo:g}, {hi:g}], but got {v!r}")
        return x

    def integer(self, key: str, default: int, *, lo: int = 0, hi: int = 2**31 - 1) -> int:
        x = self.number(key, float(default), lo=lo, hi=hi)
        if x != int(x):
            raise self.error(key, f"expected a whole number, but got {self.data[key]!r}")
        return int(x)

    def text(self, key: str, default: str | None = None, choices: tuple[str, ...] | None = None) -> str:
        self.used.add(key)
        if key not in self.data:
            if default is None:
                raise self.error(key, "missing (expected a string)")
            return default
        v = self.data[key]
        if not isinstance(v, str):
            raise self.error(key, f"expected a string, but got {v!r}")
        if choices is not None and v not in choices:
            raise self.error(key, f"expected one of {', '.join(choices)}, but got {v!r}")
        return v

    def flag(self, key: str, default: bool) -> bool:
        self.used.add(key)
        v = self.data.get(key, default)
        if not isinstance(v, bool):
            raise self.error(key, f"expected true or false, but got {v!r}")
        return v

    def vector(self, key: str, default: tuple[float, float, float]) -> tuple[float, float, float]:
        self.used.add(key)
        v = self.data.get(key, list(default))
        if not (
            isinstance(v, list)
            and len(v) == 3
            and all(isinstance(x, int | float) and not isinstance(x, bool) for x in v)
        ):
            raise self.error(key, f"expected three numbers [x, y, z], but got {v!r}")
        return (float(v[0]), float(v[1]), float(v[2]))

    def table(self, key: str) -> Table:
        self.used.add(key)
        return Table(self.data.get(key, {}), self._key(key), self.source)

    def tables(self, key: str) -> list[Table]:
        self.used.add(key)
        items = self.data.get(key, [])
        if not isinstance(items, list):
            raise self.error(key, f"expected an array of tables ([[{self._key(key)}]]), but got {items!r}")
        return [Table(item, f"{self._key(key)}[{i}]", self.source) for i, item in enumerate(items)]

    def angle_rad(self, stem: str, default: float | None = None) -> float:
        """``stem_deg`` or ``stem_rad`` (exactly one), in radians."""
        has_deg, has_rad = self.has(f"{stem}_deg"), self.has(f"{stem}_rad")
        if has_deg and has_rad:
            raise self.error(f"{stem}_deg", f"give {stem}_deg or {stem}_rad, not both")
        if has_deg:
            return math.radians(self.number(f"{stem}_deg"))
        if has_rad or default is None:
            return self.number(f"{stem}_rad", default)
        return default

    def done(self) -> None:
        unknown = sorted(set(self.data) - self.used)
        if unknown:
            raise self.error(unknown[0], f"unknown key (expected one of {', '.join(sorted(self.used))})")
