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
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from bench.contract.unit_config import UNIT_MAX_RATE_DEG_S, UnitConfig, carried_lsb_deg
from bench.errors import ScenarioError
from bench.model import files
from bench.model import scenario_file as sf
from bench.model.faults import FaultEvent, FaultPlan
from bench.model.limits import Limits, overridden
from bench.model.sensors import SensorErrors, SensorModel, Vibration
from bench.units import EARTH_RATE_RAD_S

AXES = ("x", "y", "z")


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
NAV_AXES = ("north", "east", "down")


def _angle(deg: float | None, rad: float | None, default: float = 0.0) -> float:
    return math.radians(deg) if deg is not None else rad if rad is not None else default


def _sine(t: sf.BodySine | sf.GimbalSine | sf.AccelSine, axes: tuple[str, ...], where: str) -> SineTerm:
    """A sine term: an axis angle (rad), or an acceleration (m/s^2)."""
    amplitude = t.amplitude_m_s2 if isinstance(t, sf.AccelSine) else _angle(t.amplitude_deg, t.amplitude_rad)
    term = SineTerm(
        axis=axes.index(t.axis),
        amplitude=amplitude,
        period_s=t.period_s,
        phase_rad=_angle(t.phase_deg, t.phase_rad),
        start_s=t.start_s,
        end_s=files.finite_or(t.end_s),
        clock=t.clock,
    )
    if term.end_s <= term.start_s:
        raise ScenarioError(f"{where}.end_s: expected end_s > start_s = {term.start_s:g}, but got {term.end_s:g}")
    return term


def _sensor(t: sf.SensorAxis, base: SensorErrors) -> SensorErrors:
    given: dict[str, Any] = {k: (tuple(v) if isinstance(v, list) else v) for k, v in t.model_dump().items()}
    return dataclasses.replace(base, **{k: v for k, v in given.items() if v is not None})


def _sensor_model(t: sf.Sensor) -> SensorModel:
    base = _sensor(t.all, SensorErrors())
    x, y, z = (_sensor(a, base) for a in (t.x, t.y, t.z))
    v = t.vibration
    vibration = Vibration(
        amplitude_deg=v.amplitude_deg, frequency_hz=v.frequency_hz, axes=(AXES.index(v.axes[0]), AXES.index(v.axes[1]))
    )
    return SensorModel(axes=(x, y, z), vibration=vibration, seed=t.seed)


def _integrator(t: sf.Integrator, source: str) -> dict[str, Any]:
    """The pulse-rebalanced integrators (SPEC 1): the threshold a pulse is sent at, in LSB (the report's
    1; 0.5 rounds), and where each axis's residual starts (within the threshold)."""
    th, r0 = t.threshold_lsb, tuple(t.residual_lsb)
    for i, r in enumerate(r0):
        if not -th < r < th:
            raise ScenarioError(
                f"{source}: integrator.residual_lsb: expected each within (-{th:g}, {th:g}) LSB, but got {r:g} on "
                f"{AXES[i]}"
            )
    return {"threshold_lsb": th, "residual0_lsb": (r0[0], r0[1], r0[2])}


def _unit(t: sf.Unit) -> UnitConfig:
    return UnitConfig(
        sample_period_us=0,  # the mission's (Scenario.unit_config)
        algorithm=t.algorithm,
        arithmetic=t.arithmetic,
        # rounded once to what HC_CONFIG carries: the integrators count with the LSB the unit is told
        lsb_deg=carried_lsb_deg(t.lsb_deg),
        rounding=t.rounding,
        orthonormalize=t.orthonormalize,
        update_divider=t.update_divider,
        count_correction=t.count_correction,
    )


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


def _motion(m: sf.Motion, sample_period_s: float, source: str) -> dict[str, Any]:
    pattern_s = files.finite_or(m.pattern_s)
    terms = tuple(_sine(x, AXES, f"{source}: motion.sine[{i}]") for i, x in enumerate(m.sine))
    gimbal = tuple(_sine(x, GIMBALS, f"{source}: motion.gimbal[{i}]") for i, x in enumerate(m.gimbal))
    # vehicle acceleration along NAV axes: amplitude_m_s2 sin(2 pi tau / period_s + phase)
    accel = tuple(_sine(x, NAV_AXES, f"{source}: motion.accel[{i}]") for i, x in enumerate(m.accel))
    if gimbal and terms:
        raise ScenarioError(f"{source}: motion.gimbal: give body-axis sine terms or rate-table gimbal angles, not both")
    _check_gimbal_edges(gimbal, source)
    quantize = None
    if m.quantized is not None:
        q = m.quantized
        quantize = Quantize(interval_s=q.interval_s, min_step_rad=_angle(q.min_step_deg, q.min_step_rad))
        if abs(quantize.interval_s - sample_period_s) > 1e-12:
            raise ScenarioError(
                f"{source}: motion.quantized.interval_s: expected mission.sample_period_s = {sample_period_s:g} (the "
                f"unit samples at the quantizing interval), but got {quantize.interval_s:g}"
            )
    for i, term in enumerate(terms):
        if term.clock == "pattern" and math.isfinite(term.end_s) and term.end_s > pattern_s:
            raise ScenarioError(
                f"{source}: motion.sine[{i}].end_s: expected at most motion.pattern_s = {pattern_s:g}, "
                f"but got {term.end_s:g}"
            )
    return {"pattern_s": pattern_s, "terms": terms, "gimbal": gimbal, "accel": accel, "quantize": quantize}


