"""Where the samples' blocks go: into the link (stamped, traced, counted, decoded) and the replies (the
judge's monitor), the faults a block holds where they happened, and the bench's own figures of the run
(send intervals and late sends in real time, its socket's drops). Times: seconds of the run's clock;
records' ``t_s`` epoch seconds.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from bench.contract.names import AttitudeFlags
from bench.loop.exchange import NO_SAMPLE, Block
from bench.loop.link import CanLink
from bench.loop.unit_status import UnitStatus


class Replies(Protocol):
    """Where the runner puts what it sends and receives; the judge's monitor is one."""

    unit: UnitStatus
    last_sent: int  # the newest sample sent
    restart_sample: int | None  # the last sample sent before the unit first said it restarted

    @property
    def last_reply(self) -> int: ...

    def note_sent(self, k: int, t_s: float) -> None: ...

    def has_reply(self, k: int) -> bool: ...

    def reply_state(self, k: int) -> tuple[int, AttitudeFlags]:
        """(mode, flags) the unit reported with its reply to sample k."""
        ...

    def heading_error_deg(self, k: int) -> float: ...

    def handle_block(self, frames: Any, decoded: Any) -> None:
        """A block of records (of an exchange, or one frame of the procedure) and, by message name, the
        frames received that decode."""
        ...

    def set_aside(self, frames: Any, decoded: Any) -> None:
        """A block taken without looking at what it says (set aside before a check): only when its frames
        came."""
        ...

    def note_event(self, t_s: float, text: str) -> None: ...

    def note_command(self, mode: int | None = None) -> None: ...

    def note_fault(self, k: int, text: str) -> None: ...


@dataclass
class RunStats:
    pacing: str
    wall_s: float = 0.0  # host time the run took (time.perf_counter, whatever the run's clock)
    late_sends: int = 0
    bench_dropped: int = 0  # frames the bench's own socket dropped (SO_RXQ_OVFL; the native exchange)
    send_interval_s: list[float] = field(default_factory=list)
    phase_s: dict[str, tuple[int, float]] = field(default_factory=dict)  # samples, host seconds of each phase


class Intake:
    """Takes the blocks of one run."""

    def __init__(self, link: CanLink, replies: Replies, stats: RunStats, *, realtime: bool) -> None:
        self.link, self.replies, self.stats, self.realtime = link, replies, stats, realtime
        self._drops_base: int | None = None  # the socket's drop count the run's first block found
        self._last_send_t: float | None = None

    def phase_begins(self) -> None:
        """A new phase: its first send interval is not measured from the last phase's."""
        self._last_send_t = None

    def _part(self, frames: Any) -> None:
        self.replies.handle_block(frames, self.link.take(frames))

    def take(self, block: Block) -> bool:
        """A block into the link (trace, counts) and the replies, the faults it holds where they happened;
        True if it holds a frame received."""
        frames, start = block.frames, 0
        for ev in block.events:
            self._part(frames[start : ev.row])
            start = ev.row
            self.replies.note_fault(ev.k, ev.text)
            self.link.note(f"bench fault: {ev.text}", ev.t_s)
        self._part(frames[start:])
        for _ in range(block.configs):
            self.replies.unit.note_config()
        rx = frames["rx"] == 1
        if self.realtime:
            self._note_sends(block, frames["t_s"][~rx & (frames["k"] != NO_SAMPLE)])
        # the kernel's total, counted from what the run's first block found (drops before the samples are of
        # frames the bench sets aside anyway: a slow start, e.g. importing the recorder)
        if self._drops_base is None:
            self._drops_base = block.rx_overflow_first
        self.stats.bench_dropped = max(self.stats.bench_dropped, block.rx_overflow - self._drops_base)
        return bool(rx.any())

    def _note_sends(self, block: Block, sent_t: Any) -> None:
        """Real time: the intervals between the samples' sends (when each was due out, frame by frame: a
        sample a fault dropped is no gap of the bench's)."""
        times = block.attempts_s if block.attempts_s is not None else sent_t.tolist()
        if times:
            if self._last_send_t is not None:
                self.stats.send_interval_s.append(float(times[0]) - self._last_send_t)
            self.stats.send_interval_s.extend(np.diff(times).tolist())
            self._last_send_t = float(times[-1])
        self.stats.late_sends += block.late
