"""The contract is one: the DBC, the C core and the Python side agree on every name, value and layout."""

from __future__ import annotations

import re

from bench.contract import dbc
from bench.contract.names import ALGORITHM, ARITHMETIC, COUNTER, MODE, ROUNDING
from bench.contract.unit_config import UnitConfig
from bench.paths import ROOT
from bench.unit import core

HEADER = (ROOT / "firmware_stub" / "include" / "hc_core.h").read_text()


def c_enum(prefix: str) -> dict[str, int]:
    """NAME -> value of the C header's enumerators HC_<prefix>_NAME = value."""
    return {m.group(1): int(m.group(2)) for m in re.finditer(rf"\bHC_{prefix}_([A-Z0-9_]+) = (\d+)", HEADER)}


def test_c_enums_are_the_dbc_value_tables() -> None:
    assert {k: v for k, v in c_enum("MODE").items()} == {name.upper(): raw for raw, name in MODE.items()}
    assert {k: v for k, v in c_enum("ALG").items() if k != "COUNT"} == {n.upper(): r for r, n in ALGORITHM.items()}
    assert {k: v for k, v in c_enum("ARITH").items() if k != "COUNT"} == {n.upper(): r for r, n in ARITHMETIC.items()}
    assert {k: v for k, v in c_enum("CNT").items() if k != "COUNT"} == {n.upper(): r for r, n in COUNTER.items()}
    assert ROUNDING.names() == ["truncate", "nearest"]


def test_core_counter_names_are_the_dbcs() -> None:
    for raw, name in COUNTER.items():
        assert core.Core.counter_name(raw) == name
    assert core.Core.counter_name(len(COUNTER.items())) == "?"


def test_ctypes_layouts_are_checked_against_the_library() -> None:
    lib = core.library()  # raises UnitError if a struct's size differs
    assert lib.hc_config_size() == 24 and lib.hc_frame_size() == 16


def test_unit_config_carries_the_lsb_in_steps_of_the_dbc() -> None:
    cfg = UnitConfig(10000, 0.06, "coning_two_previous", "fixed32", "truncate", True, 4)
    sig = cfg.signals()
    assert sig["ALGORITHM"] == ALGORITHM.CONING_TWO_PREVIOUS and sig["ARITHMETIC"] == ARITHMETIC.FIXED32
    assert sig["ROUNDING"] == 0 and sig["ORTHONORMALIZE"] == 1 and sig["UPDATE_DIVIDER"] == 4
    msg = dbc.load().get_message_by_name("HC_CONFIG")
    assert cfg.mismatches(dbc.raw_signals(msg, dbc.encode(msg, sig), scaling=True)) == []
    assert cfg.mismatches({**sig, "ALGORITHM": 1.0}) == ["ALGORITHM 1.0 (want 4)"]
