"""The verdict: one typed summary of a run, judged in one place against the scenario's limits.

Errors in deg (heading error = unit - truth), drift in deg/h, latency and service time in ms;
counters as the unit reports them (HC_COUNTERS, lower-case names), counted over the run (the
last report less the run's baseline: :meth:`~bench.loop.unit_status.UnitStatus.run_counters`).
:func:`bench.judge.summarize.summarize` measures what the monitor holds (the part a replay of the
trace must reproduce: :data:`MEASURED`) and :func:`judge` sorts every finding into the unit's failures,
the bench's inconclusive conditions and the bench's errors; the verdict is their outcome
(:mod:`bench.judge.verdict`). Latency (reply - send) is judged only in real time; in lockstep the
unit's service time is reported (reply - the later of its sample's send and the previous reply),
and the bench's window of samples in flight is never held against the unit.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any

from bench.contract.names import FAULT_COUNTERS
from bench.judge import clocks, self_report
from bench.judge.verdict import NOT_AVAILABLE, NOT_JUDGED, Measurement, Outcome, measure, outcome_of
from bench.loop.watchdog import Record, Stall
from bench.model.limits import Limits

#: The contract's silence bound: a pause of the stream this many sample periods longer than its
#: sequence distance is what a unit reads as a sequence wrap (256 samples lost).
SILENCE_BOUND_PERIODS = 128
#: Realtime: the share of late sends (over half a period) past which the pacing was not held.
LATE_SHARE = 0.01


@dataclass
class RunFacts:
    """What the run itself tells, beyond the replies: pacing, abort, the unit process, real time."""

    pacing: str = "lockstep"
    channel: str = ""
    interface: str = ""
    aborted: str | None = None
    abort_kind: str = ""  # "unit" (the unit misbehaved), "link" (the bus or link failed), "operator"
    unit_left_in_idle: bool | None = None
    unit_exited: bool = False
    lockstep_stream: bool = False  # the commands said LOCKSTEP (lost samples by the sequence alone)
    window: int = 0  # lockstep: samples in flight
    link_stalls: int = 0  # sends the link refused at first and took within the bound
    bench_dropped: int = 0  # frames the bench's own socket dropped (SO_RXQ_OVFL)
    wall_s: float = math.nan
    late_sends: int = 0
    send_interval_s: list[float] = field(default_factory=list)
    sample_period_s: float = math.nan
    phase_s: dict[str, tuple[int, float]] = field(default_factory=dict)  # samples, host seconds, per phase
    path: str = ""  # the exchange the samples went through: NativeExchange, DirectBus or FrameExchange
    watchdog: Record | None = None  # the bench's own stalls over the run (bench.loop.watchdog)
    unit_clock: str = "own"  # the unit's clock's domain (bench.judge.clocks.DOMAINS)
    reply_timeout_s: float = 1.0
    silence_timeout_s: float = 2.0
    identify: bool = False  # identify the unit's error model whatever the verdict (bench run --identify)
    diagnose: bool = True  # diagnose a failed run (its error model identified)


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
    service_ms: dict[str, float] = field(default_factory=dict)  # lockstep: the unit's own time per sample
    bias_truth_deg_h: list[float] = field(default_factory=list)  # the sensors' constant biases, where ALIGN saw them
    bias_resolution_deg_h: float = math.inf  # what ALIGN's observation resolves: 2 LSB / its duration (SPEC 1)
    bias_rate_truth_deg_h2: list[float] = field(default_factory=list)  # the sensors' bias drifts, where ALIGN fit them
    bias_rate_resolution_deg_h2: float = math.inf  # what it resolves of them: 16 LSB / T^2
    unit_counters_total: dict[str, int] = field(default_factory=dict)  # as reported: since its power-on
    ortho_error: float = math.nan  # the same HC_HEALTH's largest |(C^T C - I)ij|
    max_ortho_error: float = math.nan  # the largest ORTHO_ERROR of the run (every HC_HEALTH from the first command)
    health_worst: list[float] = field(default_factory=list)  # its least consistent (DET_MINUS_ONE, ORTHO_ERROR)
    uptime_ms: list[float] = field(default_factory=list)  # the first and last heartbeat's UPTIME since a restart
    uptime_t_s: list[float] = field(default_factory=list)  # and when they came (frame time)
    cadence_ms: dict[str, float] = field(default_factory=dict)  # periodic status frames: the mean interval
    # the same without the bench's stalls left out of the span (a stall that only delayed frames leaves the count)
    cadence_as_stamped_ms: dict[str, float] = field(default_factory=dict)
    status_span_s: float = 0.0  # from the unit's first status frame to its last
    longest_gap_s: dict[str, float] = field(default_factory=dict)  # periodic status frames: the longest interval
    sample_period_s: float = math.nan
    unit_config: dict[str, float] = field(default_factory=dict)  # its last HC_CONFIG_REPORT's signals
    protocol_version: int | None = None  # the contract's version its heartbeat names
    pacing: str = "lockstep"
    window: int = 0
    lockstep_stream: bool = False
    channel: str = ""  # the bus actually opened: python-can's interface and channel
    interface: str = ""
    aborted: str | None = None
    unit_left_in_idle: bool | None = None
    wall_s: float = math.nan
    throughput_samples_s: float = math.nan
    phase_samples_s: dict[str, float] = field(default_factory=dict)  # samples per host second, per phase
    sample_path: str = ""  # the exchange: NativeExchange (SocketCAN), DirectBus (in-process), FrameExchange
    late_sends: int = 0
    send_jitter_ms: dict[str, float] = field(
        default_factory=lambda: {"p50": math.nan, "p99": math.nan, "max": math.nan}
    )
    link_stalls: int = 0
    bench_rx_dropped: int = 0  # frames the bench's own receive queue dropped (the kernel's SO_RXQ_OVFL count)
    bus: dict[str, Any] = field(default_factory=dict)  # bus statistics (bench.loop.bus_stats): bus_load_pct ...
    bench_stalls: list[dict[str, float]] = field(default_factory=list)  # the bench's own pauses past the bound
    bench_watchdog: dict[str, Any] = field(default_factory=dict)  # the bench's scheduling: its stalls (watchdog)
    unit_clock: dict[str, Any] = field(default_factory=dict)  # the unit's clock: domain, rate, error (clocks.clock)
    status_gaps: dict[str, list[list[float]]] = field(default_factory=dict)  # required frames: [from, to, unit's s]
    unit_silences: list[list[float]] = field(default_factory=list)  # [from, to]: nothing from the unit, past 1 s
    started_s: float = math.nan  # when sample 0 went (frame time): "+12.3 s" is from here
    missing_in_stalls: int = 0  # missing replies whose wait overlapped a stall of the bench
    reordered: list[int] = field(default_factory=list)  # samples the link delivered after the next one
    gap_allowance_deg: list[float] = field(default_factory=list)  # heading, tilt: what lost samples cost any unit
    silence_timeout_s: float = 2.0
    faults: dict[str, Any] = field(default_factory=dict)  # what the bench injected (empty: nothing)
    files: dict[str, str] = field(default_factory=dict)
    contract_coverage: list[str] = field(default_factory=list)  # the contract's features seen (bench.judge.coverage)
    measurements: list[dict[str, Any]] = field(default_factory=list)  # verdict.Measurement, each judged
    failures: list[str] = field(default_factory=list)  # the unit's: FAIL
    inconclusive: list[str] = field(default_factory=list)  # conditions the bench could not hold
    errors: list[str] = field(default_factory=list)  # the bench, the bus or the link failed: ERROR
    diagnoses: list[str] = field(default_factory=list)  # the likely fault of a failed unit, with evidence
    identified: dict[str, Any] = field(default_factory=dict)  # the unit's error model (bench.judge.identify)
    allan: dict[str, Any] = field(
        default_factory=dict
    )  # Allan deviation of its errors over NAVIGATE (bench.judge.allan)
    verdict: str = "fail"  # verdict.Outcome's value

    def settle(self) -> None:
        """The verdict of the findings as they now stand."""
        self.verdict = outcome_of(self.errors, self.failures, self.inconclusive).value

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
    "service_ms",
    "bench_stalls",
    "status_gaps",
    "unit_silences",
    "reordered",
    "gap_allowance_deg",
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


def _largest_difference(told: list[float], truth: list[float]) -> float:
    """The largest axis's |told - truth|; NaN where there is no truth to hold it to."""
    return max(abs(u - t) for u, t in zip(told, truth, strict=True)) if truth else math.nan


