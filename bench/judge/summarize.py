"""A run measured: what the monitor holds, made into one :class:`~bench.judge.summary.RunSummary` and judged.

The part a replay of the trace must reproduce is :data:`~bench.judge.summary.MEASURED`. Errors in deg
(heading error = unit - truth), drift in deg/h, latency and service time in ms, times in epoch seconds
as the frames carry them.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import numpy.typing as npt

from bench.contract.names import AttitudeFlags
from bench.judge import allan, clocks, diagnose, identify, self_report
from bench.judge.measure import slope
from bench.judge.monitor import Monitor
from bench.judge.summary import SILENCE_BOUND_PERIODS, RunFacts, RunSummary, judge
from bench.judge.verdict import Outcome
from bench.loop.unit_status import UnitStatus
from bench.loop.watchdog import Record, Stall, overlap_s

PCTS = ("p50", "p95", "p99", "max")
Mask = npt.NDArray[np.bool_]


def _pcts(values: Any, qs: tuple[float, ...]) -> list[float]:
    """Several percentiles at once, one partial sort in place (``values`` is reordered; a long run has
    8.6 MB of them)."""
    return [float(v) for v in np.percentile(values, qs, overwrite_input=True)] if len(values) else [math.nan] * len(qs)


def _pct(values: Any, q: float) -> float:
    return float(np.percentile(values, q)) if len(values) else math.nan


CHUNK = 1 << 16  # samples a series is made of at a time (a 3-hour run's are 8.6 MB each)


def latency_ms(monitor: Monitor, timed: Any, chunk: int = CHUNK) -> Any:
    """reply - send of the samples ``timed``, ms: the one array, its chunks made in place."""
    out = np.empty(int(np.count_nonzero(timed)))
    at = 0
    for a in range(0, timed.shape[0], chunk):
        m = timed[a : a + chunk]
        d = monitor.reply_wall_s[a : a + chunk][m]
        d -= monitor.sent_wall_s[a : a + chunk][m]
        out[at : at + d.shape[0]] = d
        at += d.shape[0]
    out *= 1e3
    return out


def service_ms(monitor: Monitor, replied: Any, chunk: int = CHUNK) -> Any:
    """Lockstep: how long the unit took over each sample, ms: its reply less the later of the sample's
    send and the previous reply (before that the unit was still busy with the sample before). Made a
    chunk at a time into the one array."""
    n = int(np.count_nonzero(replied))
    if n < 2:
        return np.empty(0)
    out = np.empty(n - 1)
    at, before = 0, None  # the reply before the chunk's first (none before the first reply)
    for a in range(0, replied.shape[0], chunk):
        m = replied[a : a + chunk]
        reply = monitor.reply_wall_s[a : a + chunk][m]
        if reply.shape[0] == 0:
            continue
        sent = monitor.sent_wall_s[a : a + chunk][m]
        if before is None:
            sent, prev, later = sent[1:], reply[:-1], reply[1:]
        else:
            prev, later = np.concatenate(([before], reply[:-1])), reply
        np.maximum(sent, prev, out=sent)  # free from
        np.subtract(later, sent, out=out[at : at + sent.shape[0]])
        at += sent.shape[0]
        before = float(reply[-1])
    out *= 1e3
    return out


def stalls(
    monitor: Monitor, sent: Any, phases: list[tuple[str, int, int]], period_s: float, chunk: int = 1 << 16
) -> list[dict[str, float]]:
    """The bench's own pauses within a phase, past the contract's silence bound: a unit on the sample
    clock reads each as 256 lost samples. Each with the sample after it and its length, s."""
    out: list[dict[str, float]] = []
    for _, k0, k1 in phases:
        last: tuple[Any, Any] | None = None  # the chunk before's last sample sent and its time
        for a in range(k0, k1 + 1, chunk):  # (a 3-hour run's series at once would be six of 8.6 MB)
            k = a + np.flatnonzero(sent[a : min(a + chunk, k1 + 1)])
            if not k.size:
                continue
            t = monitor.sent_wall_s[k]
            if last is not None:
                k, t = np.concatenate((last[0], k)), np.concatenate((last[1], t))
            last = k[-1:], t[-1:]
            over = (np.diff(t) / period_s - np.diff(k)) >= SILENCE_BOUND_PERIODS
            out += [{"before_sample": int(k[i + 1]), "pause_s": float(t[i + 1] - t[i])} for i in np.flatnonzero(over)]
    return out


def _with_sample_rate_load(bus: dict[str, Any], simulated_s: float) -> dict[str, Any]:
    """The load the run's frames would make at the sample rate (over the simulated time): what a real bus
    would carry; lockstep runs faster or slower than that, and its load over the wall time says so."""
    if not bus or not simulated_s > 0:
        return bus
    return bus | {"bus_load_pct_at_sample_rate": 100.0 * bus["bus_bits"] / simulated_s / bus["bus_bitrate_bps"]}


def _nanmax(values: Any, where: Mask, absolute: bool = False, chunk: int = CHUNK) -> float:
    """max (|values| with ``absolute``) over ``where``, NaN ignored (NaN if nothing is left), a chunk at a time."""
    best = -math.inf
    for a in range(0, values.shape[0], chunk):
        v = values[a : a + chunk][where[a : a + chunk]]
        if absolute:
            np.abs(v, out=v)
        best = max(best, float(np.fmax.reduce(v, initial=-math.inf)))
    return best if best > -math.inf else math.nan


def _errors(monitor: Monitor, replied: Mask, nav: Mask) -> dict[str, Any]:
    """The attitude errors: over every reply (ALIGN holds the entry), drift over NAVIGATE's; their Allan
    deviation over NAVIGATE's longest stretch of replies with both errors."""
    # (a 3-hour run's series are 8.6 MB each: one held at a time, made a chunk at a time, the heading's
    # unwrapped in place for its Allan deviation. The stretch is known before either is made: within NAVIGATE's
    # replies (whose heading errors are there) the tilt error is there where the unit's pitch and roll are)
    t_s = monitor.column("t_s")
    scn = monitor.stim.scenario
    last = replied.shape[0] - 1 - int(np.argmax(replied[::-1])) if replied.any() else -1  # (no index array)
    both = nav & np.isfinite(monitor.pitch_deg)
    both &= np.isfinite(monitor.roll_deg)
    span = allan.stretch(both)
    del both
    he = monitor.column("heading_error_deg")
    out = {
        "final_heading_error_deg": float(he[last]) if last >= 0 else math.nan,
        "max_abs_heading_error_deg": _nanmax(he, replied, absolute=True) if nav.any() else math.nan,
        # least-squares slope, deg/h (np.polyfit's, without its n x 2 matrix)
        "drift_deg_h": slope(t_s, he, nav, x_per=3600.0) if nav.sum() >= 2 else math.nan,
    }
    if span is not None:
        taus, heading = allan.deviation(he[span[0] : span[1]], scn.sample_period_s, unwrap=True, consume=True)
    del he
    te = monitor.column("tilt_error_deg")
    out["final_tilt_error_deg"] = float(te[last]) if last >= 0 else math.nan
    out["max_tilt_error_deg"] = _nanmax(te, replied) if nav.any() else math.nan
    a: dict[str, Any] = {}
    if span is not None:
        _, tilt = allan.deviation(te[span[0] : span[1]], scn.sample_period_s)
        a = allan.table(t_s, span[0], span[1], scn.lsb_deg, taus, heading, tilt)
    del te
    return {"allan": a} | out


