"""The procedure and pacing of a run over a bus (SPEC 1):

heartbeat -> HC_CONFIG, checked against HC_CONFIG_REPORT -> ALIGN_ENTRY x 4 ->
ALIGN (stationary samples) -> NAVIGATE (the motion) -> IDLE, final report.

Pacing: ``lockstep`` sends sample k and waits for the unit's reply to k (with a
timeout), for CI and long runs; ``realtime`` sends on absolute deadlines t0 + k T
and receives between them. Every wait goes through the run's :class:`Clock`
(seconds), so on a simulated clock no test waits on the wall.

The runner meets the rest of the bench through small interfaces: a
:class:`~bench.loop.link.CanLink` to send and receive, a :class:`Replies` sink
that pairs replies with samples (the judge's monitor), and an optional
:class:`~bench.loop.faults.Injector` that sends samples through :class:`Runner`'s
``send_frame`` / ``sent`` / ``idle`` / ``fault``.
"""

from __future__ import annotations

import contextlib
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol

import can
import numpy as np

from bench.contract import dbc
from bench.contract.names import BIAS_ESTIMATION, BIAS_STATE, MODE, AttitudeFlags
from bench.errors import UnitError
from bench.loop.clock import Clock
from bench.loop.faults import Injector
from bench.loop.link import CanLink, Decoded
from bench.loop.unit_status import UnitStatus
from bench.stimulus.emulator import Stimulus

MAX_CONSECUTIVE_MISSING = 20


class Replies(Protocol):
    """Where the runner puts what it sends and receives; the judge's monitor is one."""

    unit: UnitStatus

    @property
    def last_reply(self) -> int: ...

    def note_sent(self, k: int, t_s: float) -> None: ...

    def handle(self, d: Decoded) -> None: ...

    def has_reply(self, k: int) -> bool: ...

    def reply_state(self, k: int) -> tuple[int, AttitudeFlags]:
        """(mode, flags) the unit reported with its reply to sample k."""
        ...

    def heading_error_deg(self, k: int) -> float: ...

    def note_event(self, t_s: float, text: str) -> None: ...

    def note_fault(self, k: int, text: str) -> None: ...


@dataclass
class RunStats:
    pacing: str
    wall_s: float = 0.0  # host time the run took (time.perf_counter, whatever the run's clock)
    late_sends: int = 0
    send_interval_s: list[float] = field(default_factory=list)


@dataclass(frozen=True)
class Timeouts:
    heartbeat_s: float = 3.0  # for the first heartbeat
    ack_s: float = 2.0  # for a command's or a configuration's answer
    reply_s: float = 1.0  # lockstep: for the reply to a sample
    silence_s: float = 2.0  # supervision: the unit says nothing this long


