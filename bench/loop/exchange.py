"""The per-sample exchange in blocks: the one seam of a run's sample phase.

A block is samples k0..k1: their INTEG_COUNTS payloads go to the unit and every frame
both ways comes back as one record (:data:`FRAME_DTYPE`, in the order the bench saw
them), which the link, the trace and the monitor then take in bulk. Three kinds:

* :class:`NativeExchange`: python-can's own SocketCAN socket driven by the bench's C loop
  (``bench/native/hcx.c``, ``build/libhcx.so``): a window of samples in flight, replies
  matched by sequence number, or absolute 100 Hz deadlines; python-can opens, configures
  and owns the socket, and remains the path of every frame outside the per-sample phase.
* the in-process unit's own (:meth:`bench.unit.direct.DirectBus.lockstep`), on its
  simulated clock;
* :class:`~bench.loop.frame_exchange.FrameExchange`: frame by frame through python-can, for
  every other interface and for runs with faults injected.

Record fields: ``t_s`` epoch seconds (as python-can stamps),
``can_id`` the Linux can_id (``CAN_EFF_FLAG`` / ``CAN_RTR_FLAG`` / ``CAN_ERR_FLAG`` kept),
``k`` the sample a sent INTEG_COUNTS frame carries (:data:`NO_SAMPLE` otherwise), ``rx``
1 for a frame received, ``dlc``, ``data``.
"""

from __future__ import annotations

import ctypes
import os
import socket
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import NamedTuple, Protocol

import can
import numpy as np
import numpy.typing as npt

from bench.errors import LinkError
from bench.paths import BUILD

FRAME_DTYPE = np.dtype(
    [
        ("t_s", "<f8"),
        ("can_id", "<u4"),
        ("k", "<u4"),
        ("rx", "u1"),
        ("dlc", "u1"),
        ("data", "u1", (8,)),
        ("pad", "u1", (6,)),
    ]
)
NO_SAMPLE = 0xFFFFFFFF
SO_RXQ_OVFL = getattr(socket, "SO_RXQ_OVFL", 40)  # Linux's values (Python names neither)
SO_RCVBUFFORCE = getattr(socket, "SO_RCVBUFFORCE", 33)
CAN_EFF_FLAG = 0x80000000
CAN_RTR_FLAG = 0x40000000
CAN_ERR_FLAG = 0x20000000
CAN_EFF_MASK = 0x1FFFFFFF

Frames = npt.NDArray[np.void]
#: frames taken at once of what is already waiting: a unit that keeps more coming without a pause floods the
#: bus (at 1 Mbit/s a waiting queue empties far sooner), and the bench would never get to send
MAX_WAITING_FRAMES = 20000


class Event(NamedTuple):
    """Something the bench did to the samples (a fault), before record ``row`` of its block."""

    row: int
    k: int
    t_s: float  # epoch seconds
    text: str


@dataclass
class Block:
    """What one block of the exchange did."""

    frames: Frames
    sent: int = 0  # samples sent
    answered: int = 0  # samples whose reply completed (lockstep)
    missing: int = 0  # lockstep: samples given up after the reply timeout
    late: int = 0  # realtime: sends more than half a period late
    rx_overflow: int = 0  # the socket's drops since it was opened, as of the block's last frame (SO_RXQ_OVFL)
    rx_overflow_first: int = 0  # the same, as the block's first frame received carried it
    stopped: bool = False  # lockstep: too many consecutive samples without a reply
    error: str = ""  # what failed (a system call, the record running short); "" if nothing
    events: list[Event] = field(default_factory=list)  # faults injected (the frame exchange)
    configs: int = 0  # HC_CONFIG frames among the records (a config fault)
    attempts_s: list[float] | None = None  # realtime, frame by frame: when each sample was due out (run's now())
    exception: BaseException | None = None  # what stopped the block (the runner raises it after taking the block)


Payloads = npt.NDArray[np.uint8]  # (n, 8): the INTEG_COUNTS payloads of a block's samples


@dataclass(frozen=True)
class Flow:
    """Lockstep's flow control: at most ``window`` samples without a reply in flight, each reply waited for
    ``reply_s``, the block stopped after ``max_missing`` samples in a row without one."""

    window: int = 16
    reply_s: float = 1.0
    max_missing: int = 20


