"""The bench watches its own scheduling: a stall is a stretch of time in which the bench (its process, or
the whole machine or VM it runs in) was not scheduled, so that nothing it saw or did not see in it can be
held against the unit.

* :class:`HostWatchdog`: threads of the bench's C (``bench/native/hcw.c``, in ``build/libhcx.so``), one on
  each CPU, that ask to wake every :data:`PERIOD_S` and record each wake-up later than :data:`THRESHOLD_S`,
  as ``cyclictest`` measures a host. They run for the whole of a run on a real bus, beside the exchange: in
  the VM beside the unit, so a stall of the whole VM, or of the vCPU the unit was on, is seen.
* :class:`SimWatchdog`: the in-process core's, on the simulated clock: the host's scheduling is nobody's
  there; a test freezes the bench on purpose (:meth:`bench.unit.direct.DirectBus.freeze`).

Times are epoch seconds, as the frames' receive stamps are. A stall is :class:`Stall` (start, end).
"""

from __future__ import annotations

import ctypes
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol

from bench.errors import LinkError

PERIOD_S = 0.01  # how often the watchdog asks to wake
THRESHOLD_S = 0.1  # a wake-up this much later than asked is a stall (shorter ones move no verdict)


@dataclass(frozen=True)
class Stall:
    start_s: float  # epoch s: when the bench was due to wake
    end_s: float  # epoch s: when it woke
    what: str = "bench"  # "bench": the bench was not scheduled; "unit": the unit process waited for a CPU

    @property
    def length_s(self) -> float:
        return self.end_s - self.start_s


def merged(stalls: list[Stall]) -> list[Stall]:
    """The stalls of every CPU as one timeline: overlapping ones (a whole VM held up is a stall on each of its
    vCPUs) made one."""
    out: list[Stall] = []
    for s in sorted(stalls, key=lambda x: x.start_s):
        if out and s.start_s <= out[-1].end_s and s.what == out[-1].what:
            out[-1] = Stall(out[-1].start_s, max(out[-1].end_s, s.end_s), s.what)
        else:
            out.append(s)
    return out


def overlap_s(stalls: list[Stall], t0_s: float, t1_s: float) -> float:
    """How much of [t0_s, t1_s] the bench was stalled for."""
    return sum(max(0.0, min(s.end_s, t1_s) - max(s.start_s, t0_s)) for s in stalls)


def within(stalls: list[Stall], t0_s: float, t1_s: float) -> Stall | None:
    """The longest stall that overlaps [t0_s, t1_s], or None."""
    hit = [s for s in stalls if s.start_s < t1_s and s.end_s > t0_s]
    return max(hit, key=lambda s: s.length_s) if hit else None


@dataclass
class Record:
    """What a watchdog saw over a run: its stalls (the first :data:`MAX_LISTED`), their count and total."""

    source: str  # "host" (the bench's C thread), "simulated" (the in-process core's clock), "none"
    period_s: float = PERIOD_S
    threshold_s: float = THRESHOLD_S
    stalls: list[Stall] = field(default_factory=list)
    count: int = 0
    total_s: float = 0.0
    wakes: int = 0
    # the unit process's waits for a CPU (where the bench started it on this machine: /proc/PID/schedstat), each
    # sampling interval's wait as one stretch at its end
    unit_waits: list[Stall] = field(default_factory=list)

    def judged(self) -> list[Stall]:
        """Every stretch in which this machine did not run the bench, or the unit process it started."""
        return sorted([*self.stalls, *self.unit_waits], key=lambda s: s.start_s)

    def to_dict(self) -> dict[str, Any]:
        longest = max(self.stalls, key=lambda s: s.length_s) if self.stalls else None
        return {
            "source": self.source,
            "period_s": self.period_s,
            "threshold_s": self.threshold_s,
            "count": self.count,
            "total_s": self.total_s,
            "longest_s": longest.length_s if longest else 0.0,
            "longest_at_s": longest.start_s if longest else None,
            "wakes": self.wakes,
            "stalls": [[s.start_s, s.end_s] for s in self.stalls],
            "unit_waits": [[s.start_s, s.end_s] for s in self.unit_waits],
        }

    @staticmethod
    def from_dict(d: dict[str, Any]) -> Record:
        stalls = [Stall(float(a), float(b)) for a, b in d.get("stalls", [])]
        waits = [Stall(float(a), float(b), "unit") for a, b in d.get("unit_waits", [])]
        return Record(
            source=str(d.get("source", "none")),
            period_s=float(d.get("period_s", PERIOD_S)),
            threshold_s=float(d.get("threshold_s", THRESHOLD_S)),
            stalls=stalls,
            count=int(d.get("count", len(stalls))),
            total_s=float(d.get("total_s", sum(s.length_s for s in stalls))),
            wakes=int(d.get("wakes", 0)),
            unit_waits=waits,
        )


