"""What of the contract a run exercised: each frame, each value of each enumerated signal, each flag set,
each counter counting, as seen on the bus (both ways), from the DBC alone.

A **feature** is a name: ``frame HC_BIAS`` (the frame went by), ``HC_CONFIG.ARITHMETIC=FIXED24`` (an
enumerated signal took that value), ``ATTITUDE.GAP_BEFORE=1`` (a flag), ``HC_CONFIG.UPDATE_DIVIDER>1``,
``HC_HEALTH.DET_MINUS_ONE!=0``, ``HC_COUNTERS.GAP_EVENTS>0`` (the unit reported that counter above 0).
:func:`features` is the whole list the DBC makes; a :class:`Coverage` listener on the link collects those
a run's frames show (frames whose CRC fails show nothing); a campaign's table is the cases each was seen
in (bench.apps.campaign). Frames of other ids are not the contract's.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

import can
import numpy as np

from bench.contract import dbc
from bench.loop.exchange import Frames, message_record, records

#: Signals that are no feature: checksums, sequence echoes, rolling counters, values.
_NOT_FEATURES = {"CRC", "COMMAND_COUNTER", "ENTRY_COUNTER", "SEQUENCE"}
#: Numeric signals whose features are a condition on their value.
_CONDITIONS: dict[tuple[str, str], tuple[str, Any]] = {
    ("HC_CONFIG", "UPDATE_DIVIDER"): (">1", lambda v: v > 1),
    ("HC_HEALTH", "DET_MINUS_ONE"): ("!=0", lambda v: v != 0),
    ("HC_HEALTH", "ORTHO_ERROR"): (">0", lambda v: v > 0),
}
#: Flags whose 0 is a behaviour of its own (the rest: their 1 only).
_BOTH_VALUES = {("ATTITUDE", "ATTITUDE_VALID"), ("ATTITUDE", "BIAS_APPLIED")}
#: Features no frame on the bench's bus can exercise: what a unit's shell tells its core of its own link, and
#: a caller's reply array too small (no shell hands one). Each is exercised where it can be, by the test named.
BY_THE_SHELL = {
    "HC_COUNTERS.RX_OVERFLOW>0": (
        "the shell's socket queue overflowing (SO_RXQ_OVFL): "
        "tests/test_hil_vcan.py::test_a_flood_is_counted_frame_for_frame"
    ),
    "HC_COUNTERS.REJECTED_REMOTE>0": (
        "a remote frame the shell is handed: tests/test_pil.py::"
        "test_bad_lines_are_answered_with_bel_and_counted_and_the_link_goes_on"
    ),
    "HC_COUNTERS.LINK_ERRORS>0": (
        "a malformed SLCAN line: "
        "tests/test_pil.py::test_bad_lines_are_answered_with_bel_and_counted_and_the_link_goes_on"
    ),
    "HC_COUNTERS.TX_OVERFLOW>0": "a caller's reply array too small: firmware_stub/test/test_hc_core.c test_periodic",
}
#: Messages the unit sends whose enumerated signals only repeat what another frame carries (the
#: configuration report mirrors HC_CONFIG; its values are judged against it, not features of their own).
_MIRRORS = {"HC_CONFIG_REPORT"}


def _signal_features(msg: Any) -> dict[str, str]:
    out: dict[str, str] = {}
    if msg.name in _MIRRORS:
        return out
    for s in msg.signals:
        key = (msg.name, s.name)
        if s.name in _NOT_FEATURES or (s.name.endswith("_COUNTER") and s.length == 8 and not s.choices):
            continue
        if msg.name == "HC_COUNTERS":
            if s.name == "COUNTER_ID":
                for name in s.choices.values():
                    out[f"HC_COUNTERS.{name}>0"] = f"the unit reported its {name} counter above 0"
            continue
        if s.choices:
            for name in s.choices.values():
                out[f"{msg.name}.{s.name}={name}"] = f"{msg.name}'s {s.name} was {name}"
        elif key in _CONDITIONS:
            cond, _ = _CONDITIONS[key]
            out[f"{msg.name}.{s.name}{cond}"] = f"{msg.name}'s {s.name} {cond}"
        elif s.length == 1:
            for v in (0, 1) if key in _BOTH_VALUES else (1,):
                out[f"{msg.name}.{s.name}={v}"] = f"{msg.name}'s {s.name} was {v}"
    return out


def features(db: Any = None) -> dict[str, str]:
    """Every feature of the contract, in the DBC's order: name -> what it means."""
    db = db if db is not None else dbc.load()
    out: dict[str, str] = {}
    for msg in db.messages:
        out[f"frame {msg.name}"] = f"a {msg.name} frame (0x{msg.frame_id:03X}) went by"
        out |= _signal_features(msg)
    return out


