"""The procedure and pacing of a run over a bus (SPEC 1):

heartbeat -> HC_CONFIG, checked against HC_CONFIG_REPORT -> ALIGN_ENTRY x 4 ->
ALIGN (stationary samples) -> NAVIGATE (the motion) -> IDLE, final report.

Pacing: ``lockstep`` keeps a window of samples in flight (``window``; 1 is strict
lockstep: send sample k, wait for the reply to k), each waited for with a timeout,
for CI and long runs; ``realtime`` sends on absolute deadlines t0 + k T and receives
between them. In lockstep the bench's commands say LOCKSTEP (the unit then counts lost
samples by the sequence alone), unless a fault plan makes silences that the unit is to
tell from its clock: the bench never makes a pause that the unit may read as lost samples.
The run begins with IDLE and its complete counters report: the baseline the run's counters
are counted from. Every wait goes through the run's :class:`Clock` (seconds), so on a
simulated clock no test waits on the wall.

The samples go one way: in blocks through an :class:`~bench.loop.exchange.Exchange` (python-can's
SocketCAN socket driven by the bench's C loop, the in-process core, or frame by frame through
python-can for every other interface and for runs with faults injected), the link, trace and monitor
taking each block in bulk, while with a threaded exchange the next is on the bus (:mod:`bench.loop.pacing`).

The runner meets the rest of the bench through small interfaces: a
:class:`~bench.loop.link.CanLink` to send and receive, a :class:`~bench.loop.intake.Replies` sink
that pairs replies with samples (the judge's monitor), and an optional
:class:`~bench.loop.faults.Injector` that the frame exchange sends samples through.
"""

from __future__ import annotations

import contextlib
import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import can

from bench.contract.names import BIAS_ESTIMATION, BIAS_STATE, MODE, AttitudeFlags
from bench.errors import LinkError, UnitError
from bench.loop.clock import Clock
from bench.loop.exchange import MAX_WAITING_FRAMES, Block, Exchange, Flow
from bench.loop.faults import Injector
from bench.loop.frame_exchange import FrameExchange
from bench.loop.intake import Intake, Replies, RunStats
from bench.loop.link import CanLink
from bench.loop.pacing import BLOCK_SAMPLES, REALTIME_BLOCK_S, Packer, ahead, spans
from bench.loop.watchdog import Watchdog
from bench.stimulus.emulator import Stimulus

MAX_CONSECUTIVE_MISSING = 20
LOCKSTEP_WINDOW = 16  # samples in flight: the unit's receive queue holds far more (vcan has no back-pressure)


@dataclass(frozen=True)
class Timeouts:
    heartbeat_s: float = 3.0  # for the first heartbeat
    ack_s: float = 2.0  # for a command's or a configuration's answer
    reply_s: float = 1.0  # lockstep: for the reply to a sample
    silence_s: float = 2.0  # supervision: the unit says nothing this long


