"""The input files other than a scenario, as typed models (read by :mod:`bench.model.files`): a campaign
(``campaigns/*.toml``), its list of equivalent mutants (``*.equivalent.toml``), a python-can bus
configuration (``--bus-config``, INI) and a run's manifest (``STEM.manifest.json``, what ``bench replay``
rebuilds the run from). Times in s; names and ids of the safe character set (:class:`~bench.model.files.Named`).
"""

from __future__ import annotations

import re
from typing import Annotated, Any

from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from bench.model.faults import KINDS
from bench.model.files import STRICT, Named, OneOf
from bench.model.scenario_file import LimitsT, Requirements

Name = Annotated[str, Named(64)]


class Table(BaseModel):
    model_config = STRICT


# ---------------------------------------------------------------- a campaign


class CaseLimits(Table):
    """A case's limits over its scenario's (each a positive number)."""

    max_heading_error_deg: float | None = Field(None, gt=0)
    max_tilt_error_deg: float | None = Field(None, gt=0)
    max_latency_ms: float | None = Field(None, gt=0)
    max_drift_deg_h: float | None = Field(None, gt=0)
    max_ortho_error: float | None = Field(None, gt=0)
    abort_heading_error_deg: float | None = Field(None, gt=0)
    max_clock_error_pct: float | None = Field(None, gt=0)


FAULT_SPEC = r"[a-z_]+@[0-9]+(\.[0-9]*)?(x[1-9][0-9]*)?"


class Case(Table):
    """One ``[[case]]``: a scenario (FILE.toml or FILE.toml:VARIANT, relative to the campaign file), what it
    changes of it, and the verdict expected."""

    id: Name
    scenario: str = Field(min_length=1, max_length=300, pattern=r"^[^\x00-\x1f]+\.toml(:[A-Za-z0-9_.-]+)?$")
    description: str = Field("", max_length=2000)
    set: dict[str, Any] = Field(default_factory=dict, description="Tables over the scenario's, key by key.")
    unset: list[Annotated[str, Field(pattern=r"^[a-z_]+(\.[a-z_]+)*$")]] = []
    faults: list[Annotated[str, Field(pattern=f"^{FAULT_SPEC}$")]] = []
    limits: CaseLimits = CaseLimits()
    requirements: Requirements = Requirements()
    expect: Annotated[str, OneOf(("pass", "fail"))] = "pass"
    expect_failures: list[Annotated[str, Field(min_length=1, max_length=300)]] = []
    quick: dict[str, Any] | bool = Field(
        default_factory=dict, description="--quick: tables over the case's (false: the case is left out)."
    )

    @field_validator("faults")
    @classmethod
    def _kinds(cls, v: list[str]) -> list[str]:
        for spec in v:
            if spec.split("@", 1)[0] not in KINDS:
                raise ValueError(f"fault {spec!r}: expected KIND@AT_S[xCOUNT] with KIND one of {', '.join(KINDS)}")
        return v

    @field_validator("quick")
    @classmethod
    def _quick(cls, v: dict[str, Any] | bool) -> dict[str, Any] | bool:
        if v is True:
            raise ValueError("expected a table of changes, or false")
        return v

    @model_validator(mode="after")
    def _expected(self) -> Case:
        if (self.expect == "fail") != bool(self.expect_failures):
            raise ValueError('expect_failures: expected, with expect = "fail" only, a list of texts')
        return self


class CampaignFile(Table):
    """A campaign: cases run one after another (or on a Dask cluster), each judged against what it expects."""

    name: Name | None = None
    description: str = Field("", max_length=2000)
    case: list[Case] = Field(min_length=1)


# ---------------------------------------------------------------- the requirement catalogue


class Requirement(Table):
    text: str = Field(min_length=1, max_length=300, description="The requirement, in one line.")
    source: str = Field(min_length=1, max_length=200, description="Where it comes from: SPEC, the contract.")


class RequirementsFile(Table):
    """The requirement ids measurements check (campaigns/requirements.toml), each with its line of text."""

    requirement: dict[Name, Requirement] = Field(min_length=1)


# ---------------------------------------------------------------- the equivalent mutants

MUTANT_ID = r"^firmware_stub/src/[a-z_]+\.(c|h|inc):[1-9][0-9]*:[0-9a-f]{8}$"


class Mutant(Table):
    id: str = Field(pattern=MUTANT_ID, description="FILE:LINE:HASH, as bench mutate names a mutant.")
    why: str = Field(min_length=1, max_length=2000)
    test: str | None = Field(
        None,
        pattern=r"^tests/[A-Za-z0-9_/]+\.py::[A-Za-z0-9_]+$",
        description="The test that checks the reason (tests/FILE.py::NAME): without one, a mutant whose frames "
        "differ from the core's is a survivor whatever the reason.",
    )


class EquivalentFile(Table):
    """The mutants argued equivalent to the core: ``bench mutate`` runs each like every mutant, and takes the
    argument only for one whose frames differ from the core's and whose reason a named test checks."""

    mutant: list[Mutant] = []


# ---------------------------------------------------------------- a bus configuration


def _number(v: Any) -> Any:
    return int(v) if isinstance(v, str) and re.fullmatch(r"[0-9]+", v.strip()) else v


