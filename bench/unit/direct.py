"""The C core as a unit on a python-can bus, in-process, for runs and tests without SocketCAN.

* :class:`DirectBus`: the bus is the core itself, called in the bench's thread, on a simulated
  clock (``bench run --in-process``, the studies, most tests).
* :class:`VirtualUnit`: a thread on python-can's ``virtual`` interface that feeds every frame it
  receives to :class:`~bench.unit.core.Core` and sends the replies, on the host's monotonic clock.

The same frames, DBC and core as the real ``hc_unit`` process. The core's time is microseconds.
"""

from __future__ import annotations

import hashlib
import struct
import threading
import time
from collections import deque
from collections.abc import Callable, Iterator
from contextlib import contextmanager

import can
import numpy as np

from bench.contract import dbc
from bench.errors import UnitError
from bench.loop.clock import Clock, SimClock
from bench.loop.exchange import (
    FRAME_DTYPE,
    NO_SAMPLE,
    Block,
    Exchange,
    Flow,
    Payloads,
    message_record,
    native_for,
    records,
)
from bench.loop.watchdog import SimWatchdog
from bench.unit import core
from bench.unit.core import Core
from bench.unit.transcript import Transcript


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
                    self._send(self.core.handle_frame(_now_us(), core.frame_key(msg), bytes(msg.data)))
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


#: How often the in-process unit's clock is polled while the bench waits: its shortest status period's tenth.
POLL_STEP_US = 10_000


ANY_FLOW = Flow()  # the core answers every sample at once: no flow to control


