"""CanLink: DBC-named frames over any python-can bus. Owns no configuration.

python-can is the backend layer (socketcan, virtual, PCAN, Kvaser, slcan ...);
this module only speaks in the names of ``dbc/heading.dbc``. A frame that
cannot be decoded is counted by reason and returned as ``None``, never raised.
Timestamps are epoch seconds from the link's clock (python-can's convention).
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Callable
from typing import Any, NamedTuple

import can

from bench.contract import dbc
from bench.errors import LinkError
from bench.loop.clock import Clock, WallClock


class Decoded(NamedTuple):
    name: str
    signals: dict[str, float]
    t_s: float  # the frame's timestamp (python-can: seconds, epoch-based)


class CanLink:
    """Send and receive DBC-named frames on ``bus``; ``rejected`` counts bad frames by reason."""

    def __init__(self, bus: can.BusABC | None, clock: Clock | None = None, db: Any | None = None) -> None:
        self._bus = bus
        self.clock: Clock = clock if clock is not None else WallClock()
        self._db = db if db is not None else dbc.load()
        self._by_name = {m.name: m for m in self._db.messages}
        self._by_id = {m.frame_id: m for m in self._db.messages}
        self._fast = {m.frame_id: dbc.layout(m) for m in self._db.messages}
        self.rejected: Counter[str] = Counter()  # "unknown_id", "length", "checksum", "error_or_remote"
        self.sent: Counter[str] = Counter()  # by DBC name ("other" for ids the DBC does not define)
        self.received: Counter[str] = Counter()
        self.tracers: list[can.Listener] = []  # see every frame, both ways, as the trace records it
        self.annotators: list[Callable[[str, float], None]] = []  # take events for the trace
        self._last_t_s = 0.0

    def stamp(self, t_s: float) -> float:
        """The timestamp a frame is traced and judged with: to the microsecond of a candump log, never
        going back, so that a replay of the trace sees exactly what the live monitor saw."""
        t = round(max(t_s, self._last_t_s), 6)
        self._last_t_s = t
        return t

    @property
    def bus(self) -> can.BusABC:
        if self._bus is None:
            raise LinkError("this link has no bus (a replay)")
        return self._bus

    def message(self, name: str) -> Any:
        try:
            return self._by_name[name]
        except KeyError:
            raise LinkError(f"{name}: no such message in the DBC") from None

    def frame(self, name: str, **signals: float) -> can.Message:
        """The can.Message for ``name`` with its CRC sealed (nothing is sent)."""
        msg = self.message(name)
        return can.Message(
            arbitration_id=msg.frame_id, data=dbc.encode(msg, signals), is_extended_id=msg.is_extended_frame
        )

    def send_frame(self, frame: can.Message) -> float:
        """Send a prepared frame; returns its timestamp (the clock's time just before sending)."""
        frame.timestamp = self.stamp(self.clock.wall())
        frame.is_rx = False
        try:
            self.bus.send(frame, timeout=0.2)
        except can.CanError as exc:
            raise LinkError(f"send 0x{frame.arbitration_id:03x} on {self.bus.channel_info}: {exc}") from exc
        msg = self._by_id.get(frame.arbitration_id)
        self.sent[msg.name if msg is not None and not frame.is_extended_id else "other"] += 1
        for tracer in self.tracers:
            tracer.on_message_received(frame)
        return float(frame.timestamp)

    def send(self, name: str, **signals: float) -> float:
        return self.send_frame(self.frame(name, **signals))

    def note(self, text: str) -> None:
        """An event for the trace (e.g. a fault the bench injected), stamped now."""
        t = self.clock.wall()
        for annotate in self.annotators:
            annotate(text, t)

    def receive(self, frame: can.Message) -> Decoded | None:
        """A frame from the bus: stamped, traced, decoded (or counted and None)."""
        frame.timestamp = self.stamp(float(frame.timestamp))
        frame.is_rx = True
        for tracer in self.tracers:
            tracer.on_message_received(frame)
        return self.decode(frame)

    def decode(self, frame: can.Message) -> Decoded | None:
        """Decode a received frame, or count why it cannot be and return None."""
        if frame.is_error_frame or frame.is_remote_frame:
            self.rejected["error_or_remote"] += 1
            return None
        msg = self._by_id.get(frame.arbitration_id)
        if msg is None or frame.is_extended_id != msg.is_extended_frame:
            self.rejected["unknown_id"] += 1
            return None
        fast = self._fast[frame.arbitration_id]
        try:
            signals = fast.decode(bytes(frame.data)) if fast is not None else dbc.decode(msg, bytes(frame.data))
        except dbc.FrameError as exc:
            self.rejected[exc.reason] += 1
            return None
        self.received[msg.name] += 1
        return Decoded(msg.name, signals, float(frame.timestamp))

    def recv(self, timeout: float) -> tuple[can.Message, Decoded | None] | None:
        """The next frame (raw, decoded-or-None), or None if none came within ``timeout`` s."""
        frame = self.bus.recv(timeout)
        if frame is None:
            return None
        return frame, self.receive(frame)
