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
import itertools
import math
import re
import tomllib
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from bench.contract.names import ALGORITHM, ARITHMETIC, BIAS_ESTIMATION, ROUNDING
from bench.contract.unit_config import POWER_ON, UNIT_MAX_RATE_DEG_S, UnitConfig, carried_lsb_deg
from bench.errors import ScenarioError
from bench.model.faults import FaultPlan, read_plan
from bench.model.limits import Limits, overridden, read_limits
from bench.model.sensors import SensorErrors, SensorModel, Vibration
from bench.model.toml_table import Table
from bench.units import EARTH_RATE_RAD_S

AXES = ("x", "y", "z")
ALGORITHMS = tuple(ALGORITHM.names())
ARITHMETICS = tuple(ARITHMETIC.names())
ROUNDINGS = tuple(ROUNDING.names())
BIAS_ESTIMATIONS = tuple(BIAS_ESTIMATION.names())


@dataclass(frozen=True)
class SineTerm:
    """``amplitude * sin(2 pi tau / period_s + phase_rad)`` added to one axis angle (or acceleration).

    ``tau`` is the time within the pattern (clock "pattern") or the mission time
    (clock "mission"); the term acts while ``start_s <= tau < end_s``.
    """

    axis: int
    amplitude: float  # rad for an angle term (terms, gimbal), m/s^2 for an acceleration term (accel)
    period_s: float
    phase_rad: float = 0.0
    start_s: float = 0.0
    end_s: float = math.inf
    clock: str = "pattern"


@dataclass(frozen=True)
class Stop:
    """A vehicle stop: ``duration_s`` standing still from motion time ``start_s`` (the bench commands STOP).
    Motion time stands still during a stop, so a later stop's ``start_s`` counts the motion only."""

    start_s: float
    duration_s: float


@dataclass(frozen=True)
class Quantize:
    """The report's quantized motion (SPEC 5): at each sampling instant every axis steps to its sine
    value if the step is at least ``min_step_rad``; truth and unit update only by those steps."""

    interval_s: float
    min_step_rad: float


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
    unit: UnitConfig  # [unit]: what HC_CONFIG tells the unit (its sample period is the mission's)
    pattern_s: float
    terms: tuple[SineTerm, ...]
    sensors: SensorModel = field(default_factory=SensorModel)
    gimbal: tuple[SineTerm, ...] = ()  # rate-table gimbal angles (axis 0 inner/roll, 1 middle/pitch, 2 outer/yaw)
    accel: tuple[SineTerm, ...] = ()  # vehicle acceleration in NAV (north, east, down), m/s^2
    stops: tuple[Stop, ...] = ()
    quantize: Quantize | None = None
    variant: str = ""
    faults: FaultPlan = field(default_factory=FaultPlan)
    limits: Limits = field(default_factory=Limits)
    threshold_lsb: float = 1.0  # [integrator]: a pulse at +-threshold (the report's 1 LSB; 0.5 rounds)
    residual0_lsb: tuple[float, float, float] = (0.0, 0.0, 0.0)  # where each integrator's residual starts

    @property
    def n_align(self) -> int:
        """Samples in the alignment period."""
        return round(self.align_s / self.sample_period_s)

    @property
    def n_samples(self) -> int:
        """Samples after the baseline sample at t = 0: alignment plus motion."""
        stopped = sum(s.duration_s for s in self.stops)
        return self.n_align + round((self.duration_s + stopped) / self.sample_period_s)

    @property
    def sample_period_us(self) -> int:
        return round(self.sample_period_s * 1e6)

    @property
    def unit_config(self) -> UnitConfig:
        """The configuration the unit must be in for this scenario (sent as HC_CONFIG)."""
        return dataclasses.replace(self.unit, sample_period_us=self.sample_period_us)

    @property
    def lsb_deg(self) -> float:
        """The integrators' LSB, deg: the one the unit is told (rounded once to what HC_CONFIG carries)."""
        return self.unit.lsb_deg

    def with_unit(self, **changes: Any) -> Scenario:
        """The scenario with some of [unit] changed."""
        return dataclasses.replace(self, unit=dataclasses.replace(self.unit, **changes))


GIMBALS = ("inner", "middle", "outer")


