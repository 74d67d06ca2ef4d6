"""A scenario file (``scenarios/*.toml``) as a typed, nested model: what each table may hold, its units in
the key names, its ranges. :mod:`bench.model.scenario` reads a file into it (:mod:`bench.model.files`) and
makes the run's :class:`~bench.model.scenario.Scenario`; its JSON Schema is ``schemas/scenario.schema.json``.

Angles of a sine term may be given in deg or rad (``amplitude_deg`` / ``amplitude_rad``), never both; a key
left out is the model's default (``None``: none, or the ``[sensor.all]`` value for a sensor axis).
"""

from __future__ import annotations

from typing import Annotated, Any

from pydantic import BaseModel, Field, model_validator

from bench.contract.names import ALGORITHM, ARITHMETIC, BIAS_ESTIMATION, ROUNDING
from bench.model.faults import KINDS
from bench.model.files import STRICT, Named, OneOf
from bench.model.limits import LIMIT_NAMES, REQUIREMENT_KEYS

ALGORITHMS = tuple(ALGORITHM.names())
ARITHMETICS = tuple(ARITHMETIC.names())
ROUNDINGS = tuple(ROUNDING.names())
BIAS_ESTIMATIONS = tuple(BIAS_ESTIMATION.names())
LSB_MAX_DEG = 1.6777215  # HC_CONFIG.INTEG_LSB's 24 bits of 1e-7 deg

Vector = Annotated[list[float], Field(min_length=3, max_length=3)]


class Table(BaseModel):
    model_config = STRICT


def _one_unit(t: Any, stem: str) -> Any:
    if isinstance(t, dict) and f"{stem}_deg" in t and f"{stem}_rad" in t:
        raise ValueError(f"{stem}_deg: give {stem}_deg or {stem}_rad, not both")
    return t


class Mission(Table):
    duration_s: float = Field(gt=0, description="How long the motion runs, s (after ALIGN).")
    sample_period_s: float = Field(0.01, ge=1e-4, le=1.0, description="Counter sampling period, s.")
    latitude_deg: float = Field(45.0, ge=-90.0, le=90.0)


class Initial(Table):
    heading_deg: float = Field(0.0, ge=0.0, le=360.0)
    pitch_deg: float = Field(0.0, ge=-90.0, le=90.0)
    roll_deg: float = Field(0.0, ge=-180.0, le=180.0)


class Align(Table):
    duration_s: float = Field(1.0, ge=0.0, description="ALIGN: the vehicle stands still this long, s.")
    bias_estimation: Annotated[str, OneOf(BIAS_ESTIMATIONS)] = "none"


class Unit(Table):
    """[unit]: what HC_CONFIG tells the unit (its sample period is the mission's)."""

    algorithm: Annotated[str, OneOf(ALGORITHMS)] = "second_order"
    arithmetic: Annotated[str, OneOf(ARITHMETICS)] = "double"
    lsb_deg: float = Field(0.06, gt=0.0, le=LSB_MAX_DEG, description="The integrators' LSB, deg.")
    rounding: Annotated[str, OneOf(ROUNDINGS)] = "nearest"
    orthonormalize: bool = False
    update_divider: int = Field(1, ge=1, le=8)
    count_correction: bool = False


class Integrator(Table):
    threshold_lsb: float = Field(1.0, ge=0.05, le=1.0, description="A pulse at +-threshold (1: the report's).")
    residual_lsb: Vector = Field(default_factory=lambda: [0.0, 0.0, 0.0])


class _Sine(Table):
    period_s: float = Field(gt=0)
    phase_deg: float | None = None
    phase_rad: float | None = None
    start_s: float = Field(0.0, ge=0.0)
    end_s: float | None = None
    clock: Annotated[str, OneOf(("pattern", "mission"))] = "pattern"

    @model_validator(mode="before")
    @classmethod
    def _units(cls, t: Any) -> Any:
        return _one_unit(_one_unit(t, "phase"), "amplitude")


class _AngleSine(_Sine):
    amplitude_deg: float | None = None
    amplitude_rad: float | None = None

    @model_validator(mode="after")
    def _amplitude(self) -> _AngleSine:
        if self.amplitude_deg is None and self.amplitude_rad is None:
            raise ValueError("amplitude_rad: missing (give amplitude_deg or amplitude_rad)")
        return self


class BodySine(_AngleSine):
    """A sine term of a body axis angle: amplitude sin(2 pi tau / period_s + phase)."""

    axis: Annotated[str, OneOf(("x", "y", "z"))]


class GimbalSine(_AngleSine):
    """A rate table's gimbal angle (inner: roll, middle: pitch, outer: yaw)."""

    axis: Annotated[str, OneOf(("inner", "middle", "outer"))]