def measurements(s: RunSummary, lim: Limits) -> list[Measurement]:
    """Every limit of the run as a typed measurement, judged."""
    req, pacing = lim.requirement, s.pacing
    bias = (s.bias_deg_h, s.bias_truth_deg_h, "deg/h", s.bias_resolution_deg_h)
    bias_rate = (s.bias_rate_deg_h2, s.bias_rate_truth_deg_h2, "deg/h/h", s.bias_rate_resolution_deg_h2)
    gap = s.gap_allowance_deg or [0.0, 0.0]
    rows: list[tuple[str, float, str, float, str]] = [  # name, value, unit, limit, the pacing it is judged in
        ("max_heading_error_deg", s.max_abs_heading_error_deg, "deg", lim.max_heading_error_deg + gap[0], ""),
        ("max_tilt_error_deg", s.max_tilt_error_deg, "deg", lim.max_tilt_error_deg + gap[1], ""),
        ("max_drift_deg_h", abs(s.drift_deg_h), "deg/h", lim.max_drift_deg_h, ""),
        ("bias_error_deg_h", _largest_difference(bias[0], bias[1]), bias[2], bias[3], ""),
        ("bias_rate_error_deg_h2", _largest_difference(bias_rate[0], bias_rate[1]), bias_rate[2], bias_rate[3], ""),
        ("max_ortho_error", s.max_ortho_error, "", lim.max_ortho_error, ""),
        ("max_latency_ms", s.latency_ms["p99"], "ms", lim.max_latency_ms, "realtime"),
        ("missing_replies", float(s.missing_replies), "samples", 0.0, ""),
        ("unit_clock_error_pct", s.unit_clock.get("error_pct", math.nan), "%", lim.max_clock_error_pct, ""),
    ]
    ms = [
        measure(name, value, unit, limit, requirement=req(name), pacing=only or "any", run_pacing=pacing)
        for name, value, unit, limit, only in rows
    ]
    if s.gap_allowance_deg:
        for m, base, extra in zip(ms, (lim.max_heading_error_deg, lim.max_tilt_error_deg), gap, strict=False):
            m.note = (
                f"the limit {base:g} deg + {extra:.4f} deg the lost samples' path costs a unit that spreads a gap's "
                "counts evenly, as the contract says"
            )
    if s.unit_clock:
        m = next(m for m in ms if m.name == "unit_clock_error_pct")
        override, m.note = clocks.clock_note(s.unit_clock)
        m.outcome = override or m.outcome
    if pacing != "realtime":
        latency = next(m for m in ms if m.name == "max_latency_ms")
        latency.note += f"; the unit's service time p99 {s.service_ms['p99']:.2f} ms"
    return ms


