"""What the unit says about itself: heartbeat, health, bias, counters and configuration reports.

The procedure waits on it (a mode acknowledged, a configuration reported back)
and the verdict reads it (counters, det(C) - 1, bias). Fed with decoded frames;
angles in deg, as the DBC scales them.

The unit's counters are cumulative since its power-on; a run is judged on its own share of them: the
difference between the first complete HC_COUNTERS round after the bench's first command (the baseline,
the answer to the run's opening IDLE) and the last (:meth:`UnitStatus.run_counters`). A unit that
restarted in between counts from zero again, so its last round is the run's.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt

from bench.contract import dbc
from bench.contract.names import COUNTER, MODE
from bench.loop.link import Decoded

#: The periodic status frames whose cadence is judged against their DBC cycle time, frame by frame
#: (HC_COUNTERS, a round of frames, by its rounds).
CADENCED = frozenset(("HC_HEARTBEAT", "HC_HEALTH", "HC_BIAS", "HC_BIAS_RATE", "HC_CONFIG_REPORT"))
_ORTHO = dbc.load().get_message_by_name("HC_HEALTH").get_signal_by_name("ORTHO_ERROR")
ORTHO_STEP: float = _ORTHO.scale  # HC_HEALTH.ORTHO_ERROR's resolution
#: where it saturates (its DBC maximum, less half a step): no consistency is told above it
ORTHO_SATURATED: float = float(_ORTHO.maximum or 0.0) - ORTHO_STEP / 2
STATUS_FRAMES = frozenset(("HC_HEARTBEAT", "HC_HEALTH", "HC_BIAS", "HC_BIAS_RATE", "HC_COUNTERS", "HC_CONFIG_REPORT"))


def _ranges() -> dict[str, list[tuple[str, float, float]]]:
    """Each status frame's signals with the range the DBC gives them ([min|max])."""
    out: dict[str, list[tuple[str, float, float]]] = {}
    for name in STATUS_FRAMES:
        msg = dbc.load().get_message_by_name(name)
        out[name] = [
            (sig.name, float(sig.minimum), float(sig.maximum))
            for sig in msg.signals
            if sig.minimum is not None and sig.maximum is not None
        ]
    return out


RANGES = _ranges()


#: Status frames whose handling no event or other frame depends on: taken a block at a time (handle_plain).
PLAIN = frozenset(("HC_BIAS", "HC_BIAS_RATE"))
MAX_OUT_OF_RANGE = 5  # the first few are evidence enough
_COUNTER_NAMES = {raw: name.lower() for raw, name in COUNTER.items()}
_LAST_COUNTER = COUNTER.items()[-1][0]  # the last of a round of HC_COUNTERS
#: The status frames' rolling counters: each frame one more than the last of its kind (modulo 2^8).
ROLLING = {"HC_HEALTH": "HEALTH_COUNTER", "HC_COUNTERS": "COUNTERS_COUNTER", "HC_HEARTBEAT": "HEARTBEAT_COUNTER"}
RANGE_SLACK = 1e-9  # relative: the DBC's limits as floats
#: A periodic status frame's interval this long (s) is kept, with when it was, for the judge to hold against
#: the bench's own stalls and the unit's clock (the required frames' gaps are judged from 2 s on).
GAP_KEPT_S = 1.0
MAX_GAPS_KEPT = 10000  # per frame: past that only the longest interval is kept
MAX_HEARTBEATS_KEPT = 200_000  # (bench time, UPTIME) pairs: a 27-hour run's at 2 Hz


def _bounds(name: str, present: tuple[str, ...]) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
    """The ranges of ``name``'s signals ``present``, with their slack, as columns (k, 1)."""
    got = {sig: (lo, hi) for sig, lo, hi in RANGES[name]}
    lo = np.array([got[s][0] - RANGE_SLACK * abs(got[s][0]) for s in present])[:, None]
    hi = np.array([got[s][1] + RANGE_SLACK * abs(got[s][1]) for s in present])[:, None]
    return lo, hi


_BOUNDS: dict[tuple[str, tuple[str, ...]], tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]] = {}


