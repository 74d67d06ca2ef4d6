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

from bench.core import Core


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
