"""Diagnoses: the likely fault of a unit that failed, named with the figure that shows it.

A failed limit names a symptom ("max tilt error 0.28 deg"); a unit's developer needs the fault.
Each test below compares the unit's replies with truth in the way one kind of fault shows, over
the samples of NAVIGATE that have a reply, and speaks only when that way fits far better than the
plain pairing:

* a reply lag of k samples: the unit's attitude matches truth k samples earlier;
* a sign or axis convention: heading = -truth; pitch and roll swapped, or negated;
* an earth-rate error: the heading drift is a multiple of the vertical earth rate Omega sin(lat)
  (-2: added instead of removed; -1: not removed; +1: removed twice; within 10 %);
* a scale factor: the heading error is proportional to the angle turned;
* a bias: the heading error grows in proportion to time;
* a counter wrap: the replies stop, or the error jumps, where a 16-bit counter wrapped.

Angles in deg, drift in deg/h, time in s. Attitude of truth from ``mat_nb`` (body -> NAV):
heading atan2(C21, C11), pitch asin(-C31), roll atan2(C32, C33).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import numpy as np

from bench.judge import measure
from bench.units import EARTH_RATE_RAD_S, wrap_deg

if TYPE_CHECKING:
    from bench.judge.monitor import Monitor
    from bench.judge.summary import RunSummary

EARTH_RATE_DEG_H = math.degrees(EARTH_RATE_RAD_S) * 3600.0  # 15.041 deg/h
MAX_SAMPLES = 200_000  # a long run is looked at on an even subset
LAGS = range(-4, 5)
CLEARLY = 0.25  # a fit must leave at most this share of the plain pairing's rms error


def _rms(x: Any) -> float:
    x = x[np.isfinite(x)]
    return float(np.sqrt(np.mean(x * x))) if x.size else math.nan


def _truth(monitor: Monitor, k: Any) -> tuple[Any, Any, Any]:
    return measure.angles_deg(monitor.stim.truth.mat_nb_at(k))


def diagnose(monitor: Monitor, nav: Any, s: RunSummary) -> list[str]:
    """What fault the replies of ``nav`` samples point to, most telling first (empty: none is clear)."""
    wrap = _wrap(monitor)
    if wrap:
        return [wrap]
    k = np.flatnonzero(nav & np.isfinite(monitor.pitch_deg))
    if k.size < 20:
        return []
    k = k[:: max(1, k.size // MAX_SAMPLES)]
    out: list[str] = []
    lag = _lag(monitor, k)
    if lag:
        out.append(lag)
        return out  # the other tests would read the lag as something else
    out += _conventions(monitor, k)
    if out:
        return out
    out += _heading_growth(monitor, k, s)
    return out


def _wrap(monitor: Monitor) -> str:
    """The first sample the unit left unanswered, or where its heading error jumped, is one where a counter
    wrapped (a raw difference past +-32768 that only the 16-bit modulo makes small)."""
    r = monitor.stim.readings.astype(np.int64)
    raw = np.abs(np.diff(r, axis=0)) > 32768
    wrapped = np.flatnonzero(raw.any(axis=1)) + 1  # samples whose counts wrapped since the one before
    if wrapped.size == 0:
        return ""
    sent = np.isfinite(monitor.sent_wall_s)
    missing = np.flatnonzero(sent & np.isnan(monitor.heading_deg))
    he = monitor.column("heading_error_deg")
    jumps = np.flatnonzero(np.abs(np.diff(he)) > 1.0) + 1
    for what, where in (("the replies stop", missing[:1]), ("the heading error jumps", jumps[:1])):
        if where.size and where[0] in wrapped:
            k = int(where[0])
            axes = "".join("XYZ"[i] for i in np.flatnonzero(raw[k - 1]))
            return (
                f"a counter wrap: {what} at sample {k}, the first where COUNT_{axes} wrapped "
                f"({r[k - 1][np.flatnonzero(raw[k - 1])[0]]} -> {r[k][np.flatnonzero(raw[k - 1])[0]]}): take each "
                "counter's difference modulo 65536, as a signed 16-bit number"
            )
    return ""


def _lag(monitor: Monitor, k: Any) -> str:
    """The shift j for which the unit's reply to sample k best matches truth at sample k - j."""
    k = k[(k >= max(LAGS)) & (k <= monitor.stim.n + min(LAGS))]
    if k.size < 20:
        return ""
    h, p, r = monitor.heading_deg[k], monitor.pitch_deg[k], monitor.roll_deg[k]
    _, tp0, tr0 = _truth(monitor, k)
    by_tilt = math.hypot(float(np.std(tp0)), float(np.std(tr0))) > 0.5  # the fastest motion tells the lag best
    cost = {}
    for j in LAGS:
        th, tp, tr = _truth(monitor, k - j)
        cost[j] = math.hypot(_rms(p - tp), _rms(r - tr)) if by_tilt else _rms(wrap_deg(h - th))
    best = min(cost, key=lambda j: cost[j])
    if best == 0 or not cost[best] < 0.5 * cost[0]:
        return ""
    when = "behind" if best > 0 else "ahead of"
    return (
        f"the replies lag truth by {best} sample{'s' if abs(best) != 1 else ''}: each reply is the attitude "
        f"{abs(best)} sample{'s' if abs(best) != 1 else ''} {when} the sample it names (rms "
        f"{'tilt' if by_tilt else 'heading'} error {cost[best]:.4f} deg at that lag, {cost[0]:.4f} deg as paired)"
        if best > 0
        else f"the replies run {-best} samples ahead of truth (rms error {cost[best]:.4f} deg at that shift, "
        f"{cost[0]:.4f} deg as paired)"
    )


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