MAX_LISTED = 4096  # the C side's HCW_MAX_STALLS


class Watchdog(Protocol):
    def start(self) -> None: ...

    def stop(self) -> None: ...

    def record(self) -> Record:
        """The stalls so far."""
        ...

    def stalled_s(self) -> float:
        """The bench's stalled time so far, s (what a timeout of the bench's leaves out)."""
        ...


class _Stall(ctypes.Structure):
    _fields_ = [
        ("start_s", ctypes.c_double),
        ("end_s", ctypes.c_double),
        ("cpu", ctypes.c_int32),
        ("pad", ctypes.c_int32),
    ]


class HostWatchdog:
    """The bench's C watchdog thread (one per process)."""

    def __init__(self, period_s: float = PERIOD_S, threshold_s: float = THRESHOLD_S) -> None:
        from bench.loop.exchange import library

        self._lib = library()
        self._lib.hcw_start.argtypes = [ctypes.c_int64, ctypes.c_int64]
        self._lib.hcw_start.restype = ctypes.c_int
        self._lib.hcw_stalls.argtypes = [
            ctypes.POINTER(_Stall),
            ctypes.c_size_t,
            ctypes.POINTER(ctypes.c_int64),
            ctypes.POINTER(ctypes.c_uint64),
        ]
        self._lib.hcw_stalls.restype = ctypes.c_size_t
        self._lib.hcw_stalled_ns.restype = ctypes.c_int64
        self.period_s, self.threshold_s = period_s, threshold_s
        self._on = False

    def start(self) -> None:
        rc = self._lib.hcw_start(round(self.period_s * 1e9), round(self.threshold_s * 1e9))
        if rc:
            raise LinkError(f"the bench's watchdog could not start (errno {rc})")
        self._on = True

    def stop(self) -> None:
        if self._on:
            self._lib.hcw_stop()
            self._on = False

    def record(self) -> Record:
        out = (_Stall * MAX_LISTED)()
        total, wakes = ctypes.c_int64(), ctypes.c_uint64()
        count = int(self._lib.hcw_stalls(out, MAX_LISTED, ctypes.byref(total), ctypes.byref(wakes)))
        stalls = merged([Stall(out[i].start_s, out[i].end_s) for i in range(min(count, MAX_LISTED))])
        return Record(
            "host", self.period_s, self.threshold_s, stalls, len(stalls), total.value * 1e-9, int(wakes.value)
        )

    def stalled_s(self) -> float:
        return float(self._lib.hcw_stalled_ns()) * 1e-9


class SimWatchdog:
    """The in-process core's: stalls only where the bench was frozen on purpose (:meth:`add`)."""

    def __init__(self) -> None:
        self._stalls: list[Stall] = []

    def start(self) -> None:
        pass

    def stop(self) -> None:
        pass

    def add(self, start_s: float, end_s: float) -> None:
        self._stalls.append(Stall(start_s, end_s))

    def record(self) -> Record:
        total = sum(s.length_s for s in self._stalls)
        return Record("simulated", 0.0, 0.0, list(self._stalls), len(self._stalls), total, 0)

    def stalled_s(self) -> float:
        return sum(s.length_s for s in self._stalls)


SCHED_PERIOD_S = 0.05  # how often the unit process's schedstat is read
UNIT_WAIT_KEPT_S = 0.05  # a sampling interval's wait for a CPU this long is kept


class UnitWaits:
    """The waits for a CPU of the unit processes this bench started on its own machine (``bench/unit/process``),
    read from ``/proc/PID/schedstat`` (its second field: ns on a run queue) every :data:`SCHED_PERIOD_S` by a
    thread: a unit process that was runnable and not run is the machine's, not the unit's software."""

    def __init__(self, pids: Callable[[], list[int]]) -> None:
        self._pids = pids
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, name="unit-schedstat", daemon=True)
        self.waits: list[Stall] = []

    @staticmethod
    def waited_ns(pid: int) -> int | None:
        try:
            with open(f"/proc/{pid}/schedstat", encoding="ascii") as f:
                return int(f.read().split()[1])
        except (OSError, ValueError, IndexError):
            return None

    def _loop(self) -> None:
        last: dict[int, int] = {}
        while not self._stop.wait(SCHED_PERIOD_S):
            now = time.time()
            for pid in self._pids():
                w = self.waited_ns(pid)
                if w is None:
                    continue
                step_s = (w - last.get(pid, w)) * 1e-9
                last[pid] = w
                if step_s >= UNIT_WAIT_KEPT_S and len(self.waits) < MAX_LISTED:
                    self.waits.append(Stall(now - step_s, now, "unit"))

    def start(self) -> None:
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=1.0)