def judge(
    s: RunSummary, lim: Limits, injected: dict[str, int], *, numeric_fault: bool = False, facts: RunFacts | None = None
) -> None:
    """Sort every finding of the run into ``s.failures`` (the unit's), ``s.inconclusive`` (conditions the
    bench could not hold) and ``s.errors`` (the bench, bus or link failed), in the order a reader needs
    them; ``s.measurements`` each limit's."""
    facts = facts or RunFacts(pacing=s.pacing)
    if s.aborted is not None:
        kind = facts.abort_kind or "unit"
        {"link": s.errors, "operator": s.inconclusive}.get(kind, s.failures).append(f"aborted: {s.aborted}")
    if facts.unit_exited:
        s.failures.append("the unit process exited")
    if s.replies == 0:
        s.failures.append("no replies from the unit")
    ms = _judge_limits(s, lim, injected)
    if numeric_fault:
        s.failures.append("the unit flagged a numeric fault")
    told = (self_report.health_inconsistency(*s.health_worst) if len(s.health_worst) == 2 else "",)
    s.failures.extend(x for x in told if x)
    _judge_cadence(s)
    _judge_time(s)
    for reason, count in s.bench_rejected.items():  # unknown ids, error and remote frames: other nodes, the bus
        if reason in ("checksum", "length"):
            s.failures.append(f"the bench rejected {count} frames from the unit ({reason})")
    ms.append(_judge_counters(s, lim, injected))
    s.measurements = [m.to_dict() for m in ms]


def stalls_of(s: RunSummary) -> list[Stall]:
    """The stretches this machine ran neither the bench nor the unit process it started (the watchdog's)."""
    return Record.from_dict(s.bench_watchdog).judged() if s.bench_watchdog else []


def _judge_time(s: RunSummary) -> None:
    """What the unit's frames say of its time, judged only where the bench was awake to see it: a required
    frame that stopped, the unit silent past the contract's timeout."""
    stalls = stalls_of(s)
    if not s.bench_rx_dropped:  # frames the bench's socket lost would make gaps: not the unit's
        limits = self_report.gap_limits_s(s.sample_period_s)
        fail, doubt = clocks.gap_findings(s.status_gaps, limits, stalls, s.unit_clock.get("domain", "own"), s.started_s)
        s.failures.extend(fail)
        s.inconclusive.extend(doubt)
    limit = max(s.silence_timeout_s, 3.0 * s.sample_period_s)  # the in-process core is polled at the samples
    fail, doubt = clocks.silence_findings(s.unit_silences, limit, stalls, s.started_s)
    s.failures.extend(fail)
    s.inconclusive.extend(doubt)