def _sine(t: Table, axes: tuple[str, ...] = AXES, amplitude_key: str | None = None) -> SineTerm:
    """A sine term: an axis angle (``amplitude_deg`` or ``amplitude_rad``), or with ``amplitude_key`` another
    quantity whose unit that key names."""
    axis = t.text("axis", choices=axes)
    term = SineTerm(
        axis=axes.index(axis),
        amplitude=t.angle_rad("amplitude") if amplitude_key is None else t.number(amplitude_key),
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


NAV_AXES = ("north", "east", "down")


def _sensor(t: Table, base: SensorErrors) -> SensorErrors:
    s = SensorErrors(
        bias_deg_h=t.number("bias_deg_h", base.bias_deg_h),
        bias_drift_deg_h_h=t.number("bias_drift_deg_h_h", base.bias_drift_deg_h_h),
        scale_factor=t.number("scale_factor", base.scale_factor, positive=True),
        asymmetry=t.number("asymmetry", base.asymmetry, lo=-1.0, hi=1.0),
        nonlinearity=t.number("nonlinearity", base.nonlinearity, lo=-1.0, hi=1.0),
        full_scale_deg_s=t.number("full_scale_deg_s", base.full_scale_deg_s, positive=True),
        hysteresis_deg_s=t.number("hysteresis_deg_s", base.hysteresis_deg_s, lo=0.0),
        cross_axis=t.vector("cross_axis", base.cross_axis),
        g_sensitivity_deg_h_g=t.vector("g_sensitivity_deg_h_g", base.g_sensitivity_deg_h_g),
        arw_deg_rt_h=t.number("arw_deg_rt_h", base.arw_deg_rt_h, lo=0.0),
    )
    t.done()
    return s


def _sensor_model(t: Table) -> SensorModel:
    base = _sensor(t.table("all"), SensorErrors())
    axes = tuple(_sensor(t.table(a), base) for a in AXES)
    vt = t.table("vibration")
    pair = vt.text("axes", "xy", choices=("xy", "yz", "xz"))
    vibration = Vibration(
        amplitude_deg=vt.number("amplitude_deg", 0.0, lo=0.0),
        frequency_hz=vt.number("frequency_hz", 0.0, lo=0.0),
        axes=(AXES.index(pair[0]), AXES.index(pair[1])),
    )
    vt.done()
    seed = t.integer("seed", 0)
    t.done()
    return SensorModel(axes=(axes[0], axes[1], axes[2]), vibration=vibration, seed=seed)


def _read(top: Table, name: str, read: Callable[[Table], dict[str, Any]]) -> dict[str, Any]:
    """The fields ``read`` takes from table ``name``; any other key of it is an error."""
    t = top.table(name)
    out = read(t)
    t.done()
    return out


def _mission(t: Table) -> dict[str, Any]:
    return {
        "duration_s": t.number("duration_s", positive=True),
        "sample_period_s": t.number("sample_period_s", 0.01, lo=1e-4, hi=1.0),
        "latitude_deg": t.number("latitude_deg", 45.0, lo=-90.0, hi=90.0),
    }


def _initial(t: Table) -> dict[str, Any]:
    return {
        "heading_deg": t.number("heading_deg", 0.0, lo=0.0, hi=360.0),
        "pitch_deg": t.number("pitch_deg", 0.0, lo=-90.0, hi=90.0),
        "roll_deg": t.number("roll_deg", 0.0, lo=-180.0, hi=180.0),
    }


def _align(t: Table) -> dict[str, Any]:
    return {
        "align_s": t.number("duration_s", 1.0, lo=0.0),
        "bias_estimation": t.text("bias_estimation", "none", choices=BIAS_ESTIMATIONS),
    }


def _integrator(t: Table) -> dict[str, Any]:
    """The pulse-rebalanced integrators (SPEC 1): the threshold a pulse is sent at, in LSB (the report's
    1; 0.5 rounds), and where each axis's residual starts (within the threshold)."""
    th = t.number("threshold_lsb", 1.0, lo=0.05, hi=1.0)
    r0 = t.vector("residual_lsb", (0.0, 0.0, 0.0))
    for i, r in enumerate(r0):
        if not -th < r < th:
            raise t.error("residual_lsb", f"expected each within (-{th:g}, {th:g}) LSB, but got {r:g} on {AXES[i]}")
    return {"threshold_lsb": th, "residual0_lsb": r0}


def _unit(t: Table) -> dict[str, Any]:
    unit = UnitConfig(
        sample_period_us=0,  # the mission's (Scenario.unit_config)
        algorithm=t.text("algorithm", "second_order", choices=ALGORITHMS),
        arithmetic=t.text("arithmetic", "double", choices=ARITHMETICS),
        # rounded once to what HC_CONFIG carries: the integrators count with the LSB the unit is told
        lsb_deg=carried_lsb_deg(t.number("lsb_deg", POWER_ON.lsb_deg, positive=True, hi=1.6777215)),
        rounding=t.text("rounding", "nearest", choices=ROUNDINGS),
        orthonormalize=t.flag("orthonormalize", False),
        update_divider=t.integer("update_divider", 1, lo=1, hi=8),
        count_correction=t.flag("count_correction", False),
    )
    return {"unit": unit}


def _check_gimbal_edges(gimbal: tuple[SineTerm, ...], source: str) -> None:
    """A rate table's gimbal angle cannot jump: every window edge must fall on a zero of its sine."""
    for i, g in enumerate(gimbal):
        for edge in (g.start_s, g.end_s):
            if not math.isfinite(edge) or (edge == 0 and not g.phase_rad):
                continue
            value_deg = math.degrees(g.amplitude * math.sin(2 * math.pi * edge / g.period_s + g.phase_rad))
            if abs(value_deg) > 1e-7:
                raise ScenarioError(
                    f"{source}: motion.gimbal[{i}]: a gimbal angle cannot jump: expected the sine to be 0 at "
                    f"{edge:g} s (the window edge), but it is {value_deg:.6g} deg"
                )


def _motion(top: Table, sample_period_s: float, source: str) -> dict[str, Any]:
    t = top.table("motion")
    pattern_s = t.number("pattern_s", math.inf, positive=True)
    terms = tuple(_sine(x) for x in t.tables("sine"))
    gimbal = tuple(_sine(x, GIMBALS) for x in t.tables("gimbal"))
    # vehicle acceleration along NAV axes: amplitude_m_s2 sin(2 pi tau / period_s + phase)
    accel = tuple(_sine(x, NAV_AXES, "amplitude_m_s2") for x in t.tables("accel"))
    if gimbal and terms:
        raise t.error("gimbal", "give body-axis sine terms or rate-table gimbal angles, not both")
    _check_gimbal_edges(gimbal, source)
    quantize = None
    if t.has("quantized"):
        q = t.table("quantized")
        quantize = Quantize(
            interval_s=q.number("interval_s", positive=True, hi=1.0), min_step_rad=q.angle_rad("min_step", 0.0)
        )
        q.done()
        if abs(quantize.interval_s - sample_period_s) > 1e-12:
            raise q.error(
                "interval_s",
                f"expected mission.sample_period_s = {sample_period_s:g} (the unit samples "
                f"at the quantizing interval), but got {quantize.interval_s:g}",
            )
    t.done()
    for i, term in enumerate(terms):
        if term.clock == "pattern" and math.isfinite(term.end_s) and term.end_s > pattern_s:
            raise ScenarioError(
                f"{source}: motion.sine[{i}].end_s: expected at most motion.pattern_s = {pattern_s:g}, "
                f"but got {term.end_s:g}"
            )
    return {"pattern_s": pattern_s, "terms": terms, "gimbal": gimbal, "accel": accel, "quantize": quantize}


def _stops(top: Table, source: str) -> tuple[Stop, ...]:
    stops = []
    for t in top.tables("stop"):
        stops.append(Stop(start_s=t.number("start_s", lo=0.0), duration_s=t.number("duration_s", positive=True)))
        t.done()
    stops.sort(key=lambda st: st.start_s)
    for a, b in itertools.pairwise(stops):  # start_s is motion time: the motion stands still during a stop
        if b.start_s == a.start_s:
            raise ScenarioError(
                f"{source}: stop: two stops at {a.start_s:g} s of motion (give one, with the two durations summed)"
            )
    return tuple(stops)


def parse(data: dict[str, Any], source: str = "<scenario>", path: Path | None = None) -> Scenario:
    """Validate a decoded TOML document, table by table; errors name ``source`` and the key."""
    top = Table(data, "", source)
    name = top.text("name")
    if not NAME_RE.fullmatch(name):
        raise top.error(
            "name", f"expected letters, digits, '_', '-' or '.' (it names the run's files), but got {name!r}"
        )
    fields: dict[str, Any] = {"name": name, "path": path, "description": top.text("description", "")}
    for table, read in (
        ("mission", _mission),
        ("initial", _initial),
        ("align", _align),
        ("unit", _unit),
        ("integrator", _integrator),
    ):
        fields |= _read(top, table, read)
    fields |= _motion(top, fields["sample_period_s"], source)
    fields["stops"] = _stops(top, source)
    fields["sensors"] = _sensor_model(top.table("sensor"))
    fields["faults"] = read_plan(top)
    fields["limits"] = read_limits(top)
    top.done()

    period = fields["sample_period_s"]
    timed = [("mission.duration_s", fields["duration_s"]), ("align.duration_s", fields["align_s"])]
    timed += [("stop.start_s", st.start_s) for st in fields["stops"]]
    timed += [("stop.duration_s", st.duration_s) for st in fields["stops"]]
    for key, value in timed:
        if abs(value / period - round(value / period)) > 1e-6:
            raise ScenarioError(
                f"{source}: {key}: expected a whole number of samples of {period:g} s, but got {value:g}"
            )
    return check(Scenario(**fields), source)


NAME_RE = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]*")
MAX_SAMPLES = 5_000_000  # a run is held in memory: about 300 bytes a sample


