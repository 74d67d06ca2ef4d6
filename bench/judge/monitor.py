"""The monitor: pairs the unit's replies with the samples sent, by sequence number, and gives the errors.

Fed with decoded frames, live by the runner (it is the runner's
:class:`~bench.loop.runner.Replies`) or from a trace by the replay. Errors:
heading error = unit - truth, wrapped to [-180, 180) deg; tilt error = the angle
between the unit's and the true vertical (third rows of ``mat_nb``), deg;
tilt = acos(C33). Times are seconds of scenario time, and the frames' epoch
seconds for latency.
"""

from __future__ import annotations

import math

import numpy as np

from bench.contract.names import AttitudeFlags
from bench.loop.link import Decoded
from bench.loop.unit_status import STATUS_FRAMES, UnitStatus
from bench.stimulus.emulator import Stimulus
from bench.units import FloatArray, wrap_deg


class Monitor:
    """Collects replies for the samples of ``stim`` (fed from one thread: the runner's, or the replay's)."""

    def __init__(self, stim: Stimulus) -> None:
        self.stim = stim
        n1 = stim.n + 1
        self.heading_deg = np.full(n1, np.nan)
        self.pitch_deg = np.full(n1, np.nan)
        self.roll_deg = np.full(n1, np.nan)
        self.mode = np.full(n1, -1, dtype=np.int16)
        self.flags = np.zeros(n1, dtype=np.uint8)  # AttitudeFlags
        self.sent_wall_s = np.full(n1, np.nan)
        self.reply_wall_s = np.full(n1, np.nan)
        self.duplicates = 0
        self.unpaired = 0
        self.last_sent = -1
        self._last_reply = -1  # newest sample with an ATTITUDE reply
        self._last_attitude_k = -1
        self.unit = UnitStatus()
        self.events: list[tuple[float, str]] = []  # (frame time, text)
        self.det_series: list[tuple[int, float]] = []  # (last sample sent, det(C) - 1) per HC_HEALTH
        self.faults: list[tuple[int, str]] = []  # (sample, what the bench injected)

    # ------------------------------------------------------------- what the runner tells
    @property
    def last_reply(self) -> int:
        return self._last_reply

    def note_sent(self, k: int, t_s: float) -> None:
        self.sent_wall_s[k] = t_s
        if k > self.last_sent:
            self.last_sent = k

    def note_event(self, t_s: float, text: str) -> None:
        self.events.append((t_s, text))

    def note_fault(self, k: int, text: str) -> None:
        self.faults.append((k, text))

    def has_reply(self, k: int) -> bool:
        return not math.isnan(self.heading_deg[k]) and not math.isnan(self.pitch_deg[k])

    def reply_state(self, k: int) -> tuple[int, AttitudeFlags]:
        return int(self.mode[k]), AttitudeFlags(int(self.flags[k]))

    def heading_error_deg(self, k: int) -> float:
        return float(self.errors(k, k + 1)["heading_error_deg"][0])

    # ------------------------------------------------------------- frames
    def _k_for(self, seq: int, modulus: int) -> int:
        k = self.last_sent - ((self.last_sent - seq) % modulus)
        return k if k >= 0 else -1

    def handle(self, d: Decoded) -> None:
        s = d.signals
        if d.name == "ATTITUDE":
            k = self._k_for(int(s["SEQUENCE_ECHO"]), 256)
            if k < 0:
                self.unpaired += 1
                return
            if not math.isnan(self.heading_deg[k]):
                self.duplicates += 1
            self.heading_deg[k] = s["HEADING"]
            self.mode[k] = int(s["MODE"])
            self.flags[k] = int(AttitudeFlags.of(s))
            self.reply_wall_s[k] = d.t_s
            self._last_attitude_k = k
            self._last_reply = max(self._last_reply, k)
        elif d.name == "ATTITUDE_TILT":
            low = int(s["SEQUENCE_ECHO_LOW"])
            k = self._last_attitude_k
            if k < 0 or (k & 0x7F) != low:
                k = self._k_for(low, 128)
            if k < 0:
                self.unpaired += 1
                return
            self.pitch_deg[k] = s["PITCH"]
            self.roll_deg[k] = s["ROLL"]
        elif d.name in STATUS_FRAMES:
            for text in self.unit.handle(d):
                self.events.append((d.t_s, text))
            if d.name == "HC_HEALTH":
                self.det_series.append((self.last_sent, s["DET_MINUS_ONE"]))

    # ------------------------------------------------------------- errors
    def errors(self, k0: int = 0, k1: int | None = None) -> dict[str, FloatArray]:
        """Truth, unit and error series of samples [k0, k1) (NaN where no reply), degrees."""
        sl = slice(k0, k1)
        mat = self.stim.truth.mat_nb[sl]
        truth_heading = np.degrees(np.arctan2(mat[:, 1, 0], mat[:, 0, 0]))
        truth_tilt = np.degrees(np.arccos(np.clip(mat[:, 2, 2], -1.0, 1.0)))
        heading = self.heading_deg[sl]
        p, r = np.radians(self.pitch_deg[sl]), np.radians(self.roll_deg[sl])
        unit_down = np.stack((-np.sin(p), np.sin(r) * np.cos(p), np.cos(r) * np.cos(p)), axis=1)
        cos_err = np.clip(np.einsum("kj,kj->k", unit_down, mat[:, 2, :]), -1.0, 1.0)
        return {
            "t_s": self.stim.truth.t_s[sl],
            "truth_heading_deg": truth_heading,
            "unit_heading_deg": wrap_deg(heading),
            "heading_error_deg": wrap_deg(heading - truth_heading),
            "truth_tilt_deg": truth_tilt,
            "unit_tilt_deg": np.degrees(np.arccos(np.clip(np.cos(p) * np.cos(r), -1.0, 1.0))),
            "tilt_error_deg": np.degrees(np.arccos(cos_err)),
            "latency_ms": (self.reply_wall_s[sl] - self.sent_wall_s[sl]) * 1e3,
        }

    def angles_deg(self) -> tuple[FloatArray, FloatArray, FloatArray]:
        return self.heading_deg, self.pitch_deg, self.roll_deg
