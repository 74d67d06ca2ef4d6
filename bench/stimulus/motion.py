"""Rate-table emulator: a scenario becomes body rates and their exact integrals.

Frames: rates are of the body relative to NAV (north, east, down), in body
axes X, Y, Z (forward, right, down), rad/s. Time ``t_s`` is scenario time:
t = 0 starts ALIGN, the motion clock starts ``align_s`` later and stands still
during the scenario's stops (so the motion resumes where it stopped).

Each sine term of an axis angle, A sin(2 pi tau / P + phi) on its window
[start, end) of the pattern, contributes its derivative to the rate; the
integral of the rate is computed in closed form, so a term that does not
return to zero at its window's end simply leaves its angle there.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable

import numpy as np
import numpy.typing as npt

from bench.model.scenario import Scenario, SineTerm
from bench.units import FloatArray


def _clock(
    term: SineTerm, pattern_s: float, tm_s: FloatArray, *, end_inclusive: bool = False
) -> tuple[FloatArray, FloatArray]:
    """(tau, number of whole patterns before tau) for motion time ``tm_s`` >= 0: tau in [0, P), or with
    ``end_inclusive`` in (0, P] after the start (the instant a pattern ends still belongs to it, as the
    report's program counts the time within its pattern; to a part in 1e9 of P, whatever the rounding of
    the instant)."""
    if term.clock == "mission" or not math.isfinite(pattern_s):
        return tm_s, np.zeros_like(tm_s)
    if end_inclusive:
        reps = np.where(tm_s > 0.0, np.ceil(tm_s / pattern_s - 1e-9) - 1.0, 0.0)
    else:
        reps = np.floor(tm_s / pattern_s)
    return tm_s - reps * pattern_s, reps


def _term_rate(term: SineTerm, tau: FloatArray, moving: npt.NDArray[np.bool_]) -> FloatArray:
    """The term's rate at its clock's times ``tau`` (0 outside its window and before the motion starts):
    A w cos(w tau + phi), made in one buffer (truth evaluates it at 16 times a sample)."""
    w = 2.0 * math.pi / term.period_s
    on = moving & (tau >= term.start_s)
    if math.isfinite(term.end_s):
        on &= tau < term.end_s
    rate = tau * w
    rate += term.phase_rad
    np.cos(rate, out=rate)
    rate *= term.amplitude * w
    return np.where(on, rate, 0.0)


def _term_integral(term: SineTerm, pattern_s: float, tm_s: FloatArray) -> FloatArray:
    """Integral of the term's rate from motion time 0 to ``tm_s``."""
    w = 2.0 * math.pi / term.period_s
    a, ph = term.amplitude, term.phase_rad
    tm = np.maximum(tm_s, 0.0)
    tau, reps = _clock(term, pattern_s, tm)
    s0 = math.sin(w * term.start_s + ph)
    inside = a * (np.sin(w * np.clip(tau, term.start_s, term.end_s) + ph) - s0)
    if not math.isfinite(term.end_s):
        return np.asarray(inside, dtype=np.float64)
    per_pattern = a * (math.sin(w * term.end_s + ph) - s0)
    return np.asarray(reps * per_pattern + inside, dtype=np.float64)


def _stop_spans(scn: Scenario) -> list[tuple[float, float]]:
    """Each stop as (start, duration) on the clock of time since ALIGN: a stop's ``start_s`` is motion
    time, so each starts that much later for the stops before it (as the procedure commands them)."""
    spans, stopped = [], 0.0
    for stop in scn.stops:
        spans.append((stop.start_s + stopped, stop.duration_s))
        stopped += stop.duration_s
    return spans


def motion_time_s(scn: Scenario, t_s: FloatArray) -> FloatArray:
    """Motion clock at scenario times: starts after ALIGN, stands still during stops."""
    tm = np.asarray(t_s, dtype=np.float64) - scn.align_s
    out = tm.copy()
    for start, duration in _stop_spans(scn):
        out -= np.clip(tm - start, 0.0, duration)
    return out