def rate_bound_deg_s(scn: Scenario) -> tuple[float, float, float]:
    """An upper bound of the body rates the motion makes, deg/s per axis (every sine at its peak at once)."""
    out = [0.0, 0.0, 0.0]
    for term in scn.terms:
        out[term.axis] += math.degrees(abs(term.amplitude) * 2.0 * math.pi / term.period_s)
    gimbal = sum(math.degrees(abs(g.amplitude) * 2.0 * math.pi / g.period_s) for g in scn.gimbal)
    out = [r + gimbal for r in out]  # a gimbal's rate reaches every body axis
    if scn.quantize is not None:  # a quantized step can be the whole swing of a window's sine
        for term in scn.terms:
            out[term.axis] = max(out[term.axis], 2.0 * math.degrees(abs(term.amplitude)) / scn.sample_period_s)
    bias = [abs(a.bias_deg_h) / 3600.0 + abs(a.bias_drift_deg_h_h) * 24.0 / 3600.0 for a in scn.sensors.axes]
    sf = [a.scale_factor * (1.0 + abs(a.asymmetry) + abs(a.nonlinearity)) for a in scn.sensors.axes]
    earth = math.degrees(EARTH_RATE_RAD_S)
    return (out[0] * sf[0] + bias[0] + earth, out[1] * sf[1] + bias[1] + earth, out[2] * sf[2] + bias[2] + earth)