def _unit(u: UnitStatus, stalls: list[Stall], domain: str, max_clock_error_pct: float) -> dict[str, Any]:
    """What the unit said of itself: counters, configuration, health, heartbeat, its clock, cadence (in its
    own time where its clock holds or is emulated, else the bus's; less what the bench's stalls hid of each
    frame), the required frames' long gaps, bias."""
    clock = clocks.clock(list(u.uptime_span_ms), list(u.uptime_span_t_s), domain)
    unseen = {name: sum(overlap_s(stalls, a, b) for a, b in gaps) for name, gaps in u.gaps.items()}
    trusted = domain == "emulated" or clock["error_pct"] <= max_clock_error_pct
    return {
        "unit_clock": clock,
        "cadence_ms": self_report.cadences(u, clock["rate"] if trusted else 1.0, unseen),
        "cadence_as_stamped_ms": self_report.cadences(u, clock["rate"] if trusted else 1.0),
        "status_gaps": _status_gaps(u),
        "unit_counters": u.run_counters(),
        "unit_counters_total": dict(u.counters),
        "counters_reports": u.counter_rounds,
        "counters_t_s": u.counters_t_s,
        "unit_config": dict(u.config or {}),
        "protocol_version": u.protocol_version,
        "det_minus_one": u.det_minus_one,
        "ortho_error": u.ortho_error,
        "max_ortho_error": u.ortho_error_max,
        "health_worst": list(u.health_worst),
        "uptime_ms": list(u.uptime_span_ms),
        "uptime_t_s": list(u.uptime_span_t_s),
        "longest_gap_s": dict(u.longest_gap_s),
        "status_span_s": float(np.nan_to_num(u.status_span_t_s[1] - u.status_span_t_s[0])),
        "bias_deg_h": list(u.bias_deg_h),
        "bias_rate_deg_h2": list(u.bias_rate_deg_h2),
    }


