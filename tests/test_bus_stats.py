"""Bus statistics: bits on the wire with stuffing, load, frames per id and direction (bench.loop.bus_stats)."""

from __future__ import annotations

import can
import numpy as np
import pytest

from bench.apps import session
from bench.loop.bus_stats import TAIL_BITS, BusStats, frame_bits
from bench.loop.exchange import CAN_EFF_FLAG, CAN_ERR_FLAG, CAN_RTR_FLAG, records
from bench.output import report
from bench.unit.direct import DirectBus
from conftest import load_scenario


def wire_bits(can_id: int, data: bytes, extended: bool = False, remote: bool = False) -> int:
    """ISO 11898-1 classic frame, bit by bit: the fields, CRC-15, stuffing from SOF through the CRC."""
    dlc = len(data)
    bits = [0]
    if extended:
        bits += [(can_id >> (28 - i)) & 1 for i in range(11)] + [1, 1] + [(can_id >> (17 - i)) & 1 for i in range(18)]
        bits += [int(remote), 0, 0]
    else:
        bits += [(can_id >> (10 - i)) & 1 for i in range(11)] + [int(remote), 0, 0]
    bits += [(dlc >> (3 - i)) & 1 for i in range(4)]
    if not remote:
        bits += [(byte >> (7 - i)) & 1 for byte in data for i in range(8)]
    crc = 0
    for b in bits:
        nxt = b ^ ((crc >> 14) & 1)
        crc = ((crc << 1) & 0x7FFF) ^ (0x4599 if nxt else 0)
    bits += [(crc >> (14 - i)) & 1 for i in range(15)]
    out, run, last = 0, 0, None
    for b in bits:
        out += 1
        run = run + 1 if b == last else 1
        last = b
        if run == 5:
            out += 1  # the stuff bit
            last, run = 1 - b, 1
    return out + TAIL_BITS


def test_stuffed_bits_are_counted_as_on_the_wire() -> None:
    rng = np.random.default_rng(2)
    for extended, remote, dlc in (
        (False, False, 8),
        (False, False, 3),
        (True, False, 8),
        (False, True, 0),
        (False, False, 0),
    ):
        n = 300
        ids = rng.integers(0, 1 << (29 if extended else 11), n)
        data = rng.integers(0, 256, (n, 8)).astype(np.uint8)
        data[:50] = 0  # long runs: the most stuffing
        data[50:100] = 0xFF
        flags = (CAN_EFF_FLAG if extended else 0) | (CAN_RTR_FLAG if remote else 0)
        rows = enumerate(zip(ids, data, strict=True))
        frames = records([(0.01 * i, int(cid) | flags, 0, 1, dlc, bytes(d)) for i, (cid, d) in rows])
        got = frame_bits(frames)
        want = [wire_bits(int(i), bytes(d[:dlc]), extended, remote) for i, d in zip(ids, data, strict=True)]
        assert got.tolist() == want, (extended, remote, dlc)
    assert frame_bits(records([(0.0, CAN_ERR_FLAG, 0, 1, 8, bytes(8))])).tolist() == [0]  # an error frame: none
    # an 8-byte standard frame: 111 bits unstuffed, at most 24 stuff bits more
    assert wire_bits(0x555, bytes([0x55] * 8)) >= 111 and wire_bits(0, bytes(8)) <= 111 + 24


def test_a_runs_summary_carries_its_bus_statistics() -> None:
    bus = DirectBus()
    try:
        s = session.execute(
            load_scenario("section4", duration_s=10.0), bus, session.Options(stem=None), clock=bus.clock
        )
    finally:
        bus.shutdown()
    assert s.bus["bus_frames"]["0x100 tx"] == s.frames_sent == 1201
    assert s.bus["bus_frames"]["0x200 rx"] == s.bus["bus_frames"]["0x201 rx"] == 1201
    # 100 Hz samples and their two replies, 108 - 130 bits each, plus the periodic frames: 7 - 10 % of 500 kbit/s
    assert 6.0 < s.bus["bus_load_pct"] < 12.0
    assert s.bus["bus_load_pct_at_sample_rate"] == pytest.approx(s.bus["bus_load_pct"], rel=0.15)  # simulated clock
    assert s.bus["bus_frames_per_s"]["0x100 tx"] == pytest.approx(100.0, rel=0.05)
    assert s.bus["bus_error_frames"] == 0 and "nominal" in s.bus["bus_bitrate_source"]
    line = next(x for x in report.text(s).splitlines() if x.strip().startswith("bus "))
    assert "of 500 kbit/s (nominal)" in line and "lockstep runs faster than real time" in line, line


def test_frame_by_frame_and_in_bulk_count_the_same() -> None:
    rng = np.random.default_rng(9)
    one, bulk = BusStats(250_000), BusStats(250_000)
    msgs = [
        can.Message(
            arbitration_id=int(rng.integers(0, 0x7FF)),
            data=bytes(rng.integers(0, 256, 8).tolist()),
            timestamp=float(i) / 100.0,
            is_rx=bool(i % 2),
            is_extended_id=False,
        )
        for i in range(3000)
    ]
    msgs.append(can.Message(is_error_frame=True, timestamp=30.0))
    for m in msgs:
        one.on_message_received(m)
    bulk.on_message_received(msgs[0])
    for m in msgs[1:]:
        bulk.on_message_received(m)
    a, b = one.summary(), bulk.summary()
    assert a == b and a["bus_error_frames"] == 1 and a["bus_bitrate_source"] == "configured"
