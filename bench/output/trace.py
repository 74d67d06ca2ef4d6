"""The trace of a run: every frame both ways, as a candump log (``STEM.log``), Vector ASC (``STEM.asc``)
and BLF (``STEM.blf``), all on the one channel name of the bus the run opened, so that can-utils
(``canplayer -I STEM.log``, ``log2asc``) and python-can's tools replay them as they are.

Timestamps are the frames' epoch seconds, to the microsecond (what the live monitor judged with, so
``bench replay`` sees the same). Events the bench notes (faults it injected) go to the ASC file's
comments; a candump log has none.
"""

from __future__ import annotations

import copy
from datetime import datetime
from pathlib import Path

import can
import can.io.blf as blf
import numpy as np
from can.util import channel2int

from bench.loop.exchange import CAN_EFF_FLAG, CAN_ERR_FLAG, CAN_RTR_FLAG, Frames, as_message

# One BLF CAN_MESSAGE object as python-can's BLFWriter packs it (base header, v1 header, CAN_MSG_STRUCT)
_BLF_OBJECT = np.dtype(
    [
        ("signature", "S4"),
        ("header_size", "<u2"),
        ("header_version", "<u2"),
        ("object_size", "<u4"),
        ("object_type", "<u4"),
        ("flags", "<u4"),
        ("client_index", "<u2"),
        ("object_version", "<u2"),
        ("timestamp", "<u8"),
        ("channel", "<u2"),
        ("msg_flags", "u1"),
        ("dlc", "u1"),
        ("arbitration_id", "<u4"),
        ("data", "u1", (8,)),
    ]
)
assert _BLF_OBJECT.itemsize == (
    blf.OBJ_HEADER_BASE_STRUCT.size + blf.OBJ_HEADER_V1_STRUCT.size + blf.CAN_MSG_STRUCT.size
), "python-can's BLF layout changed"


class ASCWriter(can.ASCWriter):
    """python-can's ASC writer with the milliseconds of its header dates zero-padded (python-can 4.6
    writes 12:00:00.73 for 12:00:00.073, which moves the measurement's start by up to 0.9 s)."""

    def _format_header_datetime(self, dt: datetime) -> str:
        return dt.strftime(f"%a %b %d %H:%M:%S.{dt.microsecond // 1000:03d} %Y")


class Trace(can.Listener):
    """Writes every frame to the three trace files; closed whatever happens to the run."""

    def __init__(self, stem: Path, channel: str = "can0") -> None:
        stem.parent.mkdir(parents=True, exist_ok=True)
        self.channel = channel
        self.paths = [stem.with_suffix(".log"), stem.with_suffix(".asc"), stem.with_suffix(".blf")]
        self._log = can.CanutilsLogWriter(str(self.paths[0]), channel=channel)
        self._asc = ASCWriter(str(self.paths[1]))
        # zlib level 1 (python-can's default is 6): a third of the time for a file 15 % larger
        self._blf = can.BLFWriter(str(self.paths[2]), compression_level=1)
        self.frames = 0

    def on_message_received(self, msg: can.Message) -> None:
        self.frames += 1
        if msg.channel not in (None, self.channel):
            msg = copy.copy(msg)
            msg.channel = self.channel
        self._log.on_message_received(msg)
        self._asc.on_message_received(msg)
        self._blf.on_message_received(msg)
        if self.frames % 2000 == 0:
            self._log.file.flush()
            self._asc.file.flush()

    def write_block(self, frames: Frames) -> None:
        """A block of records (bench.loop.exchange), written in bulk: the same lines and objects that
        :meth:`on_message_received` writes one by one (tests/test_trace.py holds them to it)."""
        n = frames.shape[0]
        if n == 0:
            return
        cid = frames["can_id"]
        special = (cid & (CAN_EFF_FLAG | CAN_RTR_FLAG | CAN_ERR_FLAG)) != 0
        if self.frames == 0 or special.any() or (frames["dlc"] != 8).any():
            for row in frames:  # the writers' own first line and header; frames out of the common run
                self.on_message_received(as_message(row, self.channel))
            return
        self.frames += n
        t = frames["t_s"]
        rx = frames["rx"] == 1
        self._log.file.write(_log_lines(frames, self.channel))
        self._log.last_timestamp = float(t[-1])
        asc_ch = channel2int(self.channel)
        asc_ch = self._asc.channel if asc_ch is None else asc_ch + 1
        self._asc.file.write(_asc_lines(frames, self._asc.started, asc_ch))
        self._asc.last_timestamp = float(t[-1])
        w = self._blf
        blf_ch = channel2int(self.channel)
        objs = np.zeros(n, dtype=_BLF_OBJECT)
        objs["signature"] = b"LOBJ"
        objs["header_size"] = blf.OBJ_HEADER_BASE_STRUCT.size + blf.OBJ_HEADER_V1_STRUCT.size
        objs["header_version"] = 1
        objs["object_size"] = _BLF_OBJECT.itemsize
        objs["object_type"] = blf.CAN_MESSAGE
        objs["flags"] = blf.TIME_ONE_NANS
        objs["timestamp"] = np.maximum(((t - w.start_timestamp) * 1e9).astype(np.int64), 0)
        objs["channel"] = w.channel if blf_ch is None else blf_ch + 1
        objs["msg_flags"] = np.where(rx, 0, blf.DIR)
        objs["dlc"] = 8
        objs["arbitration_id"] = cid
        objs["data"] = frames["data"]
        w.stop_timestamp = float(t[-1])
        w._buffer.append(objs.tobytes())
        w._buffer_size += objs.nbytes
        w.object_count += n
        while w._buffer_size >= w.max_container_size:
            w._flush()
        self._log.file.flush()
        self._asc.file.flush()

    def note(self, text: str, t_s: float) -> None:
        """An event in the trace (the ASC file's comments)."""
        self._asc.log_event(text, t_s)

    def stop(self) -> None:
        self._log.stop()
        self._asc.stop()
        self._blf.stop()


