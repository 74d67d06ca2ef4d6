"""The DBC's value tables as names: the one place modes, algorithms, arithmetics and counters are named.

    MODE.NAVIGATE == 2        MODE.name(2) == "NAVIGATE"        MODE.value("navigate") == 2
    ALGORITHM.names() == ["first_order", "second_order", ...]   (lower case, as scenario files say them)

Every table is read from ``dbc/heading.dbc``; the C core's enums are checked against
the same tables at compile time (``firmware_stub/src/hc_core.c``) and by the tests.
"""

from __future__ import annotations

from enum import IntFlag

from bench.contract import dbc
from bench.errors import LinkError


class Choices:
    """One VAL_ table: raw value <-> name (upper case in the DBC, case-insensitive here)."""

    def __init__(self, message: str, signal: str) -> None:
        self.where = f"{message}.{signal}"
        self._by_raw = dbc.choices(message, signal)
        self._by_name = {label.upper(): raw for raw, label in self._by_raw.items()}

    def __getattr__(self, name: str) -> int:
        try:
            return self._by_name[name]
        except KeyError:
            raise AttributeError(f"{self.where} has no value {name}") from None

    def value(self, name: str) -> int:
        """Raw value of ``name`` (any case); LinkError naming the table and its names if none."""
        try:
            return self._by_name[name.upper()]
        except KeyError:
            raise LinkError(f"{self.where}: expected one of {', '.join(self.names())}, but got {name!r}") from None

    def name(self, raw: int) -> str:
        """The DBC's name of ``raw``, or ``"?<raw>"`` for a value the table lacks."""
        return self._by_raw.get(int(raw), f"?{raw}")

    def names(self) -> list[str]:
        return [v.lower() for v in self._by_raw.values()]

    def items(self) -> list[tuple[int, str]]:
        return sorted(self._by_raw.items())


MODE = Choices("HC_COMMAND", "MODE_REQUEST")
BIAS_ESTIMATION = Choices("HC_COMMAND", "BIAS_ESTIMATION")
BIAS_STATE = Choices("HC_HEALTH", "BIAS_STATE")
ENTRY_ITEM = Choices("ALIGN_ENTRY", "ENTRY_ITEM")
ALGORITHM = Choices("HC_CONFIG", "ALGORITHM")
ARITHMETIC = Choices("HC_CONFIG", "ARITHMETIC")
ROUNDING = Choices("HC_CONFIG", "ROUNDING")
COUNTER = Choices("HC_COUNTERS", "COUNTER_ID")

#: The contract's version this bench speaks (HC_HEARTBEAT.PROTOCOL_VERSION; hc_core.h HC_PROTOCOL_VERSION).
PROTOCOL_VERSION = 2

#: Counters that only the bench's faults may move: each must equal what the bench caused.
FAULT_COUNTERS = (
    "rejected_checksum",
    "rejected_length",
    "rejected_stale",
    "rejected_duplicate",
    "rejected_implausible",
    "unknown_id",
    "rejected_remote",
    "commands_refused",
    "configs_refused",
    "entries_rejected",
    "gaps_bounded",
    "tx_overflow",
)


class AttitudeFlags(IntFlag):
    """The one-bit signals of ATTITUDE, packed in this order (bit 0 first)."""

    VALID = 1
    BIAS_APPLIED = 2
    CONFIG_ERROR = 4
    NUMERIC_FAULT = 8
    GAP_BEFORE = 16

    @classmethod
    def of(cls, signals: dict[str, float]) -> AttitudeFlags:
        return cls(
            int(signals["ATTITUDE_VALID"])
            | int(signals["BIAS_APPLIED"]) << 1
            | int(signals["CONFIG_ERROR"]) << 2
            | int(signals["NUMERIC_FAULT"]) << 3
            | int(signals["GAP_BEFORE"]) << 4
        )
