"""Bus statistics of a run, as a bus analyser reads them: frames per id and direction, their bits on the
wire with bit stuffing (ISO 11898-1 classic frames: SOF to CRC stuffed, then the CRC delimiter, ACK, EOF
and the 3-bit intermission), the load against the bitrate, error and remote frames, the bus state.

A listener of the link (:class:`~bench.loop.link.CanLink`'s tracers): frame by frame, or a block of an
exchange in bulk (the bits of a block counted by the bench's C, ``bench/native/hcx_bits.c``). Times
are the frames' epoch seconds; rates per second of the run's span (first to last frame).
"""

from __future__ import annotations

import math
from collections import Counter
from typing import Any

import can
import numpy as np
import numpy.typing as npt

from bench.loop.exchange import CAN_EFF_MASK, CAN_ERR_FLAG, CAN_RTR_FLAG, Frames, library, message_record, records

#: The bitrate the load is given against when the interface does not say its own (vcan, in-process).
NOMINAL_BITRATE = 500_000
PENDING_ROWS = 1024  # blocks smaller than this wait to be counted together (numpy's cost is per call)
TAIL_BITS = 13  # CRC delimiter, ACK slot and delimiter, 7 EOF bits, 3 intermission: never stuffed


def frame_bits(frames: Frames | Any) -> npt.NDArray[np.uint16]:
    """Bits on the wire of each record of ``frames`` (classic frames, bit stuffing counted exactly: SOF
    through the CRC stuffed, then :data:`TAIL_BITS`; an error frame none), counted by the bench's C
    (``hcx_block_bits``, bench/native/hcx_bits.c)."""
    recs = np.ascontiguousarray(frames)
    out = np.zeros(recs.shape[0], dtype=np.uint16)
    library().hcx_block_bits(recs.ctypes.data, recs.shape[0], out.ctypes.data)
    return out


class BusStats(can.Listener):
    """Counts every frame the link sees, both ways."""

    def __init__(self, bitrate: int | None = None) -> None:
        self.bitrate = bitrate
        self.frames: Counter[tuple[int, str]] = Counter()  # (id, "tx" | "rx") -> frames
        self.bits = 0
        self.error_frames = 0
        self.remote_frames = 0
        self.first_t_s = math.inf
        self.last_t_s = -math.inf
        self._pending: list[Frames] = []  # small blocks (the procedure's frames), counted a thousand at a time
        self._pending_n = 0

    def on_message_received(self, msg: can.Message) -> None:
        self.write_block(records([message_record(msg, float(msg.timestamp), bool(msg.is_rx))]))

    def _flush(self) -> None:
        if self._pending:
            frames = np.concatenate(self._pending)
            self._pending, self._pending_n = [], 0
            self._count(frames)

    def write_block(self, frames: Frames | Any) -> None:
        if frames.shape[0] >= PENDING_ROWS:
            self._count(frames)
            return
        self._pending.append(frames.copy())
        self._pending_n += frames.shape[0]
        if self._pending_n >= PENDING_ROWS:
            self._flush()

    def _count(self, frames: Frames | Any) -> None:
        if frames.shape[0] == 0:
            return
        t = frames["t_s"]
        self.first_t_s = min(self.first_t_s, float(t.min()))
        self.last_t_s = max(self.last_t_s, float(t.max()))
        cid = frames["can_id"].astype(np.int64)
        err = (cid & CAN_ERR_FLAG) != 0
        self.error_frames += int(np.count_nonzero(err))
        ok = ~err
        rtr = (cid & CAN_RTR_FLAG) != 0
        self.remote_frames += int(np.count_nonzero(ok & rtr))
        ids = cid & CAN_EFF_MASK
        direction = np.where(frames["rx"] == 1, 1, 0)
        keys, counts = np.unique(2 * ids[ok] + direction[ok], return_counts=True)  # one key: id and direction
        for k, c in zip(keys.tolist(), counts.tolist(), strict=True):
            self.frames[(int(k) >> 1, "rx" if k & 1 else "tx")] += int(c)
        self.bits += int(frame_bits(frames).sum(dtype=np.int64))

    def summary(self, state: str = "") -> dict[str, Any]:
        """What the run's summary carries: load in % of the bitrate, bits/s, frames/s per id and direction."""
        self._flush()
        span = self.last_t_s - self.first_t_s
        rate = self.bitrate or NOMINAL_BITRATE
        per_s = (lambda n: n / span) if span > 0 else (lambda n: math.nan)
        return {
            "bus_load_pct": 100.0 * per_s(self.bits) / rate,
            "bus_bitrate_bps": rate,
            "bus_bitrate_source": "configured"
            if self.bitrate
            else f"nominal (none configured: {NOMINAL_BITRATE} bit/s)",
            "bus_bits_per_s": per_s(self.bits),
            "bus_bits": self.bits,
            "bus_span_s": span if span > 0 else math.nan,
            "bus_frames_per_s": {f"0x{i:03X} {d}": per_s(n) for (i, d), n in sorted(self.frames.items())},
            "bus_frames": dict(sorted((f"0x{i:03X} {d}", n) for (i, d), n in self.frames.items())),
            "bus_error_frames": self.error_frames,
            "bus_remote_frames": self.remote_frames,
            "bus_state": state,
        }
