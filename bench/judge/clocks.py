"""The bench's time and the unit's, kept apart: what falls within a stall of the bench is not judged, and
the unit's clock is a domain of its own.

* The bench's stalls (:mod:`bench.loop.watchdog`): a required frame's gap, a silence of the unit or a
  missing reply is judged only for the time the bench was awake to see it. Where the kernel's receive
  stamps show that frames came on time while the bench was stalled, they stand (nothing to excuse).
* The unit's clock: its heartbeat's UPTIME against the frames' times is a measurement of its own (its rate,
  against a real unit's crystal: :data:`~bench.model.limits.Limits.max_clock_error_pct`). Its domain:
  ``own`` (a unit process or a real unit: its time is the bus's), ``emulated`` (firmware in QEMU, whose
  clock loses the ticks of the host's scheduling: its rate is not the unit's, and gaps are measured in
  its own time), ``simulated`` (the in-process core, on the bench's simulated clock).

Times: frame times epoch s; UPTIME ms; a run's moments said as seconds from its sample 0 ("+12.3 s").
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from bench.loop.watchdog import Stall, overlap_s, within

DOMAINS = ("own", "emulated", "simulated")
UPTIME_SLACK_MS = 1000.0  # two heartbeat periods (500 ms): where in its period each heartbeat was sent
CLOCK_MIN_S = 10.0  # a clock's rate over less than this (10 x the slack) says little


def unit_time_s(points: list[tuple[float, float]], t_s: Any) -> Any:
    """Frame times (epoch s) as the unit's own (UPTIME, s): piecewise linear between its heartbeats, and at
    the bench's rate beyond the first and the last."""
    t = np.asarray(t_s, dtype=float)
    if len(points) < 2:
        return t
    pt = np.array(points, dtype=float)
    bench, unit = pt[:, 0], pt[:, 1] * 1e-3
    inside = np.interp(t, bench, unit)
    return np.where(t < bench[0], unit[0] + t - bench[0], np.where(t > bench[-1], unit[-1] + t - bench[-1], inside))


def clock(uptime_ms: list[float], uptime_t_s: list[float], domain: str) -> dict[str, Any]:
    """The unit's clock over the run: its domain, the UPTIME it told and the time that passed between its
    first and last heartbeat, its rate, and the error past the slack of where each heartbeat was sent."""
    out: dict[str, Any] = {"domain": domain, "told_s": math.nan, "elapsed_s": math.nan, "rate": math.nan}
    out["error_pct"] = math.nan
    if len(uptime_ms) != 2 or len(uptime_t_s) != 2:
        return out
    elapsed_ms = (uptime_t_s[1] - uptime_t_s[0]) * 1e3
    told_ms = uptime_ms[1] - uptime_ms[0]
    out |= {"told_s": told_ms * 1e-3, "elapsed_s": elapsed_ms * 1e-3}
    if elapsed_ms >= CLOCK_MIN_S * 1e3:
        out["rate"] = told_ms / elapsed_ms
        out["error_pct"] = 100.0 * max(0.0, abs(told_ms - elapsed_ms) - UPTIME_SLACK_MS) / elapsed_ms
    return out


def clock_note(c: dict[str, Any]) -> tuple[str, str]:
    """Whether the unit's clock rate is judged, and why not: (outcome override or "", note)."""
    if c["domain"] == "emulated":
        return "not judged", (
            f"the unit's clock is emulated (QEMU): its rate {c['rate']:.3f} is the host's scheduling of the "
            "emulator, not the unit's; its cadence and gaps are judged in its own time"
        )
    if math.isnan(c["error_pct"]):
        return "not available", f"fewer than {CLOCK_MIN_S:g} s between the unit's first and last heartbeat"
    return "", (
        f"UPTIME advanced {c['told_s'] * 1e3:.0f} ms while {c['elapsed_s'] * 1e3:.0f} ms passed between its "
        f"heartbeats (rate {c['rate']:.5f}; {UPTIME_SLACK_MS:g} ms allowed for where in its period each was sent)"
    )


