"""The DBC contract from Python: the shared frame vectors, the fast layout codec, CRC and rejections."""

from __future__ import annotations

import math

import numpy as np
import pytest

from bench.contract import dbc
from bench.errors import LinkError
from conftest import VECTORS


def frame_vectors() -> list[tuple[str, dict[str, int], bytes]]:
    rows = []
    for line in (VECTORS / "frames.csv").read_text().splitlines():
        if line.startswith("#") or not line:
            continue
        name, kv, hexdata = line.split(",")
        raw = {k: int(v) for k, v in (item.split("=") for item in kv.split(";"))}
        rows.append((name, raw, bytes.fromhex(hexdata)))
    return rows


def test_crc_check_value() -> None:
    assert dbc.crc8(b"123456789") == 0x4B
    assert dbc.crc8(b"") == 0x00


@pytest.mark.parametrize("name,raw,payload", frame_vectors())
def test_vector_round_trips_through_cantools(name: str, raw: dict[str, int], payload: bytes) -> None:
    msg = dbc.load().get_message_by_name(name)
    assert dbc.raw_signals(msg, payload, scaling=False) == raw
    physical = dbc.raw_signals(msg, payload, scaling=True)
    assert dbc.encode(msg, {k: v for k, v in physical.items() if k != "CRC"}) == payload
    if dbc.has_crc(msg):
        assert payload[7] == dbc.crc8(payload[:7])


@pytest.mark.parametrize("name", [m.name for m in dbc.load().messages if dbc.Layout.supports(m)])
def test_layout_codec_matches_cantools(name: str) -> None:
    msg = dbc.load().get_message_by_name(name)
    fast = dbc.layout(msg)
    assert fast is not None
    rng = np.random.default_rng(7)
    for _ in range(200):
        data = bytearray(rng.integers(0, 256, 8, dtype=np.uint8).tobytes())
        if fast.crc:
            data[7] = dbc.crc8(bytes(data[:7]))
        want = dbc.raw_signals(msg, bytes(data), scaling=True)
        got = fast.decode(bytes(data))
        assert got.keys() == want.keys()
        for k in want:
            assert got[k] == pytest.approx(want[k], rel=1e-12, abs=1e-12, nan_ok=True), k


def test_encode_many_matches_cantools() -> None:
    msg = dbc.load().get_message_by_name("INTEG_COUNTS")
    fast = dbc.layout(msg)
    assert fast is not None
    rng = np.random.default_rng(3)
    cols = {s: rng.integers(0, 65536, 300) for s in ("COUNT_X", "COUNT_Y", "COUNT_Z")}
    cols["SEQUENCE"] = rng.integers(0, 256, 300)
    packed = fast.encode_many(cols)
    for i in range(300):
        want = dbc.encode(msg, {k: int(v[i]) for k, v in cols.items()})
        assert packed[i].tobytes() == want


def test_bad_crc_and_length_are_named() -> None:
    msg = dbc.load().get_message_by_name("ATTITUDE")
    signals = {s.name: 0.0 for s in msg.signals if s.name != "CRC"}
    good = dbc.encode(msg, {**signals, "HEADING": 10.0, "SEQUENCE_ECHO": 1, "MODE": 2})
    bad = bytes([good[0] ^ 1]) + good[1:]
    with pytest.raises(dbc.FrameError, match="ATTITUDE: CRC") as exc:
        dbc.decode(msg, bad)
    assert exc.value.reason == "checksum"
    with pytest.raises(dbc.FrameError, match="ATTITUDE: length 7") as exc2:
        dbc.decode(msg, good[:7])
    assert exc2.value.reason == "length"
    fast = dbc.layout(msg)
    assert fast is not None
    with pytest.raises(dbc.FrameError):
        fast.decode(bad)


def test_encode_out_of_range_names_the_signal() -> None:
    msg = dbc.load().get_message_by_name("ALIGN_ENTRY")
    with pytest.raises(LinkError, match="ALIGN_ENTRY"):
        dbc.encode(msg, {"ENTRY_ITEM": 0, "LATITUDE": 95.0, "ENTRY_COUNTER": 0})


def test_choices_come_from_the_dbc() -> None:
    assert dbc.choice_value("HC_CONFIG", "ALGORITHM", "second_order") == 1
    assert dbc.choices("HC_COUNTERS", "COUNTER_ID")[4] == "SAMPLES_LOST"
    with pytest.raises(LinkError, match="expected one of"):
        dbc.choice_value("HC_CONFIG", "ALGORITHM", "fourth_order")


def test_every_signal_is_documented_and_every_message_has_a_sender() -> None:
    for msg in dbc.load().messages:
        assert msg.senders, msg.name
        assert msg.comment, msg.name
        for sig in msg.signals:
            assert sig.comment, f"{msg.name}.{sig.name}"
            assert sig.receivers, f"{msg.name}.{sig.name}"


@pytest.mark.parametrize("name", [m.name for m in dbc.load().messages if dbc.Layout.supports(m)])
def test_decode_many_matches_decode_frame_by_frame(name: str) -> None:
    msg = dbc.load().get_message_by_name(name)
    fast = dbc.layout(msg)
    assert fast is not None
    rng = np.random.default_rng(11)
    data = rng.integers(0, 256, (300, 8), dtype=np.uint8)
    if fast.crc:
        for row in data[::2]:  # every other row sealed, the rest (almost all) with a bad CRC
            row[7] = dbc.crc8(row[:7].tobytes())
    columns, ok = fast.decode_many(data)
    for i, row in enumerate(data):
        try:
            want = fast.decode(row.tobytes())
        except dbc.FrameError:
            assert not ok[i]
            continue
        assert ok[i]
        got = {k: float(v[i]) for k, v in columns.items()}
        assert got.keys() == want.keys()
        for k in want:  # (an IEEE single's random bits may be a NaN)
            assert got[k] == want[k] or (math.isnan(got[k]) and math.isnan(want[k])), k
