"""The sample phase's blocks: which samples go in each, their payloads, and the thread that makes them.

Samples k0..k1 go to an :class:`~bench.loop.exchange.Exchange` a block at a time: in lockstep
:data:`BLOCK_SAMPLES` (or what the exchange asks for), in real time :data:`REALTIME_BLOCK_S` of them.
With a threaded exchange (a real bus) the next block is on the bus while the runner takes the one
before; :func:`ahead` owns that thread. Times are seconds of the run's clock.
"""

from __future__ import annotations

import contextlib
import queue
import sys
import threading
from collections.abc import Callable, Iterator
from typing import Any

import numpy as np

from bench.contract import dbc
from bench.loop.exchange import Block
from bench.stimulus.emulator import Stimulus

BLOCK_SAMPLES = 1024  # lockstep: samples per block of the exchange
REALTIME_BLOCK_S = 0.25  # realtime: a block's length in time (supervision runs between blocks)

Span = tuple[int, int]  # first and last sample of a block


class Packer:
    """The INTEG_COUNTS payloads of a stimulus's samples, packed by the DBC layout as they are sent (a
    3-hour run's are not all held at once)."""

    def __init__(self, stim: Stimulus, msg: Any) -> None:
        self.stim = stim
        layout = dbc.layout(msg)
        assert layout is not None, "INTEG_COUNTS must stay a plain integer frame"
        self._layout = layout

    def payloads(self, a: int, b: int) -> np.ndarray:
        """Samples a..b: (b - a + 1, 8) bytes."""
        r = self.stim.readings[a : b + 1]
        cols: dict[str, np.ndarray] = {"COUNT_X": r[:, 0], "COUNT_Y": r[:, 1], "COUNT_Z": r[:, 2]}
        cols["SEQUENCE"] = np.arange(a, b + 1)
        return self._layout.encode_many(cols)


def spans(k0: int, k1: int, step: int) -> list[Span]:
    return [(a, min(a + step - 1, k1)) for a in range(k0, k1 + 1, step)]


def _in_turn(produce: Callable[[int, int], Block], todo: list[Span]) -> Iterator[tuple[int, int, Block]]:
    """Each span's blocks in the caller's thread. A block that ends early (the frame exchange cuts one at
    a missing reply, so that supervision looks at once) is followed by one with the rest of its span."""
    for a, b in todo:
        while a <= b:
            block = produce(a, b)
            sent = block.sent if 0 < block.sent <= b - a + 1 else b - a + 1
            yield a, a + sent - 1, block
            a += sent


@contextlib.contextmanager
def ahead(
    produce: Callable[[int, int], Block], todo: list[Span], threaded: bool, leftover: Callable[[Block], None]
) -> Iterator[Iterator[tuple[int, int, Block]]]:
    """The blocks of ``todo`` as ``produce`` makes them: in the caller's thread, or (``threaded``) in one
    of their own, a block ahead. On leaving, the thread is stopped and the blocks it had already put on
    the bus go to ``leftover`` (the trace and the monitor take them too)."""
    if not threaded:
        yield _in_turn(produce, todo)
        return
    made: queue.Queue[tuple[int, int, Block] | BaseException | None] = queue.Queue(maxsize=2)
    stop = threading.Event()

    def worker() -> None:
        try:
            for a, b in todo:
                if stop.is_set():
                    break
                block = produce(a, b)
                made.put((a, b, block))
                if block.stopped or block.error or block.exception:  # the runner stops on it: send no more
                    break
        except BaseException as exc:  # handed to the runner's thread
            made.put(exc)
        made.put(None)

    done = False

    def taken() -> Iterator[tuple[int, int, Block]]:
        nonlocal done
        while (item := made.get()) is not None:
            if isinstance(item, BaseException):
                done = True
                made.get()  # the worker's None after it
                raise item
            yield item
        done = True

    switch_s = sys.getswitchinterval()
    # the exchange thread takes the GIL back within 1 ms when its C call returns (a block's end)
    sys.setswitchinterval(min(switch_s, 0.001))
    thread = threading.Thread(target=worker, name="exchange", daemon=True)
    thread.start()
    try:
        yield taken()
    finally:
        stop.set()
        while not done and (item := made.get()) is not None:
            if not isinstance(item, BaseException):
                with contextlib.suppress(Exception):
                    leftover(item[2])
        thread.join()
        sys.setswitchinterval(switch_s)