def at(t_s: float, t0_s: float) -> str:
    return f"{t_s - t0_s:+.1f} s" if math.isfinite(t0_s) else f"{t_s:.3f}"


def stall_text(st: Stall, t0_s: float) -> str:
    if st.what == "unit":
        return (
            f"the unit process waited {st.length_s:.1f} s for a CPU of this machine at {at(st.start_s, t0_s)} "
            "(/proc/PID/schedstat: the host's scheduling, not the unit's software)"
        )
    return f"the bench itself was not scheduled for {st.length_s:.1f} s at {at(st.start_s, t0_s)}"


def gap_findings(
    gaps: dict[str, list[list[float]]], limits_s: dict[str, float], stalls: list[Stall], domain: str, t0_s: float
) -> tuple[list[str], list[str]]:
    """The required periodic frames that stopped: each gap [from, to, in the unit's time s] past its limit
    (20 cycles, 2 s), judged for the time the bench was awake (an emulated unit's gaps in its own time).
    Returns (the unit's failures, what the bench's stalls leave unjudged)."""
    fail: list[str] = []
    doubt: list[str] = []
    for name in sorted(gaps):
        limit = limits_s.get(name, math.inf)
        worst_fail: tuple[float, float] | None = None
        worst_doubt: tuple[float, float, Stall] | None = None
        for a, b, unit_s in gaps[name]:
            length = unit_s if domain == "emulated" else b - a
            if not length > limit:
                continue
            awake = length - overlap_s(stalls, a, b)
            st = within(stalls, a, b)
            if awake > limit or st is None:
                worst_fail = max(worst_fail or (0.0, a), (length, a))
            elif worst_doubt is None or length > worst_doubt[0]:
                worst_doubt = (length, a, st)
        if worst_fail is not None:
            clock = " of the unit's own clock" if domain == "emulated" else ""
            fail.append(
                f"{name} stopped for {worst_fail[0]:.1f} s{clock} within the run (at {at(worst_fail[1], t0_s)}; "
                f"its limit {limit:g} s)"
            )
        elif worst_doubt is not None:
            doubt.append(
                f"{stall_text(worst_doubt[2], t0_s)}: the unit's {name} gap of {worst_doubt[0]:.1f} s is not judged"
            )
    return fail, doubt


def silence_findings(
    silences: list[list[float]], limit_s: float, stalls: list[Stall], t0_s: float
) -> tuple[list[str], list[str]]:
    """The unit silent (no frame of its at all) longer than the contract's silence timeout, for the time the
    bench was awake: (the unit's failures, what the bench's stalls leave unjudged)."""
    over = [(b - a, a, b) for a, b in silences if b - a > limit_s]
    if not over:
        return [], []
    fails = [(n, a, b) for n, a, b in over if n - overlap_s(stalls, a, b) > limit_s or within(stalls, a, b) is None]
    if fails:
        n, a, _ = max(fails)
        return [f"the unit was silent {n:.1f} s (at {at(a, t0_s)}; the contract's silence timeout {limit_s:g} s)"], []
    n, a, b = max(over)
    st = within(stalls, a, b)
    assert st is not None
    return [], [f"{stall_text(st, t0_s)}: the unit's silence of {n:.1f} s is not judged"]


def missing_in_stalls(sent_s: Any, missing: Any, stalls: list[Stall], reply_s: float) -> Any:
    """Of the samples ``missing`` (indices) their reply, those whose wait overlapped a stall of the bench (sent
    from ``reply_s`` before one began to its end): the bench was not awake to see the reply come."""
    if not stalls or len(missing) == 0:
        return np.zeros(len(missing), dtype=bool)
    t = np.asarray(sent_s)[missing]
    hit = np.zeros(len(missing), dtype=bool)
    for st in stalls:
        hit |= (t >= st.start_s - reply_s) & (t <= st.end_s)
    return hit
