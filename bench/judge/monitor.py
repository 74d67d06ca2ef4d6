"""The monitor: pairs the unit's replies with the samples sent, by sequence number, and gives the errors.

Fed with blocks of frames, live by the runner (it is the runner's
:class:`~bench.loop.intake.Replies`) or from a trace by the replay. Errors:
heading error = unit - truth, wrapped to [-180, 180) deg; tilt error = the angle
between the unit's and the true vertical (third rows of ``mat_nb``), deg;
tilt = acos(C33). Times are seconds of scenario time, and the frames' epoch
seconds for latency.

Pairing: a reply's 8-bit SEQUENCE_ECHO names the newest sample sent with that sequence number, and
only if it was sent less than :data:`MAX_REPLY_LAG` samples ago; the first reply to a sample is the
one kept (a second is a duplicate, counted). So no reply is ever paired with a sample it did not
answer: a reply to a frame the bench did not record (an aborted send) would name a sample 256 earlier,
which has its own reply already or is too old.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from typing import Any

import numpy as np
import numpy.typing as npt

from bench.contract.names import AttitudeFlags
from bench.judge import measure
from bench.loop.exchange import NO_SAMPLE, Frames
from bench.loop.link import Decoded, DecodedRows
from bench.loop.unit_status import PLAIN, STATUS_FRAMES, UnitStatus
from bench.stimulus.emulator import Stimulus
from bench.units import FloatArray, wrap_deg

MAX_REPLY_LAG = 128  # samples: a reply later than this is not paired (the sequence is 8 bits)
SILENCE_KEPT_S = 1.0  # an interval this long (s) in which no frame at all came from the unit is kept
MAX_SILENCES_KEPT = 10000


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
        self._det = np.empty((1024, 2))  # (last sample sent, det(C) - 1) per HC_HEALTH: see det_series
        self._n_det = 0
        self.faults: list[tuple[int, str]] = []  # (sample, what the bench injected)
        self.unit_last_rx_s = math.nan  # the frame time of the unit's newest frame (any of its frames)
        self.silences: list[tuple[float, float]] = []  # (from, to): frame times with nothing from the unit between
        self.restart_sample: int | None = None  # the last sample sent before the unit first said it restarted

    # ------------------------------------------------------------- what the runner tells
    @property
    def last_reply(self) -> int:
        return self._last_reply

    @property
    def det_series(self) -> FloatArray:
        """(n, 2): the last sample sent before each HC_HEALTH and its det(C) - 1 (a 3-hour run has 108,000: as
        a list of tuples they were 14 MB)."""
        return self._det[: self._n_det]

    def note_sent(self, k: int, t_s: float) -> None:
        self.sent_wall_s[k] = t_s
        if k > self.last_sent:
            self.last_sent = k

    def note_command(self, mode: int | None = None) -> None:
        """The bench sent HC_COMMAND asking for ``mode`` (the run's counters are counted from the answer
        to the first)."""
        self.unit.note_command(mode)

    def note_event(self, t_s: float, text: str) -> None:
        self.events.append((t_s, text))

    def note_fault(self, k: int, text: str) -> None:
        self.faults.append((k, text))

    def has_reply(self, k: int) -> bool:
        return not math.isnan(self.heading_deg[k]) and not math.isnan(self.pitch_deg[k])

    def reply_state(self, k: int) -> tuple[int, AttitudeFlags]:
        return int(self.mode[k]), AttitudeFlags(int(self.flags[k]))

    def heading_error_deg(self, k: int) -> float:
        return float(self.errors(k, k + 1, ("heading_error_deg",))["heading_error_deg"][0])

    # ------------------------------------------------------------- frames
    def _status(self, d: Decoded) -> None:
        """One of the unit's own frames (few: one by one)."""
        for text in self.unit.handle(d):
            self.events.append((d.t_s, text))
            if text == "the unit restarted" and self.restart_sample is None:
                self.restart_sample = self.last_sent  # the sample sent before the heartbeat that said so
        if d.name == "HC_HEALTH":
            self._det_rows(np.array([self.last_sent]), np.array([d.signals["DET_MINUS_ONE"]]))

    def _det_rows(self, last_sent: Any, det_minus_one: Any) -> None:
        n = self._n_det + len(last_sent)
        if n > self._det.shape[0]:
            grown = np.empty((max(n, 2 * self._det.shape[0]), 2))
            grown[: self._n_det] = self._det[: self._n_det]
            self._det = grown
        self._det[self._n_det : n, 0] = last_sent
        self._det[self._n_det : n, 1] = det_minus_one
        self._n_det = n

    def handle_block(self, frames: Frames, decoded: dict[str, DecodedRows]) -> None:
        """A block of records (bench.loop.exchange; one frame of the procedure is a block of one) and its
        frames received that decode, by message name (:meth:`bench.loop.link.CanLink.take`)."""
        k_row = frames["k"].astype(np.int64)
        k_row[frames["k"] == NO_SAMPLE] = -1
        tx = (frames["rx"] == 0) & (k_row >= 0)
        ks = k_row[tx]
        self.sent_wall_s[ks] = frames["t_s"][tx]
        # the newest sample sent when each row came (what a reply's sequence echo is paired with)
        last_sent_row = np.maximum.accumulate(np.maximum(k_row, self.last_sent))
        if ks.size:
            self.last_sent = max(self.last_sent, int(ks.max()))
        att_rows, att_k = np.empty(0, dtype=np.intp), np.empty(0, dtype=np.int64)
        if "ATTITUDE" in decoded:
            att_rows, att_k = self._attitude(frames, decoded["ATTITUDE"], last_sent_row)
        if "ATTITUDE_TILT" in decoded:
            self._tilt(decoded["ATTITUDE_TILT"], last_sent_row, att_rows, att_k)
        if att_k.size:
            self._last_attitude_k = int(att_k[-1])
        self._heard(frames, decoded)
        # the unit's own frames (few) one by one, in the block's order, each with the sample sent before it
        mine = [name for name in decoded if name in STATUS_FRAMES]
        if not mine:
            return
        for name in mine:
            self.unit.check_ranges(name, decoded[name].signals)
        for name in [n for n in mine if n in PLAIN]:
            self.unit.handle_plain(name, frames["t_s"][decoded[name].rows], decoded[name].signals)
        mine = [n for n in mine if n not in PLAIN]
        if "HC_HEALTH" in mine:  # the many HC_HEALTH (one a sample period) at once where that changes nothing
            health = decoded["HC_HEALTH"]
            hb = decoded["HC_HEARTBEAT"].signals if "HC_HEARTBEAT" in decoded else None
            if self.unit.health_at_once(frames["t_s"][health.rows], health.signals, hb):
                self._det_rows(last_sent_row[health.rows], health.signals["DET_MINUS_ONE"])
                mine.remove("HC_HEALTH")
        if "HC_COUNTERS" in mine:  # a round of them a second, one counter a frame: likewise
            counters = decoded["HC_COUNTERS"]
            if self.unit.counters_at_once(frames["t_s"][counters.rows], counters.signals):
                mine.remove("HC_COUNTERS")
        rows = {name: decoded[name].rows.tolist() for name in mine}
        columns = {name: [(n, v.tolist()) for n, v in decoded[name].signals.items()] for name in mine}
        status = sorted((r, name, i) for name in mine for i, r in enumerate(rows[name]))
        at = [r for r, _, _ in status]  # (the block's rows are thousands; its status frames a few dozen)
        t_s, sent = frames["t_s"][at].tolist(), last_sent_row[at].tolist()
        keep = self.last_sent
        for j, (_, name, i) in enumerate(status):
            self.last_sent = int(sent[j])
            self._status(Decoded(name, {n: v[i] for n, v in columns[name]}, t_s[j]))
        self.last_sent = keep

    def set_aside(self, frames: Frames, decoded: dict[str, DecodedRows]) -> None:
        """A block the bench took without looking (set aside before a check, so that nothing on the bus before
        it may satisfy it): the unit was heard, and its periodic frames came when they came (their cadence and
        gaps are the unit's, however long the bench took to drain them); nothing they say is taken."""
        self._heard(frames, decoded)
        times = {name: frames["t_s"][d.rows] for name, d in decoded.items() if name in STATUS_FRAMES}
        ids = decoded["HC_COUNTERS"].signals["COUNTER_ID"] if "HC_COUNTERS" in decoded else None
        self.unit.note_set_aside(times, ids)

    def _heard(self, frames: Frames, decoded: dict[str, DecodedRows]) -> None:
        """When the unit was heard: the intervals past SILENCE_KEPT_S with no frame of its between."""
        rows = [rs for rs, _ in decoded.values()]
        if not rows:
            return
        t = np.sort(frames["t_s"][np.concatenate(rows)])
        if not math.isnan(self.unit_last_rx_s):
            t = np.concatenate(([self.unit_last_rx_s], t))
        long = np.flatnonzero(np.diff(t) > SILENCE_KEPT_S)
        room = MAX_SILENCES_KEPT - len(self.silences)
        self.silences += [(float(t[i]), float(t[i + 1])) for i in long[: max(room, 0)]]
        self.unit_last_rx_s = (
            max(float(t[-1]), self.unit_last_rx_s) if not math.isnan(self.unit_last_rx_s) else float(t[-1])
        )

    def _paired(self, echo: npt.NDArray[np.int64], last_sent: npt.NDArray[np.int64], modulus: int) -> Any:
        """The samples the echoes name: the newest sent with that sequence, if less than MAX_REPLY_LAG ago
        (-1: none)."""
        k = last_sent - ((last_sent - echo) % modulus)
        return np.where((k >= 0) & (last_sent >= 0) & (last_sent - k < MAX_REPLY_LAG), k, -1)

    def _attitude(self, frames: Frames, att: DecodedRows, last_sent_row: Any) -> tuple[Any, Any]:
        """The block's ATTITUDE frames: the first reply to each sample kept. Returns their rows and samples."""
        rows, sig = att
        self.unit.check_rolling_many("ATTITUDE", "ATTITUDE_COUNTER", sig["ATTITUDE_COUNTER"])
        k = self._paired(sig["SEQUENCE_ECHO"].astype(np.int64), last_sent_row[rows], 256)
        paired = k >= 0
        self.unpaired += int(np.count_nonzero(~paired))
        keep = paired & _first_of_each(k) & np.isnan(self.heading_deg[np.maximum(k, 0)])
        self.duplicates += int(np.count_nonzero(paired & ~keep))  # the first reply to a sample is kept
        kk = k[keep]
        self.heading_deg[kk] = sig["HEADING"][keep]
        self.mode[kk] = sig["MODE"][keep].astype(np.int16)
        flags = (
            sig["ATTITUDE_VALID"].astype(np.uint8)
            | sig["BIAS_APPLIED"].astype(np.uint8) << 1
            | sig["CONFIG_ERROR"].astype(np.uint8) << 2
            | sig["NUMERIC_FAULT"].astype(np.uint8) << 3
            | sig["GAP_BEFORE"].astype(np.uint8) << 4
        )
        self.flags[kk] = flags[keep]
        self.reply_wall_s[kk] = frames["t_s"][rows[keep]]
        if kk.size:
            self._last_reply = max(self._last_reply, int(kk.max()))
        return rows, k

    def _tilt(self, tilt: DecodedRows, last_sent_row: Any, att_rows: Any, att_k: Any) -> None:
        """The block's ATTITUDE_TILT frames: each with the ATTITUDE before it where their echoes agree, else
        by its own 7-bit echo."""
        rows, sig = tilt
        low = sig["SEQUENCE_ECHO_LOW"].astype(np.int64)
        before = np.searchsorted(att_rows, rows, side="left") - 1  # the latest ATTITUDE before
        latest = att_k[np.maximum(before, 0)] if att_k.size else np.zeros(rows.shape[0], dtype=np.int64)
        k_att = np.where(before >= 0, latest, self._last_attitude_k)
        k_low = self._paired(low, last_sent_row[rows], 128)
        k = np.where((k_att >= 0) & ((k_att & 0x7F) == low), k_att, k_low)
        paired = k >= 0
        self.unpaired += int(np.count_nonzero(~paired))
        keep = paired & _first_of_each(k) & np.isnan(self.pitch_deg[np.maximum(k, 0)])
        self.pitch_deg[k[keep]] = sig["PITCH"][keep]
        self.roll_deg[k[keep]] = sig["ROLL"][keep]

    # ------------------------------------------------------------- errors
    def errors(self, k0: int = 0, k1: int | None = None, names: tuple[str, ...] | None = None) -> dict[str, FloatArray]:
        """Truth, unit and error series of samples [k0, k1) (NaN where no reply), degrees: those of
        ``names`` (default :data:`COLUMNS`), each made only where asked for."""
        sl = slice(k0, k1)
        want = self.COLUMNS if names is None else names
        truth = self.stim.truth  # of the true matrix only the rows asked for: two for the heading, one the vertical
        truth_heading = down = np.empty(0)
        if {"truth_heading_deg", "heading_error_deg"} & set(want):
            truth_heading = measure.heading_deg(truth.mat_nb_rows_at(sl, (0, 1)))
        if {"truth_tilt_deg", "tilt_error_deg"} & set(want):
            down = truth.mat_nb_rows_at(sl, (2,))[:, 0, :]
        out: dict[str, FloatArray] = {}
        for name in want:
            if name == "t_s":
                out[name] = self.stim.truth.t_s[sl]
            elif name == "truth_heading_deg":
                out[name] = truth_heading
            elif name == "unit_heading_deg":
                out[name] = wrap_deg(self.heading_deg[sl])
            elif name == "heading_error_deg":
                out[name] = measure.heading_error_deg(self.heading_deg[sl], truth_heading)
            elif name == "truth_tilt_deg":
                out[name] = measure.tilt_deg_of_down(down)
            elif name == "unit_tilt_deg":
                unit_down = measure.down_b(self.pitch_deg[sl], self.roll_deg[sl])
                out[name] = measure.tilt_deg_of_down(unit_down)
            elif name == "tilt_error_deg":
                out[name] = measure.tilt_error_deg(self.pitch_deg[sl], self.roll_deg[sl], down)
            elif name == "latency_ms":
                out[name] = (self.reply_wall_s[sl] - self.sent_wall_s[sl]) * 1e3
            else:
                raise KeyError(name)
        return out

    COLUMNS = (
        "t_s",
        "truth_heading_deg",
        "unit_heading_deg",
        "heading_error_deg",
        "truth_tilt_deg",
        "unit_tilt_deg",
        "tilt_error_deg",
        "latency_ms",
    )

    def column(self, name: str, chunk: int = 1 << 16) -> FloatArray:
        """One series of :meth:`errors` over the whole run, computed a chunk at a time (a 3-hour run's
        errors all at once would hold a dozen full-length arrays)."""
        if name == "t_s":
            return self.stim.truth.t_s
        out = np.empty(self.stim.n + 1)
        for k0, part in zip(range(0, out.shape[0], chunk), self.column_parts(name, chunk), strict=False):
            out[k0 : k0 + part.shape[0]] = part
        return out

    def column_parts(self, name: str, chunk: int = 1 << 16) -> Iterator[FloatArray]:
        """:meth:`column` a chunk at a time, in order: a writer of the series holds one chunk, not 8.6 MB of
        a 3-hour run (the summary and STEM.npz each make the errors: kept for both, they were held through
        the files' writing, the run's peak 8 MB higher)."""
        if name == "t_s":
            yield self.stim.truth.t_s
            return
        n1 = self.stim.n + 1
        for k0 in range(0, n1, chunk):
            yield self.errors(k0, min(k0 + chunk, n1), (name,))[name]

    def angles_deg(self) -> tuple[FloatArray, FloatArray, FloatArray]:
        return self.heading_deg, self.pitch_deg, self.roll_deg


def _first_of_each(k: npt.NDArray[np.int64]) -> npt.NDArray[np.bool_]:
    """True at the first occurrence of each value of ``k`` (in its order)."""
    if bool((k[1:] > k[:-1]).all()):  # rising, as replies nearly always come: each is its value's first
        return np.ones(k.shape[0], dtype=bool)
    first = np.zeros(k.shape[0], dtype=bool)
    first[np.unique(k, return_index=True)[1]] = True
    return first