class Exchange(Protocol):
    """Sends a block of samples and records the frames both ways."""

    def lockstep(self, k0: int, payloads: Payloads, due_s: float, period_s: float, flow: Flow) -> Block:
        """Samples k0.. as ``flow`` lets them go; sample k0 + j is due at ``due_s`` + j ``period_s`` on the
        run's clock (a simulated clock moves on to it; a wall clock's lockstep goes as fast as the unit
        answers)."""
        ...

    def realtime(self, k0: int, payloads: Payloads, t0_s: float, period_s: float) -> Block:
        """Samples k0.. at the absolute deadlines t0_s + (k - k0) period_s on the run's clock."""
        ...


class _Params(ctypes.Structure):
    _fields_ = [
        ("fd", ctypes.c_int),
        *((name, ctypes.c_uint32) for name in ("sample_id", "reply_id", "window", "max_missing")),
        *((name, ctypes.c_int64) for name in ("reply_timeout_ns", "period_ns", "t0_ns")),
    ]


class _Result(ctypes.Structure):
    _fields_ = [
        *(
            (name, ctypes.c_uint32)
            for name in ("sent", "answered", "missing", "late", "rx_overflow", "rx_overflow_first")
        ),
        ("error", ctypes.c_int32),
        ("stopped", ctypes.c_uint32),
    ]


LIB_PATH = Path(os.environ.get("HCX_LIB", BUILD / "libhcx.so"))
_lib: ctypes.CDLL | None = None


def library() -> ctypes.CDLL:
    """``build/libhcx.so`` (``make`` builds it), its record layout checked against :data:`FRAME_DTYPE`."""
    global _lib
    if _lib is not None:
        return _lib
    if not LIB_PATH.exists():
        raise LinkError(f"{LIB_PATH}: the bench's native exchange is not built (run make)")
    lib = ctypes.CDLL(str(LIB_PATH))
    lib.hcx_frame_size.restype = ctypes.c_size_t
    if lib.hcx_frame_size() != FRAME_DTYPE.itemsize:
        raise LinkError(f"{LIB_PATH}: hcx_frame_t is {lib.hcx_frame_size()} bytes, FRAME_DTYPE {FRAME_DTYPE.itemsize}")
    size_t, ptr, u32 = ctypes.c_size_t, ctypes.c_void_p, ctypes.c_uint32
    lib.hcx_exchange.argtypes = [ctypes.POINTER(_Params), u32, u32, ptr, ptr, size_t, ctypes.POINTER(_Result)]
    lib.hcx_exchange.restype = size_t
    # the trace's lines (bench.output.trace)
    lib.hcx_format_log.argtypes = [ptr, size_t, ctypes.c_char_p, ptr, size_t]
    lib.hcx_format_log.restype = size_t
    lib.hcx_format_asc.argtypes = [ptr, size_t, ctypes.c_double, ctypes.c_uint, ptr, size_t]
    lib.hcx_format_asc.restype = size_t
    # the bits on the wire (bench.loop.bus_stats)
    lib.hcx_block_bits.argtypes = [ptr, size_t, ptr]
    lib.hcx_block_bits.restype = ctypes.c_uint64
    _lib = lib
    return lib


#: The bench's socket's receive buffer: 2 s of a fully loaded 1 Mbit/s bus (a CAN frame takes ~1 KB of it).
RCVBUF_BYTES = 16 << 20


def watch_drops(fd: int) -> int:
    """Turn on SO_RXQ_OVFL on the bench's SocketCAN socket (the kernel then says, with each frame, how many
    it dropped) and give it a receive buffer of :data:`RCVBUF_BYTES` (SO_RCVBUFFORCE as root, else up
    to net.core.rmem_max). Returns the buffer the kernel granted, bytes."""
    s = socket.socket(fileno=os.dup(fd))  # the same socket: options set on it are the bus's
    try:
        s.setsockopt(socket.SOL_SOCKET, SO_RXQ_OVFL, 1)
        try:
            s.setsockopt(socket.SOL_SOCKET, SO_RCVBUFFORCE, RCVBUF_BYTES)
        except OSError:
            s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, RCVBUF_BYTES)
        return int(s.getsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF))
    finally:
        os.close(s.detach())


def record_capacity(n: int) -> int:
    """Records a block of n samples may need: each sample, its two replies, and what the unit sends on its
    own in the meantime (heartbeat, health, counter rounds) with room to spare."""
    return 4 * n + 2048


