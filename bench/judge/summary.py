"""The verdict: one typed summary of a run, judged in one place against the scenario's limits.

Errors in deg (heading error = unit - truth), drift in deg/h, latency in ms;
counters as the unit reports them (HC_COUNTERS, lower-case names).
:func:`summarize` measures what the monitor holds (the part a replay of the
trace must reproduce: :data:`MEASURED`) and :func:`judge` lists every failure;
the verdict is "pass" only when there is none.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from bench.contract.names import FAULT_COUNTERS, AttitudeFlags
from bench.judge.monitor import Monitor
from bench.model.scenario import Limits


@dataclass
class RunFacts:
    """What the run itself tells, beyond the replies: pacing, abort, the unit process, real time."""

    pacing: str = "lockstep"
    channel: str = ""
    interface: str = ""
    aborted: str | None = None
    unit_left_in_idle: bool | None = None
    unit_exited: bool = False
    wall_s: float = math.nan
    late_sends: int = 0
    send_interval_s: list[float] = field(default_factory=list)
    sample_period_s: float = math.nan
    phase_s: dict[str, tuple[int, float]] = field(default_factory=dict)  # samples, host seconds, per phase
    path: str = ""  # how the samples went: "blocks" (the exchange) or "frames" (one by one)


@dataclass
class RunSummary:
    scenario: str
    samples: int
    simulated_s: float
    frames_sent: int
    replies: int
    missing_replies: int
    duplicate_replies: int
    unpaired_replies: int
    bench_rejected: dict[str, int]
    unit_counters: dict[str, int]
    counters_reports: int
    counters_t_s: float  # when the unit's last complete HC_COUNTERS report came (frame time, epoch s)
    final_heading_error_deg: float
    max_abs_heading_error_deg: float
    final_tilt_error_deg: float
    max_tilt_error_deg: float
    drift_deg_h: float
    det_minus_one: float
    bias_deg_h: list[float]
    bias_rate_deg_h2: list[float]
    latency_ms: dict[str, float]
    pacing: str = "lockstep"
    channel: str = ""  # the bus actually opened: python-can's interface and channel
    interface: str = ""
    aborted: str | None = None
    unit_left_in_idle: bool | None = None
    wall_s: float = math.nan
    throughput_samples_s: float = math.nan
    phase_samples_s: dict[str, float] = field(default_factory=dict)  # samples per host second, per phase
    sample_path: str = ""  # "blocks": the per-sample exchange in bulk; "frames": frame by frame
    late_sends: int = 0
    send_jitter_ms: dict[str, float] = field(
        default_factory=lambda: {"p50": math.nan, "p99": math.nan, "max": math.nan}
    )
    faults: dict[str, Any] = field(default_factory=dict)  # what the bench injected (empty: nothing)
    files: dict[str, str] = field(default_factory=dict)
    failures: list[str] = field(default_factory=list)
    verdict: str = "fail"

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    def differences(self, live: dict[str, Any], rel: float = 1e-9) -> list[str]:
        """The measured fields that differ from ``live`` (a summary's JSON), numbers within ``rel``."""
        mine = self.to_dict()
        return [k for k in MEASURED if not _close(mine[k], live.get(k), rel)]


#: Fields that come from the replies alone, so a replay of the trace must reproduce them.
MEASURED = (
    "scenario",
    "samples",
    "simulated_s",
    "frames_sent",
    "replies",
    "missing_replies",
    "duplicate_replies",
    "unpaired_replies",
    "bench_rejected",
    "unit_counters",
    "final_heading_error_deg",
    "max_abs_heading_error_deg",
    "final_tilt_error_deg",
    "max_tilt_error_deg",
    "drift_deg_h",
    "det_minus_one",
    "bias_deg_h",
    "bias_rate_deg_h2",
    "latency_ms",
)


def _close(a: Any, b: Any, rel: float) -> bool:
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(_close(a[k], b[k], rel) for k in a)
    if isinstance(a, list | tuple) and isinstance(b, list | tuple):
        return len(a) == len(b) and all(_close(x, y, rel) for x, y in zip(a, b, strict=True))
    if isinstance(a, float) or isinstance(b, float):
        x = math.nan if a is None else float(a)
        y = math.nan if b is None else float(b)
        return (math.isnan(x) and math.isnan(y)) or math.isclose(x, y, rel_tol=rel, abs_tol=1e-12)
    return bool(a == b)


def _pcts(values: Any, qs: tuple[float, ...]) -> list[float]:
    """Several percentiles at once, one partial sort in place (``values`` is reordered; a long run has
    8.6 MB of them)."""
    return [float(v) for v in np.percentile(values, qs, overwrite_input=True)] if len(values) else [math.nan] * len(qs)


def slope(x: Any, y: Any, mask: Any, chunk: int = 1 << 16) -> float:
    """Least-squares slope of y on x over ``mask`` (np.polyfit's degree 1), a chunk at a time. Sums are
    numpy's pairwise ones, not BLAS's (whose threads would make the last bits depend on the process): a
    sweep's mission (bench.apps.sweep) calls this on the same arrays and gets the same bits."""
    n = int(np.count_nonzero(mask))
    x_mean = sum(float(x[i : i + chunk][mask[i : i + chunk]].sum()) for i in range(0, len(x), chunk)) / n
    sxy = sxx = 0.0
    for i in range(0, len(x), chunk):
        m = mask[i : i + chunk]
        dx = x[i : i + chunk][m] - x_mean
        sxy += float((dx * y[i : i + chunk][m]).sum())
        sxx += float((dx * dx).sum())
    return sxy / sxx


def _pct(values: Any, q: float) -> float:
    return float(np.percentile(values, q)) if len(values) else math.nan


def summarize(
    monitor: Monitor,
    *,
    bench_rejected: dict[str, int] | None = None,
    injected: dict[str, int] | None = None,
    no_reply: set[int] | None = None,
    facts: RunFacts | None = None,
    faults: dict[str, Any] | None = None,
) -> RunSummary:
    """Measure the run in ``monitor`` and judge it against its scenario's limits.

    ``injected``: what the bench's faults should show in the unit's counters; ``no_reply``: the samples
    those faults leave without a reply (not held against the unit)."""
    scn = monitor.stim.scenario
    facts = facts or RunFacts()
    # (a 3-hour run's series are 8.6 MB each: only those needed, made a chunk at a time)
    e = {name: monitor.column(name) for name in ("t_s", "heading_error_deg", "tilt_error_deg")}
    sent = np.isfinite(monitor.sent_wall_s)
    if no_reply:
        sent[list(no_reply)] = False
    replied = sent & np.isfinite(monitor.heading_deg)
    nav = replied.copy()
    nav[: scn.n_align + 1] = False
    he, te = e["heading_error_deg"], e["tilt_error_deg"]
    timed = replied & np.isfinite(monitor.reply_wall_s)
    lat = (monitor.reply_wall_s[timed] - monitor.sent_wall_s[timed]) * 1e3
    last = int(np.flatnonzero(replied)[-1]) if replied.any() else -1
    drift = math.nan
    if nav.sum() >= 2:  # least-squares slope, deg/h (np.polyfit's, without its n x 2 matrix)
        drift = slope(e["t_s"] / 3600.0, he, nav)
    u = monitor.unit
    dev = np.abs(np.asarray(facts.send_interval_s) - facts.sample_period_s) * 1e3
    s = RunSummary(
        scenario=scn.name,
        samples=int(monitor.stim.n + 1),
        simulated_s=float(monitor.stim.n * scn.sample_period_s),
        frames_sent=int(sent.sum()),
        replies=int(replied.sum()),
        missing_replies=int((sent & ~replied).sum()),
        duplicate_replies=monitor.duplicates,
        unpaired_replies=monitor.unpaired,
        bench_rejected=dict(bench_rejected or {}),
        unit_counters=dict(u.counters),
        counters_reports=u.counter_rounds,
        counters_t_s=u.counters_t_s,
        final_heading_error_deg=float(he[last]) if last >= 0 else math.nan,
        max_abs_heading_error_deg=float(np.nanmax(np.abs(he[nav]))) if nav.any() else math.nan,
        final_tilt_error_deg=float(te[last]) if last >= 0 else math.nan,
        max_tilt_error_deg=float(np.nanmax(te[nav])) if nav.any() else math.nan,
        drift_deg_h=drift,
        det_minus_one=u.det_minus_one,
        bias_deg_h=list(u.bias_deg_h),
        bias_rate_deg_h2=list(u.bias_rate_deg_h2),
        latency_ms=dict(zip(("p50", "p95", "p99", "max"), _pcts(lat, (50, 95, 99, 100)), strict=True)),
        pacing=facts.pacing,
        channel=facts.channel,
        interface=facts.interface,
        aborted=facts.aborted,
        unit_left_in_idle=facts.unit_left_in_idle,
        wall_s=facts.wall_s,
        throughput_samples_s=(monitor.stim.n + 1) / facts.wall_s if facts.wall_s > 0 else math.nan,
        phase_samples_s={mode: n / secs for mode, (n, secs) in facts.phase_s.items() if secs > 0},
        sample_path=facts.path,
        late_sends=facts.late_sends,
        send_jitter_ms={"p50": _pct(dev, 50), "p99": _pct(dev, 99), "max": _pct(dev, 100)},
        faults=faults or {},
    )
    flagged = bool(np.any(monitor.flags & int(AttitudeFlags.NUMERIC_FAULT)))
    s.failures = judge(s, scn.limits, injected or {}, numeric_fault=flagged, unit_exited=facts.unit_exited)
    if u.saturated:
        s.failures.append(
            f"the unit's fixed-point arithmetic saturated ({s.unit_counters.get('saturations', '?')} times)"
        )
    s.verdict = "fail" if s.failures else "pass"
    return s


def judge(
    s: RunSummary, lim: Limits, injected: dict[str, int], *, numeric_fault: bool = False, unit_exited: bool = False
) -> list[str]:
    """Every reason the run fails, in the order a reader needs them (empty: a pass)."""
    out = []
    if s.aborted is not None:
        out.append(f"aborted: {s.aborted}")
    if unit_exited:
        out.append("the unit process exited")
    if s.replies == 0:
        out.append("no replies from the unit")
    if s.missing_replies:
        out.append(f"{s.missing_replies} samples got no reply")
    if not s.max_abs_heading_error_deg <= lim.max_heading_error_deg:
        out.append(f"max |heading error| {s.max_abs_heading_error_deg:.4f} deg > {lim.max_heading_error_deg} deg")
    if not s.max_tilt_error_deg <= lim.max_tilt_error_deg:
        out.append(f"max tilt error {s.max_tilt_error_deg:.4f} deg > {lim.max_tilt_error_deg} deg")
    if math.isfinite(lim.max_drift_deg_h) and not abs(s.drift_deg_h) <= lim.max_drift_deg_h:
        out.append(f"heading drift {s.drift_deg_h:+.3f} deg/h beyond {lim.max_drift_deg_h} deg/h")
    if s.latency_ms["p99"] > lim.max_latency_ms:
        out.append(f"reply latency p99 {s.latency_ms['p99']:.1f} ms > {lim.max_latency_ms} ms")
    if numeric_fault:
        out.append("the unit flagged a numeric fault")
    if s.counters_reports == 0:
        out.append("the unit sent no HC_COUNTERS report")
    if injected.get("unit_restarted"):
        return out  # its counters started again from zero
    for name in FAULT_COUNTERS:
        got, expected = s.unit_counters.get(name, 0), injected.get(name, 0)
        if got != expected:
            out.append(f"unit: counter {name} = {got}, but the bench caused {expected}")
    lost, dropped = s.unit_counters.get("samples_lost", 0), injected.get("samples_lost", 0)
    if lost > dropped:
        out.append(
            f"bus: {lost - dropped} samples lost that the bench did not drop (the unit counted {lost}, "
            f"the bench dropped {dropped})"
        )
    elif lost < dropped:
        out.append(f"unit: counted {lost} samples lost, but the bench dropped {dropped}")
    if s.unit_counters.get("rx_overflow", 0):
        out.append(
            f"bus: the unit's receive queue dropped {s.unit_counters['rx_overflow']} frames "
            "(the bench sent faster than the unit read)"
        )
    for reason, count in s.bench_rejected.items():
        out.append(f"the bench rejected {count} frames from the unit ({reason})")
    return out
