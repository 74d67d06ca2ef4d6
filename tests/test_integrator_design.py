"""The integrator's threshold as a design choice (SPEC 1): with the report's +-1 LSB thresholds the counts
lag the angle by about 1/2 LSB in the direction of motion, and under in-phase pitch and roll of unequal
amplitudes A and B the counted path encloses an area every cycle: heading gained per cycle
2 LSB (A - B) cos(phase). Rounding thresholds (+-1/2 LSB) or a unit that reads its counts 1/2 LSB ahead
in the direction of the last pulse (HC_CONFIG COUNT_CORRECTION) remove it.

Missions here are 300 s of continuous motion at 10 ms through the C core (exact update, perfect
sensors): 120 cycles of 2.5 s, where the effect is already 1.26 deg.
"""

from __future__ import annotations

import math
import tomllib

import pytest

from bench.apps import section3, session
from bench.model import scenario
from bench.paths import SCENARIOS
from bench.unit.direct import DirectBus

pytestmark = pytest.mark.slow

LSB_DEG = 0.06
PERIOD_S = 2.5
DURATION_S = 300.0


def gained_deg(
    a_deg: float,
    b_deg: float,
    phase_deg: float,
    threshold: float = 1.0,
    correct: bool = False,
    arithmetic: str = "double",
) -> float:
    text = f"""name = "integrator_lag"
[mission]
duration_s = {DURATION_S}
sample_period_s = 0.01
latitude_deg = 45.0
[align]
duration_s = 1.0
[unit]
algorithm = "exact"
arithmetic = "{arithmetic}"
lsb_deg = {LSB_DEG}
count_correction = {str(correct).lower()}
[integrator]
threshold_lsb = {threshold}
[[motion.sine]]
axis = "x"
amplitude_deg = {a_deg}
period_s = {PERIOD_S}
[[motion.sine]]
axis = "y"
amplitude_deg = {b_deg}
period_s = {PERIOD_S}
phase_deg = {phase_deg}
[limits]
max_heading_error_deg = 1000.0
max_tilt_error_deg = 1000.0
"""
    scn = scenario.parse(tomllib.loads(text), "integrator_lag")
    bus = DirectBus()
    try:
        s = session.execute(scn, bus, session.Options(stem=None), clock=bus.clock)
    finally:
        bus.shutdown()
    return s.final_heading_error_deg


def closed_form_deg(a_deg: float, b_deg: float, phase_deg: float) -> float:
    """2 LSB (A - B) cos(phase) per cycle (rad), over the mission's cycles, in deg."""
    per_cycle = 2.0 * math.radians(LSB_DEG) * math.radians(a_deg - b_deg) * math.cos(math.radians(phase_deg))
    return math.degrees(per_cycle) * DURATION_S / PERIOD_S


def test_in_phase_unequal_amplitudes_gain_the_closed_forms_heading() -> None:
    got = gained_deg(10.0, 5.0, 0.0)
    assert got == pytest.approx(closed_form_deg(10.0, 5.0, 0.0), rel=0.1)


def test_the_controls_equal_amplitudes_antiphase_and_swapped() -> None:
    base = gained_deg(10.0, 5.0, 0.0)
    assert abs(gained_deg(10.0, 10.0, 0.0)) < 0.05 * abs(base)  # equal amplitudes: the lag is along the motion
    assert gained_deg(10.0, 5.0, 180.0) == pytest.approx(-base, rel=0.1)  # antiphase flips the sign
    assert gained_deg(5.0, 10.0, 0.0) == pytest.approx(-base, rel=0.1)  # so does swapping the amplitudes


@pytest.mark.parametrize("threshold,correct", [(0.5, False), (1.0, True)])
def test_rounding_integrators_or_the_units_correction_remove_it(threshold: float, correct: bool) -> None:
    assert abs(gained_deg(10.0, 5.0, 0.0, threshold, correct)) < 0.05 * closed_form_deg(10.0, 5.0, 0.0)


@pytest.mark.parametrize("arithmetic", ["float", "fixed32"])
def test_the_units_correction_works_in_every_arithmetic(arithmetic: str) -> None:
    assert abs(gained_deg(10.0, 5.0, 0.0, arithmetic=arithmetic)) > 0.9 * closed_form_deg(10.0, 5.0, 0.0)
    assert abs(gained_deg(10.0, 5.0, 0.0, correct=True, arithmetic=arithmetic)) < 0.05 * closed_form_deg(10.0, 5.0, 0.0)


@pytest.mark.parametrize(
    "threshold,correct,most_deg,least_deg",
    [(1.0, False, math.inf, 20.0), (0.5, False, 1.0, 0.0), (1.0, True, 1.0, 0.0)],
)
def test_the_integrators_contribution_to_3_4_4a(
    threshold: float, correct: bool, most_deg: float, least_deg: float
) -> None:
    """The report's 3.4.4(a), 3 hours: +30 deg through the report's integrators, under 1 deg through either
    design that removes the lag (bench study section3 --threshold-lsb 0.5 / --count-correction)."""
    row = section3.run_case(
        "3.4.4(a)", SCENARIOS / "report_3_4_4.toml", "a", threshold_lsb=threshold, count_correction=correct
    )
    assert least_deg <= abs(row["integrator_contribution_deg"]) < most_deg, row["integrator_contribution_deg"]
