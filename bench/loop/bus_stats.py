"""Bus statistics of a run, as a bus analyser reads them: frames per id and direction, their bits on the
wire with bit stuffing (ISO 11898-1 classic frames: SOF to CRC stuffed, then the CRC delimiter, ACK, EOF
and the 3-bit intermission), the load against the bitrate, error and remote frames, the bus state.

A listener of the link (:class:`~bench.loop.link.CanLink`'s tracers): frame by frame, or a block of an
exchange in bulk (the bits of a block computed with numpy, column by column over its frames). Times
are the frames' epoch seconds; rates per second of the run's span (first to last frame).
"""

from __future__ import annotations

import math
from collections import Counter
from typing import Any

import can
import numpy as np
import numpy.typing as npt

from bench.loop.exchange import CAN_EFF_FLAG, CAN_EFF_MASK, CAN_ERR_FLAG, CAN_RTR_FLAG, Frames, message_record, records

#: The bitrate the load is given against when the interface does not say its own (vcan, in-process).
NOMINAL_BITRATE = 500_000
PENDING_ROWS = 1024  # blocks smaller than this wait to be counted together (numpy's cost is per call)
TAIL_BITS = 13  # CRC delimiter, ACK slot and delimiter, 7 EOF bits, 3 intermission: never stuffed
CRC15 = 0x4599


def _bits(value: npt.NDArray[np.int64], width: int) -> npt.NDArray[np.uint8]:
    """The ``width`` low bits of each value, most significant first, (n, width)."""
    shifts = np.arange(width - 1, -1, -1, dtype=np.int64)
    return ((value[:, None] >> shifts) & 1).astype(np.uint8)


def _crc_step(crc: Any, bit: Any) -> Any:
    nxt = bit ^ ((crc >> 14) & 1)
    return ((crc << 1) & 0x7FFF) ^ (nxt * CRC15)


def _tables() -> tuple[npt.NDArray[np.int64], npt.NDArray[np.int64], npt.NDArray[np.int64]]:
    """CRC-15 a byte at a time; the stuffing automaton a byte at a time: its state is the value and length
    (1 - 4) of the current run, s = 4 v + length - 1 (a run reaching 5 is stuffed at once: the stuff bit,
    of the other value, starts a run of length 1)."""
    crc = np.zeros(256, dtype=np.int64)
    for i in range(256):
        c = 0
        for j in range(7, -1, -1):
            c = _crc_step(c, (i >> j) & 1)
        crc[i] = c
    nxt = np.zeros((8, 256), dtype=np.int64)
    stuff = np.zeros((8, 256), dtype=np.int64)
    for s in range(8):
        for byte in range(256):
            v, n, k = s // 4, s % 4 + 1, 0
            for j in range(7, -1, -1):
                b = (byte >> j) & 1
                v, n = (v, n + 1) if b == v else (b, 1)
                if n == 5:
                    k, v, n = k + 1, 1 - v, 1
            nxt[s, byte], stuff[s, byte] = 4 * v + n - 1, k
    return crc, nxt, stuff


_CRC_TABLE, _STUFF_NEXT, _STUFF_COUNT = _tables()


def _crc15(bits: npt.NDArray[np.uint8]) -> npt.NDArray[np.int64]:
    lead = bits.shape[1] % 8
    crc = np.zeros(bits.shape[0], dtype=np.int64)
    for j in range(lead):
        crc = _crc_step(crc, bits[:, j].astype(np.int64))
    packed = np.packbits(bits[:, lead:], axis=1).astype(np.int64)
    for b in range(packed.shape[1]):
        crc = ((crc << 8) & 0x7FFF) ^ _CRC_TABLE[((crc >> 7) ^ packed[:, b]) & 0xFF]
    return crc


def _stuff_bits(bits: npt.NDArray[np.uint8]) -> npt.NDArray[np.int64]:
    """Stuff bits of each row (SOF first): the automaton from SOF's run, the lead bits one at a time,
    then a byte at a time."""
    n = bits.shape[0]
    state = 4 * bits[:, 0].astype(np.int64)  # the run SOF starts: its value, length 1
    count = np.zeros(n, dtype=np.int64)
    rest = bits[:, 1:]
    lead = rest.shape[1] % 8
    for j in range(lead):
        b = rest[:, j].astype(np.int64)
        v, length = state // 4, state % 4 + 1
        length = np.where(b == v, length + 1, 1)
        v = b
        five = length == 5
        count += five
        state = np.where(five, 4 * (1 - v), 4 * v + length - 1)
    packed = np.packbits(rest[:, lead:], axis=1).astype(np.int64)
    for col in range(packed.shape[1]):
        count += _STUFF_COUNT[state, packed[:, col]]
        state = _STUFF_NEXT[state, packed[:, col]]
    return count


def frame_bits(
    can_id: npt.NDArray[np.int64], data: npt.NDArray[np.uint8], dlc: int, extended: bool, remote: bool
) -> npt.NDArray[np.int64]:
    """Bits on the wire of classic frames of one shape (all ``dlc`` bytes, standard or extended, data or
    remote), bit stuffing counted exactly: SOF through the CRC stuffed, then :data:`TAIL_BITS`."""
    n = can_id.shape[0]
    zero, one = np.zeros((n, 1), np.uint8), np.ones((n, 1), np.uint8)
    rtr = one if remote else zero
    if extended:
        head = [zero, _bits(can_id >> 18, 11), one, one, _bits(can_id & 0x3FFFF, 18), rtr, zero, zero]
    else:
        head = [zero, _bits(can_id, 11), rtr, zero, zero]
    payload = np.unpackbits(data[:, :dlc], axis=1, bitorder="big") if dlc and not remote else np.zeros((n, 0), np.uint8)
    body = np.concatenate([*head, _bits(np.full(n, dlc, np.int64), 4), payload], axis=1)
    stuffed = np.concatenate([body, _bits(_crc15(body), 15)], axis=1)
    out: npt.NDArray[np.int64] = stuffed.shape[1] + _stuff_bits(stuffed) + TAIL_BITS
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
        ext = (cid & CAN_EFF_FLAG) != 0
        rtr = (cid & CAN_RTR_FLAG) != 0
        self.remote_frames += int(np.count_nonzero(ok & rtr))
        ids = cid & CAN_EFF_MASK
        direction = np.where(frames["rx"] == 1, 1, 0)
        keys, counts = np.unique(2 * ids[ok] + direction[ok], return_counts=True)  # one key: id and direction
        for k, c in zip(keys.tolist(), counts.tolist(), strict=True):
            self.frames[(int(k) >> 1, "rx" if k & 1 else "tx")] += int(c)
        dlc = np.minimum(frames["dlc"], 8)
        for e in (False, True):
            for r in (False, True):
                for length in np.unique(dlc[ok & (ext == e) & (rtr == r)]).tolist():
                    sel = ok & (ext == e) & (rtr == r) & (dlc == length)
                    self.bits += int(frame_bits(ids[sel], frames["data"][sel], int(length), e, r).sum())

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
