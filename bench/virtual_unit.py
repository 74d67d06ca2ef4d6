"""The C core as a unit on a python-can bus, in-process: a thread that feeds every
frame it receives to :class:`bench.core.Core` and sends the replies.

For runs and tests without SocketCAN (``bench run --in-process``): the same
frames, DBC and core as the real ``hc_unit`` process, over python-can's
``virtual`` interface. Time is the monotonic clock in microseconds.
"""

from __future__ import annotations

import threading
import time

import can

from bench import dbc
from bench.core import Core

INTEG_COUNTS_ID = dbc.load().get_message_by_name("INTEG_COUNTS").frame_id


def _now_us() -> int:
    return time.monotonic_ns() // 1000


class VirtualUnit:
    """Runs until :meth:`stop`. ``bus`` is the unit's own end of the bus."""

    def __init__(self, bus: can.BusABC) -> None:
        self.bus = bus
        self.core = Core(_now_us())
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, name="virtual-unit", daemon=True)
        self.errors: list[str] = []

    def start(self) -> VirtualUnit:
        self._thread.start()
        return self

    def _send(self, frames: list[tuple[int, bytes]]) -> None:
        for frame_id, data in frames:
            self.bus.send(can.Message(arbitration_id=frame_id, data=data, is_extended_id=False))

    def _loop(self) -> None:
        try:
            while not self._stop.is_set():
                msg = self.bus.recv(0.01)
                if msg is not None and not msg.is_error_frame and not msg.is_remote_frame:
                    key = msg.arbitration_id | (0x80000000 if msg.is_extended_id else 0)
                    self._send(self.core.handle_frame(_now_us(), key, bytes(msg.data)))
                self._send(self.core.poll(_now_us()))
        except Exception as exc:
            self.errors.append(repr(exc))

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)
        self.bus.shutdown()

    def __enter__(self) -> VirtualUnit:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()


class DirectBus(can.BusABC):
    """A python-can bus whose far end is the C core itself, called in this thread: every frame sent is
    handed to ``hc_handle_frame`` and its replies are what ``recv`` returns.

    No threads and no wall clock: the unit's time is a simulated clock that moves on by one sample period
    per INTEG_COUNTS frame and by :meth:`advance` (silences), so periodic frames come as samples go. The
    frames, the DBC, the core and the monitor are those of a bus run; only the bus is left out, which
    makes long studies fast and repeatable.
    """

    def __init__(self, channel: str = "direct", sample_period_us: int = 10000) -> None:
        super().__init__(channel=channel)
        self.core = Core(0)
        self.now_us = 0
        self.sample_period_us = sample_period_us  # the unit's clock moves on by this per INTEG_COUNTS frame
        self._queue: list[can.Message] = []
        self.channel_info = "C core in-process (direct)"

    def _push(self, frames: list[tuple[int, bytes]]) -> None:
        t = time.time()
        for frame_id, data in frames:
            self._queue.append(can.Message(arbitration_id=frame_id, data=data, is_extended_id=False, timestamp=t))

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        key = msg.arbitration_id | (0x80000000 if msg.is_extended_id else 0)
        if key == INTEG_COUNTS_ID:
            self.now_us += self.sample_period_us
        self._push(self.core.handle_frame(self.now_us, key, bytes(msg.data)))
        self._push(self.core.poll(self.now_us))  # what falls due as the clock moves on

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        if not self._queue:
            self._push(self.core.poll(self.now_us))
        if not self._queue:
            return None, False
        return self._queue.pop(0), False

    def advance(self, seconds: float) -> None:
        """Let ``seconds`` pass for the unit (nothing is sent): what falls due comes in."""
        self.now_us += round(seconds * 1e6)
        self._push(self.core.poll(self.now_us))

    def restart(self) -> None:
        """Power-cycle the unit: a new core, in IDLE, saying RESTARTED."""
        self.core = Core(self.now_us)

    def shutdown(self) -> None:
        super().shutdown()