class Coverage(can.Listener):
    """The features the frames a link sees exercise (both ways): :attr:`seen`."""

    def __init__(self) -> None:
        self.db = dbc.load()
        self.universe = features(self.db)
        self.seen: set[str] = set()
        self._by_id: dict[int, Any] = {m.frame_id: m for m in self.db.messages}
        self._layouts = {m.frame_id: dbc.layout(m) for m in self.db.messages}
        self._open: dict[int, set[str]] = {}
        # per id: the bits of the signals its open features are told from, and the values those bits had in
        # frames already observed whose CRC held (a block whose frames all repeat one of them says nothing new)
        self._known: dict[int, tuple[int, set[int]]] = {}
        self._signal_of: dict[str, tuple[str, ...]] = {}  # feature -> the signals it is told from
        for m in self.db.messages:
            mine = {f for f in self.universe if f == f"frame {m.name}" or f.startswith(m.name + ".")}
            self._open[m.frame_id] = mine
            for f in mine:
                sig = f.removeprefix(m.name + ".")
                named = [s.name for s in m.signals if sig.startswith(s.name) and not sig[len(s.name) :][:1].isalnum()]
                named = [n for n in named if not sig[len(n) :].startswith("_")]
                self._signal_of[f] = ("COUNTER_ID", "COUNTER_VALUE") if m.name == "HC_COUNTERS" else tuple(named)

    def on_message_received(self, msg: can.Message) -> None:
        self.write_block(records([message_record(msg, float(msg.timestamp), bool(msg.is_rx))]))

    def write_block(self, frames: Frames | Any) -> None:
        if frames.shape[0] == 0:
            return
        ids = frames["can_id"].astype(np.int64)
        eight = frames["dlc"] == 8
        for fid in np.unique(ids).tolist():
            left = self._open.get(int(fid))
            if not left:
                continue
            rows = np.flatnonzero((ids == fid) & eight)
            if rows.shape[0]:
                self._observe(int(fid), np.ascontiguousarray(frames["data"][rows]).reshape(-1, 8), left)

    def _observe(self, fid: int, data: np.ndarray[Any, Any], left: set[str]) -> None:
        msg = self._by_id[fid]
        lay = self._layouts[fid]
        if lay is not None:  # only the signals the features still open are told from, of one frame of each of
            # their values (what is seen is a set: the frames with the same bits there say the same)
            wanted = {n for f in left for n in self._signal_of.get(f, ())}
            bits = lay.bits(wanted)
            word = data.view("<u8").reshape(-1) & np.uint64(bits)
            known_bits, known = self._known.get(fid, (bits, set()))
            if known_bits != bits:  # features closed since: the values are of other bits now
                known = set()
            first = int(word[0])
            if first in known and bool((word == word[0]).all()):  # the run's steady state: nothing new
                return
            reps = _one_good_of_each(lay, data, word)
            if not reps.shape[0]:
                return
            known.update(word[reps].tolist())
            self._known[fid] = (bits, known)
            cols, _ = lay.decode_many(data[reps], wanted)
        else:  # multiplexed (ALIGN_ENTRY): few frames, cantools
            decoded: list[Any] = []
            for row in data:
                try:
                    decoded.append(msg.decode(bytes(row), decode_choices=False))
                except Exception:
                    continue
            if not decoded:
                return
            cols = {s.name: np.array([d.get(s.name, np.nan) for d in decoded], dtype=np.float64) for s in msg.signals}
        got = {f"frame {msg.name}"}
        if msg.name == "HC_COUNTERS":
            names: Any = msg.get_signal_by_name("COUNTER_ID").choices
            for cid in np.unique(cols["COUNTER_ID"][cols["COUNTER_VALUE"] > 0]).astype(int).tolist():
                if cid in names:
                    got.add(f"HC_COUNTERS.{names[cid]}>0")
        else:
            for s in msg.signals:
                col = cols.get(s.name)
                if col is None or not np.isfinite(col).any():
                    continue
                key = (msg.name, s.name)
                if s.choices:
                    for v in np.unique(col[np.isfinite(col)]).astype(int).tolist():
                        if v in s.choices:
                            got.add(f"{msg.name}.{s.name}={s.choices[v]}")
                elif key in _CONDITIONS:
                    cond, test = _CONDITIONS[key]
                    if bool(np.any(test(col))):
                        got.add(f"{msg.name}.{s.name}{cond}")
                elif s.length == 1:
                    for v in np.unique(col[np.isfinite(col)]).astype(int).tolist():
                        got.add(f"{msg.name}.{s.name}={v}")
        new = got & left
        self.seen |= new
        left -= new

    def summary(self) -> list[str]:
        """The features seen, in the DBC's order."""
        return [f for f in self.universe if f in self.seen]


