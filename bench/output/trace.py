"""The trace of a run: every frame both ways, as a candump log (``STEM.log``), Vector ASC (``STEM.asc``),
BLF (``STEM.blf``) and ASAM MDF4 (``STEM.mf4``: the bus-logging groups of python-can's MF4Writer on
asammdf and one of classic frames 8 bytes wide, with ``dbc/heading.dbc`` attached, so asammdf and CANape
decode its signals), all on the one
channel name of the bus the run opened, so that can-utils (``canplayer -I STEM.log``, ``log2asc``) and
python-can's tools replay them as they are.

Timestamps are the frames' epoch seconds, to the microsecond (what the live monitor judged with, so
``bench replay`` sees the same). Events the bench notes (faults it injected) go to the ASC file's
comments; a candump log has none.
"""

from __future__ import annotations

import copy
import ctypes
import hashlib
import threading
import zlib
from concurrent.futures import Future, ThreadPoolExecutor
from datetime import datetime
from pathlib import Path
from typing import Any

import can
import can.io.blf as blf
import can.io.mf4 as mf4
import numpy as np
from asammdf import Signal
from asammdf.blocks.v4_blocks import SourceInformation
from asammdf.blocks.v4_constants import BUS_TYPE_CAN, SOURCE_BUS
from can.util import channel2int

from bench.errors import LinkError
from bench.loop.exchange import CAN_EFF_FLAG, CAN_ERR_FLAG, CAN_RTR_FLAG, Frames, as_message
from bench.loop.exchange import library as native_library
from bench.paths import DBC_PATH

HCX_LINE_MAX = 128  # bench/native/hcx.h


def _native() -> ctypes.CDLL | None:
    """The bench's C library, whose hcx_format_log/asc print a block's lines (None: not built; then
    python-can's writers take the frames one by one, the same lines slower)."""
    try:
        return native_library()
    except LinkError:
        return None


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


class BLFWriter(can.BLFWriter):
    """python-can's BLF writer whose containers are compressed on a thread of their own, written in order
    (zlib lets go of the GIL: the run goes on on the other core meanwhile). :meth:`stop` waits for them."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self._writer = ThreadPoolExecutor(1, thread_name_prefix="blf")
        self._written: list[Future[None]] = []

    def _flush(self) -> None:
        if self.file.closed:
            return
        buffer = b"".join(self._buffer)
        if not buffer:
            return
        chunk, tail = buffer[: self.max_container_size], buffer[self.max_container_size :]
        self._buffer, self._buffer_size = [tail], len(tail)
        self.uncompressed_size += blf.OBJ_HEADER_BASE_STRUCT.size + blf.LOG_CONTAINER_STRUCT.size + len(chunk)
        pending = []
        for f in self._written:
            if f.done():
                f.result()  # a write's error raised here
            else:
                pending.append(f)
        self._written = [*pending, self._writer.submit(self._container, chunk)]

    def _container(self, chunk: bytes) -> None:
        """One LOG_CONTAINER, as python-can's _flush writes it."""
        data = zlib.compress(chunk, self.compression_level) if self.compression_level else chunk
        method = blf.ZLIB_DEFLATE if self.compression_level else blf.NO_COMPRESSION
        size = blf.OBJ_HEADER_BASE_STRUCT.size + blf.LOG_CONTAINER_STRUCT.size + len(data)
        self.file.write(
            blf.OBJ_HEADER_BASE_STRUCT.pack(b"LOBJ", blf.OBJ_HEADER_BASE_STRUCT.size, 1, size, blf.LOG_CONTAINER)
        )
        self.file.write(blf.LOG_CONTAINER_STRUCT.pack(method, len(chunk)))
        self.file.write(data)
        self.file.write(b"\x00" * (size % 4))

    def file_size(self) -> int:
        self._drain()
        return int(super().file_size())

    def _drain(self) -> None:
        for f in self._written:
            f.result()  # in order; a write's error raised here
        self._written = []

    def stop(self) -> None:
        try:
            self._flush()
            self._drain()
        finally:
            self._writer.shutdown(wait=True)
        super().stop()  # its own flush finds nothing; then the header


