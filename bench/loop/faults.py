"""Fault injection between the emulator and the bus: a :class:`~bench.model.faults.FaultPlan` applied to
the INTEG_COUNTS frames of a run (the kinds, and what the unit should count for each, are listed in
:mod:`bench.model.faults`).

The injector keeps what the unit's counters should then show (``expected``) and a log of every fault
with its sample and time, which goes to the trace (ASC events), the recording and the summary. It
sends through a :class:`SampleOut` (the runner).
"""

from __future__ import annotations

import dataclasses
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol

import can
import numpy as np

from bench.contract import dbc
from bench.contract.names import BIAS_ESTIMATION, MODE
from bench.errors import ScenarioError
from bench.model.faults import BAD_LATITUDE_DEG, NOT_A_MODE, NOT_AN_ITEM, UNKNOWN_ID, FaultPlan
from bench.model.scenario import check_faults, fault_samples
from bench.stimulus.emulator import Stimulus

#: The contract's bound on the updates one sample makes (hc_core.h HC_MAX_UPDATES_PER_SAMPLE).
MAX_UPDATES_PER_SAMPLE = 256


class SampleOut(Protocol):
    """What the injector needs of the loop: send a frame, say a sample went, let time pass, log a fault."""

    def send_frame(self, frame: can.Message) -> float: ...

    def sent(self, k: int, t_s: float) -> None: ...

    def idle(self, seconds: float) -> None: ...

    def fault(self, k: int, text: str) -> None: ...

    def send_config(self, signals: dict[str, float]) -> None: ...