class _FloodCheck:
    """Frames read from a backlog, judged by their stamps: more than :data:`MAX_WAITING_FRAMES` stamped within one
    second of each other is a unit flooding the bus; the same number over minutes is a bench that was slow."""

    def __init__(self) -> None:
        self._from_s = -math.inf
        self._n = 0

    def add(self, t_s: Any) -> None:
        if float(t_s[-1]) - self._from_s > 1.0:
            self._from_s, self._n = float(t_s[0]), 0
        self._n += int(t_s.shape[0])
        if self._n > MAX_WAITING_FRAMES:
            raise UnitError(f"the unit floods the bus: more than {MAX_WAITING_FRAMES} frames within 1 s")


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
        exchange: Exchange | None = None,
        threaded_exchange: bool = False,
        window: int = LOCKSTEP_WINDOW,
        watchdog: Watchdog | None = None,
    ) -> None:
        if pacing not in ("lockstep", "realtime"):
            raise ValueError(f"pacing: expected lockstep or realtime, but got {pacing!r}")
        self.stim, self.link, self.replies, self.clock = stim, link, replies, clock
        self.pacing = pacing
        self.timeouts = timeouts
        self.on_progress = on_progress
        self.supervised = supervised  # studies let a bad unit run on to be measured
        self.injector = injector
        self.max_replies_behind = max_replies_behind
        # the fast exchange where there is one, unless the samples are to be touched on their way
        touched = injector is not None or bool(extra_frames)
        self.exchange: Exchange = (
            exchange
            if exchange is not None and not touched
            else FrameExchange(link, clock, injector=injector, extra_frames=extra_frames)
        )
        self.threaded_exchange = threaded_exchange and self.exchange is exchange  # a thread of its own (a real bus)
        if not 1 <= window <= 64:
            raise ValueError(f"window: expected 1 to 64 samples in flight, but got {window}")
        self.window = window
        self.watchdog = watchdog  # the bench's own stalls: a silence is counted in the time the bench was awake
        self._stalled_at_rx = 0.0  # the watchdog's stalled time when the last frame came
        # the stream is untimed (LOCKSTEP) unless the unit must tell a silence from its clock
        silences = injector is not None and any(ev.kind == "silence" for ev in injector.plan.events)
        self.lockstep_stream = pacing == "lockstep" and not silences
        if injector is not None:  # its own commands carry the stream's LOCKSTEP too
            injector.lockstep = self.lockstep_stream
        self.no_counters = False  # the unit sends no HC_COUNTERS (commands are acknowledged by mode)
        self.phase = "IDLE"  # the mode the bench has commanded
        self._last_rx = clock.now()
        self._same_time_rx = 0  # frames received in a row without the clock moving
        self.stats = RunStats(pacing)
        self._cmd_counter = 0
        self._phase_start = 0
        self._t_sample0: float | None = None  # lockstep: when sample 0 went
        self.packer = Packer(stim, link.message("INTEG_COUNTS"))
        self.intake = Intake(link, replies, self.stats, realtime=pacing == "realtime")

    # ------------------------------------------------------------- receiving
    def pump(self, timeout_s: float) -> int:
        """Receive what comes (waiting up to ``timeout_s`` for the first frame) into the replies; returns
        how many frames came."""
        got = self.link.recv(max(0.0, timeout_s))
        return 0 if got is None else self._handle(got)

    def _handle(self, got: tuple[Any, Any]) -> int:
        n = int(got[0].shape[0])
        now = self.clock.now()
        self._same_time_rx = self._same_time_rx + n if now == self._last_rx else 0
        self._flooding(self._same_time_rx)  # a simulated clock stands still while frames keep coming
        self._heard(now)
        self.replies.handle_block(*got)
        return n

    def drain(self) -> int:
        """Take every frame already waiting (into the trace, and into the replies only as frames heard when
        they came): nothing that was on the bus before a check may satisfy it, and a bench slower than the
        unit's frames for a while (a loaded host's VM) still hears the unit's cadence through them. Only
        frames the interface stamped before the drain began: a unit that keeps talking while a slow bench
        drains ends it (the rest are read by what comes next); a backlog is no flood, more than
        :data:`MAX_WAITING_FRAMES` stamped within one second is. Returns how many there were."""
        n = 0
        until_s = self.clock.wall()
        flood = _FloodCheck()
        while (got := self.link.recv(0.0, until_s)) is not None:
            n += got[0].shape[0]
            flood.add(got[0]["t_s"])
            self._heard(self.clock.now())
            self.replies.set_aside(*got)
        return n

    def take_waiting(self) -> None:
        """Take (into the replies) every frame already waiting: those stamped before now, and the block the
        first after them begins (a unit that keeps talking does not keep the bench here; nothing is left in
        the link for an exchange that reads the socket itself)."""
        until_s = self.clock.wall()
        flood = _FloodCheck()
        while (got := self.link.recv(0.0, until_s)) is not None:
            flood.add(got[0]["t_s"])
            self._handle(got)
        if self.link.holds_frame:
            self.pump(0.0)

    def _heard(self, now: float) -> None:
        self._last_rx = now
        self._stalled_at_rx = self.watchdog.stalled_s() if self.watchdog is not None else 0.0

    def _silent_s(self) -> float:
        """How long the unit has said nothing, in the time the bench was awake to hear it."""
        stalled = self.watchdog.stalled_s() - self._stalled_at_rx if self.watchdog is not None else 0.0
        return self.clock.now() - self._last_rx - stalled

    @staticmethod
    def _flooding(n: int) -> None:
        if n > MAX_WAITING_FRAMES:
            raise UnitError(f"the unit floods the bus: more than {MAX_WAITING_FRAMES} frames came without a pause")

    def idle(self, seconds: float) -> None:
        """Let ``seconds`` pass, receiving what comes."""
        end = self.clock.now() + seconds
        while (left := end - self.clock.now()) > 0:
            self.pump(left)

    def wait_for(self, predicate: Callable[[], bool], timeout_s: float) -> bool:
        """Receive until ``predicate`` holds or ``timeout_s`` has passed in the time the bench was awake (its
        own stalls, as its watchdog saw them, are not the unit's). At the deadline the frames stamped before it
        that the bench has not yet read are read and judged: a bench that was not scheduled reads late what
        came in time."""
        deadline = self.clock.now() + timeout_s
        wall_deadline = self.clock.wall() + timeout_s
        stalled0 = self._stalled()
        while not predicate():
            stalled = self._stalled() - stalled0
            left = deadline + stalled - self.clock.now()
            if left <= 0:
                return self._judged_at(predicate, wall_deadline + stalled)
            self.pump(min(left, 0.05))
        return True

    def _stalled(self) -> float:
        return self.watchdog.stalled_s() if self.watchdog is not None else 0.0

    def _judged_at(self, predicate: Callable[[], bool], until_s: float) -> bool:
        """``predicate`` once every frame stamped at or before ``until_s`` (epoch s) has been read."""
        flood = _FloodCheck()
        while not predicate() and (got := self.link.recv(0.0, until_s)) is not None:
            flood.add(got[0]["t_s"])
            self._handle(got)
        return predicate()

    # ------------------------------------------------------------- commands
    def _send_command(self, mode: int, bias_estimation: int) -> None:
        """HC_COMMAND with a report request (the unit answers with health and counters), counted."""
        self._cmd_counter = (self._cmd_counter + 1) % 256
        self.replies.note_command(mode)
        self.link.send(
            "HC_COMMAND",
            MODE_REQUEST=mode,
            BIAS_ESTIMATION=bias_estimation,
            REPORT_REQUEST=1,
            RESET_COUNTERS=0,
            LOCKSTEP=int(self.lockstep_stream),
            COMMAND_COUNTER=self._cmd_counter,
        )

    def _acked(self, want: int, rounds: int, updates: int) -> bool:
        """The unit says it is in mode ``want`` and has sent its report since: a complete HC_COUNTERS round
        (its last id), or, from a unit that sends no HC_COUNTERS at all, its mode again."""
        u = self.replies.unit
        if u.mode != want:
            return False
        return u.counter_rounds > rounds or (self.no_counters and u.mode_updates > updates)

    def command(self, mode: str, bias_estimation: str = "none") -> None:
        """Send HC_COMMAND with a report request; wait for a complete report in that mode. A unit that
        sends no HC_COUNTERS (an optional frame) is waited for once, then acknowledged by its mode."""
        want = MODE.value(mode)
        u = self.replies.unit
        rounds, updates = u.counter_rounds, u.mode_updates
        self._send_command(want, BIAS_ESTIMATION.value(bias_estimation))
        acked = self.wait_for(lambda: self._acked(want, rounds, updates), self.timeouts.ack_s)
        if not acked and u.counter_frames == 0 and u.mode == want and u.mode_updates > updates:
            self.no_counters = acked = True
            self.replies.note_event(self.clock.wall(), "the unit sends no HC_COUNTERS: its counters are not available")
        if not acked:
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
    def _restarted(self, k: int) -> None:
        if self.supervised and self.replies.unit.restarts and self.phase != "IDLE":
            at = self.replies.restart_sample if self.replies.restart_sample is not None else k
            raise UnitError(self._restart_text(at))

    def _restart_text(self, at: int) -> str:
        if self.replies.unit.unsaid_restarts:  # the contract: a unit back from a restart says RESTARTED
            return (
                f"the unit came back from a power-on without saying RESTARTED: its uptime went back (near sample {at})"
            )
        return f"the unit restarted: it says RESTARTED and is back in IDLE (near sample {at})"

    def supervise(self, k: int) -> None:
        """Stop the run (UnitError with the reason) when the unit misbehaves; called as samples go."""
        if not self.supervised:
            return
        rep, u = self.replies, self.replies.unit
        self._restarted(k)
        silent = self._silent_s()
        if silent > self.timeouts.silence_s and not self.threaded_exchange:
            self.take_waiting()  # what came while the bench itself was held up is no silence
            silent = self._silent_s()
        if silent > self.timeouts.silence_s:
            raise UnitError(f"the unit has been silent for {silent:.1f} s (timeout {self.timeouts.silence_s:g} s)")
        r, sent = rep.last_reply, rep.last_sent  # samples a fault kept back are not waited for
        if sent - r > self.max_replies_behind and sent >= self.max_replies_behind:
            raise UnitError(
                f"reply sequence out of step: sample {sent} sent, newest reply to sample {r} "
                f"(more than {self.max_replies_behind} behind)"
            )
        if r < 0:
            return
        mode, flags = rep.reply_state(r)
        if AttitudeFlags.NUMERIC_FAULT in flags:
            raise UnitError(f"the unit flagged NUMERIC_FAULT at sample {r}")
        refused_at = None if self.injector is None else self.injector.config_refused_at
        if AttitudeFlags.CONFIG_ERROR in flags and (refused_at is None or r < refused_at):
            raise UnitError(f"the unit flagged CONFIG_ERROR at sample {r}")
        if mode != MODE.value(self.phase) and r > self._phase_start + 1:
            self.idle(0.6)  # a heartbeat tells whether it restarted
            if u.restarts:
                raise UnitError(self._restart_text(r))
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
        self.send_config(cfg.signals())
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

    def send_config(self, signals: dict[str, float]) -> None:
        """HC_CONFIG, counted (each is answered with an HC_CONFIG_REPORT)."""
        self.replies.unit.note_config()
        self.link.send("HC_CONFIG", **signals)

    # ------------------------------------------------------------- samples
    def _take(self, block: Block) -> None:
        if self.intake.take(block):
            self._heard(self.clock.now())

    def _producer(self, k0: int) -> tuple[Callable[[int, int], Block], int]:
        """How a block of samples a..b is made, and how many a block holds."""
        ex, period = self.exchange, self.stim.scenario.sample_period_s
        payloads = self.packer.payloads
        if self.pacing == "realtime":
            t0 = self.clock.now() + 0.01
            return (lambda a, b: ex.realtime(a, payloads(a, b), t0 + (a - k0) * period, period)), max(
                1, round(REALTIME_BLOCK_S / period)
            )
        if self._t_sample0 is None:
            self._t_sample0 = self.clock.now() - k0 * period
        t_sample0 = self._t_sample0
        step = BLOCK_SAMPLES

        flow = Flow(self.window, self.timeouts.reply_s, MAX_CONSECUTIVE_MISSING)

        def lockstep(a: int, b: int) -> Block:
            return ex.lockstep(a, payloads(a, b), t_sample0 + a * period, period, flow)

        return lockstep, step

    def samples(self, k0: int, k1: int) -> None:
        """Samples k0..k1 through the exchange, block by block; each block is taken (trace, monitor) and
        the unit supervised while, with a threaded exchange, the next is already on the bus."""
        self.take_waiting()  # what the procedure left waiting comes first
        self._phase_start = k0
        self.intake.phase_begins()
        produce, step = self._producer(k0)
        with ahead(produce, spans(k0, k1, step), self.threaded_exchange, self._take) as blocks:
            for a, b, block in blocks:
                self._take(block)
                if block.exception is not None:
                    raise block.exception
                self._restarted(b)  # the reason, whatever else the block says (no replies from an IDLE unit)
                self._check_block(a, b, block)
                self.supervise(b)
                if self.on_progress is not None:
                    self.on_progress(b)
        if self.pacing == "realtime":
            self.wait_for(lambda: self.replies.has_reply(k1), self.timeouts.reply_s)

    def _check_block(self, a: int, b: int, block: Block) -> None:
        if block.error:
            raise LinkError(f"samples {a}..{b} on {self.link.bus.channel_info}: {block.error}")
        if block.stopped:
            last = a + block.sent - 1
            raise UnitError(
                f"the unit stopped replying: no reply to samples {last - MAX_CONSECUTIVE_MISSING + 1}..{last}"
            )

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
        self.command("IDLE")  # also the baseline of the run's counters (its complete report)
        self.configure()
        self.enter_alignment()
        for mode, k0, k1 in self.stim.phases():
            self.command(mode, scn.bias_estimation)
            t_phase = time.perf_counter()
            self.samples(k0, k1)
            self.stats.phase_s[mode] = (k1 - k0 + 1, time.perf_counter() - t_phase)
        self.stats.wall_s = time.perf_counter() - t_start
        self.command("IDLE")
        return self.stats

    def abort_to_idle(self) -> bool:
        """Best effort after a failed or interrupted run (the bus may be what failed): command IDLE and wait a
        moment for the unit to say it is there. Returns whether it did."""
        u = self.replies.unit
        with contextlib.suppress(Exception):
            updates, reports = u.mode_updates, u.counter_rounds  # and its final counters, not those from before
            self._send_command(MODE.IDLE, BIAS_ESTIMATION.NONE)
            return self.wait_for(
                lambda: u.mode_updates > updates and self._acked(MODE.IDLE, reports, updates), self.timeouts.ack_s
            )
        return False
