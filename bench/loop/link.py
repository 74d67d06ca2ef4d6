"""CanLink: DBC-named frames over any python-can bus. Owns no configuration.

python-can is the backend layer (socketcan, virtual, PCAN, Kvaser, slcan ...);
this module only speaks in the names of ``dbc/heading.dbc``. Frames go through it
in blocks of records (:mod:`bench.loop.exchange`), a single frame as a block of one. A
frame that cannot be decoded is counted by reason and left out, never raised.
Timestamps are epoch seconds from the link's clock (python-can's convention).
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Callable
from typing import Any, NamedTuple

import can
import numpy as np
import numpy.typing as npt

from bench.contract import dbc
from bench.errors import LinkError
from bench.loop.clock import Clock, WallClock
from bench.loop.exchange import (
    CAN_EFF_FLAG,
    CAN_EFF_MASK,
    CAN_ERR_FLAG,
    CAN_RTR_FLAG,
    Frames,
    as_message,
    message_record,
    records,
)

RECV_BATCH = 256  # frames already waiting taken as one block (numpy's cost is per call)
STALL_BOUND_S = 2.0  # how long a send the link refuses is retried before the link is called failed


class Decoded(NamedTuple):
    name: str
    signals: dict[str, float]
    t_s: float  # the frame's timestamp (python-can: seconds, epoch-based)


def _add(counter: Counter[str], key: str, n: int | np.integer) -> None:
    """Count n more under key; a key is there only once something was counted (as one by one)."""
    if n:
        counter[key] += int(n)


class DecodedRows(NamedTuple):
    """The frames of one message in a block: their rows in the block, and their signals as columns."""

    rows: npt.NDArray[np.intp]
    signals: dict[str, npt.NDArray[np.float64]]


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
        self.stalls = 0  # sends the link refused at first and took within STALL_BOUND_S
        self._held: can.Message | None = None  # read past a recv's ``until_s``: the next recv's first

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

    def transmit(self, frame: can.Message) -> float:
        """Put a prepared frame on the bus (not traced nor counted: the caller's block records it); returns
        the clock's wall time just before it went. A link that refuses it for a moment (a full interface
        queue, python-can's slcan write timeout) is waited out for up to :data:`STALL_BOUND_S`, counted in
        ``stalls``; past that, LinkError: the link failed."""
        t_s = self.clock.wall()
        try:
            self.bus.send(frame, timeout=0.2)
        except can.CanError as exc:
            self.stalls += 1
            t_s = self._wait_out(frame, exc)
        return t_s

    def _wait_out(self, frame: can.Message, first: can.CanError) -> float:
        give_up = self.clock.now() + STALL_BOUND_S
        while self.clock.now() < give_up:
            self.clock.sleep(0.01)
            try:
                t_s = self.clock.wall()
                self.bus.send(frame, timeout=0.2)
                return t_s
            except can.CanError:
                continue
        raise LinkError(
            f"send 0x{frame.arbitration_id:03x} on {self.bus.channel_info}: the link refused it for "
            f"{STALL_BOUND_S:g} s ({first})"
        ) from first

    def send_frame(self, frame: can.Message) -> float:
        """Send a prepared frame, traced and counted as a block of one; returns its timestamp."""
        rows = records([message_record(frame, self.transmit(frame), rx=False)])
        self.take(rows)
        frame.timestamp = float(rows["t_s"][0])
        return frame.timestamp

    def send(self, name: str, **signals: float) -> float:
        return self.send_frame(self.frame(name, **signals))

    def note(self, text: str, t_s: float | None = None) -> None:
        """An event for the trace (e.g. a fault the bench injected), stamped ``t_s`` (epoch s; now)."""
        t = self.clock.wall() if t_s is None else t_s
        for annotate in self.annotators:
            annotate(text, t)

    def recv(self, timeout: float, until_s: float | None = None) -> tuple[Frames, dict[str, DecodedRows]] | None:
        """The next frame, and up to :data:`RECV_BATCH` more that are already waiting, as one block, taken
        (:meth:`take`: stamped, traced, counted, decoded); None if none came within ``timeout`` s.
        ``until_s``: only frames the interface stamped at or before it (epoch s); the first one after is
        kept for the next call (None, and no wait, if it is the next frame)."""
        frame = self.recv_frame(timeout)
        if frame is None:
            return None
        if until_s is not None and frame.timestamp > until_s:
            self._held = frame
            return None
        rows = [message_record(frame, float(frame.timestamp), rx=True)]
        while len(rows) < RECV_BATCH and (more := self.bus.recv(0.0)) is not None:
            if until_s is not None and more.timestamp > until_s:
                self._held = more
                break
            rows.append(message_record(more, float(more.timestamp), rx=True))
        frames = records(rows)
        return frames, self.take(frames)

    def recv_frame(self, timeout: float) -> can.Message | None:
        """The next frame as python-can gives it (one a bounded :meth:`recv` read past first), not taken."""
        frame, self._held = self._held, None
        return frame if frame is not None else self.bus.recv(timeout)

    @property
    def holds_frame(self) -> bool:
        """A frame read past a bounded :meth:`recv` waits in the link (an exchange that reads the socket itself
        must come after it)."""
        return self._held is not None

    # ------------------------------------------------------------- blocks (bench.loop.exchange)
    def take(self, frames: Frames) -> dict[str, DecodedRows]:
        """A block of records, in the order the bench saw them: stamped (in place), traced, counted and
        decoded. Returns the received frames that decode, by message name."""
        if frames.shape[0] == 0:
            return {}
        t = np.maximum.accumulate(np.maximum(frames["t_s"], self._last_t_s))
        frames["t_s"] = np.round(t, 6)
        self._last_t_s = float(frames["t_s"][-1])
        for tracer in self.tracers:
            write_block = getattr(tracer, "write_block", None)
            if write_block is not None:
                write_block(frames)
            else:  # a python-can listener of the caller's
                for row in frames:
                    tracer.on_message_received(as_message(row))
        cid = frames["can_id"]
        rx = frames["rx"] == 1
        plain = (cid & (CAN_EFF_FLAG | CAN_RTR_FLAG | CAN_ERR_FLAG)) == 0
        ids = cid & CAN_EFF_MASK
        for frame_id, count in zip(*np.unique(ids[~rx & plain], return_counts=True), strict=True):
            msg = self._by_id.get(int(frame_id))
            self.sent[msg.name if msg is not None else "other"] += int(count)
        _add(self.sent, "other", np.count_nonzero(~rx & ~plain))
        _add(self.rejected, "error_or_remote", np.count_nonzero(rx & (cid & (CAN_RTR_FLAG | CAN_ERR_FLAG) != 0)))
        out: dict[str, DecodedRows] = {}
        rx_plain = rx & plain
        known = np.zeros(frames.shape[0], dtype=bool)
        for frame_id in np.unique(ids[rx_plain]):
            msg = self._by_id.get(int(frame_id))
            if msg is None or msg.is_extended_frame:
                continue
            rows = np.flatnonzero(rx_plain & (ids == frame_id))
            known[rows] = True
            out[msg.name] = self._decode(msg, frames, rows)
            _add(self.received, msg.name, len(out[msg.name].rows))
        extended = rx & ((cid & CAN_EFF_FLAG) != 0) & ((cid & (CAN_RTR_FLAG | CAN_ERR_FLAG)) == 0)
        _add(self.rejected, "unknown_id", np.count_nonzero(rx_plain & ~known) + np.count_nonzero(extended))
        return out

    def _decode(self, msg: Any, frames: Frames, rows: npt.NDArray[np.intp]) -> DecodedRows:
        """The rows of one message: those of its length whose CRC holds, decoded (the others counted)."""
        right_length = frames["dlc"][rows] == msg.length
        _add(self.rejected, "length", np.count_nonzero(~right_length))
        rows = rows[right_length]
        fast = self._fast[msg.frame_id]
        if fast is not None:
            signals, ok = fast.decode_many(frames["data"][rows])
            _add(self.rejected, "checksum", np.count_nonzero(~ok))
            return DecodedRows(rows[ok], {k: v[ok] for k, v in signals.items()})
        good, columns = [], []
        for r in rows:
            try:
                columns.append(dbc.decode(msg, bytes(frames["data"][r][: msg.length])))
                good.append(r)
            except dbc.FrameError as exc:
                self.rejected[exc.reason] += 1
        names = [s.name for s in msg.signals]
        return DecodedRows(
            np.asarray(good, dtype=np.intp), {n: np.asarray([c[n] for c in columns], dtype=np.float64) for n in names}
        )