class Runner:
    """Drives one scenario through ``link``; replies go to ``replies``."""

    def __init__(
        self,
        stim: Stimulus,
        link: CanLink,
        replies: Replies,
        clock: Clock,
        *,
        pacing: str = "lockstep",
        timeouts: Timeouts = Timeouts(),
        on_progress: Callable[[int], None] | None = None,
        extra_frames: dict[int, list[can.Message]] | None = None,
        max_replies_behind: int = 50,
        supervised: bool = True,
        injector: Injector | None = None,
    ) -> None:
        if pacing not in ("lockstep", "realtime"):
            raise ValueError(f"pacing: expected lockstep or realtime, but got {pacing!r}")
        self.stim, self.link, self.replies, self.clock = stim, link, replies, clock
        self.pacing = pacing
        self.timeouts = timeouts
        self.on_progress = on_progress
        self.extra_frames = extra_frames or {}  # sent just before sample k (fault injection, tests)
        self.supervised = supervised  # studies let a bad unit run on to be measured
        self.injector = injector
        self.max_replies_behind = max_replies_behind
        self.phase = "IDLE"  # the mode the bench has commanded
        self._last_rx = clock.now()
        self.stats = RunStats(pacing)
        self._cmd_counter = 0
        self._phase_start = 0
        self._t_sample0: float | None = None  # lockstep: when sample 0 went
        msg = link.message("INTEG_COUNTS")
        self._counts_id = msg.frame_id
        self._payloads = self._pack(msg)

    # ------------------------------------------------------------- receiving
    def pump(self, timeout_s: float) -> bool:
        """Receive one frame (waiting up to ``timeout_s``) into the replies; False if none came."""
        got = self.link.recv(max(0.0, timeout_s))
        if got is None:
            return False
        self._last_rx = self.clock.now()
        _, decoded = got
        if decoded is not None:
            self.replies.handle(decoded)
        return True

    def drain(self) -> int:
        """Take every frame already waiting (into the trace, not the replies): nothing that was on the bus
        before a check may satisfy it. Returns how many there were."""
        n = 0
        while self.link.recv(0.0) is not None:
            n += 1
        return n

    def idle(self, seconds: float) -> None:
        """Let ``seconds`` pass, receiving what comes."""
        end = self.clock.now() + seconds
        while (left := end - self.clock.now()) > 0:
            self.pump(left)

    def wait_for(self, predicate: Callable[[], bool], timeout_s: float) -> bool:
        deadline = self.clock.now() + timeout_s
        while not predicate():
            left = deadline - self.clock.now()
            if left <= 0:
                return False
            self.pump(min(left, 0.05))
        return True

    # ------------------------------------------------------------- commands
    def _send_command(self, mode: int, bias_estimation: int) -> None:
        """HC_COMMAND with a report request (the unit answers with health and counters), counted."""
        self._cmd_counter = (self._cmd_counter + 1) % 256
        self.link.send(
            "HC_COMMAND",
            MODE_REQUEST=mode,
            BIAS_ESTIMATION=bias_estimation,
            REPORT_REQUEST=1,
            RESET_COUNTERS=0,
            COMMAND_COUNTER=self._cmd_counter,
        )

    def command(self, mode: str, bias_estimation: str = "none") -> None:
        """Send HC_COMMAND with a report request; wait for a complete report in that mode."""
        want = MODE.value(mode)
        u = self.replies.unit
        rounds = u.counter_rounds
        self._send_command(want, BIAS_ESTIMATION.value(bias_estimation))
        if not self.wait_for(lambda: u.mode == want and u.counter_rounds > rounds, self.timeouts.ack_s):
            raise UnitError(
                f"the unit did not enter {mode} within {self.timeouts.ack_s:g} s "
                f"(mode in force: {MODE.name(u.mode) if u.mode is not None else 'unknown'})"
            )
        self.phase = mode
        self.replies.note_event(self.clock.wall(), f"bench commanded {mode}")
        if mode == "NAVIGATE" and u.bias_state == BIAS_STATE.VALID:
            self.replies.note_event(
                self.clock.wall(), "unit bias estimates, deg/h: " + ", ".join(f"{b:+.3f}" for b in u.bias_deg_h)
            )

    # ------------------------------------------------------------- supervision
    def supervise(self, k: int) -> None:
        """Stop the run (UnitError with the reason) when the unit misbehaves; called as samples go."""
        if not self.supervised:
            return
        rep, u = self.replies, self.replies.unit
        if u.restarts and self.phase != "IDLE":
            raise UnitError(f"the unit restarted: it says RESTARTED and is back in IDLE (near sample {k})")
        silent = self.clock.now() - self._last_rx
        if silent > self.timeouts.silence_s:
            raise UnitError(f"the unit has been silent for {silent:.1f} s (timeout {self.timeouts.silence_s:g} s)")
        r = rep.last_reply
        if k - r > self.max_replies_behind and k >= self.max_replies_behind:
            raise UnitError(
                f"reply sequence out of step: sample {k} sent, newest reply to sample {r} "
                f"(more than {self.max_replies_behind} behind)"
            )
        if r < 0:
            return
        mode, flags = rep.reply_state(r)
        if AttitudeFlags.NUMERIC_FAULT in flags:
            raise UnitError(f"the unit flagged NUMERIC_FAULT at sample {r}")
        if AttitudeFlags.CONFIG_ERROR in flags:
            raise UnitError(f"the unit flagged CONFIG_ERROR at sample {r}")
        if mode != MODE.value(self.phase) and r > self._phase_start + 1:
            self.idle(0.6)  # a heartbeat tells whether it restarted
            if u.restarts:
                raise UnitError(f"the unit restarted: it says RESTARTED and is back in IDLE (at sample {r})")
            raise UnitError(f"the unit left {self.phase} (mode {MODE.name(mode)}) at sample {r}")
        limit = self.stim.scenario.limits.abort_heading_error_deg
        if math.isfinite(limit) and self.phase == "NAVIGATE":
            err = rep.heading_error_deg(r)
            if abs(err) > limit:
                raise UnitError(f"heading error {err:+.3f} deg at sample {r} beyond the abort limit {limit:g} deg")

    def configure(self) -> None:
        """Send the scenario's configuration and refuse to run unless the unit reports it back."""
        cfg = self.stim.scenario.unit_config
        u = self.replies.unit
        self.drain()
        reports = u.config_reports
        self.link.send("HC_CONFIG", **cfg.signals())
        # The unit answers HC_CONFIG with a report at once, but a periodic one sent before it may come
        # first: wait for a report in agreement; after the timeout the last report is the unit's word.
        self.wait_for(lambda: u.config_reports > reports and not cfg.mismatches(u.config), self.timeouts.ack_s)
        if u.config_reports == reports:
            raise UnitError(f"the unit sent no HC_CONFIG_REPORT within {self.timeouts.ack_s:g} s of HC_CONFIG")
        wrong = cfg.mismatches(u.config)
        if wrong:
            raise UnitError("the unit is not set up for this scenario: " + ", ".join(wrong))

    def enter_alignment(self) -> None:
        scn = self.stim.scenario
        values = (scn.latitude_deg, scn.pitch_deg, scn.roll_deg, scn.heading_deg)
        for i, value in enumerate(values):
            name = ("LATITUDE", "PITCH", "ROLL", "HEADING")[i]
            self.link.send("ALIGN_ENTRY", ENTRY_ITEM=i, ENTRY_COUNTER=i, **{name: value})

    # ------------------------------------------------------------- samples
    def _pack(self, msg: Any) -> list[bytes]:
        """Every INTEG_COUNTS payload of the run, packed by the DBC layout before the run starts."""
        fast = dbc.layout(msg)
        assert fast is not None, "INTEG_COUNTS must stay a plain integer frame"
        r = self.stim.readings
        k = np.arange(r.shape[0])
        data = fast.encode_many({"COUNT_X": r[:, 0], "COUNT_Y": r[:, 1], "COUNT_Z": r[:, 2], "SEQUENCE": k})
        return [row.tobytes() for row in data]

    # The injector's view of the runner (bench.loop.faults.SampleOut)
    def send_frame(self, frame: can.Message) -> float:
        return self.link.send_frame(frame)

    def sent(self, k: int, t_s: float) -> None:
        self.replies.note_sent(k, t_s)

    def fault(self, k: int, text: str) -> None:
        self.replies.note_fault(k, text)
        self.link.note(f"bench fault: {text}")

    def send_sample(self, k: int) -> bool:
        """Send sample k (through the fault injector, if any); True if a reply to it is due."""
        for extra in self.extra_frames.get(k, ()):
            self.link.send_frame(extra)
        frame = can.Message(arbitration_id=self._counts_id, data=self._payloads[k], is_extended_id=False)
        if self.injector is not None:
            return self.injector.send(k, frame, self)
        self.sent(k, self.link.send_frame(frame))
        return True

    def samples_lockstep(self, k0: int, k1: int) -> None:
        missing = 0
        self._phase_start = k0
        period = self.stim.scenario.sample_period_s
        if self._t_sample0 is None:
            self._t_sample0 = self.clock.now() - k0 * period
        for k in range(k0, k1 + 1):
            self.clock.catch_up(self._t_sample0 + k * period)  # sample k is due k periods after sample 0
            if not self.send_sample(k):
                continue
            if self.wait_for(lambda k=k: self.replies.has_reply(k), self.timeouts.reply_s):  # type: ignore[misc]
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
        clock = self.clock
        t0 = clock.now() + 0.01
        last_send = math.nan
        intervals = self.stats.send_interval_s
        self._phase_start = k0
        for k in range(k0, k1 + 1):
            deadline = t0 + (k - k0) * period
            # receive until 1 ms before the deadline, then sleep to it (spinning starves the unit on a
            # machine of few cores); 1 us of slack, or float rounding would pump ever shorter timeouts
            while (left := deadline - 0.001 - clock.now()) > 1e-6:
                self.pump(left)
            clock.sleep(deadline - clock.now())
            now = clock.now()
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
        self.wait_for(lambda: self.replies.has_reply(k1), self.timeouts.reply_s)

    def samples(self, k0: int, k1: int) -> None:
        if self.pacing == "lockstep":
            self.samples_lockstep(k0, k1)
        else:
            self.samples_realtime(k0, k1)

    # ------------------------------------------------------------- procedure
    def run(self) -> RunStats:
        scn = self.stim.scenario
        t_start = time.perf_counter()  # the host's time: throughput is the host's, not the simulation's
        u = self.replies.unit
        stale = self.drain()
        if stale:
            self.replies.note_event(self.clock.wall(), f"{stale} frames already on the bus, set aside unread")
        if not self.wait_for(lambda: u.heartbeats > 0, self.timeouts.heartbeat_s):
            raise UnitError(
                f"no HC_HEARTBEAT from the unit on {self.link.bus.channel_info} within {self.timeouts.heartbeat_s:g} s"
            )
        if u.mode != MODE.IDLE:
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
        u = self.replies.unit
        with contextlib.suppress(Exception):
            rounds = u.mode_updates
            self._send_command(MODE.IDLE, BIAS_ESTIMATION.NONE)
            reports = u.counter_rounds  # and its final counters, so the summary's are not from before
            return self.wait_for(
                lambda: u.mode_updates > rounds and u.mode == MODE.IDLE and u.counter_rounds > reports,
                self.timeouts.ack_s,
            )
        return False
