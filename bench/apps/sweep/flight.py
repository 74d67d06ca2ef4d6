"""Flying missions: the motion's truth shared by a worker's missions, one mission through the sensor
models, integrators and the C core's batch path, a task of missions (what a Dask worker runs).
"""

from __future__ import annotations

import dataclasses
import math
import zlib
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from bench.apps.sweep.grid import DRAWN, Point
from bench.apps.sweep.missions import basis_hash, draw, mission_scenario, mission_seed
from bench.errors import BenchError
from bench.judge import measure
from bench.model.scenario import Scenario
from bench.model.sensors import SensorModel
from bench.stimulus import integrator, truth
from bench.unit import core

RESULTS = (
    "final_heading_error_deg",
    "max_abs_heading_error_deg",
    "drift_deg_h",
    "final_tilt_error_deg",
    "max_tilt_error_deg",
    "max_abs_det_minus_one",  # the unit flags a numeric fault past 0.1 (a run over the bus stops there)
)


NUMERIC_FAULT_DET = 0.1  # firmware_stub/src/hc_core.c


#: samples a chunk of the core's batch path (the buffers a worker reuses)
CHUNK = 8192


#: samples a task should hold, roughly (a task of ~0.5 s: cheap to lose with its worker)
TASK_SAMPLES = 2_000_000


@dataclass(frozen=True)
class Motion:
    """What every mission of a scenario shares: its truth and the series derived from it."""

    truth: truth.Truth
    heading_deg: npt.NDArray[np.float64]  # (n+1,) as the monitor computes it
    down_b: npt.NDArray[np.float64]  # (n+1, 3) row 2 of mat_nb: NAV down in body axes
    t_h: npt.NDArray[np.float64]  # (n+1,) sample times, h
    nav: npt.NDArray[np.bool_]  # (n+1,) the NAVIGATE samples (a run summary's mask for its drift)


_motions: dict[str, Motion] = {}


def motion_of(scn: Scenario) -> Motion:
    """The scenario's motion, computed once per process (a worker's tasks share it)."""
    key = basis_hash(dataclasses.replace(scn, sensors=SensorModel()))
    if key not in _motions:
        _motions.clear()  # one scenario at a time: a 3-hour truth is ~100 MB
        tr = truth.propagate(scn)
        mat = tr.mat_nb_at(slice(None))
        nav = np.ones(tr.t_s.shape[0], dtype=bool)
        nav[: scn.n_align + 1] = False
        _motions[key] = Motion(
            truth=tr,
            heading_deg=measure.heading_deg(mat),
            down_b=np.ascontiguousarray(mat[:, 2, :]),
            t_h=tr.t_s / 3600.0,
            nav=nav,
        )
    return _motions[key]


@dataclass
class _Buffers:
    readings: npt.NDArray[np.uint16]
    seq: npt.NDArray[np.uint8]
    heading_bam: npt.NDArray[np.uint32]
    mats: npt.NDArray[np.float64]
    heading_error_deg: npt.NDArray[np.float64]


_buffers: _Buffers | None = None


def _buffers_for(n1: int) -> _Buffers:
    global _buffers
    if _buffers is None or _buffers.readings.shape[0] < n1:
        _buffers = _Buffers(
            readings=np.empty((n1, 3), dtype=np.uint16),
            seq=(np.arange(n1) % 256).astype(np.uint8),
            heading_bam=np.empty(CHUNK, dtype=np.uint32),
            mats=np.empty((CHUNK, 3, 3)),
            heading_error_deg=np.zeros(n1),
        )
    return _buffers


def fly(run: Scenario, motion: Motion) -> dict[str, float]:
    """One mission's results (:data:`RESULTS`), the unit's C core in-process, a chunk at a time."""
    tr = motion.truth
    n1 = tr.t_s.shape[0]
    buf = _buffers_for(n1)
    readings = integrator.readings_for(run, tr, out=buf.readings)
    c = core.Core()
    core.setup_for(c, run)
    na = run.n_align + 1
    c.run_counts(readings[:na], buf.seq[:na])
    if not c.command("NAVIGATE"):
        raise BenchError(f"{run.name}: the core refused NAVIGATE")
    max_head = max_tilt = max_det = 0.0
    head = tilt = math.nan
    for k0 in range(na, n1, CHUNK):
        k1 = min(k0 + CHUNK, n1)
        m = k1 - k0
        c.run_counts(readings[k0:k1], buf.seq[k0:k1], heading_out=buf.heading_bam[:m], mats_out=buf.mats[:m])
        err = measure.heading_error_deg(buf.heading_bam[:m] * measure.HEADING_DEG_PER_BAM, motion.heading_deg[k0:k1])
        tilt_deg = measure.reported_tilt_error_deg(buf.mats[:m], motion.down_b[k0:k1])
        max_head = max(max_head, float(np.abs(err).max()))
        max_tilt = max(max_tilt, float(tilt_deg.max()))
        buf.heading_error_deg[k0:k1] = err
        det = measure.det(buf.mats[:m])
        max_det = max(max_det, float(np.abs(det - 1.0).max()))
        head, tilt = float(err[-1]), float(tilt_deg[-1])
    return {
        "final_heading_error_deg": head,
        "max_abs_heading_error_deg": max_head,
        "drift_deg_h": measure.slope(motion.t_h, buf.heading_error_deg[:n1], motion.nav) if n1 - na >= 2 else math.nan,
        "final_tilt_error_deg": tilt,
        "max_tilt_error_deg": max_tilt,
        "max_abs_det_minus_one": max_det,
    }


@dataclass(frozen=True)
class Task:
    """Missions [i0, i1) of one point: what a worker is sent."""

    base: Scenario
    point: Point
    key: str
    seed: int
    i0: int
    i1: int

    @property
    def name(self) -> str:
        """Its part file's name (the point by its key's CRC, the missions by their range)."""
        return f"p{zlib.crc32(self.key.encode()):08x}-{self.i0:07d}-{self.i1:07d}"


def fly_batch(task: Task) -> dict[str, Any]:
    """A task's missions, as the columns of its part (lists; the client writes the Parquet)."""
    motion = motion_of(task.base)
    cols: dict[str, list[Any]] = {name: [] for name in ("run", "mission_seed", *DRAWN, *RESULTS)}
    for i in range(task.i0, task.i1):
        m_seed = mission_seed(task.seed, task.key, i)
        run = mission_scenario(task.base, task.point, m_seed)
        row = {"run": i, "mission_seed": m_seed, **draw(task.point, m_seed), **fly(run, motion)}
        for name, col in cols.items():
            col.append(row[name])
    return cols