def check(scn: Scenario, source: str | None = None) -> Scenario:
    """The checks that need the whole scenario: what the unit can take, what the run can hold, and that the
    stops and faults fall within the mission. Returns ``scn``; ScenarioError names the file and key."""
    where = source or str(scn.path or scn.name)
    if scn.n_samples + 1 > MAX_SAMPLES:
        hours = MAX_SAMPLES * scn.sample_period_s / 3600.0
        raise ScenarioError(
            f"{where}: mission.duration_s: {scn.n_samples + 1} samples, expected at most {MAX_SAMPLES} "
            f"({hours:.1f} h at {scn.sample_period_s:g} s)"
        )
    for axis, rate in zip("xyz", rate_bound_deg_s(scn), strict=True):
        if rate > UNIT_MAX_RATE_DEG_S:
            raise ScenarioError(
                f"{where}: motion: the rate about {axis} can reach {rate:.0f} deg/s, beyond the "
                f"{UNIT_MAX_RATE_DEG_S:g} deg/s the unit takes as plausible (faster counts are a corrupted frame)"
            )
        counts = rate * scn.sample_period_s / scn.lsb_deg
        if counts > 32767:
            raise ScenarioError(
                f"{where}: motion: up to {counts:.0f} counts a sample about {axis}, beyond what a 16-bit counter "
                f"tells (32767): shorten mission.sample_period_s or raise unit.lsb_deg"
            )
    motion_end = scn.duration_s
    for i, st in enumerate(scn.stops):
        if st.start_s >= motion_end:
            raise ScenarioError(
                f"{where}: stop[{i}].start_s: expected a time within the motion (before {motion_end:g} s), "
                f"but got {st.start_s:g}"
            )
    check_faults(scn, scn.faults, where)
    return scn