GAP_LISTED_S = 2.0  # the shortest limit of a required frame's gap (bench.judge.self_report.gap_limits_s)
MAX_LISTED = 100  # the longest gaps and silences kept in the summary


def _status_gaps(u: UnitStatus) -> dict[str, list[list[float]]]:
    """The required frames' gaps that may be judged: [from, to (frame times), the unit's own time between s]."""
    out = {}
    for name in sorted(self_report.REQUIRED & set(u.gaps)):
        g = np.array(u.gaps[name], dtype=float).reshape(-1, 2)
        own = np.diff(clocks.unit_time_s(u.heartbeat_points, g), axis=1)[:, 0] if g.size else np.empty(0)
        keep = np.flatnonzero(np.maximum(g[:, 1] - g[:, 0], own) > GAP_LISTED_S)
        keep = keep[np.argsort(g[keep, 0] - g[keep, 1], kind="stable")][:MAX_LISTED]
        if keep.size:
            out[name] = [[float(g[i, 0]), float(g[i, 1]), float(own[i])] for i in sorted(keep)]
    return out


def _silences(monitor: Monitor) -> list[list[float]]:
    longest = sorted(monitor.silences, key=lambda x: x[0] - x[1])[:MAX_LISTED]
    return [[a, b] for a, b in sorted(longest)]


def _sent_in_stalls(monitor: Monitor, sent: Mask, stalls: list[Stall]) -> set[int]:
    """The samples sent within a stall of the bench or just after it (a unit on its clock may see a gap)."""
    k = np.flatnonzero(sent)
    if not stalls or not k.size:
        return set()
    t = np.maximum.accumulate(monitor.sent_wall_s[k])  # in send order
    starts = np.searchsorted(t, [st.start_s for st in stalls], side="left")
    ends = np.searchsorted(t, [st.end_s + 0.1 for st in stalls], side="right")
    out: set[int] = set()
    for a, b in zip(starts, ends, strict=True):
        out.update(int(x) + d for x in k[a:b] for d in (0, 1))
    return out


def _reordered(monitor: Monitor, sent: Mask, replied: Mask) -> list[int]:
    """Samples the link may have delivered after the next one: no reply to k, and the reply to k + 1 says
    GAP_BEFORE (the unit took k + 1 as following a lost sample, then k as stale); a swap where the unit's
    REJECTED_STALE counted as many, a lost sample otherwise."""
    k = np.flatnonzero(sent[:-1] & ~replied[:-1] & replied[1:])
    gap = (monitor.flags[k + 1] & int(AttitudeFlags.GAP_BEFORE)) != 0
    return [int(x) for x in k[gap]]


def _timing(monitor: Monitor, replied: Mask, facts: RunFacts) -> dict[str, Any]:
    """Latency and service time of the replies, and how the run itself went (pacing, speed, the bench)."""
    timed = replied & np.isfinite(monitor.reply_wall_s)
    lat = latency_ms(monitor, timed)
    dev = np.abs(np.asarray(facts.send_interval_s) - facts.sample_period_s) * 1e3
    n = monitor.stim.n + 1
    return {
        "latency_ms": dict(zip(PCTS, _pcts(lat, (50, 95, 99, 100)), strict=True)),
        "service_ms": dict(zip(PCTS, _pcts(service_ms(monitor, timed), (50, 95, 99, 100)), strict=True)),
        "pacing": facts.pacing,
        "window": facts.window,
        "lockstep_stream": facts.lockstep_stream,
        "channel": facts.channel,
        "interface": facts.interface,
        "aborted": facts.aborted,
        "unit_left_in_idle": facts.unit_left_in_idle,
        "wall_s": facts.wall_s,
        "throughput_samples_s": n / facts.wall_s if facts.wall_s > 0 else math.nan,
        "phase_samples_s": {mode: k / secs for mode, (k, secs) in facts.phase_s.items() if secs > 0},
        "sample_path": facts.path,
        "late_sends": facts.late_sends,
        "send_jitter_ms": {"p50": _pct(dev, 50), "p99": _pct(dev, 99), "max": _pct(dev, 100)},
        "link_stalls": facts.link_stalls,
        "bench_rx_dropped": facts.bench_dropped,
    }


