"""Outcomes of a run and its typed measurements: the verdict is about the unit, never the bench.

Outcomes, as trusted test systems have them (CANoe's test steps, openhtf's records):

    PASS          every measurement within its limit, every check of the unit clean
    FAIL          the unit broke a limit or the contract
    INCONCLUSIVE  the bench could not hold the conditions a measurement needs (its own late sends or
                  stalls, a link slower than the pacing): which, and why, is said; nothing is held
                  against the unit
    ERROR         the bench, the bus or the link failed: the run says nothing about the unit

Precedence: ERROR > FAIL > INCONCLUSIVE > PASS. Exit codes of ``bench run``, ``operate`` and
``replay``: :data:`EXIT_CODES` (2 is a usage error or bad input, refused before anything is sent).

A :class:`Measurement` is a value with its unit, the limit it is judged by (``<=``), the margin
(limit - value: negative is a failure), the pacing it applies to (timing limits apply only in real
time, where the timing is the unit's) and the requirement id it checks (a scenario's
``[limits.requirements]``).
"""

from __future__ import annotations

import enum
import math
from dataclasses import asdict, dataclass
from typing import Any


class Outcome(enum.Enum):
    PASS = "pass"
    FAIL = "fail"
    INCONCLUSIVE = "inconclusive"
    ERROR = "error"


#: The process exit code of each outcome (2: the command line or the scenario was refused).
EXIT_CODES = {Outcome.PASS: 0, Outcome.FAIL: 1, Outcome.INCONCLUSIVE: 3, Outcome.ERROR: 4}
EXIT_USAGE = 2


def exit_code(outcome: str) -> int:
    return EXIT_CODES[Outcome(outcome)]


# a measurement's own state: judged against its limit, or why not
JUDGED, NOT_JUDGED, NOT_AVAILABLE = "judged", "not judged", "not available"


@dataclass
class Measurement:
    name: str
    value: float
    unit: str
    limit: float  # value <= limit passes; inf: nothing to judge
    requirement: str = ""
    pacing: str = "any"  # "any", or "realtime": a timing limit, judged only where the timing is the unit's
    outcome: str = "pass"  # Outcome's value, or NOT_JUDGED / NOT_AVAILABLE
    note: str = ""

    @property
    def margin(self) -> float:
        return self.limit - self.value if math.isfinite(self.limit) else math.inf

    def to_dict(self) -> dict[str, Any]:
        return asdict(self) | {"margin": self.margin}


def measure(
    name: str, value: float, unit: str, limit: float, *, requirement: str = "", pacing: str = "any", run_pacing: str
) -> Measurement:
    """One measurement judged: pass or fail on its limit, not judged where its pacing is not the run's or
    it has no limit, not available where the unit gave nothing to measure (NaN)."""
    m = Measurement(name, value, unit, limit, requirement, pacing)
    if not math.isfinite(limit):
        m.outcome, m.note = NOT_JUDGED, "no limit"
    elif pacing != "any" and pacing != run_pacing:
        m.outcome, m.note = NOT_JUDGED, f"a {pacing} limit: this run is {run_pacing}, the timing is the bench's"
    elif math.isnan(value):
        m.outcome, m.note = NOT_AVAILABLE, "nothing to measure"
    else:
        m.outcome = Outcome.PASS.value if value <= limit else Outcome.FAIL.value
    return m


def outcome_of(errors: list[str], failures: list[str], inconclusive: list[str]) -> Outcome:
    if errors:
        return Outcome.ERROR
    if failures:
        return Outcome.FAIL
    if inconclusive:
        return Outcome.INCONCLUSIVE
    return Outcome.PASS