MF4_EXTEND_ROWS = 1 << 15  # data frames gathered before they are appended to the MF4 file

#: A classic frame's record: python-can's CAN_DataFrame channels with 8 data bytes, not CAN FD's 64 (a
#: record of 20 bytes, not 76: a 3-hour run's 5.4 million frames are 110 MB to append and compress, not 410)
CLASSIC_DTYPE = np.dtype(
    [
        ("CAN_DataFrame.BusChannel", "<u1"),
        ("CAN_DataFrame.ID", "<u4"),
        ("CAN_DataFrame.IDE", "<u1"),
        ("CAN_DataFrame.DLC", "<u1"),
        ("CAN_DataFrame.DataLength", "<u1"),
        ("CAN_DataFrame.DataBytes", "(8,)u1"),
        ("CAN_DataFrame.Dir", "<u1"),
        ("CAN_DataFrame.EDL", "<u1"),
        ("CAN_DataFrame.BRS", "<u1"),
        ("CAN_DataFrame.ESI", "<u1"),
    ]
)
CLASSIC_GROUP = 3  # after python-can's data (CAN FD's width), error and remote frame groups


class MF4Writer(mf4.MF4Writer):
    """python-can's MF4 writer, taking data frames a block at a time (its own appends each frame alone:
    tens of microseconds a frame), classic frames in a bus-logging group of their own, 8 bytes wide
    (:data:`CLASSIC_DTYPE`): CAN FD frames go to python-can's 64-byte group, error and remote frames to
    its own. python-can's MF4Reader and asammdf's bus-logging decode read every group. Frames one by one
    are gathered and appended a thousand at a time."""

    def __init__(self, file: str, database: str | Path | None = None, compression_level: int = 2) -> None:
        super().__init__(file, database=database, compression_level=compression_level)
        attachment = None  # as python-can's groups have it
        if database is not None and Path(database).exists():
            dbc_bytes = Path(database).read_bytes()
            attachment = (dbc_bytes, Path(Path(database).resolve().name), hashlib.md5(dbc_bytes).digest())
        self._mdf.append(
            Signal(
                name="CAN_DataFrame",
                samples=np.array([], dtype=CLASSIC_DTYPE),
                timestamps=np.array([], dtype="<f8"),
                attachment=attachment,
                source=SourceInformation(source_type=SOURCE_BUS, bus_type=BUS_TYPE_CAN),
            )
        )
        self._pending: list[can.Message] = []
        self._rows: list[tuple[np.ndarray, np.ndarray]] = []  # blocks not yet appended: (t - start, rows)
        self._n_rows = 0

    def on_message_received(self, msg: can.Message) -> None:
        if msg.is_remote_frame or msg.is_error_frame or msg.is_fd or len(msg.data) > 8:
            self._flush()  # in order: what is gathered first
            self._extend()
            super().on_message_received(msg)
            return
        self._pending.append(msg)
        if len(self._pending) >= 1024:
            self._flush()

    def _flush(self) -> None:
        if not self._pending:
            return
        msgs, self._pending = self._pending, []
        ch = channel2int(msgs[0].channel)
        data = np.zeros((len(msgs), 8), dtype=np.uint8)
        for i, m in enumerate(msgs):
            data[i, : len(m.data)] = bytearray(m.data)
        self._append(
            np.array([m.timestamp for m in msgs], dtype=np.float64),
            np.array([m.arbitration_id for m in msgs], dtype=np.uint32),
            np.array([m.is_rx for m in msgs], dtype=bool),
            data,
            0 if ch is None else ch,
            np.array([len(m.data) for m in msgs], dtype=np.uint8),
            np.array([m.dlc for m in msgs], dtype=np.uint8),
            np.array([m.is_extended_id for m in msgs], dtype=np.uint8),
        )

    def write_block(self, t_s: np.ndarray, can_id: np.ndarray, rx: np.ndarray, data: np.ndarray, ch: int) -> None:
        """Classic standard frames of 8 bytes (the common run of the exchange's records)."""
        if self._pending:
            self._flush()
        self._append(t_s, can_id, rx, data, ch, 8, 8, 0)

    def _append(self, t_s: Any, can_id: Any, rx: Any, data: Any, ch: int, length: Any, dlc: Any, ide: Any) -> None:
        rows = np.zeros(t_s.shape[0], dtype=CLASSIC_DTYPE)
        rows["CAN_DataFrame.BusChannel"] = ch
        rows["CAN_DataFrame.ID"] = can_id
        rows["CAN_DataFrame.IDE"] = ide
        rows["CAN_DataFrame.DLC"] = dlc
        rows["CAN_DataFrame.DataLength"] = length
        rows["CAN_DataFrame.DataBytes"] = data
        rows["CAN_DataFrame.Dir"] = np.where(rx, 0, 1)
        self.last_timestamp = max(self.last_timestamp, float(t_s.max()))  # as python-can's, one by one
        self._rows.append((t_s - self._start_time, rows))
        self._n_rows += rows.shape[0]
        if self._n_rows >= MF4_EXTEND_ROWS:
            self._extend()

    def _extend(self) -> None:
        """The blocks gathered, appended as one (asammdf compresses each append into a block of its own and
        the file's save reads them all again: a 3-hour run's 1,000 blocks of 3,000 frames cost a tenth of
        the run's intake)."""
        if not self._rows:
            return
        pieces, self._rows, self._n_rows = self._rows, [], 0
        t = np.concatenate([p[0] for p in pieces]) if len(pieces) > 1 else pieces[0][0]
        rows = np.concatenate([p[1] for p in pieces]) if len(pieces) > 1 else pieces[0][1]
        self._mdf.extend(CLASSIC_GROUP, [(t, None), (rows, None)])

    def stop(self) -> None:
        self._flush()
        self._extend()
        super().stop()