def summarize(
    monitor: Monitor,
    *,
    bench_rejected: dict[str, int] | None = None,
    injected: dict[str, int] | None = None,
    no_reply: set[int] | None = None,
    facts: RunFacts | None = None,
    faults: dict[str, Any] | None = None,
    bus: dict[str, Any] | None = None,
) -> RunSummary:
    """Measure the run in ``monitor`` and judge it against its scenario's limits.

    ``injected``: what the bench's faults should show in the unit's counters; ``no_reply``: the samples
    those faults leave without a reply (not held against the unit)."""
    scn = monitor.stim.scenario
    facts = facts or RunFacts()
    injected = injected or {}
    sent = np.isfinite(monitor.sent_wall_s)
    bench_stalls = stalls(monitor, sent, monitor.stim.phases(), scn.sample_period_s)
    if no_reply:
        sent[list(no_reply)] = False
    replied = sent & np.isfinite(monitor.heading_deg)
    watchdog = facts.watchdog or Record("none", 0.0, 0.0)
    missing = np.flatnonzero(sent & ~replied)
    in_stalls = clocks.missing_in_stalls(monitor.sent_wall_s, missing, watchdog.judged(), facts.reply_timeout_s)
    swaps = [] if no_reply else _reordered(monitor, sent, replied)
    first_sample_s = float(np.nanmin(monitor.sent_wall_s)) if sent.any() else math.nan
    nav = replied.copy()
    nav[: scn.n_align + 1] = False
    simulated_s = float(monitor.stim.n * scn.sample_period_s)
    s = RunSummary(
        scenario=scn.name,
        samples=int(monitor.stim.n + 1),
        simulated_s=simulated_s,
        frames_sent=int(sent.sum()),
        replies=int(replied.sum()),
        missing_replies=int((sent & ~replied).sum()),
        duplicate_replies=monitor.duplicates,
        unpaired_replies=monitor.unpaired,
        bench_rejected=dict(bench_rejected or {}),
        sample_period_s=scn.sample_period_s,
        bus=_with_sample_rate_load(bus or {}, simulated_s),
        bench_stalls=bench_stalls,
        bench_watchdog=watchdog.to_dict(),
        unit_silences=_silences(monitor),
        started_s=first_sample_s,
        silence_timeout_s=facts.silence_timeout_s,
        faults=faults or {},
        **_errors(monitor, replied, nav),
        **_unit(monitor.unit, watchdog.judged(), facts.unit_clock, scn.limits.max_clock_error_pct),
        **self_report.bias_truth(scn),
        **_timing(monitor, replied, facts),
    )
    flagged = bool(np.any(monitor.flags & int(AttitudeFlags.NUMERIC_FAULT)))
    if no_reply:  # what the bench's faults cost any unit: its limits are widened by it
        s.gap_allowance_deg = list(identify.gap_allowance(monitor, nav, set(no_reply)))
    # samples the link swapped: as many as the unit's counters say it took as stale beyond the bench's faults
    stale = s.unit_counters.get("rejected_stale", 0) - injected.get("rejected_stale", 0)
    reordered = swaps if swaps and s.counters_reports and stale == len(swaps) else []
    s.reordered = reordered
    s.missing_in_stalls = int(np.count_nonzero(in_stalls[~np.isin(missing, reordered)]))
    judge(s, scn.limits, injected, numeric_fault=flagged, facts=facts)
    u = monitor.unit
    # the sample after a stall of the bench's stream, or the one before (held within its own send), the sample
    # the link delivered out of order, and those sent within a stall of the bench (the unit may count a gap)
    stalled = {int(x["before_sample"]) - d for x in s.bench_stalls for d in (0, 1)} | {k + 1 for k in reordered}
    stalled |= _sent_in_stalls(monitor, sent, watchdog.judged())
    lost = set(no_reply or ())
    s.failures.extend(
        self_report.findings(scn, u, monitor.flags, replied, injected, lost, s.bench_rx_dropped, stalled, monitor.mode)
    )
    if u.saturated:
        s.failures.append(
            f"the unit's fixed-point arithmetic saturated ({s.unit_counters.get('saturations', '?')} times)"
        )
    s.settle()
    if s.verdict == Outcome.FAIL.value and facts.diagnose:
        s.diagnoses = diagnose.diagnose(monitor, nav, s)
    if facts.identify and not s.identified:
        s.identified = identify.identify(monitor, nav).to_dict()
    return s