def _heading_growth(monitor: Monitor, k: Any, s: RunSummary) -> list[str]:
    """Heading error = a x (angle turned) + b x time + c: a scale factor, a rate (bias or earth rate)."""
    th, _, _ = _truth(monitor, k)
    turned = np.unwrap(np.radians(th))
    turned = np.degrees(turned - turned[0])
    t_h = monitor.stim.truth.t_s[k] / 3600.0
    err = wrap_deg(monitor.heading_deg[k] - th)
    base = _rms(err - np.mean(err))
    if not base > 1e-3:
        return []
    span_turned = float(np.ptp(turned))
    one = np.ones_like(t_h)
    fits = [("time",), ("turned",), ("turned", "time")] if span_turned > 10.0 else [("time",)]
    for terms in fits:
        a = np.stack([one, *({"time": t_h, "turned": turned}[x] for x in terms)], axis=1)
        coef, *_ = np.linalg.lstsq(a, err, rcond=None)
        if _rms(err - a @ coef) < CLEARLY * base:
            fit = dict(zip(("offset", *terms), coef.tolist(), strict=True))
            break
    else:
        return []
    out = []
    if "turned" in fit:
        out.append(
            f"a scale factor: the heading error is {fit['turned'] * 100:+.3f} % of the angle turned "
            f"(the vehicle turned through {span_turned:.0f} deg; a Z scale factor of about {1 + fit['turned']:.5f})"
        )
    if "time" in fit:
        out.append(_rate(fit["time"], monitor.stim.scenario.latitude_deg))
    return out


def _rate(rate_deg_h: float, latitude_deg: float) -> str:
    vertical = EARTH_RATE_DEG_H * math.sin(math.radians(latitude_deg))
    if abs(vertical) > 1.0:
        for ratio, what in (
            (-2.0, "earth rate added instead of removed"),
            (-1.0, "earth rate not removed"),
            (1.0, "earth rate removed twice"),
        ):
            if abs(rate_deg_h / vertical - ratio) < 0.1 * abs(ratio):
                return (
                    f"drift {rate_deg_h:+.2f} deg/h = {ratio:+g} x Omega sin(latitude) "
                    f"({vertical:.2f} deg/h at {latitude_deg:g} deg): {what}"
                )
    return (
        f"a bias: the heading error grows in proportion to time, {rate_deg_h:+.3f} deg/h (a rate bias about "
        "the vertical of that size, not a multiple of the earth rate)"
    )