@dataclass
class Injector:
    """Applies a plan to the samples of one run."""

    plan: FaultPlan
    stim: Stimulus
    restart_unit: Callable[[], None] | None = None
    expected: Counter[str] = field(default_factory=Counter)
    log: list[tuple[int, float, str]] = field(default_factory=list)
    no_reply: set[int] = field(default_factory=set)
    restarted: bool = False
    config_refused_at: int | None = None  # the sample before which a config fault sent its HC_CONFIG
    counters_reset_at: int | None = None  # the sample before which the counters were reset
    before_reset: Counter[str] = field(default_factory=Counter)  # what was expected by then
    lockstep: bool = False  # the stream's LOCKSTEP, as the runner commands it (every HC_COMMAND carries it)

    def __post_init__(self) -> None:
        scn = self.stim.scenario
        period = scn.sample_period_s
        self.by_sample: dict[int, list[str]] = {}
        check_faults(scn, self.plan, "faults")  # ScenarioError for a fault outside the motion
        first, last = fault_samples(scn)
        if self.plan.drop_rate > 0:
            rng = np.random.default_rng(self.plan.seed)
            for hit in np.flatnonzero(rng.random(self.stim.n + 1) < self.plan.drop_rate).tolist():
                if first <= hit <= last:
                    self.by_sample.setdefault(int(hit), []).append("drop")
        for ev in self.plan.events:
            k0 = round(ev.at_s / period)
            for k in range(k0, k0 + ev.span):
                self.by_sample.setdefault(k, []).append(ev.kind)
        self.delays = {round(ev.at_s / period): ev.delay_s for ev in self.plan.events if ev.kind == "delay"}
        # a silence of n samples: the next sample's gap is n + 1 periods, spread over 256 updates at most
        self.expected["gaps_bounded"] += sum(
            1 for ev in self.plan.events if ev.kind == "silence" and ev.count + 1 > MAX_UPDATES_PER_SAMPLE
        )
        self._commands = dbc.layout(dbc.load().get_message_by_name("HC_COMMAND"))
        self._held: can.Message | None = None
        self._held_k = -1

    def _note(self, out: SampleOut, k: int, text: str) -> None:
        self.log.append((k, float(self.stim.truth.t_s[k]), text))
        out.fault(k, text)

    def _lost(self, k: int, reason: str | None = None) -> None:
        self.no_reply.add(k)
        self.expected["samples_lost"] += 1
        if reason:
            self.expected[reason] += 1

    def send(self, k: int, frame: can.Message, out: SampleOut) -> bool:
        """Send sample k's frame as the plan says; True if the unit should reply to k."""
        if self._held is not None:  # the reordered previous sample goes after this one
            out.sent(k, out.send_frame(frame))
            out.send_frame(self._held)
            self._note(out, self._held_k, f"reorder: sample {self._held_k} sent after sample {k}")
            self._held = None
            return True
        kinds = self.by_sample.get(k, [])
        if not kinds:
            out.sent(k, out.send_frame(frame))
            return True
        kind = kinds[0]
        period = self.stim.scenario.sample_period_s
        self._note(out, k, f"{kind}: sample {k}")
        if kind == "drop":
            self._lost(k)
            return False
        if kind == "silence":
            self._lost(k)
            out.idle(period)  # time passes for the unit as well
            return False
        if kind == "reorder":
            self._held, self._held_k = frame, k
            self._lost(k, "rejected_stale")
            return False
        damaged = _damaged(kind, frame)
        if damaged is not None:  # sent, but not as a sample the unit may take
            out.send_frame(damaged[0])
            self._lost(k, damaged[1])
            return False
        if kind == "unknown_id":
            out.send_frame(can.Message(arbitration_id=UNKNOWN_ID, data=bytes(8), is_extended_id=False))
            self.expected["unknown_id"] += 1
        elif kind == "delay":
            out.idle(self.delays.get(k, 0.05))
        elif kind == "config":  # valid, but sent in NAVIGATE: the unit must refuse it (contract, modes)
            cfg = self.stim.scenario.unit_config
            out.send_config(dataclasses.replace(cfg, lsb_deg=cfg.lsb_deg / 2).signals())
            self.expected["configs_refused"] += 1
            self.config_refused_at = k if self.config_refused_at is None else self.config_refused_at
        elif kind == "refused_command":
            out.send_frame(self._command(NOT_A_MODE, reset=False))
            self.expected["commands_refused"] += 1
        elif kind == "bad_entry":
            msg = dbc.load().get_message_by_name("ALIGN_ENTRY")
            data = msg.encode({"ENTRY_ITEM": 0, "LATITUDE": 0.0, "ENTRY_COUNTER": 0, "CRC": 0}, strict=False)
            raw = bytearray(data)  # the latitude beyond its range, which cantools would refuse to encode
            lat = msg.get_signal_by_name("LATITUDE")
            word = int.from_bytes(raw, "little")
            value = round((BAD_LATITUDE_DEG - lat.offset) / lat.scale) & ((1 << lat.length) - 1)
            word = (word & ~(((1 << lat.length) - 1) << lat.start)) | (value << lat.start)
            raw = bytearray(word.to_bytes(8, "little"))
            raw[7] = dbc.crc8(bytes(raw[:7]))
            out.send_frame(can.Message(arbitration_id=msg.frame_id, data=bytes(raw), is_extended_id=False))
            raw[0] = NOT_AN_ITEM  # and an item the contract does not name
            raw[7] = dbc.crc8(bytes(raw[:7]))
            out.send_frame(can.Message(arbitration_id=msg.frame_id, data=bytes(raw), is_extended_id=False))
            self.expected["entries_rejected"] += 2
        elif kind == "reset_counters":
            out.send_frame(self._command(MODE.NAVIGATE, reset=True))
            self.counters_reset_at = k
            self.before_reset = Counter(self.expected)
        elif kind == "restart":
            if self.restart_unit is None:
                raise ScenarioError("fault restart: this bus has no unit process the bench can restart")
            self.restart_unit()
            self.restarted = True
        out.sent(k, out.send_frame(frame))
        if kind == "duplicate":
            out.send_frame(frame.__copy__())
            self.expected["rejected_duplicate"] += 1
        return True

    def _command(self, mode: int, *, reset: bool) -> can.Message:
        """An HC_COMMAND of the injector's own, raw (a mode the contract does not name is no value cantools
        encodes), with the stream's LOCKSTEP and no report request."""
        assert self._commands is not None
        bias = BIAS_ESTIMATION.value(self.stim.scenario.bias_estimation.upper())
        cols = {"MODE_REQUEST": mode, "BIAS_ESTIMATION": bias, "REPORT_REQUEST": 0, "RESET_COUNTERS": int(reset)}
        cols |= {"LOCKSTEP": int(self.lockstep), "COMMAND_COUNTER": 0}
        data = self._commands.encode_many({k: np.array([v]) for k, v in cols.items()})[0]
        return can.Message(arbitration_id=self._commands.msg.frame_id, data=bytes(data), is_extended_id=False)

    def books(self) -> dict[str, int]:
        """What the judge needs beside the counters: whether the unit was restarted, the first sample
        after a refused HC_CONFIG (from which every reply must flag CONFIG_ERROR), and where the counters
        were reset with what was expected by then (``before_reset:NAME``)."""
        out = {"unit_restarted": int(self.restarted)}
        if self.config_refused_at is not None:
            out["config_refused_at"] = self.config_refused_at
        if self.counters_reset_at is not None:
            out["counters_reset_at"] = self.counters_reset_at
            out |= {f"before_reset:{k}": v for k, v in self.before_reset.items()}
        return out

    def summary(self) -> dict[str, Any]:
        return {
            "injected": dict(self.expected),
            "events": [{"sample": k, "t_s": t, "fault": text} for k, t, text in self.log],
            "unit_restarted": self.restarted,
            "config_refused_at": self.config_refused_at,
            "counters_reset_at": self.counters_reset_at,
        }


def _damaged(kind: str, frame: can.Message) -> tuple[can.Message, str] | None:
    """The frame a damaging fault sends instead of the sample, and the counter the unit must count it in."""
    data = bytearray(frame.data)
    if kind == "corrupt":
        data[0] ^= 0x55
        reason = "rejected_checksum"
    elif kind == "corrupt_valid_crc":
        data[1] ^= 0x40  # 16384 counts on X
        data[7] = dbc.crc8(bytes(data[:7]))
        reason = "rejected_implausible"
    elif kind == "truncate":
        data = data[:5]
        reason = "rejected_length"
    else:
        return None
    return can.Message(arbitration_id=frame.arbitration_id, data=bytes(data), is_extended_id=False), reason