class DirectBus(can.BusABC):
    """A python-can bus whose far end is the C core itself, called in this thread: every frame sent is
    handed to ``hc_handle_frame`` and its replies are what ``recv`` returns.

    No threads and no wall clock: the unit's time is ``clock``, a :class:`SimClock` the bench's loop
    shares. ``recv(timeout)`` with nothing queued lets ``timeout`` pass on it (so a timeout costs
    nothing), and what the core schedules for the time reached (heartbeat, health, counters) comes in.
    The frames, the DBC, the core and the monitor are those of a bus run; only the bus is left out,
    which makes long studies fast and repeatable.
    """

    def __init__(
        self, channel: str = "direct", clock: SimClock | None = None, transcript: Transcript | None = None
    ) -> None:
        super().__init__(channel=channel)
        self.clock = clock if clock is not None else SimClock()
        #: every call made to the core and its answer (None: not kept): bench mutate's replay of a case
        self.transcript = transcript
        self.core = self._new_core()
        self._polled_us = self.clock.now_us()  # the unit's own clock, polled to here
        self._queue: deque[can.Message] = deque()
        self.channel_info = "C core in-process (direct)"
        db = dbc.load()
        self.sample_id = db.get_message_by_name("INTEG_COUNTS").frame_id
        self.reply_id = db.get_message_by_name("ATTITUDE_TILT").frame_id  # the last frame of a reply
        self.watchdog = SimWatchdog()  # the bench's stalls: only those frozen on purpose (freeze)
        self._freezes: list[tuple[int, float, bool, bool]] = []
        #: every frame the unit emits, in order, with the unit's time of it, hashed (None: not kept); bench
        #: mutate's trace identity: two cores whose runs hash the same emitted the same frames at the same times
        self.emitted: hashlib._Hash | None = None

    def _new_core(self) -> Core:
        now_us = self.clock.now_us()
        if self.transcript is not None:
            self.transcript.new(now_us)
        return Core(now_us)

    def freeze(self, before_sample: int, seconds: float, *, bench: bool, unit: bool) -> None:
        """Before sample ``before_sample`` goes, ``seconds`` pass with the bench, the unit or both frozen (as
        SIGSTOP freezes a process): a frozen bench is a stall its watchdog sees, while the unit it left
        running keeps its periodic frames coming, stamped on time; a frozen unit sends nothing meanwhile."""
        self._freezes.append((before_sample, seconds, bench, unit))
        self._freezes.sort()

    def _frozen(self, seconds: float, bench: bool, unit: bool) -> None:
        t0 = self.clock.wall()
        end_us = self.clock.now_us() + round(seconds * 1e6)
        if unit:
            self._polled_us = end_us  # nothing of the unit's own comes in the meantime
        else:
            self._poll(end_us)
        self.clock.sleep(seconds)
        if bench:
            self.watchdog.add(t0, self.clock.wall())

    def _push(self, frames: list[tuple[int, bytes]], t: float | None = None) -> None:
        t = self.clock.wall() if t is None else t
        if self.emitted is not None:  # at the simulated time, in us (the epoch is the host's time at the start)
            t_us = round((t - self.clock.epoch_s) * 1e6)
            for frame_id, data in frames:
                self.emitted.update(struct.pack("<qIB", t_us, frame_id, len(data)) + data)
        for frame_id, data in frames:
            self._queue.append(can.Message(arbitration_id=frame_id, data=data, is_extended_id=False, timestamp=t))

    def _poll(self, now_us: int) -> None:
        """What the core schedules up to ``now_us``, polled every POLL_STEP_US on the way (a real unit keeps its
        periodic frames coming on its own clock while the bench pauses or sleeps), then at ``now_us``."""
        t = self._polled_us + POLL_STEP_US
        while t < now_us:
            self._push(self._polled(t), self.clock.epoch_s + t / 1e6)
            t += POLL_STEP_US
        self._push(self._polled(now_us))
        self._polled_us = max(self._polled_us, now_us)

    def _polled(self, now_us: int) -> list[tuple[int, bytes]]:
        out = self.core.poll(now_us)
        if self.transcript is not None:
            self.transcript.poll(now_us, out)
        return out

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        now_us = self.clock.now_us()
        self._poll(now_us)  # what fell due before this frame
        key, data = core.frame_key(msg), bytes(msg.data)
        out = self.core.handle_frame(now_us, key, data)
        if self.transcript is not None:
            self.transcript.frame(now_us, key, data, out)
        self._push(out)

    def recv(self, timeout: float | None = None) -> can.Message | None:
        """The next reply; with none queued, ``timeout`` passes on the simulated clock (python-can's own
        ``recv`` would wait for it on the wall clock)."""
        if not self._queue:
            self._poll(self.clock.now_us())
        if not self._queue and timeout:
            self.clock.sleep(timeout)
            self._poll(self.clock.now_us())
        return self._queue.popleft() if self._queue else None

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        return self.recv(timeout), False

    # -- the runner's exchange in blocks (bench.loop.exchange.Exchange)
    def lockstep(self, k0: int, payloads: Payloads, due_s: float, period_s: float, flow: Flow = ANY_FLOW) -> Block:
        """Samples k0.. each at its due time (``due_s`` + j period, never before now): the frames a lockstep
        run of :meth:`send` and :meth:`recv` gives, in one call to the core (a planned :meth:`freeze` between)."""
        n = payloads.shape[0]
        ahead = [f for f in self._freezes if k0 <= f[0] < k0 + n]
        if not ahead:
            return self._lockstep(k0, payloads, due_s, period_s)
        at, seconds, bench, unit = ahead[0]
        self._freezes.remove(ahead[0])
        parts = [self._lockstep(k0, payloads[: at - k0], due_s, period_s)] if at > k0 else []
        self._frozen(seconds, bench, unit)
        queued = [message_record(m, float(m.timestamp), True) for m in self._queue]
        self._queue.clear()
        parts.append(Block(records(queued)))
        rest = self.lockstep(at, payloads[at - k0 :], due_s + (at - k0) * period_s, period_s, flow)
        parts.append(rest)
        return Block(
            np.concatenate([b.frames for b in parts]),
            sent=sum(b.sent for b in parts),
            answered=sum(b.answered for b in parts),
            missing=sum(b.missing for b in parts),
        )

    def _lockstep(self, k0: int, payloads: Payloads, due_s: float, period_s: float) -> Block:
        if self._queue:  # frames of the procedure not yet taken come first
            raise RuntimeError("DirectBus.lockstep with replies still queued: drain the bus first")
        n = payloads.shape[0]
        t_s = np.maximum.accumulate(np.maximum(due_s + np.arange(n) * period_s, self.clock.now()))
        now_us = np.round(t_s * 1e6).astype(np.int64)
        ids = np.full(n, self.sample_id, dtype=np.uint32)
        tx, src, done = self.core.handle_frames(now_us, ids, payloads)
        if self.transcript is not None:
            self.transcript.frames(now_us, ids, payloads, (tx, src, done))
        if done < n:  # a core that keeps its batch call's contract cannot: the unit's fault, said as such
            raise UnitError(f"the core took {done} of {n} frames in one batch call (hc_handle_frames)")
        if src.shape[0] and (int(src.max()) >= n or bool(np.any(np.diff(src.astype(np.int64)) < 0))):
            raise UnitError("the core's batch call (hc_handle_frames) gave replies for frames it was not given")
        out = np.zeros(n + tx.shape[0], dtype=FRAME_DTYPE)
        pos_tx = np.arange(n) + np.searchsorted(src, np.arange(n), side="left")
        pos_rx = np.arange(tx.shape[0]) + src.astype(np.int64) + 1
        wall = self.clock.epoch_s + t_s
        out["t_s"][pos_tx] = wall
        out["can_id"][pos_tx] = self.sample_id
        out["k"][pos_tx] = np.arange(k0, k0 + n)
        out["dlc"][pos_tx] = 8
        out["data"][pos_tx] = payloads
        out["t_s"][pos_rx] = wall[src]
        out["can_id"][pos_rx] = tx["id"]
        out["k"][pos_rx] = NO_SAMPLE
        out["rx"][pos_rx] = 1
        out["dlc"][pos_rx] = tx["len"]
        out["data"][pos_rx] = tx["data"]
        if self.emitted is not None:
            self.emitted.update(now_us[src].tobytes())  # the fields, not the records (their padding is the C's)
            for name in ("id", "len", "data"):
                self.emitted.update(np.ascontiguousarray(tx[name]).tobytes())
        self.clock.catch_up(float(t_s[-1]))
        self._polled_us = max(self._polled_us, int(now_us[-1]))
        replies = int(np.count_nonzero(tx["id"] == self.reply_id))
        return Block(out, sent=n, answered=replies, missing=n - replies)

    def realtime(self, k0: int, payloads: Payloads, t0_s: float, period_s: float) -> Block:
        return self.lockstep(k0, payloads, t0_s, period_s)

    def restart(self) -> None:
        """Power-cycle the unit: a new core, in IDLE, saying RESTARTED."""
        self.core = self._new_core()
        self._polled_us = self.clock.now_us()

    def shutdown(self) -> None:
        super().shutdown()