#: The trace's formats, by suffix: candump log, Vector ASC, BLF, MF4 (a campaign writes BLF and MF4 alone unless
#: asked: the text ones are four fifths of its size).
FORMATS = ("log", "asc", "blf", "mf4")


class _Nothing:
    """A format not written: takes what the writers take, writes nothing."""

    file = None
    last_timestamp = 0.0
    started = 0.0
    channel = 1

    def on_message_received(self, msg: can.Message) -> None:
        pass

    def log_event(self, text: str, t_s: float | None = None) -> None:
        pass

    def stop(self) -> None:
        pass


def _write_ascii(file: Any, data: Any) -> None:
    """ASCII lines the native formatter made, written past the text layer (what it holds first): the bytes
    are the file's as they are, no decode and encode again."""
    raw = getattr(file, "buffer", None)
    if raw is None:
        file.write(data.tobytes().decode("ascii"))
        return
    file.flush()
    raw.write(memoryview(data))


class Trace(can.Listener):
    """Writes every frame to the trace files of ``formats``; closed whatever happens to the run."""

    def __init__(self, stem: Path, channel: str = "can0", formats: tuple[str, ...] = FORMATS) -> None:
        stem.parent.mkdir(parents=True, exist_ok=True)
        self.channel = channel
        self.formats = tuple(f for f in FORMATS if f in formats)
        self.paths = [stem.with_suffix(f".{f}") for f in self.formats]
        path = {f: str(stem.with_suffix(f".{f}")) for f in self.formats}
        self._log: Any = can.CanutilsLogWriter(path["log"], channel=channel) if "log" in path else _Nothing()
        self._asc: Any = ASCWriter(path["asc"]) if "asc" in path else _Nothing()
        # zlib level 1 (python-can's default is 6): a third of the time for a file 15 % larger
        self._blf: Any = BLFWriter(path["blf"], compression_level=1) if "blf" in path else None
        self._mf4: Any = MF4Writer(path["mf4"], database=DBC_PATH, compression_level=1) if "mf4" in path else None
        self.frames = 0
        self._description = ""  # for the ASC file, with its first frame
        self._buf = np.empty(0, dtype=np.uint8)  # the lines of a block, printed by the bench's C
        self._stopping: threading.Thread | None = None
        self._closed = False
        self._stop_error: BaseException | None = None

    def on_message_received(self, msg: can.Message) -> None:
        self.frames += 1
        if msg.channel not in (None, self.channel):
            msg = copy.copy(msg)
            msg.channel = self.channel
        self._log.on_message_received(msg)
        self._asc.on_message_received(msg)
        if self._description:
            self._asc.log_event(self._description, float(msg.timestamp))
            self._description = ""
        for w in (self._blf, self._mf4):
            if w is not None:
                w.on_message_received(msg)
        if self.frames % 2000 == 0:
            self._flush_text()

    def _flush_text(self) -> None:
        for w in (self._log, self._asc):
            if w.file is not None:
                w.file.flush()

    def write_block(self, frames: Frames) -> None:
        """A block of records (bench.loop.exchange), written in bulk: the same lines and objects that
        :meth:`on_message_received` writes one by one (tests/test_trace.py holds them to it)."""
        n = frames.shape[0]
        if n == 0:
            return
        cid = frames["can_id"]
        special = (cid & (CAN_EFF_FLAG | CAN_RTR_FLAG | CAN_ERR_FLAG)) != 0
        lib = _native()
        if lib is None or self.frames == 0 or special.any() or (frames["dlc"] != 8).any():
            for row in frames:  # the writers' own first line and header; frames out of the common run
                self.on_message_received(as_message(row, self.channel))
            return
        self.frames += n
        t = frames["t_s"]
        rx = frames["rx"] == 1
        recs = np.ascontiguousarray(frames)
        need = n * (HCX_LINE_MAX + len(self.channel))
        if self._buf.shape[0] < need:
            self._buf = np.empty(need, dtype=np.uint8)
        out = self._buf.ctypes.data
        if self._log.file is not None:
            size = lib.hcx_format_log(recs.ctypes.data, n, self.channel.encode("ascii"), out, need)
            _write_ascii(self._log.file, self._buf[:size])
            self._log.last_timestamp = float(t[-1])
        if self._asc.file is not None:
            asc_ch = channel2int(self.channel)
            asc_ch = self._asc.channel if asc_ch is None else asc_ch + 1
            size = lib.hcx_format_asc(recs.ctypes.data, n, float(self._asc.started), asc_ch, out, need)
            _write_ascii(self._asc.file, self._buf[:size])
            self._asc.last_timestamp = float(t[-1])
        blf_ch = channel2int(self.channel)
        if self._mf4 is not None:
            self._mf4.write_block(t, cid, rx, frames["data"], 0 if blf_ch is None else blf_ch)
        if self._blf is not None:
            self._write_blf(frames, t, cid, rx, blf_ch)
        self._flush_text()

    def _write_blf(self, frames: Frames, t: Any, cid: Any, rx: Any, blf_ch: int | None) -> None:
        n = frames.shape[0]
        w = self._blf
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

    def describe(self, text: str) -> None:
        """A line of the trace's header: the MF4 file's header comment, and the ASC file's first comment
        (written with the first frame, whose time starts the ASC file)."""
        if self._mf4 is not None:
            self._mf4._mdf.header.comment = text
        self._description = text

    def note(self, text: str, t_s: float) -> None:
        """An event in the trace (the ASC file's comments)."""
        self._asc.log_event(text, t_s)

    def stop_soon(self) -> None:
        """Close the files on a thread of their own (the MF4 file is compressed and written at its close, a
        second of a 3-hour run's, mostly in zlib, which lets go of the GIL); :meth:`stop` waits for it. No
        frame may come after."""
        if self._stopping is None and not self._closed:
            self._stopping = threading.Thread(target=self._stop_writers, name="trace-stop")
            self._stopping.start()

    def _stop_writers(self) -> None:
        try:
            for w in (self._log, self._asc, self._blf, self._mf4):
                if w is not None:
                    w.stop()
        except BaseException as exc:  # raised again by stop(), in the run's thread
            self._stop_error = exc

    def stop(self) -> None:
        """Close the files (or wait for :meth:`stop_soon` to have), whatever happened to the run."""
        if self._stopping is not None:
            self._stopping.join()
        elif not self._closed:
            self._stop_writers()
        self._closed = True
        if self._stop_error is not None:
            error, self._stop_error = self._stop_error, None
            raise error
