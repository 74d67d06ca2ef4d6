"""The monitor: pairs the unit's replies with truth by sequence number, tracks errors, judges the run.

A :class:`can.Listener`: it can be fed live (``on_message_received``) or from a
trace. Errors: heading error = unit - truth, wrapped to [-180, 180) deg; tilt
error = the angle between the unit's and the true vertical (third rows of
``mat_nb``), deg; tilt = acos(C33). Times are seconds of scenario time, and
wall seconds for latency.
"""

from __future__ import annotations

import math
import threading
from dataclasses import dataclass, field
from typing import Any

import can
import numpy as np

from bench import dbc
from bench.emulator import Stimulus
from bench.transport import CanLink, Decoded
from bench.units import FloatArray, wrap_deg


@dataclass
class UnitReport:
    """What the unit last said about itself."""

    heartbeats: int = 0
    restarted: bool | None = None
    restarts: int = 0  # seen during the run: RESTARTED set again, or the uptime going back
    uptime_ms: float = 0.0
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
    counter_rounds: int = 0


class Monitor(can.Listener):
    """Collects replies for the samples of ``stim``; thread-safe for a Notifier."""

    def __init__(self, stim: Stimulus, link: CanLink) -> None:
        self.stim = stim
        self.link = link
        n1 = stim.n + 1
        self.heading_deg = np.full(n1, np.nan)
        self.pitch_deg = np.full(n1, np.nan)
        self.roll_deg = np.full(n1, np.nan)
        self.mode = np.full(n1, -1, dtype=np.int16)
        self.flags = np.zeros(n1, dtype=np.uint8)  # bit0 valid, 1 bias, 2 config error, 3 numeric fault, 4 gap
        self.sent_wall_s = np.full(n1, np.nan)
        self.reply_wall_s = np.full(n1, np.nan)
        self.duplicates = 0
        self.unpaired = 0
        self.last_sent = -1
        self.last_reply = -1  # newest sample with an ATTITUDE reply
        self._last_attitude_k = -1
        self.unit = UnitReport()
        self._counter_names = dbc.choices("HC_COUNTERS", "COUNTER_ID")
        self._last_counter_id = max(self._counter_names)
        self.events: list[tuple[float, str]] = []
        self.det_series: list[tuple[int, float]] = []  # (last sample sent, det(C) - 1) per HC_HEALTH
        self.faults: list[tuple[int, str]] = []  # (sample, what the bench injected)
        self.lock = threading.Condition()

    # ------------------------------------------------------------- pairing
    def note_sent(self, k: int, wall_s: float) -> None:
        with self.lock:
            self.sent_wall_s[k] = wall_s
            self.last_sent = max(self.last_sent, k)

    def _k_for(self, seq: int, modulus: int) -> int:
        k = self.last_sent - ((self.last_sent - seq) % modulus)
        return k if k >= 0 else -1

    def has_reply(self, k: int) -> bool:
        return not math.isnan(self.heading_deg[k]) and not math.isnan(self.pitch_deg[k])

    # ------------------------------------------------------------- can.Listener
    def on_message_received(self, msg: can.Message) -> None:
        decoded = self.link.receive(msg)
        if decoded is not None:
            self.handle(decoded)

    def handle(self, d: Decoded) -> None:
        with self.lock:
            self._handle(d)
            self.lock.notify_all()

    def _handle(self, d: Decoded) -> None:
        s = d.signals
        u = self.unit
        if d.name == "ATTITUDE":
            k = self._k_for(int(s["SEQUENCE_ECHO"]), 256)
            if k < 0:
                self.unpaired += 1
                return
            if not math.isnan(self.heading_deg[k]):
                self.duplicates += 1
            self.heading_deg[k] = s["HEADING"]
            self.mode[k] = int(s["MODE"])
            self.flags[k] = (
                int(s["ATTITUDE_VALID"])
                | int(s["BIAS_APPLIED"]) << 1
                | int(s["CONFIG_ERROR"]) << 2
                | int(s["NUMERIC_FAULT"]) << 3
                | int(s["GAP_BEFORE"]) << 4
            )
            self.reply_wall_s[k] = d.t_s
            self._last_attitude_k = k
            self.last_reply = max(self.last_reply, k)
        elif d.name == "ATTITUDE_TILT":
            low = int(s["SEQUENCE_ECHO_LOW"])
            k = self._last_attitude_k
            if k < 0 or (k & 0x7F) != low:
                k = self._k_for(low, 128)
            if k < 0:
                self.unpaired += 1
                return
            self.pitch_deg[k] = s["PITCH"]
            self.roll_deg[k] = s["ROLL"]
        elif d.name == "HC_HEARTBEAT":
            now_restarted = bool(s["RESTARTED"])
            if u.heartbeats and ((now_restarted and u.restarted is False) or s["UPTIME"] < u.uptime_ms):
                u.restarts += 1
                self.events.append((d.t_s, "the unit restarted"))
            u.heartbeats += 1
            u.restarted = now_restarted
            u.uptime_ms = s["UPTIME"]
            self._set_mode(int(s["MODE"]), d.t_s)
        elif d.name == "HC_HEALTH":
            u.det_minus_one = s["DET_MINUS_ONE"]
            self.det_series.append((self.last_sent, s["DET_MINUS_ONE"]))
            u.ortho_error = s["ORTHO_ERROR"]
            u.bias_state = int(s["BIAS_STATE"])
            self._set_mode(int(s["MODE"]), d.t_s)
        elif d.name == "HC_BIAS":
            u.bias_deg_h = (s["BIAS_X"], s["BIAS_Y"], s["BIAS_Z"])
        elif d.name == "HC_BIAS_RATE":
            u.bias_rate_deg_h2 = (s["RATE_X"], s["RATE_Y"], s["RATE_Z"])
        elif d.name == "HC_COUNTERS":
            cid = int(s["COUNTER_ID"])
            u.counters[self._counter_names.get(cid, f"ID_{cid}").lower()] = int(s["COUNTER_VALUE"])
            if cid == self._last_counter_id:
                u.counter_rounds += 1
        elif d.name == "HC_CONFIG_REPORT":
            u.config = {k: v for k, v in s.items() if k != "CRC"}
            u.config_reports += 1

    def _set_mode(self, mode: int, t_s: float) -> None:
        if mode != self.unit.mode:
            self.events.append((t_s, f"unit mode {dbc.choices('HC_HEALTH', 'MODE').get(mode, mode)}"))
        self.unit.mode = mode
        self.unit.mode_updates += 1

    # ------------------------------------------------------------- errors
    def errors(self, k0: int = 0, k1: int | None = None) -> dict[str, FloatArray]:
        """Truth, unit and error series of samples [k0, k1) (NaN where no reply), degrees."""
        sl = slice(k0, k1)
        mat = self.stim.truth.mat_nb[sl]
        truth_heading = np.degrees(np.arctan2(mat[:, 1, 0], mat[:, 0, 0]))
        truth_tilt = np.degrees(np.arccos(np.clip(mat[:, 2, 2], -1.0, 1.0)))
        heading = self.heading_deg[sl]
        p, r = np.radians(self.pitch_deg[sl]), np.radians(self.roll_deg[sl])
        unit_down = np.stack((-np.sin(p), np.sin(r) * np.cos(p), np.cos(r) * np.cos(p)), axis=1)
        cos_err = np.clip(np.einsum("kj,kj->k", unit_down, mat[:, 2, :]), -1.0, 1.0)
        return {
            "t_s": self.stim.truth.t_s[sl],
            "truth_heading_deg": truth_heading,
            "unit_heading_deg": wrap_deg(heading),
            "heading_error_deg": wrap_deg(heading - truth_heading),
            "truth_tilt_deg": truth_tilt,
            "unit_tilt_deg": np.degrees(np.arccos(np.clip(np.cos(p) * np.cos(r), -1.0, 1.0))),
            "tilt_error_deg": np.degrees(np.arccos(cos_err)),
            "latency_ms": (self.reply_wall_s[sl] - self.sent_wall_s[sl]) * 1e3,
        }

    def summary(self, bench_injected: dict[str, int] | None = None, no_reply: set[int] | None = None) -> dict[str, Any]:
        """Final and max errors, drift, bus statistics, latency percentiles and the verdict.

        ``bench_injected``: what the bench's faults should show in the unit's counters; ``no_reply``: the
        samples those faults leave without a reply (not held against the unit)."""
        scn = self.stim.scenario
        e = self.errors()
        sent = np.isfinite(self.sent_wall_s)
        if no_reply:
            sent[list(no_reply)] = False
        replied = sent & np.isfinite(self.heading_deg)
        nav = replied.copy()
        nav[: scn.n_align + 1] = False
        he, te = e["heading_error_deg"], e["tilt_error_deg"]
        lat = e["latency_ms"][replied & np.isfinite(e["latency_ms"])]

        def pct(q: float) -> float:
            return float(np.percentile(lat, q)) if lat.size else math.nan

        last = int(np.flatnonzero(replied)[-1]) if replied.any() else -1
        drift = math.nan
        if nav.sum() >= 2:
            drift = float(np.polyfit(e["t_s"][nav] / 3600.0, he[nav], 1)[0])
        counters = dict(self.unit.counters)
        summary: dict[str, Any] = {
            "scenario": scn.name,
            "samples": int(self.stim.n + 1),
            "simulated_s": float(self.stim.n * scn.sample_period_s),
            "frames_sent": int(sent.sum()),
            "replies": int(replied.sum()),
            "missing_replies": int((sent & ~replied).sum()),
            "duplicate_replies": self.duplicates,
            "unpaired_replies": self.unpaired,
            "bench_rejected": dict(self.link.rejected),
            "unit_counters": counters,
            "final_heading_error_deg": float(he[last]) if last >= 0 else math.nan,
            "max_abs_heading_error_deg": float(np.nanmax(np.abs(he[nav]))) if nav.any() else math.nan,
            "final_tilt_error_deg": float(te[last]) if last >= 0 else math.nan,
            "max_tilt_error_deg": float(np.nanmax(te[nav])) if nav.any() else math.nan,
            "drift_deg_h": drift,
            "det_minus_one": self.unit.det_minus_one,
            "bias_deg_h": list(self.unit.bias_deg_h),
            "bias_rate_deg_h2": list(self.unit.bias_rate_deg_h2),
            "latency_ms": {"p50": pct(50), "p95": pct(95), "p99": pct(99), "max": pct(100)},
        }
        summary["failures"] = self.judge(summary, bench_injected or {})
        summary["verdict"] = "pass" if not summary["failures"] else "fail"
        return summary

    def judge(self, s: dict[str, Any], injected: dict[str, int]) -> list[str]:
        lim = self.stim.scenario.limits
        out = []
        if s["replies"] == 0:
            out.append("no replies from the unit")
        if s["missing_replies"]:
            out.append(f"{s['missing_replies']} samples got no reply")
        if not s["max_abs_heading_error_deg"] <= lim.max_heading_error_deg:
            out.append(
                f"max |heading error| {s['max_abs_heading_error_deg']:.4f} deg > {lim.max_heading_error_deg} deg"
            )
        if not s["max_tilt_error_deg"] <= lim.max_tilt_error_deg:
            out.append(f"max tilt error {s['max_tilt_error_deg']:.4f} deg > {lim.max_tilt_error_deg} deg")
        if not abs(s["drift_deg_h"]) <= lim.max_drift_deg_h and math.isfinite(lim.max_drift_deg_h):
            out.append(f"heading drift {s['drift_deg_h']:+.3f} deg/h beyond {lim.max_drift_deg_h} deg/h")
        if s["latency_ms"]["p99"] > lim.max_latency_ms:
            out.append(f"reply latency p99 {s['latency_ms']['p99']:.1f} ms > {lim.max_latency_ms} ms")
        if int(np.any(self.flags & 0x08)):
            out.append("the unit flagged a numeric fault")
        if self.unit.counter_rounds == 0:
            out.append("the unit sent no HC_COUNTERS report")
        if injected.get("unit_restarted"):
            return out  # its counters started again from zero
        for name in (
            "rejected_checksum",
            "rejected_length",
            "rejected_stale",
            "rejected_duplicate",
            "rejected_implausible",
            "unknown_id",
        ):
            got, expected = s["unit_counters"].get(name, 0), injected.get(name, 0)
            if got != expected:
                out.append(f"unit: counter {name} = {got}, but the bench caused {expected}")
        lost, dropped = s["unit_counters"].get("samples_lost", 0), injected.get("samples_lost", 0)
        if lost > dropped:
            out.append(
                f"bus: {lost - dropped} samples lost that the bench did not drop (the unit counted {lost}, "
                f"the bench dropped {dropped})"
            )
        elif lost < dropped:
            out.append(f"unit: counted {lost} samples lost, but the bench dropped {dropped}")
        for reason, count in s["bench_rejected"].items():
            out.append(f"the bench rejected {count} frames from the unit ({reason})")
        return out

    def angles_deg(self) -> tuple[FloatArray, FloatArray, FloatArray]:
        return self.heading_deg, self.pitch_deg, self.roll_deg


