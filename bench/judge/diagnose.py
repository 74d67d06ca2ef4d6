"""Diagnoses: the likely fault of a unit that failed, named with its evidence, never more than it shows.

In order, the first that speaks:

1. **The unit's own word**: a unit that says SATURATED, RESTARTED, NUMERIC_FAULT or CONFIG_ERROR is
   diagnosed by that flag, and no fitted model is offered over it.
2. **A counter wrap**: the replies stop, or the error jumps, where a 16-bit counter wrapped.
3. **A discrete fault of the counts**: two axes' counts swapped, an axis's sign reversed
   (:func:`bench.judge.identify.permuted`); else **a convention of the reply**: heading = -truth; pitch and
   roll swapped, or negated (each only where it leaves a twentieth of the error as paired).
4. **The unit's error model identified** (:func:`bench.judge.identify.identify`): bias, scale factor and
   misalignment per axis, a reply lag, the earth rate's parts, the attitude moving in a STOP, fitted
   jointly with their uncertainty and chosen by BIC; each stated with its interval, or **ambiguous** where
   this motion cannot tell two apart (with both readings, and the scenario that can).

Angles in deg, rates in deg/h. Attitude of truth from ``mat_nb`` (body -> NAV): heading atan2(C21, C11),
pitch asin(-C31), roll atan2(C32, C33).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import numpy as np

from bench.contract.names import AttitudeFlags
from bench.judge import identify, measure
from bench.units import EARTH_RATE_RAD_S, wrap_deg

if TYPE_CHECKING:
    from bench.judge.monitor import Monitor
    from bench.judge.summary import RunSummary

EARTH_RATE_DEG_H = math.degrees(EARTH_RATE_RAD_S) * 3600.0  # 15.041 deg/h
MAX_SAMPLES = 200_000  # a long run's conventions are looked at on an even subset
CLEARLY = 0.05  # a convention must leave at most this share of the plain pairing's rms error


def _rms(x: Any) -> float:
    x = x[np.isfinite(x)]
    return float(np.sqrt(np.mean(x * x))) if x.size else math.nan


def _truth(monitor: Monitor, k: Any) -> tuple[Any, Any, Any]:
    return measure.angles_deg(monitor.stim.truth.mat_nb_at(k))


def diagnose(monitor: Monitor, nav: Any, s: RunSummary) -> list[str]:
    """What fault the replies of ``nav`` samples point to (empty: none is clear). Sets ``s.identified``."""
    told = own_word(monitor, s)
    if told:
        return told
    wrap = _wrap(monitor)
    if wrap:
        return [wrap]
    k = np.flatnonzero(nav & np.isfinite(monitor.pitch_deg))
    if k.size < 20:
        return []
    out = identify.permuted(monitor, nav) or _conventions(monitor, k[:: max(1, k.size // MAX_SAMPLES)])
    if out:
        return out
    found = identify.identify(monitor, nav)
    s.identified = found.to_dict()
    return model_diagnoses(found, s)


def model_diagnoses(found: identify.Identified, s: RunSummary) -> list[str]:
    """The identified model as diagnoses: each clear parameter, the ambiguous ones as such, a bias that is the
    unit's own estimate left unremoved."""
    ambiguous = {a.split(",")[0] for a in found.ambiguous}
    out = [f"ambiguous: {a}" for a in found.ambiguous]
    for term in found.terms:
        if term.text in ambiguous:
            continue
        out.append(f"identified: {term.text}{_own_estimate(term, s)}")
    return out


def _own_estimate(term: identify.Term, s: RunSummary) -> str:
    """A bias the size of the unit's own HC_BIAS estimate of that axis: estimated, not removed."""
    if not term.name.startswith("bias_") or len(s.bias_deg_h) != 3:
        return ""
    axis = "xyz".index(term.name[-1])
    told = s.bias_deg_h[axis]
    value = term.value * identify.DEG_H_PER_RAD_S
    if (
        math.isfinite(told)
        and abs(told) > 1.0
        and abs(value - told) < max(4 * term.se * identify.DEG_H_PER_RAD_S, 0.05 * abs(told))
    ):
        return f" = the unit's own HC_BIAS estimate ({told:+.3f} deg/h): estimated in ALIGN, not removed in NAVIGATE"
    return ""


def own_word(monitor: Monitor, s: RunSummary) -> list[str]:
    """What the unit said of itself that explains a failure: no model is fitted over it."""
    u = monitor.unit
    out = []
    if u.restarts:
        out.append(
            "the unit says it restarted (HC_HEARTBEAT.RESTARTED set again, or its UPTIME went back): it lost its "
            "state; what followed is its restart's, not a fault of its processing"
        )
    if u.saturated:
        out.append(
            f"the unit says its fixed-point arithmetic saturated (HC_HEARTBEAT.SATURATED; SATURATIONS "
            f"{s.unit_counters.get('saturations', '?')}): a word clamped, so the attitude after it is not a model's"
        )
    flags = monitor.flags
    for flag, text in (
        (AttitudeFlags.NUMERIC_FAULT, "the unit flagged NUMERIC_FAULT"),
        (AttitudeFlags.CONFIG_ERROR, "the unit flagged CONFIG_ERROR: it refused a configuration"),
    ):
        hit = np.flatnonzero(flags & int(flag))
        if hit.size and not (flag == AttitudeFlags.CONFIG_ERROR and s.faults.get("config_refused_at") is not None):
            out.append(f"{text} (first at sample {int(hit[0])}, in {hit.size} replies)")
    return out


