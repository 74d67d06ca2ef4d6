"""Broken units, each with one typical bug, fail and are named by their fault (bench.judge.diagnose).

A broken unit here is the real C core behind a :class:`DirectBus` whose frames are changed on the
way in (what the unit is told) or out (what it answers): one flag per bug. The correct unit passes
with no diagnosis.
"""

from __future__ import annotations

import dataclasses
import re
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import can
import numpy as np
import pytest

from bench.apps import session
from bench.contract import dbc
from bench.judge import diagnose
from bench.judge.summary import RunSummary
from bench.unit.direct import DirectBus
from conftest import load_scenario

DB = dbc.load()
MSG = {m.name: m for m in DB.messages}


def _recode(name: str, data: bytes, **changes: float) -> bytes:
    signals = dbc.decode(MSG[name], data)
    signals.update(changes)
    signals.pop("CRC", None)
    return dbc.encode(MSG[name], signals)


class BrokenUnit(DirectBus):
    """The core with one bug: ``bug`` names it."""

    def __init__(self, bug: str) -> None:
        super().__init__()
        self.bug = bug
        self._held: dict[str, bytes] = {}
        self._sum_z = 0.0
        self._prev_z: int | None = None
        self._samples = 0

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        name = DB.get_message_by_frame_id(msg.arbitration_id).name if msg.arbitration_id < 0x800 else ""
        data = bytes(msg.data)
        if name == "ALIGN_ENTRY" and self.bug == "earth_rate_sign":
            s = dbc.decode(MSG[name], data)
            if int(s["ENTRY_ITEM"]) == 0:  # latitude: earth rate's vertical part added, not removed
                data = _recode(name, data, LATITUDE=-s["LATITUDE"])
        if name == "INTEG_COUNTS" and self.bug == "no_wrap" and len(data) == 8:
            # takes differences without the 16-bit modulo: from the first wrap on, its counts are 30000 off
            s = dbc.decode(MSG[name], data)
            if self._prev_z is not None and abs(int(s["COUNT_X"]) - self._prev_z) > 32768:
                self._samples = 30000
            self._prev_z = int(s["COUNT_X"])
            data = _recode(name, data, COUNT_X=(int(s["COUNT_X"]) + self._samples) % 65536)
        if name == "INTEG_COUNTS" and self.bug in ("z_scale", "z_bias") and len(data) == 8:
            s = dbc.decode(MSG[name], data)
            z = int(s["COUNT_Z"])
            if self._prev_z is not None:
                delta = (z - self._prev_z + 32768) % 65536 - 32768
                self._sum_z += delta * (1.01 if self.bug == "z_scale" else 1.0)
            self._prev_z = z
            self._samples += 1
            # z_bias: 1 count (0.06 deg) every 400 samples: 54 deg/h at 100 Hz
            extra = self._samples / 400.0 if self.bug == "z_bias" else 0.0
            data = _recode(name, data, COUNT_Z=round(self._sum_z + extra) % 65536)
        super().send(can.Message(arbitration_id=msg.arbitration_id, data=data, is_extended_id=False), timeout)

    def recv(self, timeout: float | None = None) -> can.Message | None:
        msg = super().recv(timeout)
        if msg is None or msg.arbitration_id not in (MSG["ATTITUDE"].frame_id, MSG["ATTITUDE_TILT"].frame_id):
            return msg
        name = "ATTITUDE" if msg.arbitration_id == MSG["ATTITUDE"].frame_id else "ATTITUDE_TILT"
        data = bytes(msg.data)
        s = dbc.decode(MSG[name], data)
        if self.bug == "late_by_one":  # answers each sample with the attitude of the one before
            prev = self._held.get(name)
            self._held[name] = data
            if prev is not None:
                p = dbc.decode(MSG[name], prev)
                keep = ("HEADING",) if name == "ATTITUDE" else ("PITCH", "ROLL")
                data = _recode(name, data, **{k: p[k] for k in keep})
        elif self.bug == "heading_negated" and name == "ATTITUDE":
            data = _recode(name, data, HEADING=(360.0 - s["HEADING"]) % 360.0)
        elif self.bug == "pitch_roll_swapped" and name == "ATTITUDE_TILT":
            data = _recode(name, data, PITCH=s["ROLL"], ROLL=s["PITCH"])
        return can.Message(arbitration_id=msg.arbitration_id, data=data, is_extended_id=False, timestamp=msg.timestamp)