# ---------------------------------------------------------------- bulk formatting
# The lines python-can's CanutilsLogWriter and ASCWriter write for plain 8-byte frames with standard ids,
# built as byte matrices: "(%f) CH III#HEX16 R|T" and "% 9.6f CH  III<15 Rx|Tx  d 8 HH HH ...". Times
# are on the microsecond grid (CanLink.stamp), so rint(t 1e6) is the microsecond "%f" prints.
_HEX = np.frombuffer(b"0123456789ABCDEF", dtype=np.uint8)
_POW10 = 10 ** np.arange(1, 19, dtype=np.int64)


def _digits(values: np.ndarray, width: int) -> np.ndarray:
    """Non-negative integers as (n, width) ASCII digits, zero-padded on the left."""
    out = np.empty((values.shape[0], width), dtype=np.uint8)
    v = values.astype(np.int64)
    for i in range(width - 1, -1, -1):
        out[:, i] = 48 + v % 10
        v //= 10
    return out


def _fixed(n: int, text: str) -> np.ndarray:
    return np.broadcast_to(np.frombuffer(text.encode("ascii"), dtype=np.uint8), (n, len(text)))


def _ids(cid: np.ndarray) -> np.ndarray:
    return np.stack([_HEX[(cid >> 8) & 0xF], _HEX[(cid >> 4) & 0xF], _HEX[cid & 0xF]], axis=1)


def _asc_ids(cid: np.ndarray) -> np.ndarray:
    """Standard ids as ASC writes them: hex without leading zeros, left-justified in 15 columns."""
    digits = _ids(cid)
    nd = 1 + (cid > 0xF).astype(np.int64) + (cid > 0xFF).astype(np.int64)
    out = np.full((cid.shape[0], 15), 32, dtype=np.uint8)
    for col in range(3):
        src = 3 - nd + col  # the digit that lands in this column (none past the last digit)
        has = col < nd
        out[has, col] = digits[np.flatnonzero(has), src[has]]
    return out


def _hex(data: np.ndarray, sep: bool) -> np.ndarray:
    n = data.shape[0]
    hi, lo = _HEX[data >> 4], _HEX[data & 0xF]
    if not sep:
        return np.stack([hi, lo], axis=2).reshape(n, 16)
    cells = np.stack([hi, lo, np.full_like(hi, 32)], axis=2).reshape(n, 24)
    return cells[:, :23]


def _seconds(us: np.ndarray) -> list[tuple[slice, np.ndarray]]:
    """Microseconds as "S.ffffff", in runs of rows whose S has the same number of digits."""
    sec, frac = np.divmod(us, 1_000_000)
    widths = 1 + np.searchsorted(_POW10, sec, side="right")
    out = []
    cuts = np.flatnonzero(np.diff(widths)) + 1
    for a, b in zip(np.r_[0, cuts], np.r_[cuts, sec.size], strict=True):
        w = int(widths[a])
        part = np.concatenate([_digits(sec[a:b], w), _fixed(b - a, "."), _digits(frac[a:b], 6)], axis=1)
        out.append((slice(int(a), int(b)), part))
    return out


def _lines(lead: str, us: np.ndarray, tail: np.ndarray) -> str:
    """Lines of ``lead``, the time "S.ffffff" of ``us`` and the rows of ``tail``."""
    parts = []
    for rows, stamp in _seconds(us):
        m = stamp.shape[0]
        parts.append(np.concatenate([_fixed(m, lead), stamp, tail[rows]], axis=1).tobytes())
    return b"".join(parts).decode("ascii")


def _log_lines(frames: Frames, channel: str) -> str:
    n = frames.shape[0]
    us = np.rint(frames["t_s"] * 1e6).astype(np.int64)
    tail = np.concatenate(
        [
            _fixed(n, f") {channel} "),
            _ids(frames["can_id"]),
            _fixed(n, "#"),
            _hex(frames["data"], sep=False),
            np.where((frames["rx"] == 1)[:, None], _fixed(n, " R\n"), _fixed(n, " T\n")),
        ],
        axis=1,
    )
    return _lines("(", us, tail)


def _asc_lines(frames: Frames, started: float, channel: int) -> str:
    n = frames.shape[0]
    us = np.rint((frames["t_s"] - started) * 1e6).astype(np.int64)
    tail = np.concatenate(
        [
            _fixed(n, f" {channel}  "),
            _asc_ids(frames["can_id"]),
            _fixed(n, " "),
            np.where((frames["rx"] == 1)[:, None], _fixed(n, "Rx  "), _fixed(n, "Tx  ")),
            _fixed(n, " d 8 "),
            _hex(frames["data"], sep=True),
            _fixed(n, "\n"),
        ],
        axis=1,
    )
    return _lines(" ", us, tail)