#: How many times likelier a heading error's jump must be at a sample where a counter wrapped than at one
#: where none did, for the wraps to be its cause.
WRAP_EVIDENCE = 20.0


def _wrap(monitor: Monitor) -> str:
    """The first sample the unit left unanswered, or where its heading error jumped, is one where a counter
    wrapped (a raw difference past +-32768 that only the 16-bit modulo makes small), and no coincidence:
    the replies stop at an axis's first wrap, or the jumps come at the wraps far more often than between them (a
    fast motion wraps the counters every few samples, and its heading error may move 1 deg a sample)."""
    r = monitor.stim.readings.astype(np.int64)
    raw = np.abs(np.diff(r, axis=0)) > 32768
    wrapped = np.flatnonzero(raw.any(axis=1)) + 1  # samples whose counts wrapped since the one before
    if wrapped.size == 0:
        return ""
    sent = np.isfinite(monitor.sent_wall_s)
    missing = np.flatnonzero(sent & np.isnan(monitor.heading_deg))
    he = monitor.column("heading_error_deg")
    jumped = np.zeros(he.shape[0], dtype=bool)
    jumped[1:] = np.abs(np.diff(he)) > 1.0
    jumps = np.flatnonzero(jumped)
    at_wrap = np.zeros(he.shape[0], dtype=bool)
    at_wrap[wrapped[wrapped < he.shape[0]]] = True
    # the share of wrapped samples with a jump against the share of the others: WRAP_EVIDENCE times at least
    elsewhere = float(np.mean(jumped[~at_wrap & sent])) if np.any(~at_wrap & sent) else 0.0
    jumps_follow = bool(np.mean(jumped[at_wrap]) > WRAP_EVIDENCE * elsewhere) if at_wrap.any() else False
    # the first reply missing where an axis's counter wrapped for the first time
    first_of_axis = {int(np.flatnonzero(raw[:, a])[0]) + 1 for a in range(raw.shape[1]) if raw[:, a].any()}
    stops_at_first = missing.size > 0 and int(missing[0]) in first_of_axis
    for what, where, told in (
        ("the replies stop", missing[:1], stops_at_first),
        ("the heading error jumps", jumps[:1], jumps_follow),
    ):
        if told and where.size and where[0] in wrapped:
            k = int(where[0])
            axes = "".join("XYZ"[i] for i in np.flatnonzero(raw[k - 1]))
            return (
                f"a counter wrap: {what} at sample {k}, the first where COUNT_{axes} wrapped "
                f"({r[k - 1][np.flatnonzero(raw[k - 1])[0]]} -> {r[k][np.flatnonzero(raw[k - 1])[0]]}): take each "
                "counter's difference modulo 65536, as a signed 16-bit number"
            )
    return ""


def _conventions(monitor: Monitor, k: Any) -> list[str]:
    h, p, r = monitor.heading_deg[k], monitor.pitch_deg[k], monitor.roll_deg[k]
    th, tp, tr = _truth(monitor, k)
    out = []
    plain = _rms(wrap_deg(h - th))
    if np.std(th) > 1.0 and _rms(wrap_deg(h + th)) < CLEARLY * plain:
        out.append(
            f"heading = -truth: the unit's heading is the negative of the true one (rms of unit + truth "
            f"{_rms(wrap_deg(h + th)):.4f} deg, of unit - truth {plain:.4f} deg): a sign convention "
            "(heading is atan2(C21, C11), clockwise from north)"
        )
    tilt = math.hypot(_rms(p - tp), _rms(r - tr))
    swapped = math.hypot(_rms(p - tr), _rms(r - tp))
    negated = math.hypot(_rms(p + tp), _rms(r + tr))
    moved = math.hypot(float(np.std(tp)), float(np.std(tr))) > 0.5
    if moved and swapped < CLEARLY * tilt:
        out.append(f"pitch and roll swapped (rms {swapped:.4f} deg swapped, {tilt:.4f} deg as reported)")
    elif moved and negated < CLEARLY * tilt:
        out.append(f"pitch and roll negated (rms {negated:.4f} deg negated, {tilt:.4f} deg as reported)")
    else:
        for name, got, want in (("pitch", p, tp), ("roll", r, tr)):
            if np.std(want) > 0.5 and _rms(got + want) < CLEARLY * _rms(got - want):
                out.append(f"{name} negated (rms {_rms(got + want):.4f} deg negated, {_rms(got - want):.4f} deg)")
    return out