def fly(tmp_path: Path, bug: str, scenario: str = "section4", duration_s: float = 250.0) -> RunSummary:
    """The bug through ``duration_s`` of the Section 4 motion (past its 192-s turn, so the angle turned and
    the time do not grow together)."""
    scn = load_scenario(scenario, duration_s=duration_s)
    scn = dataclasses.replace(scn, limits=dataclasses.replace(scn.limits, max_drift_deg_h=1.0))
    bus = BrokenUnit(bug)
    try:
        return session.execute(scn, bus, session.Options(stem=None), clock=bus.clock)
    finally:
        bus.shutdown()


def test_the_correct_unit_passes_without_a_diagnosis(tmp_path: Path) -> None:
    s = fly(tmp_path, "none", duration_s=20.0)
    assert s.verdict == "pass", s.failures
    assert s.diagnoses == []


@pytest.mark.parametrize(
    "bug,pattern,value",
    [
        ("late_by_one", r"the replies lag truth by 1 sample: ", None),
        ("heading_negated", r"heading = -truth", None),
        ("pitch_roll_swapped", r"pitch and roll swapped", None),
        # a unit given -latitude adds the vertical earth rate instead of removing it: -2 x 10.64 deg/h; on this
        # level motion a Z bias grows the same way, so it is said as ambiguous, both readings given
        (
            "earth_rate_sign",
            r"^ambiguous: .*drifts ([-+.0-9]+) x Omega sin\(latitude\).*added instead of removed.*"
            r"or a bias about body Z -21\.\d+ deg/h.*cannot tell them apart",
            -2.0,
        ),
        ("z_scale", r"^identified: a Z scale factor ([-+.0-9]+) % \+- ", 1.0),
        # 54 deg/h about Z, or the vertical earth rate's 5.07 x: the Section 4 motion stays level
        ("z_bias", r"^ambiguous: .*a bias about body Z ([-+.0-9]+) deg/h .*cannot tell them apart", 54.0),
        ("no_wrap", r"a counter wrap: the replies stop at sample \d+, the first where COUNT_X wrapped", None),
    ],
)
def test_a_broken_unit_fails_and_is_named_by_its_fault(
    tmp_path: Path, bug: str, pattern: str, value: float | None
) -> None:
    s = fly(tmp_path, bug)
    assert s.verdict == "fail", s.failures
    assert len(s.diagnoses) == 1, s.diagnoses  # one fault, one name
    found = re.search(pattern, s.diagnoses[0])
    assert found, (s.diagnoses, s.failures)
    if value is not None:  # the evidence figure is the bug's size
        assert float(found.group(1)) == pytest.approx(value, rel=0.1), s.diagnoses[0]


def _wrapping_monitor(readings: np.ndarray, heading_error_deg: np.ndarray) -> Any:
    """What diagnose's counter-wrap rule reads of a monitor: the counts sent and the heading error."""
    n = readings.shape[0]
    return SimpleNamespace(
        stim=SimpleNamespace(readings=readings),
        sent_wall_s=np.arange(n, dtype=float),
        heading_deg=np.zeros(n),
        column=lambda name: heading_error_deg,
    )


def test_a_counter_wrap_is_named_only_where_the_jumps_follow_the_wraps() -> None:
    n = 2000
    rng = np.random.default_rng(7)
    # one wrap of X at sample 1000, and the heading error jumps there only: the wrap is the cause
    x = np.where(np.arange(n) < 1000, 60000, 100).astype(np.int64)
    readings = np.stack((x, np.zeros(n, np.int64), np.zeros(n, np.int64)), axis=1)
    he = np.where(np.arange(n) < 1000, 0.0, 5.0)
    said = diagnose._wrap(_wrapping_monitor(readings, he))
    assert said.startswith("a counter wrap: the heading error jumps at sample 1000, the first where COUNT_X"), said
    # a fast motion (search: X and Y 13 and 18.6 deg at 0.57 s through 0.0001 deg integrators) wraps the counters
    # every few samples and moves a distorted heading 1 deg a sample: its jumps fall on wraps by chance
    steps = rng.integers(15000, 25000, size=n)
    fast = np.stack((np.cumsum(steps) % 65536, np.cumsum(steps[::-1]) % 65536, np.zeros(n, np.int64)), axis=1)
    he_fast = np.cumsum(rng.normal(0.0, 1.0, size=n))
    assert diagnose._wrap(_wrapping_monitor(fast, he_fast)) == ""