class NativeExchange:
    """The C loop on ``bus``'s SocketCAN socket (python-can's :class:`can.interfaces.socketcan.SocketcanBus`).

    The C call releases the GIL: the runner overlaps it with the processing of the block before."""

    def __init__(self, bus: can.BusABC, sample_id: int, reply_id: int) -> None:
        self._lib = library()
        self._fd = bus.fileno()
        self._sample_id, self._reply_id = sample_id, reply_id
        self.rcvbuf = watch_drops(self._fd)

    def _run(self, params: _Params, k0: int, payloads: Payloads) -> Block:
        data = np.ascontiguousarray(payloads, dtype=np.uint8)
        n = data.shape[0]
        out = np.zeros(record_capacity(n), dtype=FRAME_DTYPE)
        res = _Result()
        got = self._lib.hcx_exchange(
            ctypes.byref(params), k0, n, data.ctypes.data, out.ctypes.data, out.shape[0], ctypes.byref(res)
        )
        error = ""
        if res.error:
            error = os.strerror(res.error) if res.error != 28 else "more frames than the block's record holds"
        return Block(
            out[:got],
            res.sent,
            res.answered,
            res.missing,
            res.late,
            res.rx_overflow,
            res.rx_overflow_first,
            bool(res.stopped),
            error,
        )

    def lockstep(self, k0: int, payloads: Payloads, due_s: float, period_s: float, flow: Flow) -> Block:
        window = max(1, flow.window)
        p = _Params(
            self._fd, self._sample_id, self._reply_id, window, flow.max_missing, round(flow.reply_s * 1e9), 0, 0
        )
        return self._run(p, k0, payloads)

    def realtime(self, k0: int, payloads: Payloads, t0_s: float, period_s: float) -> Block:
        # the run's clock is time.perf_counter, which is CLOCK_MONOTONIC on Linux
        p = _Params(self._fd, self._sample_id, self._reply_id, 0, 0, 0, round(period_s * 1e9), round(t0_s * 1e9))
        return self._run(p, k0, payloads)


def native_for(bus: can.BusABC, sample_id: int, reply_id: int) -> NativeExchange | None:
    """The native exchange for a python-can SocketCAN bus (None for any other interface, or without
    ``build/libhcx.so``, or with ``HC_BENCH_NATIVE=0`` to force the frame exchange)."""
    if os.environ.get("HC_BENCH_NATIVE", "1") == "0":
        return None
    try:
        from can.interfaces.socketcan import SocketcanBus
    except ImportError:  # pragma: no cover - python-can always has it
        return None
    if not isinstance(bus, SocketcanBus) or not LIB_PATH.exists():
        return None
    return NativeExchange(bus, sample_id, reply_id)


Record = tuple[float, int, int, int, int, bytes]  # t_s, can_id, k, rx, dlc, data


def linux_can_id(frame: can.Message) -> int:
    """The Linux can_id of a python-can message (its flags in the top bits)."""
    cid = int(frame.arbitration_id)
    if frame.is_extended_id:
        cid |= CAN_EFF_FLAG
    if frame.is_remote_frame:
        cid |= CAN_RTR_FLAG
    if frame.is_error_frame:
        cid |= CAN_ERR_FLAG
    return cid


def records(rows: Sequence[Record]) -> npt.NDArray[np.void]:
    """Rows as :data:`~bench.loop.exchange.FRAME_DTYPE` records."""
    out = np.zeros(len(rows), dtype=FRAME_DTYPE)
    if rows:
        t, cid, k, rx, dlc, data = zip(*rows, strict=True)
        out["t_s"], out["can_id"], out["k"], out["rx"], out["dlc"] = t, cid, k, rx, dlc
        out["data"] = np.frombuffer(b"".join(d.ljust(8, b"\0")[:8] for d in data), dtype=np.uint8).reshape(-1, 8)
    return out


def message_record(frame: can.Message, t_s: float, rx: bool, k: int = NO_SAMPLE) -> Record:
    data = bytes(frame.data)
    return (t_s, linux_can_id(frame), k, int(rx), min(len(data), 8), data)


def as_message(row: np.void, channel: str | None = None) -> can.Message:
    """One record as a python-can message (for a tracer without a bulk writer)."""
    cid = int(row["can_id"])
    dlc = int(row["dlc"])
    return can.Message(
        timestamp=float(row["t_s"]),
        arbitration_id=cid & CAN_EFF_MASK,
        is_extended_id=bool(cid & CAN_EFF_FLAG),
        is_remote_frame=bool(cid & CAN_RTR_FLAG),
        is_error_frame=bool(cid & CAN_ERR_FLAG),
        dlc=dlc,
        data=bytes(row["data"][:dlc]),
        is_rx=bool(row["rx"]),
        channel=channel,
    )