def format_summary(s: dict[str, Any]) -> str:
    """The end-of-run summary, for a terminal."""
    lat = s["latency_ms"]
    lines = [
        f"scenario {s['scenario']}: {s['samples']} samples, {s['simulated_s']:.1f} s simulated",
        f"  heading error   final {s['final_heading_error_deg']:+.4f} deg, max |.| "
        f"{s['max_abs_heading_error_deg']:.4f} deg, drift {s['drift_deg_h']:+.4f} deg/h",
        f"  tilt error      final {s['final_tilt_error_deg']:.4f} deg, max {s['max_tilt_error_deg']:.4f} deg",
        f"  matrix          det(C)-1 = {s['det_minus_one']:.3e}",
        f"  frames          sent {s['frames_sent']}, replies {s['replies']}, missing {s['missing_replies']}, "
        f"bench rejected {sum(s['bench_rejected'].values())} {s['bench_rejected'] or ''}",
        "  unit counters   " + ", ".join(f"{k} {v}" for k, v in s["unit_counters"].items() if v or k.startswith("s")),
        f"  reply latency   p50 {lat['p50']:.2f} ms, p95 {lat['p95']:.2f} ms, p99 {lat['p99']:.2f} ms, "
        f"max {lat['max']:.2f} ms",
    ]
    faults = s.get("faults")
    if faults:
        injected = ", ".join(f"{k} {v}" for k, v in faults["injected"].items() if v) or "none counted"
        lines.append(f"  bench faults    {len(faults['events'])} injected; the unit should count: {injected}")
    if "throughput_samples_s" in s:
        lines.append(f"  throughput      {s['throughput_samples_s']:.0f} samples/s ({s['pacing']})")
    lines.append(f"verdict: {s['verdict'].upper()}" + "".join(f"\n  - {f}" for f in s["failures"]))
    return "\n".join(lines)
