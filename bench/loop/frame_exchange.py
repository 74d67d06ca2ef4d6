"""The exchange frame by frame through python-can: every interface without a native exchange (slcan,
PCAN, Kvaser, python-can's virtual bus ...), every run with faults injected, and a test's extra frames.

It fills the same :class:`~bench.loop.exchange.Block` of records as the native and the in-process
exchanges, so the runner, link, trace and monitor have one way through for the samples. One sample is
in flight in lockstep (each waited for before the next goes); real time sends on absolute deadlines and
receives between them. Times are the run's :class:`~bench.loop.clock.Clock`: ``now()`` for deadlines,
``wall()`` (epoch seconds) for the records, as python-can stamps frames.

Faults: the :class:`~bench.loop.faults.Injector` sends each sample through this exchange (its
:class:`~bench.loop.faults.SampleOut`); what it logs is kept in the block's ``events`` with the record
it comes before, so the trace holds it where it happened.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import can
import numpy as np
import numpy.typing as npt

from bench.errors import UnitError
from bench.loop.clock import Clock
from bench.loop.exchange import MAX_WAITING_FRAMES, Block, Event, Flow, Payloads, Record, message_record, records
from bench.loop.faults import Injector
from bench.loop.link import CanLink


class FrameExchange:
    """Samples frame by frame on ``link``'s bus, recorded as one block each call."""

    def __init__(
        self,
        link: CanLink,
        clock: Clock,
        *,
        injector: Injector | None = None,
        extra_frames: Mapping[int, Sequence[can.Message]] | None = None,
    ) -> None:
        self.link, self.clock, self.injector = link, clock, injector
        self.extra_frames = extra_frames or {}  # sent just before sample k (tests)
        self._counts_id = link.message("INTEG_COUNTS").frame_id
        tilt = link.message("ATTITUDE_TILT")
        echo = tilt.get_signal_by_name("SEQUENCE_ECHO_LOW")
        self._reply_id, self._echo_start = tilt.frame_id, int(echo.start)
        self._rows: list[Record] = []
        self._events: list[Event] = []
        self._configs = 0
        self._echo = -1  # the echo of the last reply received (lockstep)
        self._run_missing = 0  # samples in a row without a reply, over blocks
        self._quiet_until: float | None = None  # the end of the idles in a row so far (run's now())
        self._last_rx_now = clock.now()
        self._same_time_rx = 0

    # ------------------------------------------------------------- the injector's view (SampleOut)
    def send_frame(self, frame: can.Message) -> float:
        self._quiet_until = None
        t_s = self.link.transmit(frame)
        self._rows.append(message_record(frame, t_s, rx=False))
        return t_s

    def sent(self, k: int, t_s: float) -> None:
        """The frame just sent is sample k's (what the monitor pairs replies with)."""
        t, cid, _, rx, dlc, data = self._rows[-1]
        self._rows[-1] = (t, cid, k, rx, dlc, data)

    def idle(self, seconds: float) -> None:
        """Let ``seconds`` pass, receiving. Idles in a row (a silence, sample by sample) run from the first
        one's start: the bench's own work between blocks does not lengthen a silence the unit times."""
        start = self._quiet_until if self._quiet_until is not None else self.clock.now()
        self._quiet_until = end = start + seconds
        while (left := end - self.clock.now()) > 0:
            self._recv(left)

    def fault(self, k: int, text: str) -> None:
        self._events.append(Event(len(self._rows), k, self.clock.wall(), text))

    def send_config(self, signals: dict[str, float]) -> None:
        self._configs += 1
        self.send_frame(self.link.frame("HC_CONFIG", **signals))

    # ------------------------------------------------------------- frames
    def _recv(self, timeout_s: float) -> bool:
        frame = self.link.recv_frame(max(0.0, timeout_s))
        if frame is None:
            return False
        now = self.clock.now()
        self._same_time_rx = self._same_time_rx + 1 if now == self._last_rx_now else 0
        if self._same_time_rx > MAX_WAITING_FRAMES:  # a simulated clock stands still while frames keep coming
            raise UnitError(f"the unit floods the bus: more than {MAX_WAITING_FRAMES} frames came without a pause")
        self._last_rx_now = now
        self._rows.append(message_record(frame, float(frame.timestamp), rx=True))
        data = bytes(frame.data)
        if frame.arbitration_id == self._reply_id and not frame.is_extended_id and len(data) == 8:
            self._echo = (int.from_bytes(data, "little") >> self._echo_start) & 0x7F
        return True

    def _send_sample(self, k: int, payload: npt.NDArray[np.uint8]) -> bool:
        for extra in self.extra_frames.get(k, ()):
            self.send_frame(extra)
        frame = can.Message(arbitration_id=self._counts_id, data=payload.tobytes(), is_extended_id=False)
        if self.injector is not None:
            return self.injector.send(k, frame, self)
        self.sent(k, self.send_frame(frame))
        return True

    def _wait_reply(self, k: int, reply_s: float) -> bool:
        deadline = self.clock.now() + reply_s
        self._echo = -1
        while self._echo != k & 0x7F:
            left = deadline - self.clock.now()
            if left <= 0:
                return False
            self._recv(min(left, 0.05))
        return True

    def _block(self, **done: Any) -> Block:
        block = Block(records(self._rows), events=self._events, configs=self._configs, **done)
        self._rows, self._events, self._configs = [], [], 0
        return block

    # ------------------------------------------------------------- the exchange (bench.loop.exchange.Exchange)
    def lockstep(self, k0: int, payloads: Payloads, due_s: float, period_s: float, flow: Flow) -> Block:
        """One sample in flight whatever ``flow.window`` says: each is waited for before the next goes. The
        block ends early at a sample whose reply does not come (``sent`` says how far it went)."""
        sent = answered = missing = 0
        try:
            for j in range(payloads.shape[0]):
                k = k0 + j
                self.clock.catch_up(due_s + j * period_s)  # sample k is due j periods after the block's first
                sent += 1
                if not self._send_sample(k, payloads[j]):
                    continue
                if self._wait_reply(k, flow.reply_s):
                    answered, self._run_missing = answered + 1, 0
                    continue
                missing, self._run_missing = missing + 1, self._run_missing + 1
                # cut at a missing reply: the runner supervises (a restart, a silence) before the next sample
                stopped = self._run_missing >= flow.max_missing
                return self._block(sent=sent, answered=answered, missing=missing, stopped=stopped)
        except BaseException as exc:  # what was on the bus goes to the trace before the run stops on it
            return self._block(sent=sent, answered=answered, missing=missing, exception=exc)
        return self._block(sent=sent, answered=answered, missing=missing)

    def realtime(self, k0: int, payloads: Payloads, t0_s: float, period_s: float) -> Block:
        clock = self.clock
        late = 0
        attempts: list[float] = []
        try:
            for j in range(payloads.shape[0]):
                deadline = t0_s + j * period_s
                # receive until 1 ms before the deadline, then sleep to it (spinning starves the unit on a
                # machine of few cores); 1 us of slack, or float rounding would poll ever shorter timeouts
                while (left := deadline - 0.001 - clock.now()) > 1e-6:
                    self._recv(left)
                clock.sleep(deadline - clock.now())
                while self._recv(0.0):  # what came while the bench was held up, in its order, before the send
                    pass
                now = clock.now()
                late += now - deadline > period_s / 2
                attempts.append(now)
                self._send_sample(k0 + j, payloads[j])
        except BaseException as exc:
            return self._block(sent=len(attempts), late=late, attempts_s=attempts, exception=exc)
        return self._block(sent=len(attempts), late=late, attempts_s=attempts)
