"""What a unit says of itself, held against what the bench knows and against itself (docs/CONTRACT.md,
how a run is judged): HC_BIAS and HC_BIAS_RATE against the true sensor errors, HC_HEALTH's orthogonality
against its determinant, HC_HEARTBEAT's UPTIME against the frames' times, the periodic frames' cadence
against the DBC's cycle times. Each check returns what is wrong ("" or [] when all holds).

Units: deg/h, deg/h/h, ms; frame times in epoch seconds.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

from bench.contract import dbc


def bias_truth(scn: Any) -> dict[str, Any]:
    """What the unit's HC_BIAS (or HC_BIAS_RATE) must match, and to what, where ALIGN observes sensors
    whose only errors are a bias (and its drift), once, for T = ``align_s`` (no stops). BIAS, a constant
    bias: to 2 LSB / T (the integrators' residuals at both ends). BIAS_AND_RATE, the drift r: to 16 LSB / T^2
    (r T^2 / 4 is the second difference A(T) - 2 A(T/2) + A(0) of the observed angle, whose terms are each
    known to 1 LSB: 4 x 4 LSB / T^2)."""
    axes = scn.sensors.axes
    plain = all(dataclasses.replace(a, bias_deg_h=0.0, bias_drift_deg_h_h=0.0) == type(a)() for a in axes)
    if scn.align_s <= 0 or scn.stops or not plain:
        return {}
    t = scn.align_s
    if scn.bias_estimation == "bias" and all(a.bias_drift_deg_h_h == 0.0 for a in axes):
        return {
            "bias_truth_deg_h": [a.bias_deg_h for a in axes],
            "bias_resolution_deg_h": 2.0 * scn.lsb_deg * 3600.0 / t,
        }
    if scn.bias_estimation == "bias_and_rate":
        return {
            "bias_rate_truth_deg_h2": [a.bias_drift_deg_h_h for a in axes],
            "bias_rate_resolution_deg_h2": 16.0 * scn.lsb_deg * 3600.0**2 / t**2,
        }
    return {}


ORTHO_STEP = 1e-6  # HC_HEALTH.ORTHO_ERROR's resolution
ORTHO_MAX = 0.002047  # where it saturates


def health_inconsistency(det_minus_one: float, ortho_error: float) -> str:
    """HC_HEALTH against itself: C = R (I + E) has det C - 1 = tr E and C^T C - I = E + E^T (to first order),
    so some diagonal |E_ii| >= |det - 1| / 3 and the orthogonality error is at least 2/3 |det - 1|. A unit
    that reports less (half, to leave room for second order, less one step of the signal) reports a matrix
    it does not hold."""
    det, ortho = abs(det_minus_one), ortho_error
    if not (math.isfinite(det) and math.isfinite(ortho)) or ortho >= ORTHO_MAX - ORTHO_STEP / 2:
        return ""
    if ortho < 0.5 * det - ORTHO_STEP:
        return (
            f"the unit's HC_HEALTH is inconsistent: ORTHO_ERROR {ortho:.3g} < 2/3 |DET_MINUS_ONE| = {2 * det / 3:.3g} "
            "(a matrix whose determinant is off by d is off orthogonal by at least 2d/3)"
        )
    return ""


CADENCE_MIN_FRAMES = 20  # a mean over fewer frames says little
REPORTED = frozenset(("HC_HEALTH", "HC_BIAS", "HC_BIAS_RATE"))  # also sent on REPORT_REQUEST
CADENCE_TOLERANCE = 0.1  # a few REPORT_REQUEST answers among hundreds, and the clocks' difference


def cadences(u: Any) -> dict[str, float]:
    """Each periodic status frame's mean interval, ms: its span over its periodic frames (a command's
    REPORT_REQUEST brings one more HC_HEALTH, HC_BIAS and HC_BIAS_RATE each: the bench's commands counted
    out of them, an upper bound)."""
    out = {}
    for name, (t0, t1, n) in u.cadence.items():
        periodic = n - (u.commands if name in REPORTED else 0)
        if periodic >= CADENCE_MIN_FRAMES:
            out[name] = (t1 - t0) * 1e3 / (periodic - 1)
    return out


def cadence_off(cadence_ms: dict[str, float], sample_period_s: float, bench_rx_dropped: int) -> list[str]:
    """Each periodic status frame's mean interval against its DBC cycle time (GenMsgCycleTime): a unit that
    schedules a frame from when it sent the last (not from when it was due) drifts late by its own poll.
    Judged where samples come at least twice a cycle: the in-process core is polled at the samples only."""
    if bench_rx_dropped:  # frames the bench's socket lost would lengthen the mean: not the unit's
        return []
    db = dbc.load()
    out = []
    for name, mean_ms in cadence_ms.items():
        cycle = db.get_message_by_name(name).cycle_time
        if cycle and cycle >= 2e3 * sample_period_s and abs(mean_ms - cycle) > CADENCE_TOLERANCE * cycle:
            out.append(f"{name} every {mean_ms:.1f} ms on average, for its cycle time of {cycle} ms")
    return out


UPTIME_SLACK_MS = 1000.0  # two heartbeat periods (500 ms): where in its period each heartbeat was sent


def uptime_inconsistency(uptime_ms: list[float], uptime_t_s: list[float]) -> str:
    """HC_HEARTBEAT's UPTIME against the frames' times: it is the unit's time, and advances as they do."""
    if len(uptime_ms) != 2 or len(uptime_t_s) != 2:
        return ""
    elapsed_ms = (uptime_t_s[1] - uptime_t_s[0]) * 1e3
    told_ms = uptime_ms[1] - uptime_ms[0]
    if elapsed_ms < 10 * UPTIME_SLACK_MS or abs(told_ms - elapsed_ms) <= UPTIME_SLACK_MS + 0.01 * elapsed_ms:
        return ""
    return f"the unit's UPTIME advanced {told_ms:.0f} ms while {elapsed_ms:.0f} ms passed between its heartbeats"
