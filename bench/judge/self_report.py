"""What a unit says of itself, held against what the bench knows and against itself (docs/CONTRACT.md,
how a run is judged): HC_BIAS and HC_BIAS_RATE against the true sensor errors, HC_HEALTH's orthogonality
against its determinant, the periodic frames' cadence
against the DBC's cycle times (HC_HEARTBEAT's UPTIME, the unit's clock, and the required frames' gaps are
:mod:`bench.judge.clocks`'). Each check returns what is wrong ("" or [] when all holds).

Units: deg/h, deg/h/h, ms; frame times in epoch seconds.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np
import numpy.typing as npt

from bench.contract import dbc
from bench.contract.names import MODE, PROTOCOL_VERSION, AttitudeFlags
from bench.contract.unit_config import POWER_ON
from bench.loop.unit_status import ORTHO_SATURATED, ORTHO_STEP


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


def health_inconsistency(det_minus_one: float, ortho_error: float) -> str:
    """HC_HEALTH against itself: C = R (I + E) has det C - 1 = tr E and C^T C - I = E + E^T (to first order),
    so some diagonal |E_ii| >= |det - 1| / 3 and the orthogonality error is at least 2/3 |det - 1|. A unit
    that reports less (half, to leave room for second order, less one step of the signal) reports a matrix
    it does not hold."""
    det, ortho = abs(det_minus_one), ortho_error
    if not (math.isfinite(det) and math.isfinite(ortho)) or ortho >= ORTHO_SATURATED:
        return ""
    if ortho < 0.5 * det - ORTHO_STEP:
        return (
            f"the unit's HC_HEALTH is inconsistent: ORTHO_ERROR {ortho:.3g} < 2/3 |DET_MINUS_ONE| = {2 * det / 3:.3g} "
            "(a matrix whose determinant is off by d is off orthogonal by at least 2d/3)"
        )
    return ""


CADENCE_MIN_CYCLES = 30  # a mean over fewer cycles says little (and one frame more or less is 1/30)
REPORTED = frozenset(("HC_HEALTH", "HC_BIAS", "HC_BIAS_RATE", "HC_CONFIG_REPORT"))  # also sent on REPORT_REQUEST
REQUIRED = frozenset(("HC_HEARTBEAT", "HC_HEALTH", "HC_CONFIG_REPORT"))  # the contract's required periodic frames
CADENCE_TOLERANCE = 0.1  # a few REPORT_REQUEST answers among hundreds, and the clocks' difference


def cadences(u: Any, rate: float = 1.0, unseen_s: dict[str, float] | None = None) -> dict[str, float]:
    """Each periodic status frame's mean interval over the run in the unit's own time, ms: the span of the
    unit's status frames (less ``unseen_s``, the time the bench was stalled within that frame's gaps), times
    the unit's clock rate against the bus's, over its periodic frames less one (infinite with fewer than two).
    A command's REPORT_REQUEST brings
    one more HC_CONFIG_REPORT, HC_HEALTH, HC_BIAS and HC_BIAS_RATE each, and every HC_CONFIG the bench sent
    one more HC_CONFIG_REPORT: those are counted out (an upper bound on the extra frames). HC_COUNTERS
    counts its complete rounds (one more on each REPORT_REQUEST). An optional frame the unit never sent is
    not there; a required one is, however few came."""
    t0, t1 = u.status_span_t_s
    if not t1 > t0:
        return {}
    unseen_s = unseen_s or {}
    rate = rate if math.isfinite(rate) and rate > 0 else 1.0
    out = {}
    for name in sorted(REQUIRED | set(u.cadence)):
        extra = u.commands if name in REPORTED else 0
        if name == "HC_CONFIG_REPORT":
            extra += u.configs
        periodic = u.cadence.get(name, 0) - extra
        span_ms = (t1 - t0 - unseen_s.get(name, 0.0)) * 1e3 * rate
        out[name] = span_ms / (periodic - 1) if periodic >= 2 else math.inf
    if u.counter_frames:  # HC_COUNTERS: its rounds (REPORT_REQUEST brings one more)
        periodic = u.counter_rounds - u.commands
        span_ms = (t1 - t0 - min(unseen_s.values(), default=0.0)) * 1e3 * rate
        out["HC_COUNTERS"] = span_ms / (periodic - 1) if periodic >= 2 else math.inf
    return out


def cadence_off(
    cadence_ms: dict[str, float], sample_period_s: float, bench_rx_dropped: int, span_s: float
) -> list[str]:
    """Each periodic status frame's mean interval against its DBC cycle time (GenMsgCycleTime): a unit that
    schedules a frame from when it sent the last (not from when it was due) drifts late by its own poll.
    Judged over runs of at least 30 cycles, where samples come at least twice a cycle: the in-process
    core is polled at the samples only."""
    if bench_rx_dropped:  # frames the bench's socket lost would lengthen the mean: not the unit's
        return []
    db = dbc.load()
    out = []
    for name, mean_ms in cadence_ms.items():
        cycle = db.get_message_by_name(name).cycle_time
        if not cycle or cycle < 2e3 * sample_period_s or span_s * 1e3 < CADENCE_MIN_CYCLES * cycle:
            continue
        if not abs(mean_ms - cycle) <= CADENCE_TOLERANCE * cycle:
            out.append(f"{name} every {mean_ms:.1f} ms on average over the run, for its cycle time of {cycle} ms")
    return out


GAP_CYCLES = 20  # a required frame missing for 20 cycles (and 2 s, the silence timeout) has stopped


def gap_limits_s(sample_period_s: float) -> dict[str, float]:
    """How long each required periodic frame may be missing before it has stopped (a schedule that fell
    behind and never caught up): 20 cycle times, 2 s (the silence timeout: a unit held up that long is told
    otherwise) and three sample periods (the in-process core is polled at the samples). Judged by
    :func:`bench.judge.clocks.gap_findings` for the time the bench was awake."""
    db = dbc.load()
    out = {}
    for name in sorted(REQUIRED):
        cycle = db.get_message_by_name(name).cycle_time
        if cycle:
            out[name] = max(GAP_CYCLES * cycle * 1e-3, 2.0, 3.0 * sample_period_s)
    return out


def configuration_kept(
    scn: Any,
    report: dict[str, float] | None,
    flags: npt.NDArray[np.uint8],
    replied: npt.NDArray[np.bool_],
    books: dict[str, int],
    seen: list[dict[str, float]] | None = None,
) -> list[str]:
    """The configuration over the run: the unit's last HC_CONFIG_REPORT is still the scenario's (an HC_CONFIG
    sent outside IDLE is refused and changes nothing), and after a refused one every reply flags
    CONFIG_ERROR (until a good one: the bench sends none). A configuration no report of the run ever said
    (``seen``: each distinct report) was refused, not changed. Not told of a unit that restarted."""
    seen = seen if seen is not None else ([report] if report is not None else [])
    if books.get("unit_restarted") or report is None:
        return []
    out = []
    changed = scn.unit_config.mismatches(report)
    accepted = any(not scn.unit_config.mismatches(r) for r in seen)
    if changed and accepted:
        out.append(
            "the unit's configuration changed during the run: its last HC_CONFIG_REPORT says " + ", ".join(changed)
        )
    elif changed:
        out.append(
            "the unit refused the scenario's configuration: no HC_CONFIG_REPORT of the run said it; the last says "
            + ", ".join(changed)
        )
    at = books.get("config_refused_at")
    if at is not None:
        after = replied.copy()
        after[:at] = False
        unflagged = np.flatnonzero(after & ((flags & int(AttitudeFlags.CONFIG_ERROR)) == 0))
        if unflagged.size:
            out.append(
                f"the unit did not flag CONFIG_ERROR in {unflagged.size} replies after the HC_CONFIG it had to refuse "
                f"(before sample {at}; the first unflagged: sample {int(unflagged[0])})"
            )
    return out


def findings(
    scn: Any,
    u: Any,
    flags: npt.NDArray[np.uint8],
    replied: npt.NDArray[np.bool_],
    books: dict[str, int],
    lost: set[int],
    bench_rx_dropped: int,
    stalled: set[int],
    mode: npt.NDArray[np.int16] | None = None,
) -> list[str]:
    """What the unit's frames say that breaks the contract, beyond the numbers (the docs/CONTRACT.md list):
    another version of the contract, a power-on configuration not the contract's, frames that disagree on
    the mode, rolling counters that skip, status signals outside their DBC range, a configuration that
    changed or a refused one not flagged, ATTITUDE_VALID, GAP_BEFORE and BIAS_APPLIED not as the samples were
    (``mode``: the mode each reply said).
    ``lost``: the samples the bench's faults kept from the unit; ``stalled``: those after which the bench's
    own stream stalled past the silence bound (a unit on the sample clock may count a gap there)."""
    out = [power_on_off(u.power_on_config)]
    if u.protocol_version is not None and u.protocol_version != PROTOCOL_VERSION:
        out.append(
            f"the unit speaks version {u.protocol_version} of the contract; this bench speaks {PROTOCOL_VERSION}"
        )
    if u.mode_conflicts and not u.restarts:
        out.append("the unit's frames disagree on its mode: " + "; ".join(u.mode_conflicts))
    if u.rolling_skips and not u.restarts and not bench_rx_dropped:
        out.append("the unit's rolling counters skipped: " + "; ".join(u.rolling_skips))
    if not u.restarts:
        out += reply_flags(flags, replied, lost, stalled)
        if mode is not None:
            out.append(bias_applied_off(flags, replied, mode, scn.bias_estimation != "none" and scn.n_align >= 2))
    if u.out_of_range:
        out.append("the unit sent signals outside their DBC range: " + "; ".join(u.out_of_range))
    out.append(numeric_fault_unsaid(flags, replied, u.det_minus_one_max))
    out += configuration_kept(scn, u.config, flags, replied, books, u.configs_seen)
    return [x for x in out if x]


def reply_flags(
    flags: npt.NDArray[np.uint8], replied: npt.NDArray[np.bool_], lost: set[int], stalled: set[int]
) -> list[str]:
    """Every reply from ALIGN on says ATTITUDE_VALID (the matrix is built from the entry); GAP_BEFORE is
    set on the first reply after samples the unit did not get, and on no other (but where the bench's own
    stream stalled, which a unit may read as a gap: the verdict tells that apart)."""
    out = []
    k = np.flatnonzero(replied)
    invalid = k[(flags[k] & int(AttitudeFlags.VALID)) == 0]
    if invalid.size:
        out.append(
            f"{invalid.size} replies did not say ATTITUDE_VALID though ALIGN had built the matrix "
            f"(the first: sample {int(invalid[0])})"
        )
    after_gap = set()
    for g in sorted(lost):
        nxt = np.searchsorted(k, g, side="right")
        if nxt < k.size:
            after_gap.add(int(k[nxt]))
    flagged = {int(x) for x in k[(flags[k] & int(AttitudeFlags.GAP_BEFORE)) != 0]}
    if after_gap - flagged:
        first = min(after_gap - flagged)
        out.append(
            f"{len(after_gap - flagged)} replies after lost samples did not say GAP_BEFORE (the first: sample {first})"
        )
    extra = flagged - after_gap - stalled
    if extra:
        out.append(f"{len(extra)} replies said GAP_BEFORE where no sample was lost (the first: sample {min(extra)})")
    return out


def bias_applied_off(
    flags: npt.NDArray[np.uint8], replied: npt.NDArray[np.bool_], mode: npt.NDArray[np.int16], estimating: bool
) -> str:
    """BIAS_APPLIED says an estimate is held for NAVIGATE to remove: judged in NAVIGATE, where it is 1 in every
    reply after an ALIGN that estimated (BIAS, BIAS_AND_RATE; two samples or more) and 0 in every reply of a run
    that estimates nothing (docs/CONTRACT.md, bias observation; ALIGN's 0 and STOP's 1 are not judged)."""
    k = np.flatnonzero(replied & (mode == MODE.value("NAVIGATE")))
    held = np.full(k.shape, estimating)
    says = (flags[k] & int(AttitudeFlags.BIAS_APPLIED)) != 0
    wrong = k[says != held]
    if not wrong.size:
        return ""
    first = int(wrong[0])
    return (
        f"{wrong.size} replies said BIAS_APPLIED = {int(not held[np.searchsorted(k, first)])} where "
        f"{'an estimate is held' if held[np.searchsorted(k, first)] else 'no estimate is held'} "
        f"(the first: sample {first}, {MODE.name(int(mode[first]))})"
    )


#: NUMERIC_FAULT: |det C - 1| past this (docs/CONTRACT.md); HC_HEALTH must have said the determinant near it.
NUMERIC_FAULT_DET = 0.1


def numeric_fault_unsaid(flags: npt.NDArray[np.uint8], replied: npt.NDArray[np.bool_], det_max: float) -> str:
    """A reply says NUMERIC_FAULT (|det - 1| past 0.1) while every HC_HEALTH (``det_max``: their largest
    |DET_MINUS_ONE|, NaN: none) said a determinant within half of that: its health report is not the matrix
    it flags."""
    k = np.flatnonzero(replied)
    faulted = k[(flags[k] & int(AttitudeFlags.NUMERIC_FAULT)) != 0]
    if not faulted.size or not det_max < NUMERIC_FAULT_DET / 2:
        return ""
    return (
        f"the unit's HC_HEALTH never said |DET_MINUS_ONE| beyond {det_max:.3g}, though its reply to sample "
        f"{int(faulted[0])} said NUMERIC_FAULT (|det - 1| past {NUMERIC_FAULT_DET:g})"
    )


def power_on_off(report: dict[str, float] | None) -> str:
    """A unit just powered (its first heartbeat said RESTARTED) reports the power-on configuration until it
    accepts an HC_CONFIG (docs/CONTRACT.md, modes)."""
    wrong = POWER_ON.mismatches(report) if report is not None else []
    return (
        ("the unit's power-on configuration is not the contract's: HC_CONFIG_REPORT says " + ", ".join(wrong))
        if wrong
        else ""
    )