class AccelSine(_Sine):
    """The vehicle's acceleration along a NAV axis, m/s^2."""

    axis: Annotated[str, OneOf(("north", "east", "down"))]
    amplitude_m_s2: float


class Quantized(Table):
    interval_s: float = Field(gt=0, le=1.0)
    min_step_deg: float | None = None
    min_step_rad: float | None = None

    @model_validator(mode="before")
    @classmethod
    def _units(cls, t: Any) -> Any:
        return _one_unit(t, "min_step")


class Motion(Table):
    pattern_s: float | None = Field(None, gt=0, description="The pattern repeats every pattern_s (none: never).")
    sine: list[BodySine] = []
    gimbal: list[GimbalSine] = []
    accel: list[AccelSine] = []
    quantized: Quantized | None = None


class Stop(Table):
    start_s: float = Field(ge=0.0, description="Motion time the stop begins at, s.")
    duration_s: float = Field(gt=0)


class SensorAxis(Table):
    """One rate sensor's errors (left out: [sensor.all]'s, or none)."""

    bias_deg_h: float | None = None
    bias_drift_deg_h_h: float | None = None
    scale_factor: float | None = Field(None, gt=0)
    asymmetry: float | None = Field(None, ge=-1.0, le=1.0)
    nonlinearity: float | None = Field(None, ge=-1.0, le=1.0)
    full_scale_deg_s: float | None = Field(None, gt=0)
    hysteresis_deg_s: float | None = Field(None, ge=0.0)
    cross_axis: Vector | None = None
    g_sensitivity_deg_h_g: Vector | None = None
    arw_deg_rt_h: float | None = Field(None, ge=0.0)


class Vibration(Table):
    amplitude_deg: float = Field(0.0, ge=0.0)
    frequency_hz: float = Field(0.0, ge=0.0)
    axes: Annotated[str, OneOf(("xy", "yz", "xz"))] = "xy"


class Sensor(Table):
    all: SensorAxis = SensorAxis()
    x: SensorAxis = SensorAxis()
    y: SensorAxis = SensorAxis()
    z: SensorAxis = SensorAxis()
    vibration: Vibration = Vibration()
    seed: int = Field(0, ge=0, le=2**31 - 1)


class FaultEventT(Table):
    kind: Annotated[str, OneOf(KINDS)]
    at_s: float = Field(ge=0.0)
    count: int = Field(1, ge=1, le=1_000_000)
    delay_s: float = Field(0.05, ge=0.0, le=10.0)


class Faults(Table):
    drop_rate: float = Field(0.0, ge=0.0, le=0.5)
    seed: int = Field(0, ge=0, le=2**31 - 1)
    event: list[FaultEventT] = []


RequirementId = Annotated[str, Named(64)]


class Requirements(Table):
    """[limits.requirements]: the requirement id each measurement checks."""

    max_heading_error_deg: RequirementId | None = None
    max_tilt_error_deg: RequirementId | None = None
    max_latency_ms: RequirementId | None = None
    max_drift_deg_h: RequirementId | None = None
    max_ortho_error: RequirementId | None = None
    bias_error_deg_h: RequirementId | None = None
    bias_rate_error_deg_h2: RequirementId | None = None
    missing_replies: RequirementId | None = None
    unit_counters: RequirementId | None = None
    unit_clock_error_pct: RequirementId | None = None


class LimitsT(Table):
    """[limits]: the pass criteria (left out: the default, or none)."""

    max_heading_error_deg: float = Field(0.1, gt=0)
    max_tilt_error_deg: float = Field(0.1, gt=0)
    max_latency_ms: float = Field(100.0, gt=0)
    max_drift_deg_h: float | None = Field(None, gt=0)
    max_ortho_error: float | None = Field(None, gt=0)
    abort_heading_error_deg: float | None = Field(None, gt=0)
    max_clock_error_pct: float = Field(1.0, gt=0)
    requirements: Requirements = Requirements()


assert tuple(n for n in LimitsT.model_fields if n != "requirements") == LIMIT_NAMES
assert tuple(Requirements.model_fields) == REQUIREMENT_KEYS


class ScenarioFile(Table):
    """A scenario: t = 0 is the start of ALIGN; the vehicle stands still for align.duration_s, then the motion
    runs for mission.duration_s."""

    name: Annotated[str, Named(64)]
    description: str = Field("", max_length=2000)
    mission: Mission
    initial: Initial = Initial()
    align: Align = Align()
    unit: Unit = Unit()
    integrator: Integrator = Integrator()
    motion: Motion = Motion()
    stop: list[Stop] = []
    sensor: Sensor = Sensor()
    faults: Faults = Faults()
    limits: LimitsT = LimitsT()
    variant: dict[Annotated[str, Named(64)], dict[str, Any]] = Field(
        default_factory=dict, description="[variant.NAME]: tables over the base document, key by key."
    )
