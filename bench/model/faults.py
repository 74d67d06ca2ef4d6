"""What faults a run injects: the plan, as a scenario or the command line states it (the injector is
:mod:`bench.loop.faults`).

Declared in a scenario (``[faults]``: ``drop_rate``, ``seed``, ``[[faults.event]]`` with ``kind``,
``at_s`` in scenario time, ``count``, ``delay_s``) or on the command line (``--fault KIND@AT_S[xCOUNT]``,
``--drop-rate``). Kinds, on the INTEG_COUNTS frame of the sample at ``at_s`` (``count`` samples on):

    drop               not sent                         unit: SAMPLES_LOST (angle in the next counts)
    silence            not sent, and the time passes    unit: SAMPLES_LOST, told from its clock past 128
    duplicate          sent twice                       unit: REJECTED_DUPLICATE
    reorder            sent after the next sample       unit: SAMPLES_LOST and REJECTED_STALE
    delay              sent ``delay_s`` late            unit: nothing (the reply is late)
    corrupt            a byte flipped, old CRC          unit: REJECTED_CHECKSUM, SAMPLES_LOST
    corrupt_valid_crc  a count corrupted, CRC re-sealed unit: REJECTED_IMPLAUSIBLE, SAMPLES_LOST
    truncate           only 5 bytes sent                unit: REJECTED_LENGTH, SAMPLES_LOST
    unknown_id         a frame of an unknown id first   unit: UNKNOWN_ID
    restart            the unit is restarted            unit: back in IDLE, saying RESTARTED
    config             an HC_CONFIG first (the run's,   unit: CONFIGS_REFUSED, CONFIG_ERROR in every reply
                       half the LSB), not in IDLE             from then on, its configuration unchanged
    refused_command    an HC_COMMAND first, for a mode  unit: COMMANDS_REFUSED, nothing else changed
                       the contract does not name (5)
    bad_entry          two ALIGN_ENTRY first: latitude  unit: ENTRIES_REJECTED (2), nothing else changed
                       100 deg, and item 7 (no item)
    reset_counters     NAVIGATE again first, with       unit: every counter from 0 (judged from there on),
                       RESET_COUNTERS                         nothing else changed

A silence longer than 255 samples makes a gap the unit spreads over 256 updates at most: GAPS_BOUNDED.

The injector keeps what the unit's counters should then show (``expected``) and a log of every
fault with its sample and time, which goes to the trace (ASC events), the recording and the summary.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

from bench.errors import ScenarioError

KINDS = (
    "drop",
    "silence",
    "duplicate",
    "reorder",
    "delay",
    "corrupt",
    "corrupt_valid_crc",
    "truncate",
    "unknown_id",
    "restart",
    "config",
    "refused_command",
    "bad_entry",
    "reset_counters",
)
UNKNOWN_ID = 0x6AB


#: Kinds that act once, whatever the count: the sample is reordered, delayed, the unit restarted or told
#: to change its configuration.
ONCE = ("reorder", "delay", "restart", "config", "reset_counters")
#: The mode a refused_command asks for: no mode of the contract's (HC_COMMAND.MODE_REQUEST names 0 to 3).
NOT_A_MODE = 5
#: What a bad_entry enters: the latitude, beyond its +-90 deg; then an item ALIGN_ENTRY does not name (0 to 3).
BAD_LATITUDE_DEG = 100.0
NOT_AN_ITEM = 7


@dataclass(frozen=True)
class FaultEvent:
    kind: str
    at_s: float
    count: int = 1
    delay_s: float = 0.05

    @property
    def span(self) -> int:
        """How many consecutive samples it touches."""
        return 1 if self.kind in ONCE else self.count


@dataclass(frozen=True)
class FaultPlan:
    drop_rate: float = 0.0
    seed: int = 0
    events: tuple[FaultEvent, ...] = ()

    @property
    def empty(self) -> bool:
        return self.drop_rate == 0.0 and not self.events


def parse_cli(specs: list[str], drop_rate: float, seed: int = 0) -> FaultPlan:
    """``KIND@AT_S`` or ``KIND@AT_SxCOUNT`` items, e.g. ``drop@12.5x5``."""
    events = []
    for spec in specs:
        m = re.fullmatch(r"([a-z_]+)@([0-9]+(?:\.[0-9]*)?)(?:x([1-9][0-9]*))?", spec)
        if not m or m.group(1) not in KINDS:
            raise ScenarioError(
                f"--fault {spec}: expected KIND@AT_S[xCOUNT] (COUNT >= 1) with KIND one of {', '.join(KINDS)}"
            )
        events.append(FaultEvent(m.group(1), float(m.group(2)), int(m.group(3) or 1)))
    return FaultPlan(drop_rate=drop_rate, seed=seed, events=tuple(events))
