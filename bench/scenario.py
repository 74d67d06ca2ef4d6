"""Scenario files (``scenarios/*.toml``) -> frozen, validated dataclasses.

Everything is checked before anything is sent: a bad file raises
:class:`ScenarioError` naming the file, the key and what was expected.
Units are in the key names (``_s``, ``_deg``, ``_rad``, ``_deg_h``); an angle
amplitude may be given in degrees or radians, never both.

Timeline: t = 0 is the start of ALIGN; the vehicle stands still for
``align.duration_s``, then the motion runs for ``mission.duration_s``.
Motion is given per body axis as a sum of sine terms of the axis angle
(SPEC 5), each optionally limited to a window of a repeating pattern.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from bench.errors import ScenarioError

AXES = ("x", "y", "z")
ALGORITHMS = ("first_order", "second_order", "exact", "coning_1_12", "coning_two_previous", "inertial_appendix_b")
ARITHMETICS = ("double", "float", "fixed32", "fixed24")
ROUNDINGS = ("truncate", "nearest")
BIAS_ESTIMATIONS = ("none", "bias", "bias_and_rate")


@dataclass(frozen=True)
class SineTerm:
    """``amplitude_rad * sin(2 pi tau / period_s + phase_rad)`` added to one axis angle.

    ``tau`` is the time within the pattern (clock "pattern") or the mission time
    (clock "mission"); the term acts while ``start_s <= tau < end_s``.
    """

    axis: int
    amplitude_rad: float
    period_s: float
    phase_rad: float = 0.0
    start_s: float = 0.0
    end_s: float = math.inf
    clock: str = "pattern"


@dataclass(frozen=True)
class SensorErrors:
    """Per-axis sensor errors (issue 4 extends these)."""

    bias_deg_h: float = 0.0
    scale_factor: float = 1.0


@dataclass(frozen=True)
class Limits:
    max_heading_error_deg: float = 0.1
    max_tilt_error_deg: float = 0.1
    max_latency_ms: float = 100.0


@dataclass(frozen=True)
class Scenario:
    name: str
    path: Path | None
    description: str
    duration_s: float
    sample_period_s: float
    latitude_deg: float
    heading_deg: float
    pitch_deg: float
    roll_deg: float
    align_s: float
    bias_estimation: str
    algorithm: str
    arithmetic: str
    lsb_deg: float
    rounding: str
    orthonormalize: bool
    update_divider: int
    pattern_s: float
    terms: tuple[SineTerm, ...]
    sensors: tuple[SensorErrors, SensorErrors, SensorErrors] = field(
        default=(SensorErrors(), SensorErrors(), SensorErrors())
    )
    limits: Limits = Limits()

    @property
    def n_align(self) -> int:
        """Samples in the alignment period."""
        return round(self.align_s / self.sample_period_s)

    @property
    def n_samples(self) -> int:
        """Samples after the baseline sample at t = 0: alignment plus motion."""
        return self.n_align + round(self.duration_s / self.sample_period_s)

    @property
    def sample_period_us(self) -> int:
        return round(self.sample_period_s * 1e6)


class _Table:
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
                other = [k for k in self.data if k.startswith(stem + "_")]
                hint = f"; got {other[0]}: the unit is part of the name, expected {key}" if other else ""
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

    def table(self, key: str) -> _Table:
        self.used.add(key)
        return _Table(self.data.get(key, {}), self._key(key), self.source)

    def tables(self, key: str) -> list[_Table]:
        self.used.add(key)
        items = self.data.get(key, [])
        if not isinstance(items, list):
            raise self.error(key, f"expected an array of tables ([[{self._key(key)}]]), but got {items!r}")
        return [_Table(item, f"{self._key(key)}[{i}]", self.source) for i, item in enumerate(items)]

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


def _sine(t: _Table) -> SineTerm:
    axis = t.text("axis", choices=AXES)
    term = SineTerm(
        axis=AXES.index(axis),
        amplitude_rad=t.angle_rad("amplitude"),
        period_s=t.number("period_s", positive=True),
        phase_rad=t.angle_rad("phase", 0.0),
        start_s=t.number("start_s", 0.0, lo=0.0),
        end_s=t.number("end_s", math.inf),
        clock=t.text("clock", "pattern", choices=("pattern", "mission")),
    )
    if term.end_s <= term.start_s:
        raise t.error("end_s", f"expected end_s > start_s = {term.start_s:g}, but got {term.end_s:g}")
    t.done()
    return term


def _sensor(t: _Table) -> SensorErrors:
    s = SensorErrors(
        bias_deg_h=t.number("bias_deg_h", 0.0),
        scale_factor=t.number("scale_factor", 1.0, positive=True),
    )
    t.done()
    return s


def parse(data: dict[str, Any], source: str = "<scenario>", path: Path | None = None) -> Scenario:
    """Validate a decoded TOML document; errors name ``source``."""
    top = _Table(data, "", source)
    name = top.text("name")
    description = top.text("description", "")

    mission = top.table("mission")
    duration_s = mission.number("duration_s", positive=True)
    sample_period_s = mission.number("sample_period_s", 0.01, lo=1e-4, hi=1.0)
    latitude_deg = mission.number("latitude_deg", 45.0, lo=-90.0, hi=90.0)
    mission.done()

    initial = top.table("initial")
    heading_deg = initial.number("heading_deg", 0.0, lo=0.0, hi=360.0)
    pitch_deg = initial.number("pitch_deg", 0.0, lo=-90.0, hi=90.0)
    roll_deg = initial.number("roll_deg", 0.0, lo=-180.0, hi=180.0)
    initial.done()

    align = top.table("align")
    align_s = align.number("duration_s", 1.0, lo=0.0)
    bias_estimation = align.text("bias_estimation", "none", choices=BIAS_ESTIMATIONS)
    align.done()

    unit = top.table("unit")
    algorithm = unit.text("algorithm", "second_order", choices=ALGORITHMS)
    arithmetic = unit.text("arithmetic", "double", choices=ARITHMETICS)
    lsb_deg = unit.number("lsb_deg", 0.06, positive=True, hi=1.6777215)
    rounding = unit.text("rounding", "nearest", choices=ROUNDINGS)
    orthonormalize = unit.flag("orthonormalize", False)
    divider = unit.number("update_divider", 1, lo=1, hi=8)
    if divider != int(divider):
        raise unit.error("update_divider", f"expected a whole number of samples 1..8, but got {divider:g}")
    unit.done()

    motion = top.table("motion")
    pattern_s = motion.number("pattern_s", math.inf, positive=True)
    terms = tuple(_sine(t) for t in motion.tables("sine"))
    motion.done()
    for i, term in enumerate(terms):
        if term.clock == "pattern" and math.isfinite(term.end_s) and term.end_s > pattern_s:
            raise ScenarioError(
                f"{source}: motion.sine[{i}].end_s: expected at most motion.pattern_s = {pattern_s:g}, "
                f"but got {term.end_s:g}"
            )

    sensor = top.table("sensor")
    sensors = tuple(_sensor(sensor.table(a)) for a in AXES)
    sensor.done()

    lim = top.table("limits")
    limits = Limits(
        max_heading_error_deg=lim.number("max_heading_error_deg", 0.1, positive=True),
        max_tilt_error_deg=lim.number("max_tilt_error_deg", 0.1, positive=True),
        max_latency_ms=lim.number("max_latency_ms", 100.0, positive=True),
    )
    lim.done()
    top.done()

    for key, value in (("mission.duration_s", duration_s), ("align.duration_s", align_s)):
        if abs(value / sample_period_s - round(value / sample_period_s)) > 1e-6:
            raise ScenarioError(
                f"{source}: {key}: expected a whole number of samples of {sample_period_s:g} s, but got {value:g}"
            )

    return Scenario(
        name=name,
        path=path,
        description=description,
        duration_s=duration_s,
        sample_period_s=sample_period_s,
        latitude_deg=latitude_deg,
        heading_deg=heading_deg,
        pitch_deg=pitch_deg,
        roll_deg=roll_deg,
        align_s=align_s,
        bias_estimation=bias_estimation,
        algorithm=algorithm,
        arithmetic=arithmetic,
        lsb_deg=lsb_deg,
        rounding=rounding,
        orthonormalize=orthonormalize,
        update_divider=int(divider),
        pattern_s=pattern_s,
        terms=terms,
        sensors=(sensors[0], sensors[1], sensors[2]),
        limits=limits,
    )


def with_duration(scn: Scenario, duration_s: float) -> Scenario:
    """The scenario with another motion duration (checked like the file's)."""
    n = duration_s / scn.sample_period_s
    if not duration_s > 0 or abs(n - round(n)) > 1e-6:
        raise ScenarioError(
            f"{scn.path or scn.name}: duration {duration_s:g} s: expected a positive whole number of "
            f"{scn.sample_period_s:g} s samples"
        )
    return dataclasses.replace(scn, duration_s=duration_s)


def load(path: str | Path) -> Scenario:
    """Read and validate a scenario file."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise ScenarioError(f"{p}: cannot read: {exc.strerror}") from exc
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{p}: not valid TOML: {exc}") from exc
    return parse(data, str(p), p)