def _stops(given: list[sf.Stop], source: str) -> tuple[Stop, ...]:
    stops = sorted((Stop(start_s=t.start_s, duration_s=t.duration_s) for t in given), key=lambda st: st.start_s)
    for a, b in itertools.pairwise(stops):  # start_s is motion time: the motion stands still during a stop
        if b.start_s == a.start_s:
            raise ScenarioError(
                f"{source}: stop: two stops at {a.start_s:g} s of motion (give one, with the two durations summed)"
            )
    return tuple(stops)


def _plan(f: sf.Faults) -> FaultPlan:
    events = tuple(FaultEvent(kind=e.kind, at_s=e.at_s, count=e.count, delay_s=e.delay_s) for e in f.event)
    return FaultPlan(drop_rate=f.drop_rate, seed=f.seed, events=events)


def _limits(t: sf.LimitsT) -> Limits:
    return Limits(
        max_heading_error_deg=t.max_heading_error_deg,
        max_tilt_error_deg=t.max_tilt_error_deg,
        max_latency_ms=t.max_latency_ms,
        max_drift_deg_h=files.finite_or(t.max_drift_deg_h),
        max_ortho_error=files.finite_or(t.max_ortho_error),
        abort_heading_error_deg=files.finite_or(t.abort_heading_error_deg),
        max_clock_error_pct=t.max_clock_error_pct,
        requirements=tuple(sorted((k, v) for k, v in t.requirements.model_dump().items() if v is not None)),
    )


#: The fewest samples of ALIGN that estimate what BIAS_ESTIMATION asks for: the baseline and one increment
#: for BIAS (a mean), three increments for BIAS_AND_RATE (a line through the observed rates).
MIN_ALIGN_SAMPLES = {"none": 0, "bias": 2, "bias_and_rate": 4}


def parse(data: dict[str, Any], source: str = "<scenario>", path: Path | None = None) -> Scenario:
    """Validate a decoded TOML document as a :class:`~bench.model.scenario_file.ScenarioFile`, then the checks
    across its tables; errors name ``source`` and the key."""
    doc = files.validate(sf.ScenarioFile, data, source)
    mission = doc.mission
    fields: dict[str, Any] = {
        "name": doc.name,
        "path": path,
        "description": doc.description,
        "duration_s": mission.duration_s,
        "sample_period_s": mission.sample_period_s,
        "latitude_deg": mission.latitude_deg,
        "heading_deg": doc.initial.heading_deg,
        "pitch_deg": doc.initial.pitch_deg,
        "roll_deg": doc.initial.roll_deg,
        "align_s": doc.align.duration_s,
        "bias_estimation": doc.align.bias_estimation,
        "unit": _unit(doc.unit),
        **_integrator(doc.integrator, source),
        **_motion(doc.motion, mission.sample_period_s, source),
        "stops": _stops(doc.stop, source),
        "sensors": _sensor_model(doc.sensor),
        "faults": _plan(doc.faults),
        "limits": _limits(doc.limits),
    }
    period = fields["sample_period_s"]
    timed = [("mission.duration_s", fields["duration_s"]), ("align.duration_s", fields["align_s"])]
    timed += [("stop.start_s", st.start_s) for st in fields["stops"]]
    timed += [("stop.duration_s", st.duration_s) for st in fields["stops"]]
    for key, value in timed:
        if abs(value / period - round(value / period)) > 1e-6:
            raise ScenarioError(
                f"{source}: {key}: expected a whole number of samples of {period:g} s, but got {value:g}"
            )
    need = MIN_ALIGN_SAMPLES[fields["bias_estimation"]]
    if round(fields["align_s"] / period) < need:
        raise ScenarioError(
            f"{source}: align.duration_s: {fields['align_s']:g} s is too short for bias_estimation = "
            f"{fields['bias_estimation']!r}: expected at least {need * period:g} s ({need} samples of {period:g} s)"
        )
    return check(Scenario(**fields), source)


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
    data = files.read_toml(Path(path), "a scenario file")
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
    data = files.read_toml(p, "a scenario file (TOML)")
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
