"""The C core as a unit on a python-can bus, in-process, for runs and tests without SocketCAN.

* :class:`DirectBus`: the bus is the core itself, called in the bench's thread, on a simulated
  clock (``bench run --in-process``, the studies, most tests).
* :class:`VirtualUnit`: a thread on python-can's ``virtual`` interface that feeds every frame it
  receives to :class:`~bench.unit.core.Core` and sends the replies, on the host's monotonic clock.

The same frames, DBC and core as the real ``hc_unit`` process. The core's time is microseconds.
"""

from __future__ import annotations

import threading
import time
from collections import deque
from collections.abc import Callable, Iterator
from contextlib import contextmanager

import can

from bench.loop.clock import Clock, SimClock
from bench.unit.core import Core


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

    No threads and no wall clock: the unit's time is ``clock``, a :class:`SimClock` the bench's loop
    shares. ``recv(timeout)`` with nothing queued lets ``timeout`` pass on it (so a timeout costs
    nothing), and what the core schedules for the time reached (heartbeat, health, counters) comes in.
    The frames, the DBC, the core and the monitor are those of a bus run; only the bus is left out,
    which makes long studies fast and repeatable.
    """

    def __init__(self, channel: str = "direct", clock: SimClock | None = None) -> None:
        super().__init__(channel=channel)
        self.clock = clock if clock is not None else SimClock()
        self.core = Core(self.clock.now_us())
        self._queue: deque[can.Message] = deque()
        self.channel_info = "C core in-process (direct)"

    def _push(self, frames: list[tuple[int, bytes]]) -> None:
        t = self.clock.wall()
        for frame_id, data in frames:
            self._queue.append(can.Message(arbitration_id=frame_id, data=data, is_extended_id=False, timestamp=t))

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        key = msg.arbitration_id | (0x80000000 if msg.is_extended_id else 0)
        now_us = self.clock.now_us()
        self._push(self.core.poll(now_us))  # what fell due before this frame
        self._push(self.core.handle_frame(now_us, key, bytes(msg.data)))

    def recv(self, timeout: float | None = None) -> can.Message | None:
        """The next reply; with none queued, ``timeout`` passes on the simulated clock (python-can's own
        ``recv`` would wait for it on the wall clock)."""
        if not self._queue:
            self._push(self.core.poll(self.clock.now_us()))
        if not self._queue and timeout:
            self.clock.sleep(timeout)
            self._push(self.core.poll(self.clock.now_us()))
        return self._queue.popleft() if self._queue else None

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        return self.recv(timeout), False

    def restart(self) -> None:
        """Power-cycle the unit: a new core, in IDLE, saying RESTARTED."""
        self.core = Core(self.clock.now_us())

    def shutdown(self) -> None:
        super().shutdown()


#: The bench's end of a loop: a bus, the clock its unit runs on, how to restart the unit, and whether the
#: unit process is still alive (None where there is no process to restart or watch).
Loop = tuple[can.BusABC, Clock, Callable[[], None] | None, Callable[[], bool] | None]


@contextmanager
def in_process() -> Iterator[Loop]:
    """The C core in-process behind a :class:`DirectBus`, on its simulated clock."""
    direct = DirectBus()
    try:
        yield direct, direct.clock, direct.restart, None
    finally:
        direct.shutdown()
