"""The contract: ``dbc/heading.dbc``, its CRC-8, and sealed encoding and decoding.

Every frame with a ``CRC`` signal carries CRC-8/SAE-J1850 (poly 0x1D, init
0xFF, xorout 0xFF) of payload bytes 0..6 in byte 7. :func:`encode` fills it in;
:func:`decode` checks it and the length, raising :class:`FrameError` with the
reason so the caller can count it.
"""

from __future__ import annotations

import struct
from collections.abc import Collection, Mapping
from functools import cache
from pathlib import Path
from typing import Any

import cantools
import cantools.database
import numpy as np
import numpy.typing as npt
from cantools.database.errors import UnsupportedDatabaseFormatError

from bench.errors import LinkError
from bench.paths import DBC_PATH


class FrameError(LinkError):
    """A received frame failed its length or checksum; ``reason`` is "length" or "checksum"."""

    def __init__(self, message: str, reason: str) -> None:
        super().__init__(message)
        self.reason = reason


def _crc_table() -> list[int]:
    table = []
    for byte in range(256):
        crc = byte
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1D) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
        table.append(crc)
    return table


_CRC_TABLE = _crc_table()


def crc8(data: bytes) -> int:
    """CRC-8/SAE-J1850 of ``data``; ``crc8(b"123456789") == 0x4B``."""
    crc = 0xFF
    for b in data:
        crc = _CRC_TABLE[crc ^ b]
    return crc ^ 0xFF


@cache
def load(path: Path = DBC_PATH) -> cantools.database.can.Database:
    """The database (cached). Raises :class:`LinkError` naming the file if it cannot be read."""
    try:
        db = cantools.database.load_file(str(path))
    except (OSError, UnsupportedDatabaseFormatError) as exc:
        raise LinkError(f"{path}: cannot load the DBC: {exc}") from exc
    assert isinstance(db, cantools.database.can.Database)
    return db


def choices(message: str, signal: str) -> dict[int, str]:
    """The VAL_ table of ``signal`` in ``message``: raw value -> name."""
    sig = load().get_message_by_name(message).get_signal_by_name(signal)
    return {int(k): str(v) for k, v in (sig.choices or {}).items()}


def choice_value(message: str, signal: str, name: str) -> int:
    """Raw value of the choice ``name`` (case-insensitive) of ``signal``; LinkError if none."""
    for raw, label in choices(message, signal).items():
        if label.lower() == name.lower():
            return raw
    known = ", ".join(v.lower() for v in choices(message, signal).values())
    raise LinkError(f"{message}.{signal}: expected one of {known}, but got {name!r}")


def has_crc(msg: Any) -> bool:
    return any(s.name == "CRC" for s in msg.signals)


def encode(msg: Any, signals: dict[str, float]) -> bytes:
    """Encode ``signals`` of message ``msg`` (a cantools Message), sealing the CRC."""
    values = dict(signals)
    crc = has_crc(msg)
    if crc:
        values["CRC"] = 0
    try:
        data = bytearray(msg.encode(values, strict=True, scaling=True, padding=False))
    except (cantools.database.EncodeError, KeyError, ValueError) as exc:
        raise LinkError(f"encode {msg.name}: {exc}") from exc
    if crc:
        data[7] = crc8(bytes(data[:7]))
    return bytes(data)


def decode(msg: Any, data: bytes) -> dict[str, float]:
    """Decode raw ``data`` of ``msg``, checking length and CRC; raises :class:`FrameError`."""
    check(msg, data)
    return raw_signals(msg, bytes(data), scaling=True)


def raw_signals(msg: Any, data: bytes, *, scaling: bool) -> dict[str, float]:
    """cantools' decode of ``data`` as plain numbers (no CRC or length check)."""
    decoded = msg.decode(data, decode_choices=False, scaling=scaling)
    assert isinstance(decoded, dict)
    return {str(k): float(v) for k, v in decoded.items()}


def check(msg: Any, data: bytes) -> None:
    """Raise :class:`FrameError` if ``data`` has the wrong length or a bad CRC for ``msg``."""
    if len(data) != msg.length:
        raise FrameError(f"{msg.name}: length {len(data)}, expected {msg.length}", "length")
    if has_crc(msg) and crc8(bytes(data[:7])) != data[7]:
        raise FrameError(f"{msg.name}: CRC 0x{data[7]:02x}, expected 0x{crc8(bytes(data[:7])):02x}", "checksum")