#: The bench's end of a loop: a bus, the clock its unit runs on, how to restart the unit, and whether the
#: unit process is still alive (None where there is no process to restart or watch).
Loop = tuple[can.BusABC, Clock, Callable[[], None] | None, Callable[[], bool] | None]


@contextmanager
def in_process(emitted: hashlib._Hash | None = None, transcript: Transcript | None = None) -> Iterator[Loop]:
    """The C core in-process behind a :class:`DirectBus`, on its simulated clock; ``emitted``: the hash its
    emitted frames go into (:attr:`DirectBus.emitted`); ``transcript``: where its calls to the core go."""
    direct = DirectBus(transcript=transcript)
    direct.emitted = emitted
    try:
        yield direct, direct.clock, direct.restart, None
    finally:
        direct.shutdown()


def exchange_for(bus: can.BusABC) -> tuple[Exchange | None, bool]:
    """The fast exchange for ``bus`` and whether it runs in a thread of its own: the in-process core's own
    (on its simulated clock, in the bench's thread), the native loop on python-can's SocketCAN socket,
    or None for every other interface (the runner then goes frame by frame: bench.loop.frame_exchange)."""
    if isinstance(bus, DirectBus):
        # a DirectBus whose send or recv is changed (a test's lossy bus) goes frame by frame through them
        plain = type(bus).send is DirectBus.send and type(bus).recv is DirectBus.recv
        return (bus, False) if plain else (None, False)
    db = dbc.load()
    native = native_for(
        bus, db.get_message_by_name("INTEG_COUNTS").frame_id, db.get_message_by_name("ATTITUDE_TILT").frame_id
    )
    return native, native is not None
