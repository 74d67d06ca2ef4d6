"""The bench's time: a wall clock for runs on a real bus, a simulated one for in-process runs and tests.

Times are seconds: ``now()`` monotonic (intervals, deadlines, timeouts), ``wall()``
epoch-based (frame timestamps, as python-can stamps frames). Every wait of the loop
goes through a :class:`Clock`, so a test on a simulated clock never waits: a
timeout of 3 s costs what its polls cost, and a simulated unit sees the time
its frames say.
"""

from __future__ import annotations

import time
from typing import Protocol


class Clock(Protocol):
    def now(self) -> float:
        """Monotonic seconds."""
        ...

    def wall(self) -> float:
        """Epoch seconds, for timestamps."""
        ...

    def sleep(self, seconds: float) -> None:
        """Let ``seconds`` pass."""
        ...

    def catch_up(self, t_s: float) -> None:
        """Lockstep: sample time ``t_s`` has come. A simulated clock moves on to it (never back);
        a wall clock is left alone (lockstep runs as fast as the unit answers)."""
        ...


class WallClock:
    """The host's clocks: ``time.perf_counter``, ``time.time`` and ``time.sleep``."""

    def now(self) -> float:
        return time.perf_counter()

    def wall(self) -> float:
        return time.time()

    def sleep(self, seconds: float) -> None:
        if seconds > 0:
            time.sleep(seconds)

    def catch_up(self, t_s: float) -> None:
        pass


class SimClock:
    """Simulated time from 0: moves only by :meth:`sleep` and :meth:`catch_up`. ``wall()`` is
    ``epoch_s`` + the simulated time (the host's time at creation by default)."""

    def __init__(self, epoch_s: float | None = None) -> None:
        self.t_s = 0.0
        self.epoch_s = time.time() if epoch_s is None else epoch_s

    def now(self) -> float:
        return self.t_s

    def now_us(self) -> int:
        return round(self.t_s * 1e6)

    def wall(self) -> float:
        return self.epoch_s + self.t_s

    def sleep(self, seconds: float) -> None:
        if seconds > 0:
            self.t_s += seconds

    def catch_up(self, t_s: float) -> None:
        self.t_s = max(self.t_s, t_s)