def _judge_cadence(s: RunSummary) -> None:
    """The periodic frames' cadence, in the unit's time: with the bench's stalls left out of each frame's gaps
    (frames the unit did not send while the VM was held up) or as stamped (frames only delayed); off both
    ways, the unit's, unless the bench stalled within the run: then not judged, the stall named."""
    args = (s.sample_period_s, s.bench_rx_dropped, s.status_span_s)
    off = self_report.cadence_off(s.cadence_ms, *args)
    stamped = set(self_report.cadence_off(s.cadence_as_stamped_ms or s.cadence_ms, *args))
    names = {x.split(" ")[0] for x in stamped}
    both = [x for x in off if x.split(" ")[0] in names]
    stalls = stalls_of(s)
    if both and stalls:
        st = max(stalls, key=lambda x: x.length_s)
        s.inconclusive.append(
            f"{clocks.stall_text(st, s.started_s)} ({len(stalls)} stalls, {sum(x.length_s for x in stalls):.1f} s "
            f"in all): the cadence of {', '.join(sorted(x.split(' ')[0] for x in both))} is not judged ({both[0]})"
        )
    else:
        s.failures.extend(both)


def _missing_text(s: RunSummary, text: str) -> tuple[str, str]:
    """A missing-replies finding split by what the bench knows of them: (the unit's, the bench's or link's)."""
    ours = s.missing_in_stalls + len(s.reordered)
    if ours < s.missing_replies:
        more = f" (and {ours} more not judged)" if ours else ""
        return f"{s.missing_replies - ours} samples got no reply{more}", ""
    why = []
    if s.missing_in_stalls:
        st = max(stalls_of(s), key=lambda x: x.length_s)
        why.append(f"{s.missing_in_stalls} while {clocks.stall_text(st, s.started_s)}")
    if s.reordered:
        why.append(
            f"{len(s.reordered)} that the link delivered out of order (sample {s.reordered[0]} after "
            f"{s.reordered[0] + 1}: the unit rightly took it as stale)"
        )
    return "", f"{text}: " + "; ".join(why) + ": not the unit's"


def _judge_limits(s: RunSummary, lim: Limits, injected: dict[str, int]) -> list[Measurement]:
    """The limits' measurements; a timing limit missed while the bench sent late is inconclusive (a burst
    lengthens replies), one met despite late sends stands."""
    ms = measurements(s, lim)
    late = s.late_sends - injected.get("planned_late_sends", 0)
    unpaced = s.pacing == "realtime" and late > LATE_SHARE * max(s.frames_sent, 1)
    for m in ms:
        if m.outcome != Outcome.FAIL.value:
            if unpaced and m.pacing == "realtime" and m.outcome == Outcome.PASS.value:
                m.note = f"{late} late sends: a burst only lengthens the unit's replies, so the pass stands"
            continue
        text = (
            f"{s.missing_replies} samples got no reply"
            if m.name == "missing_replies"
            else f"{m.name} {m.value:.4g} {m.unit} > {m.limit:g} {m.unit}"
            + (f" (requirement {m.requirement})" if m.requirement else "")
        )
        if m.name == "unit_clock_error_pct":
            text = f"the unit's clock is off by {m.value:.3g} % (limit {m.limit:g} %): its {m.note}"
        if m.name == "missing_replies" and (s.missing_in_stalls or s.reordered) and not s.bench_rx_dropped:
            mine, theirs = _missing_text(s, text)
            if theirs:
                m.outcome = Outcome.INCONCLUSIVE.value
                s.inconclusive.append(theirs)
            else:
                s.failures.append(mine)
        elif m.name == "missing_replies" and s.bench_rx_dropped:  # the bench may have lost them itself
            m.outcome = Outcome.INCONCLUSIVE.value
            s.inconclusive.append(
                f"{text}, and the bench's own socket dropped {s.bench_rx_dropped} frames (SO_RXQ_OVFL): "
                "the replies may be the bench's loss"
            )
        elif unpaced and m.pacing == "realtime":
            m.outcome = Outcome.INCONCLUSIVE.value
            s.inconclusive.append(
                f"{text}, after the bench sent {late} of {s.frames_sent} samples more than half a period late "
                "(beyond any its fault plan made): it did not hold the pacing this limit needs"
            )
        else:
            s.failures.append(text)
    return ms