def in_stop(scn: Scenario, t_s: FloatArray) -> npt.NDArray[np.bool_]:
    tm = np.asarray(t_s, dtype=np.float64) - scn.align_s
    stopped = np.zeros(tm.shape, dtype=bool)
    for start, duration in _stop_spans(scn):
        stopped |= (tm >= start) & (tm < start + duration)
    return stopped


def sine_angle_rad(scn: Scenario, t_s: FloatArray) -> FloatArray:
    """The axis angles as SPEC 5 defines them, sum of A sin(2 pi tau / P + phi) on each term's window, (n, 3).

    This is what the report's quantized motion follows (its steps are these values minus the angle
    already applied); it jumps where a term ends away from zero, which rate-defined motion cannot. The
    time within the pattern runs over (0, P]: the sampling instant that ends a pattern is still its
    last (the report's Appendix F truth of 3.4.5(b) needs this: a roll of 2.6 s does not divide 600 s,
    and its jump comes one sample after the pattern's end).
    """
    tm = motion_time_s(scn, t_s)
    out = np.zeros((*tm.shape, 3))
    for term in scn.terms:
        tau, _ = _clock(term, scn.pattern_s, np.maximum(tm, 0.0), end_inclusive=True)
        w = 2.0 * math.pi / term.period_s
        on = (tau >= term.start_s) & (tau < term.end_s) & (tm >= 0.0)
        out[..., term.axis] += np.where(on, term.amplitude * np.sin(w * tau + term.phase_rad), 0.0)
    return out


def _sum_terms(scn: Scenario, t_s: FloatArray, each: Callable[[SineTerm, float, FloatArray], FloatArray]) -> FloatArray:
    """Per body axis, the sum over the scenario's terms of ``each(term, pattern_s, motion time)``, (n, 3)."""
    t = np.asarray(t_s, dtype=np.float64)
    tm = motion_time_s(scn, t)
    out = np.zeros((*t.shape, 3))
    for term in scn.terms:
        out[..., term.axis] += each(term, scn.pattern_s, tm)
    return out


def body_rate_by_axis(scn: Scenario, t_s: FloatArray) -> FloatArray:
    """:func:`body_rate_rad_s` axis first, shape (3, *t_s.shape), each axis contiguous (truth's substeps).
    The terms on one clock (the pattern's, or the mission's) share its times."""
    t = np.asarray(t_s, dtype=np.float64)
    tm = motion_time_s(scn, t)
    moving = tm >= 0.0
    out = np.zeros((3, *t.shape))
    clocks: dict[bool, FloatArray] = {}
    for term in scn.terms:
        own = term.clock == "mission" or not math.isfinite(scn.pattern_s)
        if own not in clocks:
            clocks[own] = _clock(term, scn.pattern_s, tm)[0]
        out[term.axis] += _term_rate(term, clocks[own], moving)
    if scn.stops:
        out[:, in_stop(scn, t)] = 0.0
    return out


def body_rate_rad_s(scn: Scenario, t_s: FloatArray) -> FloatArray:
    """Body rate relative to NAV at scenario times ``t_s`` (shape (n,)), shape (n, 3), rad/s."""
    return np.ascontiguousarray(np.moveaxis(body_rate_by_axis(scn, t_s), 0, -1))


def body_angle_rad(scn: Scenario, t_s: FloatArray) -> FloatArray:
    """Integral of :func:`body_rate_rad_s` from 0 to ``t_s``, shape (n, 3), rad (exact)."""
    return _sum_terms(scn, t_s, _term_integral)


G_M_S2 = 9.80665


def accel_n_g(scn: Scenario, t_s: FloatArray) -> FloatArray:
    """The vehicle's acceleration in NAV (north, east, down) at ``t_s``, in g (0 where none is given)."""
    return sine_angle_rad(dataclasses.replace(scn, terms=scn.accel), t_s) / G_M_S2