def fault_samples(scn: Scenario) -> tuple[int, int]:
    """The first and last sample a fault may touch: neither the baseline, ALIGN, nor the last sample."""
    return scn.n_align + 2, scn.n_samples - 1


def check_faults(scn: Scenario, plan: FaultPlan, where: str) -> None:
    """Every fault of ``plan`` on samples of the motion (:func:`fault_samples`)."""
    period = scn.sample_period_s
    first, last = fault_samples(scn)
    for i, ev in enumerate(plan.events):
        k0 = round(ev.at_s / period)
        if not (first <= k0 and k0 + ev.span - 1 <= last):
            raise ScenarioError(
                f"{where}: faults.event[{i}] ({ev.kind} at {ev.at_s:g} s x{ev.count}): expected samples of the "
                f"motion, {first * period:g} s to {last * period:g} s"
            )


def with_duration(scn: Scenario, duration_s: float) -> Scenario:
    """The scenario with another motion duration (checked like the file's)."""
    n = duration_s / scn.sample_period_s
    if not duration_s > 0 or abs(n - round(n)) > 1e-6:
        raise ScenarioError(
            f"{scn.path or scn.name}: duration {duration_s:g} s: expected a positive whole number of "
            f"{scn.sample_period_s:g} s samples"
        )
    return check(dataclasses.replace(scn, duration_s=duration_s))


def merge(base: dict[str, Any], over: dict[str, Any]) -> dict[str, Any]:
    out = dict(base)
    for k, v in over.items():
        out[k] = merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def variants(path: str | Path) -> list[str]:
    """Names of the variants a scenario file defines (its ``[variant.NAME]`` tables)."""
    try:
        data = tomllib.loads(Path(path).read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
        raise ScenarioError(f"{path}: cannot read its variants: {exc}") from None
    v = data.get("variant", {})
    return sorted(v) if isinstance(v, dict) else []


def with_limits(scn: Scenario, overrides: list[str]) -> Scenario:
    """The scenario with some pass criteria changed: ``NAME=VALUE`` items naming fields of [limits]."""
    return dataclasses.replace(scn, limits=overridden(scn.limits, overrides)) if overrides else scn


def load(
    path: str | Path,
    variant: str | None = None,
    overrides: dict[str, Any] | None = None,
    by: str = "",
    unset: tuple[str, ...] = (),
) -> Scenario:
    """Read and validate a scenario file, or one of its variants: ``[variant.NAME]`` tables
    override the base document key by key (``path.toml:NAME`` names one too). ``overrides``: tables
    over those again, as a variant's (``by`` names where they come from in the messages); ``unset``: dotted
    keys then taken out (``motion.quantized``: the motion as it is, not stepped)."""
    text_path = str(path)
    if variant is None and ":" in Path(text_path).name:
        text_path, _, variant = text_path.rpartition(":")
    p = Path(text_path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise ScenarioError(f"{p}: cannot read: {exc.strerror}") from exc
    except UnicodeDecodeError as exc:
        raise ScenarioError(f"{p}: not UTF-8 text (byte {exc.start}): expected a TOML file") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{p}: not valid TOML: {exc}") from exc
    table = data.pop("variant", {})
    if not isinstance(table, dict):
        raise ScenarioError(f"{p}: variant: expected tables [variant.NAME]")
    source = str(p)
    if variant:
        if variant not in table:
            raise ScenarioError(f"{p}: no variant {variant!r} (it has: {', '.join(sorted(table)) or 'none'})")
        data = merge(data, table[variant])
        source = f"{p} variant {variant}"
    if overrides:
        data = merge(data, overrides)
        source = f"{source} as {by or 'overridden'}"
    for key in unset:  # the document is this call's own (parsed above): taken out in place
        *parents, last = key.split(".")
        node: Any = data
        for part in parents:
            node = node.get(part) if isinstance(node, dict) else None
        if not isinstance(node, dict) or last not in node:
            raise ScenarioError(f"{source}: unset {key}: the scenario has no such key")
        del node[last]
    scn = parse(data, source, p)
    return dataclasses.replace(scn, variant=variant or "")