class Layout:
    """A fast codec for one message, built from its DBC signal definitions.

    For messages whose signals are all little-endian integers or IEEE singles
    (HC_HEALTH's DET_MINUS_ONE), not multiplexed (every frame of the per-sample
    path and the periodic ones): decoding is one ``int.from_bytes``
    and a shift and mask per signal (a single's 32 bits then read as one), encoding the reverse, and
    :meth:`encode_many` packs whole arrays with numpy. It gives the same values
    as cantools (tests/test_dbc.py checks it on the shared vectors and on random
    frames); :func:`layout` returns None for a message it cannot serve.
    """

    def __init__(self, msg: Any) -> None:
        self.msg = msg
        self.name: str = msg.name
        self.crc = has_crc(msg)
        self.fields: list[tuple[str, int, int, bool, float, float]] = [
            (s.name, s.start, s.length, s.is_signed, float(s.scale), float(s.offset)) for s in msg.signals
        ]
        self.floats = frozenset(s.name for s in msg.signals if s.is_float)  # IEEE singles (32 bits)

    @staticmethod
    def supports(msg: Any) -> bool:
        return (
            msg.length == 8
            and not msg.is_multiplexed()
            and all(s.byte_order == "little_endian" and (not s.is_float or s.length == 32) for s in msg.signals)
        )

    def decode(self, data: bytes) -> dict[str, float]:
        if len(data) != 8 or (self.crc and crc8(data[:7]) != data[7]):
            check(self.msg, data)  # raises FrameError with the reason
        v = int.from_bytes(data, "little")
        out = {}
        for name, start, length, signed, scale, offset in self.fields:
            raw = (v >> start) & ((1 << length) - 1)
            if name in self.floats:
                out[name] = struct.unpack("<f", raw.to_bytes(4, "little"))[0] * scale + offset
                continue
            if signed and raw >> (length - 1):
                raw -= 1 << length
            out[name] = raw * scale + offset
        return out

    def decode_many(
        self, data: npt.NDArray[np.uint8], names: Collection[str] | None = None
    ) -> tuple[dict[str, npt.NDArray[np.float64]], npt.NDArray[np.bool_]]:
        """Decode (n, 8) payloads at once: (signal columns, scaled as :meth:`decode` gives them, of those
        ``names`` (default all); the rows whose CRC holds). Columns of the rows that fail are garbage: select
        with the mask."""
        data = np.ascontiguousarray(data, dtype=np.uint8).reshape(-1, 8)
        n = data.shape[0]
        ok = self.crc_ok(data)
        word = data.view("<u8").reshape(n)
        out = {}
        for name, start, length, signed, scale, offset in self.fields:
            if names is not None and name not in names:
                continue
            if name in self.floats:
                bits = (word >> np.uint64(start)) & np.uint64((1 << length) - 1)
                with np.errstate(invalid="ignore"):  # a signalling NaN's bits stay a NaN
                    out[name] = bits.astype(np.uint32).view(np.float32).astype(np.float64) * scale + offset
                continue
            if signed:  # the field's top bit to the word's, then back: an arithmetic shift sign-extends it
                raw = (word << np.uint64(64 - start - length)).view(np.int64) >> np.int64(64 - length)
            elif length < 64:
                raw = ((word >> np.uint64(start)) & np.uint64((1 << length) - 1)).view(np.int64)
            else:
                raw = word
            value = np.multiply(raw, scale, dtype=np.float64)
            value += offset
            out[name] = value
        return out, np.asarray(ok, dtype=np.bool_)

    def crc_ok(self, data: npt.NDArray[np.uint8]) -> npt.NDArray[np.bool_]:
        """Of (n, 8) payloads, those whose CRC holds (all, for a message without one)."""
        if not self.crc:
            return np.ones(data.shape[0], dtype=bool)
        crc = np.full(data.shape[0], 0xFF, dtype=np.uint8)
        table = np.asarray(_CRC_TABLE, dtype=np.uint8)
        for i in range(7):
            crc = table[crc ^ data[:, i]]
        return np.asarray((crc ^ 0xFF) == data[:, 7], dtype=np.bool_)

    def bits(self, names: Collection[str]) -> int:
        """The payload's bits (a little-endian 64-bit word) that the signals ``names`` are read from."""
        out = 0
        for name, start, length, _signed, _scale, _offset in self.fields:
            if name in names:
                out |= ((1 << length) - 1) << start
        return out

    def encode_many(self, columns: Mapping[str, npt.NDArray[Any]]) -> npt.NDArray[np.uint8]:
        """Pack raw integer columns (one per signal but CRC) into (n, 8) payloads, CRC sealed."""
        n = len(next(iter(columns.values())))
        word = np.zeros(n, dtype=np.uint64)
        for name, start, length, _signed, _scale, _offset in self.fields:
            if name == "CRC" and self.crc:
                continue
            if name in self.floats:
                raw = np.asarray(columns[name], dtype=np.float32).view(np.uint32).astype(np.int64)
            else:
                raw = np.asarray(columns[name], dtype=np.int64) & ((1 << length) - 1)
            word |= raw.astype(np.uint64) << np.uint64(start)
        data = word.astype("<u8").view(np.uint8).reshape(n, 8).copy()
        if self.crc:
            crc = np.full(n, 0xFF, dtype=np.uint8)
            table = np.asarray(_CRC_TABLE, dtype=np.uint8)
            for i in range(7):
                crc = table[crc ^ data[:, i]]
            data[:, 7] = crc ^ 0xFF
        return data


def layout(msg: Any) -> Layout | None:
    return Layout(msg) if Layout.supports(msg) else None