@dataclass
class UnitStatus:
    heartbeats: int = 0
    restarted: bool | None = None
    restarts: int = 0  # seen during the run: RESTARTED set again, or the uptime going back
    unsaid_restarts: int = 0  # of those, the uptime went back with RESTARTED 0 (the contract wants it said)
    saturated: bool = False  # a heartbeat said SATURATED (the fixed-point arithmetic clamped)
    uptime_ms: float = 0.0
    uptime_span_ms: tuple[float, ...] = ()  # (first, last) UPTIME since the last restart
    uptime_span_t_s: tuple[float, ...] = ()  # and when they came
    protocol_version: int | None = None  # HC_HEARTBEAT.PROTOCOL_VERSION: the contract's version it speaks
    mode: int | None = None  # from HC_HEALTH / HC_HEARTBEAT
    mode_updates: int = 0
    det_minus_one: float = math.nan
    ortho_error: float = math.nan
    # HC_HEALTH from the bench's first command on: the largest ORTHO_ERROR, and the (DET_MINUS_ONE,
    # ORTHO_ERROR) least consistent (largest |det - 1| / 2 - ortho) of those below ORTHO_ERROR's saturation
    ortho_error_max: float = math.nan
    det_minus_one_max: float = math.nan  # the largest |DET_MINUS_ONE| reported
    health_worst: tuple[float, float] = (math.nan, math.nan)
    bias_deg_h: tuple[float, float, float] = (math.nan, math.nan, math.nan)
    bias_rate_deg_h2: tuple[float, float, float] = (math.nan, math.nan, math.nan)
    bias_state: int | None = None
    config: dict[str, float] | None = None
    power_on_config: dict[str, float] | None = None  # the first report before any HC_CONFIG, of a unit just powered
    first_restarted: bool | None = None  # the run's first heartbeat's RESTARTED
    config_reports: int = 0
    configs_seen: list[dict[str, float]] = field(default_factory=list)  # each distinct HC_CONFIG_REPORT (a few)
    counters: dict[str, int] = field(default_factory=dict)
    counter_rounds: int = 0  # complete HC_COUNTERS reports (the last id seen)
    counter_frames: int = 0  # HC_COUNTERS frames of any id (none: the unit has no counters to report)
    counters_t_s: float = math.nan  # when the last complete report came (frame time)
    commands: int = 0  # HC_COMMAND frames the bench sent
    configs: int = 0  # HC_CONFIG frames the bench sent (each answered with an HC_CONFIG_REPORT)
    baseline: dict[str, int] | None = None  # the counters when the run began
    baseline_restarts: int = 0
    cadence: dict[str, int] = field(default_factory=dict)  # name: frames of it
    longest_gap_s: dict[str, float] = field(default_factory=dict)  # name: its longest interval, frame to frame
    gaps: dict[str, list[tuple[float, float]]] = field(default_factory=dict)  # name: intervals past GAP_KEPT_S
    heartbeat_points: list[tuple[float, float]] = field(default_factory=list)  # (frame time s, UPTIME ms)
    _last_t_s: dict[str, float] = field(default_factory=dict)
    status_span_t_s: tuple[float, float] = (math.nan, math.nan)  # the first and last status frame's time
    out_of_range: list[str] = field(default_factory=list)  # the first status signals sent outside their DBC range
    mode_conflicts: list[str] = field(default_factory=list)  # a frame saying another mode than the one taken
    rolling_skips: list[str] = field(default_factory=list)  # a rolling counter that did not count by one
    _rolling: dict[str, int] = field(default_factory=dict)  # the last value of each
    _requested: int | None = None  # the mode the bench's last command asked for
    _taken: bool = False  # and a status frame has said it since

    def note_command(self, mode: int | None = None) -> None:
        self.commands += 1
        self._requested, self._taken = mode, False

    def note_config(self) -> None:
        self.configs += 1

    def note_set_aside(
        self, t_s: Mapping[str, npt.NDArray[np.float64]], counter_ids: npt.NDArray[np.float64] | None = None
    ) -> None:
        """Status frames the bench took without looking (set aside before a check), by name, their times (in
        order) and HC_COUNTERS' ids: they count for the cadence, the gaps and the span as :meth:`handle`
        counts them; what they say is not taken, so the rolling counters' next values are not the last
        ones' successors."""
        for name, t in t_s.items():
            if t.size == 0:
                continue
            if name in CADENCED:
                self._cadence_many(name, t)
            else:
                self._span_many(t)
            if name == "HC_COUNTERS" and counter_ids is not None:
                self.counter_frames += int(counter_ids.size)
                self.counter_rounds += int(np.count_nonzero(counter_ids == _LAST_COUNTER))
        self._rolling.clear()

    def run_counters(self) -> dict[str, int]:
        """The counters of this run: the last round less the baseline (modulo 2^32, as they wrap)."""
        if self.baseline is None or self.restarts > self.baseline_restarts:
            return dict(self.counters)
        return {k: (v - self.baseline.get(k, 0)) % (1 << 32) for k, v in self.counters.items()}

    def check_ranges(self, name: str, signals: Mapping[str, npt.NDArray[np.float64]]) -> None:
        """A block of one status frame's signals (decoded columns) held to the DBC's ranges, the first few
        outside kept in the block's order (:meth:`handle` takes the frames one by one after)."""
        if len(self.out_of_range) >= MAX_OUT_OF_RANGE:
            return
        present = tuple(sig for sig, _, _ in RANGES.get(name, ()) if sig in signals)
        if not present:
            return
        lo_hi = _BOUNDS.get((name, present))
        if lo_hi is None:
            lo_hi = _BOUNDS[(name, present)] = _bounds(name, present)
        stacked = np.stack([signals[sig] for sig in present])
        if bool(np.all((lo_hi[0] <= stacked) & (stacked <= lo_hi[1]))):  # nearly always: no signal looked at
            return
        bad: list[tuple[int, str]] = []
        for sig, lo, hi in RANGES.get(name, ()):
            v = signals.get(sig)
            if v is None:
                continue
            out = np.flatnonzero(~((lo - RANGE_SLACK * abs(lo) <= v) & (v <= hi + RANGE_SLACK * abs(hi))))
            bad += [(int(i), f"{name}.{sig} = {float(v[i]):g}, outside its range [{lo:g}, {hi:g}]") for i in out[:5]]
        room = MAX_OUT_OF_RANGE - len(self.out_of_range)
        self.out_of_range += [text for _, text in sorted(bad)[:room]]

    def handle_plain(self, name: str, t_s: npt.NDArray[np.float64], signals: Mapping[str, Any]) -> None:
        """A block of one of :data:`PLAIN`'s frames (in time order), taken at once: what :meth:`handle` does
        with each of them (their cadence, gaps and the status frames' span; the last one's values), none of
        which an event or another frame's handling depends on."""
        if t_s.size == 0:
            return
        self._cadence_many(name, t_s)
        s = {k: float(v[-1]) for k, v in signals.items()}
        if name == "HC_BIAS":
            self.bias_deg_h = (s["BIAS_X"], s["BIAS_Y"], s["BIAS_Z"])
        elif name == "HC_BIAS_RATE":
            self.bias_rate_deg_h2 = (s["RATE_X"], s["RATE_Y"], s["RATE_Z"])

    def handle(self, d: Decoded) -> list[str]:
        """Take one status frame (its ranges checked by :meth:`check_ranges` with its block); returns what it
        tells that is worth an event (a restart, a mode change)."""
        s = d.signals
        events: list[str] = []
        if d.name in CADENCED:
            self.cadence[d.name] = self.cadence.get(d.name, 0) + 1
            last = self._last_t_s.get(d.name)
            if last is not None:
                self.longest_gap_s[d.name] = max(self.longest_gap_s.get(d.name, 0.0), d.t_s - last)
                kept = self.gaps.setdefault(d.name, [])
                if d.t_s - last > GAP_KEPT_S and len(kept) < MAX_GAPS_KEPT:
                    kept.append((last, d.t_s))
            self._last_t_s[d.name] = d.t_s
        if d.name in STATUS_FRAMES:
            first, end = self.status_span_t_s
            self.status_span_t_s = (
                d.t_s if math.isnan(first) else first,
                d.t_s if math.isnan(end) else max(end, d.t_s),
            )
            self._check_rolling(d)
        if d.name == "HC_HEARTBEAT":
            events += self._heartbeat(s, d.t_s)
        elif d.name == "HC_HEALTH":
            self.det_minus_one = s["DET_MINUS_ONE"]
            self.ortho_error = s["ORTHO_ERROR"]
            if self.commands:
                self._health(float(s["DET_MINUS_ONE"]), float(s["ORTHO_ERROR"]))
            self.bias_state = int(s["BIAS_STATE"])
            events += self._set_mode(int(s["MODE"]), d.name)
        elif d.name == "HC_BIAS":
            self.bias_deg_h = (s["BIAS_X"], s["BIAS_Y"], s["BIAS_Z"])
        elif d.name == "HC_BIAS_RATE":
            self.bias_rate_deg_h2 = (s["RATE_X"], s["RATE_Y"], s["RATE_Z"])
        elif d.name == "HC_COUNTERS":
            cid = int(s["COUNTER_ID"])
            self.counter_frames += 1
            self.counters[_COUNTER_NAMES.get(cid) or COUNTER.name(cid).lower()] = int(s["COUNTER_VALUE"])
            if cid == _LAST_COUNTER:
                self.counter_rounds += 1
                self.counters_t_s = d.t_s
                if self.baseline is None and self.commands:
                    self.baseline, self.baseline_restarts = dict(self.counters), self.restarts
        elif d.name == "HC_CONFIG_REPORT":
            self.config = {k: v for k, v in s.items() if k != "CRC"}
            if self.config not in self.configs_seen and len(self.configs_seen) < MAX_OUT_OF_RANGE:
                self.configs_seen.append(self.config)
            if self.first_restarted and not self.configs and self.power_on_config is None:
                self.power_on_config = self.config
            self.config_reports += 1
        return events

    def _heartbeat(self, s: dict[str, float], t_s: float) -> list[str]:
        """HC_HEARTBEAT: a restart (RESTARTED newly set, or the uptime going back), the uptime's span, the
        contract's version, saturation, the mode."""
        events: list[str] = []
        now_restarted = bool(s["RESTARTED"])
        if self.first_restarted is None:
            self.first_restarted = now_restarted
        if self.heartbeats and ((now_restarted and self.restarted is False) or s["UPTIME"] < self.uptime_ms):
            self.restarts += 1
            self.unsaid_restarts += int(not now_restarted)
            self._rolling.clear()
            events.append("the unit restarted")
        self.heartbeats += 1
        self.restarted = now_restarted
        self.uptime_ms = s["UPTIME"]
        if events or not self.uptime_span_ms:  # the span begins again at a restart
            self.uptime_span_ms, self.uptime_span_t_s = (float(s["UPTIME"]),), (t_s,)
            self.heartbeat_points = []
        else:
            self.uptime_span_ms = (self.uptime_span_ms[0], float(s["UPTIME"]))
            self.uptime_span_t_s = (self.uptime_span_t_s[0], t_s)
        if len(self.heartbeat_points) < MAX_HEARTBEATS_KEPT:
            self.heartbeat_points.append((t_s, float(s["UPTIME"])))
        if "PROTOCOL_VERSION" in s:
            self.protocol_version = int(s["PROTOCOL_VERSION"])
        if s.get("SATURATED") and not self.saturated:
            events.append("the unit's fixed-point arithmetic saturated")
        self.saturated = self.saturated or bool(s.get("SATURATED"))
        return events + self._set_mode(int(s["MODE"]), "HC_HEARTBEAT")

    def _cadence_many(self, name: str, t_s: npt.NDArray[np.float64]) -> None:
        """What :meth:`handle` counts of each of a block's frames ``name`` (in time order): cadence, gaps, the
        status frames' span."""
        last = self._last_t_s.get(name)
        t = np.concatenate(([last], t_s)) if last is not None else t_s
        self.cadence[name] = self.cadence.get(name, 0) + int(t_s.size)
        if t.size > 1:
            gaps = np.diff(t)
            self.longest_gap_s[name] = max(self.longest_gap_s.get(name, 0.0), float(gaps.max()))
            kept = self.gaps.setdefault(name, [])
            for i in np.flatnonzero(gaps > GAP_KEPT_S)[: max(MAX_GAPS_KEPT - len(kept), 0)]:
                kept.append((float(t[i]), float(t[i + 1])))
        self._last_t_s[name] = float(t_s[-1])
        self._span_many(t_s)

    def _span_many(self, t_s: npt.NDArray[np.float64]) -> None:
        """The status frames' span, with a block of them (in time order)."""
        first, end = self.status_span_t_s
        self.status_span_t_s = (
            float(t_s[0]) if math.isnan(first) else first,
            float(t_s[-1]) if math.isnan(end) else max(end, float(t_s[-1])),
        )

    def health_at_once(
        self,
        t_s: npt.NDArray[np.float64],
        signals: Mapping[str, npt.NDArray[np.float64]],
        heartbeat: Mapping[str, npt.NDArray[np.float64]] | None,
    ) -> bool:
        """A block's HC_HEALTH frames (in time order) taken at once, where that is what :meth:`handle` taking
        them one by one would do: each says the mode the unit is in (and the one asked for, if any), as do
        the block's heartbeats (``heartbeat``: their signals), none of which says a restart, so that no frame
        changes the mode, conflicts or makes an event whatever their order; and their rolling counter counts
        by one. False (nothing taken): the caller takes them one by one."""
        mode = signals["MODE"]
        if (
            self.mode is None
            or (self._requested is not None and self.mode != self._requested)
            or not bool(np.all(mode == self.mode))
        ):
            return False
        if heartbeat is not None and heartbeat["MODE"].size:
            up = np.concatenate(([self.uptime_ms], heartbeat["UPTIME"]))
            if (
                not self.heartbeats
                or not bool(np.all(heartbeat["MODE"] == self.mode))
                or not bool(np.all(heartbeat["RESTARTED"].astype(bool) == bool(self.restarted)))
                or bool(np.any(np.diff(up) < 0))
            ):
                return False
        v = signals["HEALTH_COUNTER"].astype(np.int64)
        last = self._rolling.get("HC_HEALTH")
        if (v.size > 1 and bool(np.any(np.diff(v) % 256 != 1))) or (last is not None and (int(v[0]) - last) % 256 != 1):
            return False  # (its skips said in order with the other frames')
        self._rolling["HC_HEALTH"] = int(v[-1])
        self._cadence_many("HC_HEALTH", t_s)
        det, ortho = signals["DET_MINUS_ONE"], signals["ORTHO_ERROR"]
        self.det_minus_one, self.ortho_error = float(det[-1]), float(ortho[-1])
        if self.commands:
            self._health_many(det, ortho)
        self.bias_state = int(signals["BIAS_STATE"][-1])
        self._taken = self._taken or self._requested is not None
        self.mode_updates += int(t_s.size)
        return True

    def counters_at_once(self, t_s: npt.NDArray[np.float64], signals: Mapping[str, npt.NDArray[np.float64]]) -> bool:
        """A block's HC_COUNTERS frames (in time order; a round of them a second, each frame one counter) taken
        at once, where that is what :meth:`handle` taking them one by one would do: their rolling counter
        counts by one (a skip is said in order with the other frames') and the block does not end the first
        round, the one the run's baseline is taken from. False (nothing taken): the caller takes them one by
        one."""
        cid = signals["COUNTER_ID"].astype(np.int64)
        ends_round = cid == _LAST_COUNTER
        if self.baseline is None and self.commands and bool(ends_round.any()):
            return False
        v = signals["COUNTERS_COUNTER"].astype(np.int64)
        last = self._rolling.get("HC_COUNTERS")
        if (v.size > 1 and bool(np.any(np.diff(v) % 256 != 1))) or (last is not None and (int(v[0]) - last) % 256 != 1):
            return False
        self._rolling["HC_COUNTERS"] = int(v[-1])
        self._span_many(t_s)
        self.counter_frames += int(cid.size)
        for c, value in zip(cid.tolist(), signals["COUNTER_VALUE"].astype(np.int64).tolist(), strict=True):
            self.counters[_COUNTER_NAMES.get(c) or COUNTER.name(c).lower()] = value
        rounds = np.flatnonzero(ends_round)
        if rounds.size:
            self.counter_rounds += int(rounds.size)
            self.counters_t_s = float(t_s[rounds[-1]])
        return True

    def _health_many(self, det: npt.NDArray[np.float64], ortho: npt.NDArray[np.float64]) -> None:
        """:meth:`_health` of each, in order: the running maxima, and the first of the least consistent."""
        fin = np.isfinite(det) & np.isfinite(ortho)
        d, o = det[fin], ortho[fin]
        if not d.size:
            return
        self._health(float(d[0]), float(o[0]))  # (the maxima's NaN start, and the worst's, as one by one)
        d, o = d[1:], o[1:]
        if not d.size:
            return
        top_o, top_d = float(o.max()), float(np.abs(d).max())
        self.ortho_error_max = max(self.ortho_error_max, top_o)
        self.det_minus_one_max = max(self.det_minus_one_max, top_d)
        can = o < ORTHO_SATURATED
        if can.any():
            score = np.where(can, np.abs(d) / 2 - o, -np.inf)
            i = int(np.argmax(score))
            worst_det, worst_ortho = self.health_worst
            if not float(score[i]) <= abs(worst_det) / 2 - worst_ortho:
                self.health_worst = (float(d[i]), float(o[i]))

    def check_rolling_many(self, name: str, signal: str, values: npt.NDArray[np.float64]) -> None:
        """A block of one frame's rolling counter (ATTITUDE's, many a block), checked as the status frames' are."""
        if not values.size:
            return
        v = values.astype(np.int64)
        last = self._rolling.get(name)
        prev = np.concatenate(([v[0] - 1 if last is None else last], v[:-1]))
        self._rolling[name] = int(v[-1])
        room = MAX_OUT_OF_RANGE - len(self.rolling_skips)
        for i in np.flatnonzero((v - prev) % 256 != 1)[: max(room, 0)]:
            self.rolling_skips.append(f"{name}.{signal} went from {int(prev[i])} to {int(v[i])}")

    def _check_rolling(self, d: Decoded) -> None:
        name = ROLLING.get(d.name)
        if name is None or name not in d.signals:
            return
        v, last = int(d.signals[name]), self._rolling.get(d.name)
        self._rolling[d.name] = v
        if last is not None and (v - last) % 256 != 1 and len(self.rolling_skips) < MAX_OUT_OF_RANGE:
            self.rolling_skips.append(f"{d.name}.{name} went from {last} to {v}")

    def _health(self, det: float, ortho: float) -> None:
        if not (math.isfinite(det) and math.isfinite(ortho)):
            return
        self.ortho_error_max = ortho if not ortho <= self.ortho_error_max else self.ortho_error_max
        self.det_minus_one_max = abs(det) if not abs(det) <= self.det_minus_one_max else self.det_minus_one_max
        worst_det, worst_ortho = self.health_worst
        if ortho < ORTHO_SATURATED and not abs(det) / 2 - ortho <= abs(worst_det) / 2 - worst_ortho:
            self.health_worst = (det, ortho)

    def _set_mode(self, mode: int, frame: str) -> list[str]:
        """A status frame's MODE. Between two commands a unit is in one mode: once a frame has said the
        one asked for, every frame must (a restart aside, which the run reports as such)."""
        if mode == self._requested:
            self._taken = True
        elif self._taken and self._requested is not None and len(self.mode_conflicts) < MAX_OUT_OF_RANGE:
            self.mode_conflicts.append(
                f"{frame} said {MODE.name(mode)} after the unit had taken {MODE.name(self._requested)}"
            )
        changed = mode != self.mode
        self.mode = mode
        self.mode_updates += 1
        return [f"unit mode {MODE.name(mode)}"] if changed else []