def markdown(tab: dict[str, list[str]], universe: dict[str, str] | None = None) -> str:
    """The table as Markdown: each feature, the cases that exercised it (or where else it is exercised)."""
    universe = universe if universe is not None else features()
    zero = [f for f, cases in tab.items() if not cases and f not in BY_THE_SHELL]
    lines = [
        f"# Contract coverage: {sum(1 for c in tab.values() if c)} of {len(tab)} features exercised by the campaign, "
        f"{len([f for f in tab if not tab[f] and f in BY_THE_SHELL])} by the shell's tests, {len(zero)} by nothing",
        "",
        "| feature | what | cases |",
        "| --- | --- | --- |",
    ]
    for f, cases in tab.items():
        where = f"{len(cases)}: " + ", ".join(cases[:6]) + (" ..." if len(cases) > 6 else "") if cases else ""
        if not cases:
            where = f"none (by the shell: {BY_THE_SHELL[f]})" if f in BY_THE_SHELL else "**none**"
        lines.append(f"| `{f}` | {universe.get(f, '')} | {where} |")
    return "\n".join(lines) + "\n"


def table(
    per_case: Iterable[tuple[str, Iterable[str]]], universe: dict[str, str] | None = None
) -> dict[str, list[str]]:
    """feature -> the cases that exercised it, every feature of the contract (an empty list: none did)."""
    universe = universe if universe is not None else features()
    out: dict[str, list[str]] = {f: [] for f in universe}
    for case, seen in per_case:
        for f in seen:
            if f in out:
                out[f].append(case)
    return out


def _one_good_of_each(lay: Any, data: np.ndarray[Any, Any], word: np.ndarray[Any, Any]) -> np.ndarray[Any, Any]:
    """Rows of ``data``, one of each distinct ``word`` among those whose CRC holds: the first row of each word
    where its CRC holds (nearly always), else the first of that word's rows whose CRC does. The CRC is
    computed on those first rows alone, not on every frame of the block."""
    uniq, first = np.unique(word, return_index=True)
    ok = lay.crc_ok(data[first])
    if ok.all():
        return first
    rows = np.flatnonzero(np.isin(word, uniq[~ok]))
    rows = rows[lay.crc_ok(data[rows])]
    return np.concatenate((first[ok], rows[np.unique(word[rows], return_index=True)[1]]))
