"""The contract's coverage: every feature the DBC makes, seen on the bus from the frames alone."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import can
import numpy as np

from bench.contract import dbc
from bench.judge import coverage
from bench.loop.exchange import message_record, records
from bench.paths import ROOT


def _frames(*msgs: tuple[str, Mapping[str, float]], bad_crc: bool = False) -> np.ndarray[Any, Any]:
    db = dbc.load()
    out = []
    for name, signals in msgs:
        msg = db.get_message_by_name(name)
        data = bytearray(dbc.encode(msg, dict(signals)))
        if bad_crc:
            data[7] ^= 0xFF
        out.append(
            message_record(can.Message(arbitration_id=msg.frame_id, data=bytes(data), is_extended_id=False), 0.0, True)
        )
    return records(out)


def test_the_features_are_the_dbcs() -> None:
    f = coverage.features()
    for name in ("frame HC_BIAS_RATE", "HC_CONFIG.ROUNDING=TRUNCATE", "HC_COMMAND.RESET_COUNTERS=1"):
        assert name in f
    assert "HC_COUNTERS.GAPS_BOUNDED>0" in f and "ATTITUDE.BIAS_APPLIED=0" in f and "HC_CONFIG.UPDATE_DIVIDER>1" in f
    assert not any("CRC" in k or "SEQUENCE" in k or "_COUNTER=" in k for k in f)
    assert len([k for k in f if k.startswith("HC_COUNTERS.")]) == 18  # one per counter the DBC names
    assert set(coverage.BY_THE_SHELL) <= set(f)


def test_a_frame_shows_its_features_and_a_damaged_one_nothing() -> None:
    cov = coverage.Coverage()
    cfg = {"SAMPLE_PERIOD": 10000, "INTEG_LSB": 0.06, "ALGORITHM": 2, "ARITHMETIC": 3, "COUNT_CORRECTION": 1}
    cfg |= {"ROUNDING": 0, "ORTHONORMALIZE": 0, "UPDATE_DIVIDER": 2}
    cov.write_block(_frames(("HC_CONFIG", cfg), bad_crc=True))
    assert cov.summary() == []
    counters = {"COUNTER_ID": 14, "COUNTER_VALUE": 0, "COUNTERS_COUNTER": 0}
    cov.write_block(_frames(("HC_CONFIG", cfg), ("HC_COUNTERS", counters)))
    seen = set(cov.summary())
    assert {"frame HC_CONFIG", "HC_CONFIG.ALGORITHM=EXACT", "HC_CONFIG.ARITHMETIC=FIXED24"} <= seen
    assert {"HC_CONFIG.ROUNDING=TRUNCATE", "HC_CONFIG.COUNT_CORRECTION=1", "HC_CONFIG.UPDATE_DIVIDER>1"} <= seen
    assert "HC_CONFIG.ORTHONORMALIZE=1" not in seen and "HC_COUNTERS.GAPS_BOUNDED>0" not in seen  # a 0 counts not
    cov.write_block(_frames(("HC_COUNTERS", counters | {"COUNTER_VALUE": 3})))
    assert "HC_COUNTERS.GAPS_BOUNDED>0" in cov.summary()
    tab = coverage.table([("a", cov.summary()), ("b", ["frame HC_CONFIG"])])
    assert tab["frame HC_CONFIG"] == ["a", "b"] and tab["frame HC_BIAS"] == []
    assert "**none**" in coverage.markdown(tab)


def test_a_damaged_frame_hides_not_a_good_one_with_the_same_bits() -> None:
    """In one block: a damaged frame first, then a good one with the same open signals (the good one's
    features are seen), and a value only a damaged frame carries (not seen)."""
    cfg = {"SAMPLE_PERIOD": 10000, "INTEG_LSB": 0.06, "ALGORITHM": 2, "ARITHMETIC": 3, "COUNT_CORRECTION": 1}
    cfg |= {"ROUNDING": 0, "ORTHONORMALIZE": 0, "UPDATE_DIVIDER": 2}
    bad = _frames(("HC_CONFIG", cfg), ("HC_CONFIG", cfg | {"ORTHONORMALIZE": 1}), bad_crc=True)
    good = _frames(("HC_CONFIG", cfg | {"SAMPLE_PERIOD": 20000}))
    cov = coverage.Coverage()
    cov.write_block(np.concatenate((bad, good)))
    seen = set(cov.summary())
    assert {"frame HC_CONFIG", "HC_CONFIG.ROUNDING=TRUNCATE", "HC_CONFIG.UPDATE_DIVIDER>1"} <= seen
    assert "HC_CONFIG.ORTHONORMALIZE=1" not in seen


def test_what_only_a_shell_exercises_is_exercised_by_the_test_it_names() -> None:
    for feature, where in coverage.BY_THE_SHELL.items():
        path, _, name = where.rpartition(": ")[2].partition("::")
        if not name:  # a C test: FILE NAME
            path, name = where.rpartition(": ")[2].split(" ")
        assert f"{name}(" in (ROOT / path).read_text(), (feature, where)


def test_a_block_shows_what_its_frames_show_one_by_one() -> None:
    """Frames with every mix of flags and modes in one block (and damaged ones with a value none of the good
    ones has): the block shows the features its good frames show one at a time, no more."""
    rng = np.random.default_rng(4)
    flags = ("ATTITUDE_VALID", "BIAS_APPLIED", "CONFIG_ERROR", "NUMERIC_FAULT", "GAP_BEFORE")
    good = []
    for i in range(400):
        s: dict[str, float] = {"HEADING": float(rng.uniform(0, 359)), "SEQUENCE_ECHO": i % 256}
        s |= {"MODE": int(rng.integers(0, 3)), "ATTITUDE_COUNTER": i % 256}
        s |= {f: int(rng.random() < 0.02) for f in flags}
        good.append(("ATTITUDE", s))
    bad = [("ATTITUDE", good[0][1] | {"MODE": 3, "NUMERIC_FAULT": 1})]
    bulk, one = coverage.Coverage(), coverage.Coverage()
    block = np.concatenate([_frames(*good[:200]), _frames(*bad, bad_crc=True), _frames(*good[200:])])
    bulk.write_block(block)
    for g in good:
        one.write_block(_frames(g))
    assert bulk.summary() == one.summary()
    assert "ATTITUDE.MODE=STOP" not in bulk.summary() and "ATTITUDE.MODE=NAVIGATE" in bulk.summary()


def test_blocks_that_repeat_what_was_seen_then_one_new_frame_show_it_and_a_damaged_one_not() -> None:
    """The steady state (every frame's open signals as already seen) is passed over; the first frame with a new
    value is seen however many such blocks came before it, among repeats; a damaged frame with a value no good
    frame had, repeated blocks of it, nothing, and the value is seen once a good frame carries it."""
    calm = {"HEADING": 10.0, "SEQUENCE_ECHO": 0, "MODE": 2, "ATTITUDE_COUNTER": 0, "ATTITUDE_VALID": 1}
    calm |= {"BIAS_APPLIED": 0, "CONFIG_ERROR": 0, "NUMERIC_FAULT": 0, "GAP_BEFORE": 0}
    cov = coverage.Coverage()
    for _ in range(5):
        cov.write_block(_frames(*[("ATTITUDE", calm | {"HEADING": 10.0 + i}) for i in range(50)]))
    assert "ATTITUDE.MODE=NAVIGATE" in cov.summary() and "ATTITUDE.NUMERIC_FAULT=1" not in cov.summary()
    block = [("ATTITUDE", calm)] * 30 + [("ATTITUDE", calm | {"NUMERIC_FAULT": 1})] + [("ATTITUDE", calm)] * 30
    cov.write_block(_frames(*block))  # one new frame among repeats, not the first
    assert "ATTITUDE.NUMERIC_FAULT=1" in cov.summary()
    for _ in range(3):  # a value only damaged frames carry: not seen, and not taken as known
        cov.write_block(_frames(*[("ATTITUDE", calm | {"GAP_BEFORE": 1})] * 20, bad_crc=True))
    assert "ATTITUDE.GAP_BEFORE=1" not in cov.summary()
    cov.write_block(_frames(*[("ATTITUDE", calm | {"GAP_BEFORE": 1})] * 20))  # good now: seen
    assert "ATTITUDE.GAP_BEFORE=1" in cov.summary()
