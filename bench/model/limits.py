"""A run's pass criteria (``[limits]`` of a scenario file), each traceable to a requirement id.

Units are in the names: deg, ms, deg/h; ORTHO_ERROR has none.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

from bench.errors import ScenarioError


@dataclass(frozen=True)
class Limits:
    """Pass criteria of a run; ``abort_heading_error_deg`` stops a run as soon as it is exceeded.
    ``requirements``: (limit name, requirement id) pairs, from ``[limits.requirements]``."""

    max_heading_error_deg: float = 0.1
    max_tilt_error_deg: float = 0.1
    max_latency_ms: float = 100.0
    max_drift_deg_h: float = math.inf
    max_ortho_error: float = math.inf  # HC_HEALTH.ORTHO_ERROR, over the run (the matrix held a rotation)
    abort_heading_error_deg: float = math.inf
    max_clock_error_pct: float = 1.0  # the unit's UPTIME against the bus's time (a real unit's crystal)
    requirements: tuple[tuple[str, str], ...] = ()

    def requirement(self, name: str) -> str:
        """The requirement ``name`` checks: the scenario's ``[limits.requirements]``, else its default."""
        return dict(self.requirements).get(name) or DEFAULT_REQUIREMENTS.get(name, "")


#: The numeric criteria of [limits] (what --limit may set).
LIMIT_NAMES = (
    "max_heading_error_deg",
    "max_tilt_error_deg",
    "max_latency_ms",
    "max_drift_deg_h",
    "max_ortho_error",
    "abort_heading_error_deg",
    "max_clock_error_pct",
)
#: The requirement each measurement checks where a scenario names none (campaigns/requirements.toml).
DEFAULT_REQUIREMENTS = {
    "max_heading_error_deg": "SPEC-1-heading",
    "max_tilt_error_deg": "SPEC-1-attitude",
    "max_latency_ms": "CONTRACT-latency",
    "max_drift_deg_h": "SPEC-1-drift-1",
    "max_ortho_error": "SPEC-2-matrix-health",
    "bias_error_deg_h": "SPEC-1-ALIGN-bias-estimate",
    "bias_rate_error_deg_h2": "SPEC-1-ALIGN-bias-rate",
    "missing_replies": "CONTRACT-replies",
    "unit_counters": "CONTRACT-counters",
    "unit_clock_error_pct": "CONTRACT-clock",
}
#: What a requirement id may be given for: each measurement and check of the verdict.
REQUIREMENT_KEYS = (
    *LIMIT_NAMES[:5],
    "bias_error_deg_h",
    "bias_rate_error_deg_h2",
    "missing_replies",
    "unit_counters",
    "unit_clock_error_pct",
)


def overridden(limits: Limits, overrides: list[str]) -> Limits:
    """``limits`` with some criteria changed: ``NAME=VALUE`` items (``--limit``), NAME one of LIMIT_NAMES."""
    values: dict[str, Any] = {}
    for item in overrides:
        name, _, value = item.partition("=")
        if name not in LIMIT_NAMES:
            raise ScenarioError(f"--limit {item}: expected NAME=VALUE with NAME one of {', '.join(LIMIT_NAMES)}")
        try:
            values[name] = float(value)
        except ValueError:
            raise ScenarioError(f"--limit {item}: expected a number after '=', but got {value!r}") from None
        if not (values[name] > 0 and math.isfinite(values[name])):
            raise ScenarioError(f"--limit {item}: expected a positive finite number, but got {value!r}")
    return dataclasses.replace(limits, **values)