def _flag(v: Any) -> Any:
    words = {"1": True, "true": True, "yes": True, "on": True, "0": False, "false": False, "no": False, "off": False}
    return words.get(v.strip().lower(), v) if isinstance(v, str) else v


class BusSection(BaseModel):
    """The ``[default]`` section of a python-can configuration file: its common keys typed, an interface's own
    keys passed through as python-can reads them."""

    model_config = ConfigDict(extra="allow", strict=True, frozen=True)

    interface: str | None = Field(None, pattern=r"^[a-z0-9_]+$", max_length=40)
    channel: str | None = Field(None, min_length=1, max_length=200)
    bitrate: int | None = Field(None, gt=0, le=8_000_000)
    data_bitrate: int | None = Field(None, gt=0, le=16_000_000)
    fd: bool | None = None
    receive_own_messages: bool | None = None

    @field_validator("bitrate", "data_bitrate", mode="before")
    @classmethod
    def _numbers(cls, v: Any) -> Any:
        return _number(v)

    @field_validator("fd", "receive_own_messages", mode="before")
    @classmethod
    def _flags(cls, v: Any) -> Any:
        return _flag(v)


# ---------------------------------------------------------------- a run's manifest


class ManifestFaultEvent(Table):
    kind: Annotated[str, OneOf(KINDS)]
    at_s: float = Field(ge=0.0)
    count: int = Field(1, ge=1, le=1_000_000)
    delay_s: float = Field(0.05, ge=0.0, le=10.0)


class ManifestFaults(Table):
    drop_rate: float = Field(ge=0.0, le=0.5)
    seed: int = Field(ge=0, le=2**31 - 1)
    events: list[ManifestFaultEvent] = []


class ManifestLimits(Table):
    """The limits the run was judged by (null: none)."""

    max_heading_error_deg: float | None = Field(None, gt=0)
    max_tilt_error_deg: float | None = Field(None, gt=0)
    max_latency_ms: float | None = Field(None, gt=0)
    max_drift_deg_h: float | None = Field(None, gt=0)
    max_ortho_error: float | None = Field(None, gt=0)
    abort_heading_error_deg: float | None = Field(None, gt=0)
    max_clock_error_pct: float | None = Field(None, gt=0)
    requirements: list[Annotated[list[str], Field(min_length=2, max_length=2)]] = Field(
        default_factory=list, description="[measurement, requirement id] pairs"
    )

    @field_validator("requirements")
    @classmethod
    def _requirements(cls, v: list[list[str]]) -> list[list[str]]:
        for name, rid in v:
            if name not in Requirements.model_fields:
                raise ValueError(f"{name!r}: expected one of {', '.join(Requirements.model_fields)}")
            Named(64).check(rid)
        return v


Pair = Annotated[list[float], Field(min_length=2, max_length=2)]


class ManifestWatchdog(Table):
    source: str = Field(max_length=40)
    period_s: float = Field(ge=0)  # 0: a simulated clock's (no thread wakes)
    threshold_s: float = Field(ge=0)
    count: int = Field(ge=0)
    total_s: float = Field(ge=0)
    longest_s: float = Field(ge=0)
    longest_at_s: float | None = None
    wakes: int = Field(ge=0)
    stalls: list[Pair] = []
    unit_waits: list[Pair] = []


class ManifestCampaign(Table):
    """Where a campaign case's run came from."""

    file: str = Field(min_length=1, max_length=1000)
    sha256: str = Field(pattern=r"^[0-9a-f]{64}$")
    case: Name
    quick: bool
    command: str = Field(max_length=2000)


class Manifest(Table):
    """``STEM.manifest.json``: the scenario file, variant and duration, the limits and faults the run was judged
    by, its pacing, and the bench's own time."""

    pacing: Annotated[str, OneOf(("lockstep", "realtime"))] = "lockstep"
    lockstep_stream: bool = False
    scenario: str = Field(min_length=1, max_length=1000)
    variant: Name | None = None
    overrides: dict[str, Any] = Field(default_factory=dict, description="Tables over the scenario (a campaign's).")
    unset: list[Annotated[str, Field(pattern=r"^[a-z_]+(\.[a-z_]+)*$")]] = []
    campaign: ManifestCampaign | None = None
    duration_s: float | None = Field(None, gt=0)
    sample_period_s: float | None = Field(None, gt=0)
    faults: ManifestFaults | None = None
    limits: ManifestLimits | None = None
    created: str = Field("", max_length=40)
    watchdog: ManifestWatchdog | None = None
    unit_clock: Annotated[str, OneOf(("own", "emulated", "simulated"))] = "own"
    reply_timeout_s: float = Field(1.0, gt=0, le=3600)
    silence_timeout_s: float = Field(2.0, gt=0, le=3600)
    aborted: str | None = Field(None, max_length=2000, description="Why the run stopped early (none: it did not).")
    abort_kind: Annotated[str, OneOf(("unit", "link", "operator", ""))] = ""
    samples_sent: int | None = Field(None, ge=0, description="Samples the run sent (its trace holds them).")


assert tuple(n for n in ManifestLimits.model_fields if n != "requirements") == tuple(
    n for n in LimitsT.model_fields if n != "requirements"
)