def _judge_counters(s: RunSummary, lim: Limits, injected: dict[str, int]) -> Measurement:
    """The unit's counters over the run against what the bench caused. What the bench's own link or
    stream may have caused is inconclusive, never the unit's."""
    m = measure(
        "unit_counters", 0.0, "counters off", 0.0, requirement=lim.requirement("unit_counters"), run_pacing=s.pacing
    )
    if s.counters_reports == 0:  # HC_COUNTERS is optional: not available, not failed
        m.value, m.outcome, m.note = math.nan, NOT_AVAILABLE, "the unit sends no HC_COUNTERS"
        if any(injected.get(name, 0) for name in (*FAULT_COUNTERS, "samples_lost")):
            s.inconclusive.append(
                "the unit reports no HC_COUNTERS: what the bench's faults made it count cannot be checked"
            )
        return m
    if injected.get("unit_restarted"):
        m.outcome, m.note = NOT_JUDGED, "the unit restarted: its counters began again"
        return m
    wrong: list[str] = []  # the unit's
    doubt: list[str] = []  # maybe the bench's
    # counters reset mid-run (RESET_COUNTERS): judged from there on, the last report's values against what
    # the bench caused after the reset; else the run's difference against everything it caused
    reset = injected.get("counters_reset_at")
    counts = s.unit_counters if reset is None else s.unit_counters_total

    def caused(name: str) -> int:
        return injected.get(name, 0) - injected.get(f"before_reset:{name}", 0)

    if reset is not None:
        accepted, after = counts.get("samples_accepted", 0), s.samples - reset
        if accepted > after:
            wrong.append(
                f"unit: counter samples_accepted = {accepted} after RESET_COUNTERS before sample {reset}, but only "
                f"{after} samples went after it (the counters were not reset)"
            )
    stalled = f" (the bench's link stalled {s.link_stalls} times: a frame may have gone out in part)"
    swapped = len(s.reordered)
    reorder = (
        f" (the link delivered {swapped} samples out of order: sample {s.reordered[0]} after {s.reordered[0] + 1}; "
        "the link's, not the unit's)"
        if swapped
        else ""
    )
    for name in FAULT_COUNTERS:
        got, expected = counts.get(name, 0), caused(name)
        if name == "rejected_stale" and swapped and got - expected == swapped:
            doubt.append(f"unit: counter {name} = {got}, but the bench caused {expected}{reorder}")
        elif name == "gaps_bounded" and got > expected and s.bench_stalls and not s.lockstep_stream:
            doubt.append(
                f"unit: counter {name} = {got}, but the bench caused {expected} (the bench's own stream paused "
                f"{len(s.bench_stalls)} times: a pause past 256 periods is a bounded gap of the bench's)"
            )
        elif got != expected:
            text = f"unit: counter {name} = {got}, but the bench caused {expected}"
            (doubt if s.link_stalls else wrong).append(text + (stalled if s.link_stalls else ""))
    lost, dropped = counts.get("samples_lost", 0), caused("samples_lost")
    timed_stalls = [] if s.lockstep_stream else s.bench_stalls
    if swapped and lost - dropped == swapped:
        doubt.append(f"the unit counted {swapped} samples lost that the bench did not drop{reorder}")
    elif lost > dropped and timed_stalls:
        worst = max(timed_stalls, key=lambda x: x["pause_s"])
        doubt.append(
            f"the unit counted {lost - dropped} samples lost that the bench did not drop, after {len(timed_stalls)} "
            f"pauses of the bench's own stream past the contract's silence bound ({SILENCE_BOUND_PERIODS} periods; "
            f"the longest {worst['pause_s']:.2f} s, before sample {worst['before_sample']}): "
            "the bench's, not the unit's"
        )
    elif lost > dropped:
        wrong.append(
            f"bus: {lost - dropped} samples lost that the bench did not drop (the unit counted {lost}, "
            f"the bench dropped {dropped})"
        )
    elif lost < dropped:
        wrong.append(f"unit: counted {lost} samples lost, but the bench dropped {dropped}")
    back = {k: (1 << 32) - v for k, v in s.unit_counters.items() if v >= 1 << 31 and reset is None}
    if back:  # a run's difference past half the range: the counter went down, it does not count up
        name, by = next(iter(back.items()))
        wrong.append(f"unit: counter {name} went back by {by} over the run (a counter only counts up)")
    if s.unit_counters.get("rx_overflow", 0):
        wrong.append(
            f"bus: the unit's receive queue dropped {s.unit_counters['rx_overflow']} frames "
            "(the bench sent faster than the unit read)"
        )
    s.failures.extend(wrong)
    s.inconclusive.extend(doubt)
    m.value = float(len(wrong) + len(doubt))
    m.outcome = (Outcome.FAIL if wrong else Outcome.INCONCLUSIVE if doubt else Outcome.PASS).value
    return m
