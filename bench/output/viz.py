"""Rerun: one recording per run, constant entity paths, and a blueprint like the report's figures.

Entity paths (degrees unless named otherwise; timeline ``sim_time`` is
scenario time in seconds):

    heading/truth  heading/unit       heading_error
    tilt/truth     tilt/unit          tilt_error
    health/det_minus_one              bus/latency_ms  bus/unit/<counter>
    world/truth/vehicle  world/unit/vehicle   (3D attitude, NAV = north, east, down)
    events                            (text log)
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from bench.judge.monitor import Monitor
from bench.judge.summary import RunSummary
from bench.stimulus import truth
from bench.units import FloatArray

APP_ID = "heading_bench"
TIMELINE = "sim_time"
TRUTH_COLOR = (40, 120, 220)
UNIT_COLOR = (230, 110, 30)
BATCH_SAMPLES = 50_000  # samples logged in one go at most ...
BATCH_WALL_S = 0.5  # ... or what came in this much of the host's time
BATCH_SHARE = 0.1  # ... and no sooner than the recording then takes this share of the loop's time
SERIES_HZ = 10.0  # a recording's plots hold at most this many points per second (every sample is in STEM.npz)
ATTITUDE_PER_SERIES = 5  # the 3D view's attitude, once every this many plotted points


def blueprint() -> rrb.Blueprint:
    def series(name: str, origin: str) -> rrb.TimeSeriesView:
        return rrb.TimeSeriesView(name=name, origin=origin)

    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(series("Heading (deg)", "/heading"), series("Heading error (deg)", "/heading_error")),
            rrb.Vertical(series("Tilt (deg)", "/tilt"), series("Tilt error (deg)", "/tilt_error")),
            rrb.Vertical(
                rrb.Spatial3DView(name="Attitude: truth (blue), unit (orange)", origin="/world"),
                rrb.Tabs(
                    series("Reply latency (ms)", "/bus/latency_ms"),
                    series("Unit counters", "/bus/unit"),
                    series("det(C) - 1", "/health"),
                ),
                rrb.TextLogView(name="Events", origin="/events"),
            ),
            column_shares=[2, 2, 2],
        ),
        collapse_panels=True,
    )


def _xyzw(quat_nb: FloatArray) -> FloatArray:
    """Quaternions (w, x, y, z) as Rerun takes them, (x, y, z, w) (a batch of them is converted at once;
    one of matrices, matrix by matrix)."""
    return np.ascontiguousarray(quat_nb[..., [1, 2, 3, 0]])


def euler_to_mat(heading_deg: FloatArray, pitch_deg: FloatArray, roll_deg: FloatArray) -> FloatArray:
    """C = Rz(heading) Ry(pitch) Rx(roll) of angles in deg, (n, 3, 3)."""
    return truth.euler_matrix(np.radians(heading_deg), np.radians(pitch_deg), np.radians(roll_deg))


class Recorder:
    """Logs a run into ``rec``; call :meth:`log_samples` as samples complete, :meth:`finish` at the end."""

    def __init__(self, rec: rr.RecordingStream, sample_period_s: float = 0.01) -> None:
        self.rec = rec
        self.every = max(1, round(1.0 / (SERIES_HZ * sample_period_s)))  # samples per plotted point
        self._done = 0  # samples [0, _done) are logged
        self._last_batch = time.monotonic()
        self._batch_cost_s = 0.0  # what the last batch took to log (a slow host's batches come less often)
        self._events_logged = 0
        self._faults_logged = 0
        rec.send_blueprint(blueprint())
        rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_DOWN, static=True)
        for who, color, y in (("truth", TRUTH_COLOR, 0.0), ("unit", UNIT_COLOR, 3.0)):
            rec.log(f"world/{who}", rr.Transform3D(translation=[0.0, y, 0.0]), static=True)
            rec.log(f"world/{who}/vehicle", rr.Boxes3D(half_sizes=[[2.0, 1.0, 0.5]], colors=[color]), static=True)
            rec.log(
                f"world/{who}/vehicle/nose",
                rr.Arrows3D(vectors=[[3.0, 0.0, 0.0]], colors=[color]),
                static=True,
            )
        for path, color, name in (
            ("heading/truth", TRUTH_COLOR, "truth"),
            ("heading/unit", UNIT_COLOR, "unit"),
            ("tilt/truth", TRUTH_COLOR, "truth"),
            ("tilt/unit", UNIT_COLOR, "unit"),
            ("heading_error", UNIT_COLOR, "heading error"),
            ("tilt_error", UNIT_COLOR, "tilt error"),
        ):
            rec.log(path, rr.SeriesLines(colors=[color], names=[name]), static=True)

    def _scalars(self, path: str, t_s: FloatArray, values: FloatArray, extremes: bool = False) -> None:
        """One point per ``every`` samples: the first of each block, or with ``extremes`` the largest in
        magnitude (so that a plot of errors shows their peaks)."""
        t_s, values = decimate(t_s, values, self.every, extremes)
        ok = np.isfinite(values)
        if ok.any():
            rr.send_columns(
                path,
                indexes=[rr.TimeColumn(TIMELINE, duration=t_s[ok])],
                columns=rr.Scalars.columns(scalars=values[ok]),
                recording=self.rec,
            )

    def keep_up(self, monitor: Monitor, upto: int) -> None:
        """Log what came since the last batch when a batch is worth it: every BATCH_SAMPLES samples, or
        after BATCH_WALL_S of the host's time (a live viewer stays current; a file is not one chunk per
        100 samples, which costs more than the data), and on a host where a batch is slow to log (a VM
        without KVM) no more often than keeps the recording to BATCH_SHARE of the loop."""
        now = time.monotonic()
        wait_s = max(BATCH_WALL_S, self._batch_cost_s * (1.0 / BATCH_SHARE - 1.0))
        if upto - self._done >= BATCH_SAMPLES or (now - self._last_batch >= wait_s and upto > self._done):
            self.log_samples(monitor, upto)
            self.rec.flush()
            self._last_batch = time.monotonic()
            self._batch_cost_s = self._last_batch - now

    def log_samples(self, monitor: Monitor, upto: int) -> None:
        """Log samples [done, upto) of ``monitor`` (only those with a reply, for the unit)."""
        k0, k1 = self._done, min(upto, monitor.stim.n + 1)
        if k1 <= k0:
            return
        e = monitor.errors(k0, k1)
        t = e["t_s"]
        self._scalars("heading/truth", t, e["truth_heading_deg"])
        self._scalars("heading/unit", t, e["unit_heading_deg"])
        self._scalars("heading_error", t, e["heading_error_deg"], extremes=True)
        self._scalars("tilt/truth", t, e["truth_tilt_deg"])
        self._scalars("tilt/unit", t, e["unit_tilt_deg"])
        self._scalars("tilt_error", t, e["tilt_error_deg"], extremes=True)
        self._scalars("bus/latency_ms", t, e["latency_ms"], extremes=True)

        sel = np.arange(k0, k1)
        sel = sel[sel % (self.every * ATTITUDE_PER_SERIES) == 0]
        if sel.size:
            ts = monitor.stim.truth.t_s[sel]
            rr.send_columns(
                "world/truth/vehicle",
                indexes=[rr.TimeColumn(TIMELINE, duration=ts)],
                columns=rr.Transform3D.columns(quaternion=_xyzw(monitor.stim.truth.quat_nb_at(sel))),
                recording=self.rec,
            )
            h, p, r = (a[sel] for a in monitor.angles_deg())
            ok = np.isfinite(h) & np.isfinite(p)
            if ok.any():
                rr.send_columns(
                    "world/unit/vehicle",
                    indexes=[rr.TimeColumn(TIMELINE, duration=ts[ok])],
                    columns=rr.Transform3D.columns(
                        quaternion=_xyzw(truth.mat_to_quat(euler_to_mat(h[ok], p[ok], r[ok])))
                    ),
                    recording=self.rec,
                )
        self._done = k1
        self.log_unit_report(monitor, float(t[-1]))

    def log_unit_report(self, monitor: Monitor, t_s: float) -> None:
        self.rec.set_time(TIMELINE, duration=t_s)
        u = monitor.unit
        if np.isfinite(u.det_minus_one):
            self.rec.log("health/det_minus_one", rr.Scalars(u.det_minus_one))
        for name, value in u.counters.items():
            self.rec.log(f"bus/unit/{name}", rr.Scalars(float(value)))
        for t_wall, text in monitor.events[self._events_logged :]:
            self.rec.set_time(TIMELINE, duration=scenario_time(monitor, t_wall))
            self.rec.log("events", rr.TextLog(text))
        self._events_logged = len(monitor.events)
        for k, text in monitor.faults[self._faults_logged :]:
            self.rec.set_time(TIMELINE, duration=float(monitor.stim.truth.t_s[k]))
            self.rec.log("events", rr.TextLog(f"bench fault: {text}", level=rr.TextLogLevel.WARN))
        self._faults_logged = len(monitor.faults)

    def finish(self, monitor: Monitor, summary: RunSummary, text: str) -> None:
        self.log_samples(monitor, monitor.stim.n + 1)
        t_end = float(monitor.stim.truth.t_s[-1])
        self.log_unit_report(monitor, t_end)
        levels = {"pass": rr.TextLogLevel.INFO, "inconclusive": rr.TextLogLevel.WARN}
        self.rec.log("events", rr.TextLog(text, level=levels.get(summary.verdict, rr.TextLogLevel.ERROR)))
        self.rec.flush()


def decimate(t_s: FloatArray, values: FloatArray, every: int, extremes: bool) -> tuple[FloatArray, FloatArray]:
    """One sample of each block of ``every``: the first, or the largest in magnitude (NaN where none)."""
    if every <= 1 or len(values) == 0:
        return t_s, values
    n = len(values)
    blocks = -(-n // every)
    padded = np.full(blocks * every, np.nan)
    padded[:n] = values
    grid = padded.reshape(blocks, every)
    if extremes:
        pick = np.where(np.isfinite(grid), np.abs(grid), -1.0).argmax(axis=1)
    else:
        pick = np.zeros(blocks, dtype=np.int64)
    rows = np.arange(blocks) * every + pick
    rows = rows[rows < n]
    return t_s[rows], values[rows]


def scenario_time(monitor: Monitor, t_wall: float) -> float:
    """The scenario time of an event at frame time ``t_wall``: the time of the last sample sent before it
    (0 before the first)."""
    sent = monitor.sent_wall_s
    k = np.flatnonzero(np.isfinite(sent) & (sent <= t_wall))
    return float(monitor.stim.truth.t_s[k[-1]]) if k.size else 0.0


def open_recording(
    name: str, rrd_path: Path | None, *, spawn: bool = False, connect_url: str | None = None
) -> rr.RecordingStream:
    """A recording saved to ``rrd_path`` (if given) and streamed live to a spawned or running viewer."""
    rec = rr.RecordingStream(APP_ID, recording_id=name)
    sinks: list[Any] = []
    if rrd_path is not None:
        rrd_path.parent.mkdir(parents=True, exist_ok=True)
        sinks.append(rr.FileSink(str(rrd_path)))
    if spawn:
        rr.spawn(connect=False)
        sinks.append(rr.GrpcSink())
    elif connect_url is not None:
        sinks.append(rr.GrpcSink(connect_url) if connect_url else rr.GrpcSink())
    if sinks:
        rec.set_sinks(*sinks)
    return rec
