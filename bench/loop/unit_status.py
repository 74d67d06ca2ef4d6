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
from dataclasses import dataclass, field

from bench.contract.names import COUNTER, MODE
from bench.loop.link import Decoded

#: The periodic status frames whose cadence is judged (their DBC cycle time, 100 and 500 ms: HC_COUNTERS
#: and HC_CONFIG_REPORT, 1 s, come as often again on REPORT_REQUEST, too often for a mean to tell).
CADENCED = frozenset(("HC_HEARTBEAT", "HC_HEALTH", "HC_BIAS", "HC_BIAS_RATE"))
STATUS_FRAMES = frozenset(("HC_HEARTBEAT", "HC_HEALTH", "HC_BIAS", "HC_BIAS_RATE", "HC_COUNTERS", "HC_CONFIG_REPORT"))


@dataclass
class UnitStatus:
    heartbeats: int = 0
    restarted: bool | None = None
    restarts: int = 0  # seen during the run: RESTARTED set again, or the uptime going back
    saturated: bool = False  # a heartbeat said SATURATED (the fixed-point arithmetic clamped)
    uptime_ms: float = 0.0
    uptime_span_ms: tuple[float, ...] = ()  # (first, last) UPTIME since the last restart
    uptime_span_t_s: tuple[float, ...] = ()  # and when they came
    protocol_version: int | None = None  # HC_HEARTBEAT.PROTOCOL_VERSION: the contract's version it speaks
    mode: int | None = None  # from HC_HEALTH / HC_HEARTBEAT
    mode_updates: int = 0
    det_minus_one: float = math.nan
    ortho_error: float = math.nan
    bias_deg_h: tuple[float, float, float] = (math.nan, math.nan, math.nan)
    bias_rate_deg_h2: tuple[float, float, float] = (math.nan, math.nan, math.nan)
    bias_state: int | None = None
    config: dict[str, float] | None = None
    config_reports: int = 0
    counters: dict[str, int] = field(default_factory=dict)
    counter_rounds: int = 0  # complete HC_COUNTERS reports (the last id seen)
    counter_frames: int = 0  # HC_COUNTERS frames of any id (none: the unit has no counters to report)
    counters_t_s: float = math.nan  # when the last complete report came (frame time)
    commands: int = 0  # HC_COMMAND frames the bench sent
    baseline: dict[str, int] | None = None  # the counters when the run began
    baseline_restarts: int = 0
    cadence: dict[str, tuple[float, float, int]] = field(default_factory=dict)  # name: (first, last frame time, n)

    def note_command(self) -> None:
        self.commands += 1

    def run_counters(self) -> dict[str, int]:
        """The counters of this run: the last round less the baseline (modulo 2^32, as they wrap)."""
        if self.baseline is None or self.restarts > self.baseline_restarts:
            return dict(self.counters)
        return {k: (v - self.baseline.get(k, 0)) % (1 << 32) for k, v in self.counters.items()}

    def handle(self, d: Decoded) -> list[str]:
        """Take one status frame; returns what it tells that is worth an event (a restart, a mode change)."""
        s = d.signals
        events: list[str] = []
        if d.name in CADENCED:
            first, _, n = self.cadence.get(d.name, (d.t_s, d.t_s, 0))
            self.cadence[d.name] = (first, d.t_s, n + 1)
        if d.name == "HC_HEARTBEAT":
            now_restarted = bool(s["RESTARTED"])
            if self.heartbeats and ((now_restarted and self.restarted is False) or s["UPTIME"] < self.uptime_ms):
                self.restarts += 1
                events.append("the unit restarted")
            self.heartbeats += 1
            self.restarted = now_restarted
            self.uptime_ms = s["UPTIME"]
            if events or not self.uptime_span_ms:  # the span begins again at a restart
                self.uptime_span_ms, self.uptime_span_t_s = (float(s["UPTIME"]),), (d.t_s,)
            else:
                self.uptime_span_ms = (self.uptime_span_ms[0], float(s["UPTIME"]))
                self.uptime_span_t_s = (self.uptime_span_t_s[0], d.t_s)
            if "PROTOCOL_VERSION" in s:
                self.protocol_version = int(s["PROTOCOL_VERSION"])
            if s.get("SATURATED") and not self.saturated:
                events.append("the unit's fixed-point arithmetic saturated")
            self.saturated = self.saturated or bool(s.get("SATURATED"))
            events += self._set_mode(int(s["MODE"]))
        elif d.name == "HC_HEALTH":
            self.det_minus_one = s["DET_MINUS_ONE"]
            self.ortho_error = s["ORTHO_ERROR"]
            self.bias_state = int(s["BIAS_STATE"])
            events += self._set_mode(int(s["MODE"]))
        elif d.name == "HC_BIAS":
            self.bias_deg_h = (s["BIAS_X"], s["BIAS_Y"], s["BIAS_Z"])
        elif d.name == "HC_BIAS_RATE":
            self.bias_rate_deg_h2 = (s["RATE_X"], s["RATE_Y"], s["RATE_Z"])
        elif d.name == "HC_COUNTERS":
            cid = int(s["COUNTER_ID"])
            self.counter_frames += 1
            self.counters[COUNTER.name(cid).lower()] = int(s["COUNTER_VALUE"])
            if cid == COUNTER.items()[-1][0]:
                self.counter_rounds += 1
                self.counters_t_s = d.t_s
                if self.baseline is None and self.commands:
                    self.baseline, self.baseline_restarts = dict(self.counters), self.restarts
        elif d.name == "HC_CONFIG_REPORT":
            self.config = {k: v for k, v in s.items() if k != "CRC"}
            self.config_reports += 1
        return events

    def _set_mode(self, mode: int) -> list[str]:
        changed = mode != self.mode
        self.mode = mode
        self.mode_updates += 1
        return [f"unit mode {MODE.name(mode)}"] if changed else []
