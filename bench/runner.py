"""The procedure and pacing of a run over a bus (SPEC 1):

heartbeat -> HC_CONFIG, checked against HC_CONFIG_REPORT -> ALIGN_ENTRY x 4 ->
ALIGN (stationary samples) -> NAVIGATE (the motion) -> IDLE, final report.

Pacing: ``lockstep`` sends sample k and waits for the unit's reply to k (with a
timeout), for CI and long runs; ``realtime`` sends on absolute deadlines t0 + k T
and receives between them. Wall time in seconds (``time.perf_counter``).
"""

from __future__ import annotations

import contextlib
import math
import time
from collections.abc import Callable
from dataclasses import dataclass

import can
import numpy as np

from bench import dbc
from bench.emulator import Stimulus
from bench.errors import UnitError
from bench.faults import Injector
from bench.monitor import Monitor
from bench.transport import CanLink
from bench.units import round_away

HEARTBEAT_TIMEOUT_S = 3.0
ACK_TIMEOUT_S = 2.0
MAX_CONSECUTIVE_MISSING = 20


@dataclass
class RunStats:
    pacing: str
    wall_s: float = 0.0
    late_sends: int = 0
    send_interval_s: list[float] | None = None


class Runner:
    """Drives one scenario through ``link``; replies go to ``monitor``."""

    def __init__(
        self,
        stim: Stimulus,
        link: CanLink,
        monitor: Monitor,
        *,
        pacing: str = "lockstep",
        reply_timeout_s: float = 1.0,
        on_progress: Callable[[int], None] | None = None,
        extra_frames: dict[int, list[can.Message]] | None = None,
        silence_timeout_s: float = 2.0,
        max_replies_behind: int = 50,
        supervised: bool = True,
        injector: Injector | None = None,
    ) -> None:
        if pacing not in ("lockstep", "realtime"):
            raise ValueError(f"pacing: expected lockstep or realtime, but got {pacing!r}")
        self.stim, self.link, self.monitor = stim, link, monitor
        self.pacing = pacing
        self.reply_timeout_s = reply_timeout_s
        self.on_progress = on_progress
        self.extra_frames = extra_frames or {}  # sent just before sample k (fault injection, tests)
        self.supervised = supervised  # studies let a bad unit run on to be measured
        self.injector = injector
        self.silence_timeout_s = silence_timeout_s
        self.max_replies_behind = max_replies_behind
        self.phase = "IDLE"  # the mode the bench has commanded
        self._last_rx = time.perf_counter()
        self.stats = RunStats(pacing)
        self._cmd_counter = 0
        self._counts_payloads: list[bytes] | None = None
        self._phase_start = 0
        self._counts_id = 0
        self._payloads()

    # ------------------------------------------------------------- receiving
    def pump(self, timeout_s: float) -> bool:
        """Receive one frame (waiting up to ``timeout_s``) into the monitor; False if none came."""
        got = self.link.recv(max(0.0, timeout_s))
        if got is None:
            return False
        self._last_rx = time.perf_counter()
        _, decoded = got
        if decoded is not None:
            self.monitor.handle(decoded)
        return True

    def idle(self, seconds: float) -> None:
        """Let time pass, receiving (a bus that simulates its unit's clock moves it on instead)."""
        advance = getattr(self.link.bus, "advance", None)
        if advance is not None:
            advance(seconds)
            while self.pump(0.0):
                pass
            return
        end = time.perf_counter() + seconds
        while (left := end - time.perf_counter()) > 0:
            self.pump(left)

    def wait_for(self, predicate: Callable[[], bool], timeout_s: float) -> bool:
        deadline = time.perf_counter() + timeout_s
        while not predicate():
            left = deadline - time.perf_counter()
            if left <= 0:
                return False
            self.pump(min(left, 0.05))
        return True

    # ------------------------------------------------------------- commands
    def command(self, mode: str, bias_estimation: str = "none") -> None:
        """Send HC_COMMAND with a report request; wait for a health report in that mode."""
        want = dbc.choice_value("HC_COMMAND", "MODE_REQUEST", mode)
        rounds = self.monitor.unit.counter_rounds
        self._cmd_counter = (self._cmd_counter + 1) % 256
        self.link.send(
            "HC_COMMAND",
            MODE_REQUEST=want,
            BIAS_ESTIMATION=dbc.choice_value("HC_COMMAND", "BIAS_ESTIMATION", bias_estimation),
            REPORT_REQUEST=1,
            RESET_COUNTERS=0,
            COMMAND_COUNTER=self._cmd_counter,
        )
        u = self.monitor.unit
        if not self.wait_for(lambda: u.mode == want and u.counter_rounds > rounds, ACK_TIMEOUT_S):
            raise UnitError(f"the unit did not enter {mode} within {ACK_TIMEOUT_S} s (mode in force: {u.mode})")
        self.phase = mode
        self.monitor.events.append((time.time(), f"bench commanded {mode}"))
        if mode in ("NAVIGATE",) and u.bias_state == dbc.choice_value("HC_BIAS", "BIAS_STATE", "VALID"):
            self.monitor.events.append(
                (time.time(), "unit bias estimates, deg/h: " + ", ".join(f"{b:+.3f}" for b in u.bias_deg_h))
            )

    # ------------------------------------------------------------- supervision
    def supervise(self, k: int) -> None:
        """Stop the run (UnitError with the reason) when the unit misbehaves; called as samples go."""
        if not self.supervised:
            return
        mon = self.monitor
        if mon.unit.restarts and self.phase != "IDLE":
            raise UnitError(f"the unit restarted: it says RESTARTED and is back in IDLE (near sample {mon.last_sent})")
        silent = time.perf_counter() - self._last_rx
        if silent > self.silence_timeout_s:
            raise UnitError(f"the unit has been silent for {silent:.1f} s (timeout {self.silence_timeout_s:g} s)")
        if k - mon.last_reply > self.max_replies_behind and k >= self.max_replies_behind:
            raise UnitError(
                f"reply sequence out of step: sample {k} sent, newest reply to sample {mon.last_reply} "
                f"(more than {self.max_replies_behind} behind)"
            )
        r = mon.last_reply
        if r < 0:
            return
        flags = int(mon.flags[r])
        if flags & 0x08:
            raise UnitError(f"the unit flagged NUMERIC_FAULT at sample {r}")
        if flags & 0x04:
            raise UnitError(f"the unit flagged CONFIG_ERROR at sample {r}")
        want = dbc.choice_value("HC_COMMAND", "MODE_REQUEST", self.phase)
        if int(mon.mode[r]) != want and r > self._phase_start + 1:
            mode = dbc.choices("ATTITUDE", "MODE").get(int(mon.mode[r]), str(mon.mode[r]))
            self.idle(0.6)  # a heartbeat tells whether it restarted
            if mon.unit.restarts:
                raise UnitError(f"the unit restarted: it says RESTARTED and is back in IDLE (at sample {r})")
            raise UnitError(f"the unit left {self.phase} (mode {mode}) at sample {r}")
        limit = self.stim.scenario.limits.abort_heading_error_deg
        if math.isfinite(limit) and self.phase == "NAVIGATE":
            err = mon.errors(r, r + 1)["heading_error_deg"][0]
            if abs(err) > limit:
                raise UnitError(f"heading error {err:+.3f} deg at sample {r} beyond the abort limit {limit:g} deg")

    def expected_config(self) -> dict[str, float]:
        scn = self.stim.scenario
        return {
            "SAMPLE_PERIOD": scn.sample_period_us,
            "INTEG_LSB": round_away(scn.lsb_deg / 1e-7) * 1e-7,
            "ALGORITHM": dbc.choice_value("HC_CONFIG", "ALGORITHM", scn.algorithm),
            "ARITHMETIC": dbc.choice_value("HC_CONFIG", "ARITHMETIC", scn.arithmetic),
            "ROUNDING": dbc.choice_value("HC_CONFIG", "ROUNDING", scn.rounding),
            "ORTHONORMALIZE": int(scn.orthonormalize),
            "UPDATE_DIVIDER": scn.update_divider,
        }

    def configure(self) -> None:
        """Send the scenario's configuration and refuse to run unless the unit reports it back."""
        want = self.expected_config()
        reports = self.monitor.unit.config_reports
        self.link.send("HC_CONFIG", **want)
        u = self.monitor.unit

        def wrong() -> list[str]:
            got = u.config or {}
            return [
                f"{k} {got.get(k)} (want {v})"
                for k, v in want.items()
                if not math.isclose(got.get(k, -1), v, abs_tol=1e-9)
            ]

        # The unit answers HC_CONFIG with a report at once, but a periodic one sent before it may come
        # first: wait for a report in agreement; after the timeout the last report is the unit's word.
        self.wait_for(lambda: u.config_reports > reports and not wrong(), ACK_TIMEOUT_S)
        if u.config_reports == reports:
            raise UnitError(f"the unit sent no HC_CONFIG_REPORT within {ACK_TIMEOUT_S} s of HC_CONFIG")
        if wrong():
            raise UnitError("the unit is not set up for this scenario: " + ", ".join(wrong()))

    def enter_alignment(self) -> None:
        scn = self.stim.scenario
        items = (
            ("LATITUDE", scn.latitude_deg),
            ("PITCH", scn.pitch_deg),
            ("ROLL", scn.roll_deg),
            ("HEADING", scn.heading_deg),
        )
        for i, (name, value) in enumerate(items):
            self.link.send("ALIGN_ENTRY", ENTRY_ITEM=i, ENTRY_COUNTER=i, **{name: value})

    # ------------------------------------------------------------- samples
    def _payloads(self) -> list[bytes]:
        """Every INTEG_COUNTS payload of the run, packed by the DBC layout before the run starts."""
        if self._counts_payloads is None:
            msg = self.link.message("INTEG_COUNTS")
            fast = dbc.layout(msg)
            assert fast is not None, "INTEG_COUNTS must stay a plain integer frame"
            r = self.stim.readings
            k = np.arange(r.shape[0])
            data = fast.encode_many({"COUNT_X": r[:, 0], "COUNT_Y": r[:, 1], "COUNT_Z": r[:, 2], "SEQUENCE": k % 256})
            self._counts_id = msg.frame_id
            self._counts_payloads = [row.tobytes() for row in data]
        return self._counts_payloads

    def _counts_frame(self, k: int) -> can.Message:
        return can.Message(arbitration_id=self._counts_id, data=self._payloads()[k], is_extended_id=False)

    def send_sample(self, k: int) -> bool:
        """Send sample k (through the fault injector, if any); True if a reply to it is due."""
        for extra in self.extra_frames.get(k, ()):
            self.link.send_frame(extra)
        frame = self._counts_frame(k)
        self.link.sent["INTEG_COUNTS"] += 1
        if self.injector is not None:
            return self.injector.send(self, k, frame)
        self.monitor.note_sent(k, self.link.send_frame(frame))
        return True

    def samples_lockstep(self, k0: int, k1: int) -> None:
        missing = 0
        self._phase_start = k0
        for k in range(k0, k1 + 1):
            if not self.send_sample(k):
                continue
            if self.wait_for(lambda k=k: self.monitor.has_reply(k), self.reply_timeout_s):  # type: ignore[misc]
                missing = 0
            else:
                missing += 1
                if missing >= MAX_CONSECUTIVE_MISSING:
                    raise UnitError(f"the unit stopped replying: no reply to samples {k - missing + 1}..{k}")
            if k % 10 == 0:
                self.supervise(k)
            if self.on_progress is not None and k % 100 == 0:
                self.on_progress(k)

    def samples_realtime(self, k0: int, k1: int) -> None:
        period = self.stim.scenario.sample_period_s
        t0 = time.perf_counter() + 0.01
        last_send = math.nan
        intervals = self.stats.send_interval_s if self.stats.send_interval_s is not None else []
        self.stats.send_interval_s = intervals
        self._phase_start = k0
        for k in range(k0, k1 + 1):
            deadline = t0 + (k - k0) * period
            while True:  # receive until 1 ms before the deadline, then sleep to it (spinning starves the unit
                left = deadline - time.perf_counter()  # on a machine of few cores)
                if left <= 0.001:
                    break
                self.pump(left - 0.001)
            left = deadline - time.perf_counter()
            if left > 0:
                time.sleep(left)
            now = time.perf_counter()
            if now - deadline > period / 2:
                self.stats.late_sends += 1
            self.send_sample(k)
            if not math.isnan(last_send):
                intervals.append(now - last_send)
            last_send = now
            if k % 10 == 0:
                self.supervise(k)
            if self.on_progress is not None and k % 100 == 0:
                self.on_progress(k)
        self.wait_for(lambda: self.monitor.has_reply(k1), self.reply_timeout_s)

    def samples(self, k0: int, k1: int) -> None:
        if self.pacing == "lockstep":
            self.samples_lockstep(k0, k1)
        else:
            self.samples_realtime(k0, k1)

    # ------------------------------------------------------------- procedure
    def run(self) -> RunStats:
        scn = self.stim.scenario
        t_start = time.perf_counter()
        u = self.monitor.unit
        if not self.wait_for(lambda: u.heartbeats > 0, HEARTBEAT_TIMEOUT_S):
            raise UnitError(
                f"no HC_HEARTBEAT from the unit on {self.link.bus.channel_info} within {HEARTBEAT_TIMEOUT_S} s"
            )
        if u.mode != dbc.choice_value("HC_COMMAND", "MODE_REQUEST", "IDLE"):
            self.command("IDLE")
        self.configure()
        self.enter_alignment()
        for mode, k0, k1 in self.stim.phases():
            self.command(mode, scn.bias_estimation)
            self.samples(k0, k1)
        self.stats.wall_s = time.perf_counter() - t_start
        self.command("IDLE")
        return self.stats

    def abort_to_idle(self) -> bool:
        """Best effort after a failed or interrupted run (the bus may be what failed): command IDLE and wait a
        moment for the unit to say it is there. Returns whether it did."""
        u = self.monitor.unit
        idle = dbc.choice_value("HC_COMMAND", "MODE_REQUEST", "IDLE")
        with contextlib.suppress(Exception):
            rounds = u.mode_updates
            self.link.send(
                "HC_COMMAND",
                MODE_REQUEST=idle,
                BIAS_ESTIMATION=0,
                REPORT_REQUEST=1,
                RESET_COUNTERS=0,
                COMMAND_COUNTER=0,
            )
            return self.wait_for(lambda: u.mode_updates > rounds and u.mode == idle, ACK_TIMEOUT_S)
        return False
