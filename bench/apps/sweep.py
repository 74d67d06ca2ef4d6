"""``bench study sweep``: Monte Carlo of sensor errors over a grid of error budgets, on Dask distributed.

Words, said once here:

* a **budget** is one grid point: the one-sigma of each sensor error per axis (:data:`NOMINAL_SIGMA`'s keys,
  each axis drawn independently), times ``scale``; a grid key not given keeps its nominal sigma. A point
  may also set the unit's ``algorithm`` or ``arithmetic``.
* a **mission** is one draw of the errors flown through the scenario: the sensor models, integrators and
  the unit's C core exactly as a run over the bus (``build/libhcs.so`` + the core's batch path), the
  motion's truth computed once per worker and shared by its missions.
* mission ``i`` of point ``P`` under seed ``S`` draws from ``SeedSequence(S, spawn_key=(crc32(P), i))``: a
  result depends on neither the workers nor the order of the tasks.
* heading errors are unit minus truth in deg at every sample; ``drift_deg_h`` is their least-squares slope
  over NAVIGATE (a run summary's); tilt errors are the angle between the unit's and the true down, deg.
* a mission **meets the goal** if its |final heading error| <= goal x mission hours (0.8 deg/h over 3 h:
  2.4 deg) and the unit flagged no numeric fault (|det - 1| > 0.1, where a run stops); a budget meets
  it if that share of its missions is at least ``confidence``. The share's interval is Wilson's at the
  same confidence.

Results stream to ``OUT/parts/*.parquet`` (one file per finished task, written whole or not at all); a
sweep run again with the same arguments computes only the missing parts. ``OUT/missions.parquet`` is all
of them in grid order, ``OUT/sweep.md``, ``OUT/sweep.json`` and the PNGs the report.
"""

from __future__ import annotations

import dataclasses
import hashlib
import itertools
import json
import math
import os
import sys
import time
import zlib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from bench.contract import dbc
from bench.contract.names import ALGORITHM, ARITHMETIC
from bench.errors import BenchError
from bench.judge.summary import slope
from bench.model import scenario as scenario_mod
from bench.model.faults import FaultPlan
from bench.model.scenario import Scenario
from bench.model.sensors import SensorErrors, SensorModel
from bench.stimulus import integrator, truth
from bench.unit import core
from bench.units import wrap_deg

#: One-sigma sensor errors of the nominal specification (report Sections 4, 6), per axis.
NOMINAL_SIGMA: dict[str, float] = {
    "bias_deg_h": 1.0,
    "scale_factor": 0.005,  # 0.5 %: the drawn scale factor is 1 + N(0, sigma)
    "asymmetry": 0.0002,  # 0.02 % (SPEC 4: the matching needed)
    "nonlinearity": 0.0001,  # 0.01 % (SPEC 4: realistic)
    "bias_drift_deg_h_h": 0.1,
}
#: Grid keys: the sigmas, their common multiplier, and the unit's settings.
NUMERIC_KEYS = (*NOMINAL_SIGMA, "scale")
CHOICE_KEYS: dict[str, tuple[str, ...]] = {
    "algorithm": tuple(ALGORITHM.names()),
    "arithmetic": tuple(ARITHMETIC.names()),
}
GRID_KEYS = (*NUMERIC_KEYS, *CHOICE_KEYS)
DEFAULT_GRID: dict[str, tuple[float | str, ...]] = {"scale": (0.1, 0.25, 0.5, 1.0, 2.0)}
#: The errors drawn per mission, in the order they are drawn: axis X's five, then Y's, then Z's.
DRAWN = tuple(f"{axis}_{key}" for axis in "xyz" for key in NOMINAL_SIGMA)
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


# ------------------------------------------------------------------ the grid


Point = dict[str, float | str]


def parse_grid(items: Sequence[str]) -> dict[str, tuple[float | str, ...]]:
    """``KEY=V1,V2,...`` items -> {key: values}; BenchError naming the item for anything wrong."""
    grid: dict[str, tuple[float | str, ...]] = {}
    for item in items:
        key, eq, text = item.partition("=")
        key = key.strip()
        where = f"--grid {item!r}"
        if not eq:
            raise BenchError(f"{where}: expected KEY=V1,V2,... (keys: {', '.join(GRID_KEYS)})")
        if key not in GRID_KEYS:
            raise BenchError(f"{where}: unknown key {key!r} (keys: {', '.join(GRID_KEYS)})")
        if key in grid:
            raise BenchError(f"{where}: {key} given twice")
        words = [w.strip() for w in text.split(",")]
        if not text.strip() or any(not w for w in words):
            raise BenchError(f"{where}: an empty value (give {key}=V1,V2,...)")
        values: list[float | str] = []
        for w in words:
            if key in CHOICE_KEYS:
                if w not in CHOICE_KEYS[key]:
                    raise BenchError(f"{where}: no {key} {w!r} (one of {', '.join(CHOICE_KEYS[key])})")
                values.append(w)
                continue
            try:
                v = float(w)
            except ValueError:
                raise BenchError(f"{where}: {w!r} is not a number") from None
            if not math.isfinite(v) or v < 0 or (key == "scale" and v == 0):
                raise BenchError(f"{where}: {w!r}: a {key} must be {'> 0' if key == 'scale' else '>= 0'} and finite")
            values.append(v)
        if len(set(values)) != len(values):
            raise BenchError(f"{where}: a value given twice")
        grid[key] = tuple(values)
    return grid or dict(DEFAULT_GRID)


def points(grid: Mapping[str, Sequence[float | str]]) -> list[Point]:
    """Every combination, the first key slowest."""
    keys = list(grid)
    return [dict(zip(keys, combo, strict=True)) for combo in itertools.product(*(grid[k] for k in keys))]


def point_key(point: Point) -> str:
    """A point's canonical name (keys sorted, numbers by repr): its seeds and part files hang on it."""
    return ",".join(f"{k}={v!r}" if isinstance(v, float) else f"{k}={v}" for k, v in sorted(point.items()))


def sigmas(point: Point) -> dict[str, float]:
    """The point's one-sigma per error, per axis."""
    scale = float(point.get("scale", 1.0))
    return {k: float(point.get(k, nominal)) * scale for k, nominal in NOMINAL_SIGMA.items()}


# ------------------------------------------------------------------ one mission


def mission_seed(seed: int, key: str, i: int) -> int:
    """The 64-bit seed of mission ``i`` of the point named ``key`` under the sweep's ``seed``."""
    ss = np.random.SeedSequence(seed, spawn_key=(zlib.crc32(key.encode()), i))
    return int(ss.generate_state(1, np.uint64)[0])


def draw(point: Point, m_seed: int) -> dict[str, float]:
    """The sensor errors of a mission (:data:`DRAWN`'s names)."""
    rng = np.random.default_rng(m_seed)
    sig = sigmas(point)
    return {f"{axis}_{k}": float(rng.normal(0.0, sig[k])) for axis in "xyz" for k in NOMINAL_SIGMA}


def mission_scenario(base: Scenario, point: Point, m_seed: int) -> Scenario:
    """The scenario a mission flies: the base's motion and unit (the point's settings over them) with the
    drawn errors. A ``bench run`` of it gives the mission's row (tests/test_sweep.py)."""
    return dataclasses.replace(with_unit(base, point), sensors=sensor_model(draw(point, m_seed), m_seed))


def sensor_model(errors: Mapping[str, float], m_seed: int) -> SensorModel:
    """The sensors of a mission from its drawn errors (:data:`DRAWN`'s names: a draw, or a row)."""
    axes = tuple(
        SensorErrors(
            bias_deg_h=errors[f"{a}_bias_deg_h"],
            scale_factor=1.0 + errors[f"{a}_scale_factor"],
            asymmetry=errors[f"{a}_asymmetry"],
            nonlinearity=errors[f"{a}_nonlinearity"],
            bias_drift_deg_h_h=errors[f"{a}_bias_drift_deg_h_h"],
        )
        for a in "xyz"
    )
    return SensorModel(axes=(axes[0], axes[1], axes[2]), seed=m_seed % 2**32)


def with_unit(base: Scenario, point: Point) -> Scenario:
    """The base scenario with the point's unit settings (algorithm, arithmetic) where it has them."""
    return dataclasses.replace(
        base,
        algorithm=str(point.get("algorithm", base.algorithm)),
        arithmetic=str(point.get("arithmetic", base.arithmetic)),
    )


def mission_from_row(base: Scenario, spec: str) -> Scenario:
    """The scenario of one mission of a sweep, ``FILE.parquet:ROW`` (a row of ``missions.parquet`` or of a
    part): the base (the scenario and duration the sweep flew) with the row's errors, seed and unit.
    BenchError naming the file for a file that is not a sweep's or a row it does not have."""
    import pyarrow.parquet as pq

    path, sep, row_text = spec.rpartition(":")
    if not sep or not row_text.isdigit():
        raise BenchError(f"--mission {spec}: expected FILE.parquet:ROW (a row of a sweep's missions.parquet)")
    try:
        t = pq.read_table(path)
    except (OSError, ValueError) as e:
        raise BenchError(f"--mission {path}: not a readable Parquet file ({e})") from None
    missing = [c for c in ("mission_seed", *DRAWN) if c not in t.column_names]
    if missing:
        raise BenchError(f"--mission {path}: not a sweep's missions (no column {missing[0]})")
    row = int(row_text)
    if row >= t.num_rows:
        raise BenchError(f"--mission {spec}: the file has {t.num_rows} missions (rows 0 to {t.num_rows - 1})")
    r = t.slice(row, 1).to_pylist()[0]
    unit: Point = {k: str(r[k]) for k in CHOICE_KEYS if r.get(k) is not None}
    return dataclasses.replace(with_unit(base, unit), sensors=sensor_model(r, int(r["mission_seed"])))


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
            heading_deg=np.degrees(np.arctan2(mat[:, 1, 0], mat[:, 0, 0])),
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


_DB = dbc.load()
_HEADING_DEG_PER_BAM = float(_DB.get_message_by_name("ATTITUDE").get_signal_by_name("HEADING").scale)
_TILT_DEG_PER_RAW = float(_DB.get_message_by_name("ATTITUDE_TILT").get_signal_by_name("PITCH").scale)
_RAD_TO_DEG = 180.0 / math.pi  # the unit's k_rad_to_deg (firmware_stub/src/hc_state.h)


def _as_reported(angle_rad: npt.NDArray[np.float64], lim: int) -> npt.NDArray[np.float64]:
    """An ATTITUDE_TILT angle as the unit sends it and the bench decodes it (llround, clamp, scale), rad."""
    x = angle_rad * _RAD_TO_DEG / _TILT_DEG_PER_RAW
    raw = np.clip(np.copysign(np.floor(np.abs(x) + 0.5), x), -lim, lim - 1)
    return np.radians(raw * _TILT_DEG_PER_RAW)


def tilt_error_deg(mats: npt.NDArray[np.float64], down_b: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
    """The tilt error of the unit's matrices against the true down (NAV down in body axes), as a run's
    monitor measures it: from the pitch and roll the unit reports (hc_attitude, ATTITUDE_TILT)."""
    p = _as_reported(np.arcsin(-np.clip(mats[:, 2, 0], -1.0, 1.0)), 1 << 27)
    r = _as_reported(np.arctan2(mats[:, 2, 1], mats[:, 2, 2]), 1 << 28)
    unit_down = np.stack((-np.sin(p), np.sin(r) * np.cos(p), np.cos(r) * np.cos(p)), axis=1)
    return np.asarray(np.degrees(np.arccos(np.clip(np.einsum("kj,kj->k", unit_down, down_b), -1.0, 1.0))))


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
        err = wrap_deg(buf.heading_bam[:m] * _HEADING_DEG_PER_BAM - motion.heading_deg[k0:k1])
        tilt_deg = tilt_error_deg(buf.mats[:m], motion.down_b[k0:k1])
        max_head = max(max_head, float(np.abs(err).max()))
        max_tilt = max(max_tilt, float(tilt_deg.max()))
        buf.heading_error_deg[k0:k1] = err
        a = buf.mats[:m]
        det = (
            a[:, 0, 0] * (a[:, 1, 1] * a[:, 2, 2] - a[:, 1, 2] * a[:, 2, 1])
            - a[:, 0, 1] * (a[:, 1, 0] * a[:, 2, 2] - a[:, 1, 2] * a[:, 2, 0])
            + a[:, 0, 2] * (a[:, 1, 0] * a[:, 2, 1] - a[:, 1, 1] * a[:, 2, 0])
        )
        max_det = max(max_det, float(np.abs(det - 1.0).max()))
        head, tilt = float(err[-1]), float(tilt_deg[-1])
    return {
        "final_heading_error_deg": head,
        "max_abs_heading_error_deg": max_head,
        "drift_deg_h": slope(motion.t_h, buf.heading_error_deg[:n1], motion.nav) if n1 - na >= 2 else math.nan,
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


# ------------------------------------------------------------------ the sweep


def basis_hash(scn: Scenario) -> str:
    """A scenario's identity for resuming (its numbers, not where its file is)."""
    return hashlib.sha256(repr(dataclasses.replace(scn, path=None)).encode()).hexdigest()[:16]


@dataclass(frozen=True)
class Sweep:
    base: Scenario
    source: str  # file[:variant], as given
    grid: dict[str, tuple[float | str, ...]]
    runs: int
    seed: int
    goal_deg_h: float
    confidence: float
    batch: int

    @property
    def points(self) -> list[Point]:
        return points(self.grid)

    @property
    def mission_h(self) -> float:
        return (self.base.n_samples - self.base.n_align) * self.base.sample_period_s / 3600.0

    def tasks(self) -> list[Task]:
        out = []
        for p in self.points:
            key = point_key(p)
            for i0 in range(0, self.runs, self.batch):
                out.append(Task(self.base, p, key, self.seed, i0, min(i0 + self.batch, self.runs)))
        return out

    def identity(self) -> dict[str, Any]:
        """What the parts in an output folder depend on: a folder holds one identity's parts."""
        return {"scenario": self.source, "scenario_hash": basis_hash(self.base), "seed": self.seed}

    def default_out(self, runs_dir: Path) -> Path:
        """The same arguments, the same folder (so that running them again resumes)."""
        text = json.dumps([self.identity(), point_key_grid(self.grid), self.runs], sort_keys=True)
        return runs_dir / f"sweep-{self.base.name}-{hashlib.sha256(text.encode()).hexdigest()[:8]}"


def point_key_grid(grid: Mapping[str, Sequence[float | str]]) -> list[str]:
    return [point_key(p) for p in points(grid)]


def make(
    source: str,
    grid_items: Sequence[str],
    runs: int,
    seed: int,
    goal_deg_h: float,
    confidence: float,
    duration_s: float | None = None,
    algorithm: str | None = None,
    batch: int | None = None,
) -> Sweep:
    """The sweep the arguments ask for, every one checked (BenchError) before any work."""
    if runs < 1:
        raise BenchError(f"--runs {runs}: at least one mission per grid point")
    grid = parse_grid(grid_items)
    base = scenario_mod.load(source)  # FILE.toml or FILE.toml:VARIANT
    if duration_s is not None:
        base = scenario_mod.with_duration(base, duration_s)
    if algorithm is not None:
        base = dataclasses.replace(base, algorithm=algorithm)
    base = dataclasses.replace(base, sensors=SensorModel())
    if base.stops or base.faults != FaultPlan():
        raise BenchError(f"{source}: a sweep flies plain missions (no stops, no fault plan)")
    for p in points(grid):  # each point's unit must be one the core takes
        c = core.Core()
        if not c.configure(with_unit(base, p).unit_config):
            raise BenchError(f"{source}: the core refuses the unit of grid point {point_key(p)}")
    n = base.n_samples + 1
    batch = batch or max(1, min(runs, round(TASK_SAMPLES / n)))
    return Sweep(base, source, grid, runs, seed, goal_deg_h, confidence, batch)


def connect(scheduler: str | None, workers: int | None, dashboard: str | None) -> Any:
    """A Dask client: on the scheduler at that address, or on a new LocalCluster of processes (one thread
    each: the work is the C core's) with its dashboard at ``dashboard`` (None or "none": without one).
    BenchError if the scheduler does not answer."""
    import logging

    from dask.distributed import Client, LocalCluster

    logging.getLogger("distributed").setLevel(logging.ERROR)
    if scheduler:
        reachable(scheduler)
        try:
            return Client(scheduler, timeout="10s")  # type: ignore[no-untyped-call]
        except (OSError, TimeoutError, ValueError) as e:
            raise BenchError(f"--scheduler {scheduler}: no Dask scheduler answers there ({e})") from None
    cluster = LocalCluster(  # type: ignore[no-untyped-call]
        n_workers=workers or os.cpu_count() or 1,
        threads_per_worker=1,
        processes=True,
        dashboard_address=None if dashboard in (None, "none") else dashboard,
        silence_logs=logging.ERROR,
    )
    return Client(cluster)  # type: ignore[no-untyped-call]


def reachable(address: str, timeout_s: float = 5.0) -> None:
    """BenchError unless something listens at a scheduler's ``tcp://HOST:PORT`` (at once, where a Dask
    client would retry until its timeout)."""
    import socket
    from urllib.parse import urlsplit

    u = urlsplit(address if "://" in address else f"tcp://{address}")
    try:
        port = u.port
    except ValueError:
        port = None
    if u.scheme not in ("tcp", "tls") or not u.hostname or port is None:
        raise BenchError(f"--scheduler {address}: expected tcp://HOST:PORT (e.g. tcp://10.0.0.5:8786)")
    try:
        socket.create_connection((u.hostname, port), timeout=timeout_s).close()
    except OSError as e:
        raise BenchError(f"--scheduler {address}: no Dask scheduler answers there ({e.strerror or e})") from None


def prepare_out(sweep: Sweep, out: Path, write: bool = True) -> set[str]:
    """The output folder, checked against the sweep (BenchError if it holds another's parts); the names
    of the parts already there. ``write=False``: only the check (nothing made)."""
    parts = out / "parts"
    ident_path = out / "sweep.identity.json"
    if ident_path.exists():
        try:
            have = json.loads(ident_path.read_text())
        except (OSError, ValueError) as e:
            raise BenchError(f"{ident_path}: unreadable ({e}); give another --out") from None
        if have != sweep.identity():
            raise BenchError(
                f"{out}: holds the sweep of {have.get('scenario')} seed {have.get('seed')}, not of these "
                "arguments; give another --out"
            )
    elif out.exists() and any(out.iterdir()):
        raise BenchError(f"{out}: not empty and not a sweep's folder; give another --out")
    if not write:
        return set()
    parts.mkdir(parents=True, exist_ok=True)
    ident_path.write_text(json.dumps(sweep.identity(), indent=2) + "\n")
    for tmp in parts.glob("*.tmp"):
        tmp.unlink()  # a part a killed sweep was writing
    return {p.stem for p in parts.glob("*.parquet")}


def write_part(out: Path, task: Task, cols: Mapping[str, Sequence[Any]]) -> None:
    """One task's missions as OUT/parts/NAME.parquet, whole or not at all (written aside, then renamed)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    n = len(cols["run"])
    table = pa.table(
        {
            "point": pa.array([task.key] * n, pa.string()),
            **{k: pa.array([task.point.get(k)] * n, _arrow_type(k)) for k in GRID_KEYS if k in task.point},
            "seed": pa.array([task.seed] * n, pa.int64()),
            "run": pa.array(cols["run"], pa.int64()),
            "mission_seed": pa.array(cols["mission_seed"], pa.uint64()),
            **{k: pa.array(cols[k], pa.float64()) for k in (*DRAWN, *RESULTS)},
        }
    )
    final = out / "parts" / f"{task.name}.parquet"
    tmp = final.with_suffix(".tmp")
    pq.write_table(table, tmp)
    with tmp.open("rb") as f:
        os.fsync(f.fileno())
    tmp.replace(final)


def _arrow_type(key: str) -> Any:
    import pyarrow as pa

    return pa.string() if key in CHOICE_KEYS else pa.float64()


@dataclass
class Outcome:
    computed: int  # missions computed by this call
    kept: int  # missions found already done
    wall_s: float


def run(
    sweep: Sweep,
    out: Path,
    client: Any,
    progress: bool = True,
) -> Outcome:
    """Compute the missing parts on ``client``'s cluster as tasks finish; then the whole table and report."""
    from dask.distributed import as_completed
    from tqdm import tqdm

    done = prepare_out(sweep, out)
    tasks = sweep.tasks()
    todo = [t for t in tasks if t.name not in done]
    kept = sum(t.i1 - t.i0 for t in tasks if t.name in done)
    total = sum(t.i1 - t.i0 for t in tasks)
    t0 = time.perf_counter()
    link = getattr(client, "dashboard_link", None)
    log = sys.stderr
    print(
        f"sweep: {len(sweep.points)} grid points x {sweep.runs} missions of {sweep.source} "
        f"({sweep.mission_h:.2f} h, {sweep.base.n_samples + 1} samples each) in {len(tasks)} tasks; "
        + (f"resuming: {kept} of {total} done in {out}" if kept else f"into {out}"),
        file=log,
    )
    print(f"sweep: Dask dashboard {link}" if link else "sweep: no Dask dashboard", file=log)
    tty = log.isatty()
    bar = tqdm(
        total=total,
        initial=kept,
        unit="mission",
        file=log,
        disable=not progress,
        mininterval=0.5 if tty else 10.0,
        dynamic_ncols=True,
        desc="sweep",
    )
    computed = 0
    try:
        futures = [client.submit(fly_batch, t, key=f"sweep-{out.name}-{t.name}", pure=False) for t in todo]
        by_key = {f.key: t for f, t in zip(futures, todo, strict=True)}
        for fut in as_completed(futures):  # type: ignore[no-untyped-call]
            task = by_key[fut.key]
            try:
                cols = fut.result()
            except Exception as e:
                raise BenchError(f"sweep: task {task.name} ({task.key}) failed: {type(e).__name__}: {e}") from None
            write_part(out, task, cols)
            fut.release()
            computed += task.i1 - task.i0
            bar.update(task.i1 - task.i0)
    finally:
        bar.close()
    wall = time.perf_counter() - t0
    return Outcome(computed, kept, wall)


def table(sweep: Sweep, out: Path) -> Any:
    """Every mission of the sweep, in grid order then run (pyarrow Table), from its parts."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    parts = [pq.read_table(out / "parts" / f"{t.name}.parquet") for t in sweep.tasks()]
    return pa.concat_tables(parts)


def write_table(sweep: Sweep, out: Path) -> Any:
    import pyarrow.parquet as pq

    t = table(sweep, out)
    tmp = out / "missions.parquet.tmp"
    pq.write_table(t, tmp)
    tmp.replace(out / "missions.parquet")
    return t


# ------------------------------------------------------------------ the report


def wilson(k: int, n: int, confidence: float) -> tuple[float, float]:
    """Wilson's interval of a share k / n at two-sided ``confidence``."""
    from statistics import NormalDist

    if n == 0:
        return (math.nan, math.nan)
    z = NormalDist().inv_cdf(0.5 + confidence / 2.0)
    p = k / n
    d = 1.0 + z * z / n
    c = (p + z * z / (2 * n)) / d
    h = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / d
    return (min(p, max(0.0, c - h)), max(p, min(1.0, c + h)))


def levels(sweep: Sweep, t: Any) -> list[dict[str, Any]]:
    """Per grid point: its budget, the distribution of its missions' errors, the share meeting the goal."""
    limit = sweep.goal_deg_h * sweep.mission_h
    col = {name: t.column(name).to_numpy() for name in ("point", *RESULTS)}
    out = []
    for p in sweep.points:
        key = point_key(p)
        sel = col["point"] == key
        final = np.abs(col["final_heading_error_deg"][sel])
        faults = col["max_abs_det_minus_one"][sel] > NUMERIC_FAULT_DET
        n = int(sel.sum())
        k = int(np.count_nonzero((final <= limit) & ~faults))
        worst = int(np.flatnonzero(sel)[int(np.argmax(final))]) if n else -1
        lo, hi = wilson(k, n, sweep.confidence)
        q = round(sweep.confidence * 100)
        out.append(
            {
                "point": key,
                **p,
                "sigma": sigmas(p),
                "missions": n,
                "numeric_faults": int(faults.sum()),
                "meeting": k,
                "share": k / n if n else math.nan,
                "share_low": lo,
                "share_high": hi,
                "meets": n > 0 and k / n >= sweep.confidence,
                "demonstrated": n > 0 and lo >= sweep.confidence,
                f"p{q}_abs_final_heading_error_deg": float(np.quantile(final, sweep.confidence)) if n else math.nan,
                "mean_final_heading_error_deg": float(col["final_heading_error_deg"][sel].mean()),
                "std_final_heading_error_deg": float(col["final_heading_error_deg"][sel].std()),
                "mean_abs_drift_deg_h": float(np.abs(col["drift_deg_h"][sel]).mean()),
                "max_tilt_error_deg": float(col["max_tilt_error_deg"][sel].max()),
                "worst_row": worst,  # its row in missions.parquet (bench run --mission)
            }
        )
    return out


def loosest(sweep: Sweep, lv: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """The budgets that meet the goal with no looser one that does (larger in every sigma, same unit):
    the smallest requirement on the sensors that the sweep shows to be enough."""
    ok = [x for x in lv if x["meets"]]

    def looser(a: dict[str, Any], b: dict[str, Any]) -> bool:
        same_unit = all(a.get(k) == b.get(k) for k in CHOICE_KEYS)
        ge = all(a["sigma"][k] >= b["sigma"][k] for k in NOMINAL_SIGMA)
        return same_unit and ge and a["sigma"] != b["sigma"]

    return [b for b in ok if not any(looser(a, b) for a in ok)]


def report(sweep: Sweep, out: Path, t: Any, outcome: Outcome | None = None) -> str:
    lv = levels(sweep, t)
    best = loosest(sweep, lv)
    q = round(sweep.confidence * 100)
    limit = sweep.goal_deg_h * sweep.mission_h
    keys = list(sweep.grid)
    lines = [
        f"# Monte Carlo sweep: {sweep.source}, {sweep.base.algorithm}/{sweep.base.arithmetic}, "
        f"{sweep.mission_h:.2f} h missions, goal {sweep.goal_deg_h:g} deg/h at {sweep.confidence:.0%}",
        "",
        f"{len(lv)} grid points x {sweep.runs} missions, seed {sweep.seed}. A mission meets the goal if its "
        f"|final heading error| <= {limit:.2f} deg ({sweep.goal_deg_h:g} deg/h x {sweep.mission_h:.2f} h); "
        f"a budget meets it if at least {sweep.confidence:.0%} of its missions do (share with its Wilson "
        f"{sweep.confidence:.0%} interval; 'shown' where the interval's low end clears it too).",
        "",
        "Nominal one-sigma errors per axis (scale 1): "
        + ", ".join(f"{k} {v:g}" for k, v in NOMINAL_SIGMA.items())
        + ".",
        "",
        "| " + " | ".join(keys) + f" | missions | numeric faults | meeting | share | interval | p{q} abs final, deg "
        "| mean abs slope, deg/h | max tilt, deg | meets | worst mission |",
        "| " + " | ".join("---" for _ in keys) + " | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for x in lv:
        verdict = ("yes, shown" if x["demonstrated"] else "yes") if x["meets"] else "no"
        lines.append(
            "| "
            + " | ".join(f"{x[k]:g}" if isinstance(x[k], float) else str(x[k]) for k in keys)
            + f" | {x['missions']} | {x['numeric_faults']} | {x['meeting']} | {x['share']:.3f}"
            f" | {x['share_low']:.3f}-{x['share_high']:.3f}"
            f" | {x[f'p{q}_abs_final_heading_error_deg']:.3f} | {x['mean_abs_drift_deg_h']:.3f}"
            f" | {x['max_tilt_error_deg']:.3f} | {verdict} | row {x['worst_row']} |"
        )
    lines.append("")
    if best:
        for b in best:
            lines.append(
                f"**Loosest budget meeting the goal**: {b['point']}: one-sigma per axis "
                + ", ".join(f"{k} {v:.3g}" for k, v in b["sigma"].items())
                + f" ({b['meeting']} of {b['missions']} missions, share {b['share']:.3f}, interval "
                f"{b['share_low']:.3f}-{b['share_high']:.3f}"
                + ("" if b["demonstrated"] else f"; more missions needed to show it at {sweep.confidence:.0%}")
                + ")."
            )
    else:
        lines.append("**No budget of the grid meets the goal.**")
    lines += [
        "",
        "To fly a mission over a bus (here the worst of the last budget's): `bench run "
        f"{sweep.source} --duration-s {sweep.base.duration_s:g} "
        f"--mission {out / 'missions.parquet'}:{lv[-1]['worst_row']}` (any row; `bench operate` takes it too).",
    ]
    if outcome is not None:
        rate = outcome.computed / outcome.wall_s if outcome.wall_s > 0 else math.nan
        lines += [
            "",
            f"Computed {outcome.computed} missions in {outcome.wall_s:.1f} s ({rate:.1f} missions/s)"
            + (f", {outcome.kept} kept from before" if outcome.kept else "")
            + ".",
        ]
    lines += ["", "Figures: ecdf.png" + "".join(f", share_{k}.png" for k in numeric_keys(sweep)), ""]
    text = "\n".join(lines)
    (out / "sweep.md").write_text(text)
    summary = {
        "scenario": sweep.source,
        "algorithm": sweep.base.algorithm,
        "arithmetic": sweep.base.arithmetic,
        "mission_h": sweep.mission_h,
        "goal_deg_h": sweep.goal_deg_h,
        "confidence": sweep.confidence,
        "runs": sweep.runs,
        "seed": sweep.seed,
        "grid": sweep.grid,
        "nominal_sigma": NOMINAL_SIGMA,
        "levels": lv,
        "loosest_meeting": [b["point"] for b in best],
    }
    (out / "sweep.json").write_text(json.dumps(summary, indent=2) + "\n")
    plots(sweep, out, t, lv)
    return text


def numeric_keys(sweep: Sweep) -> list[str]:
    return [k for k in sweep.grid if k in NUMERIC_KEYS and len(sweep.grid[k]) > 1]


def plots(sweep: Sweep, out: Path, t: Any, lv: list[dict[str, Any]]) -> list[Path]:
    """ecdf.png: per point the distribution of |final heading error| against the goal; share_KEY.png: per
    numeric grid key, the share of missions meeting the goal (with its interval) against the key."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    limit = sweep.goal_deg_h * sweep.mission_h
    pts = t.column("point").to_numpy()
    final = np.abs(t.column("final_heading_error_deg").to_numpy())
    paths = []
    fig, ax = plt.subplots(figsize=(9, 5.5))
    for x in lv:
        v = np.sort(final[pts == x["point"]])
        ax.step(v, np.arange(1, v.size + 1) / v.size, where="post", lw=1.0, label=x["point"])
    ax.axvline(limit, color="k", ls="--", lw=0.8, label=f"goal {limit:.2f} deg")
    ax.axhline(sweep.confidence, color="k", ls=":", lw=0.8)
    ax.set_xscale("log")
    ax.set_xlabel(f"|heading error| at {sweep.mission_h:.2f} h, deg")
    ax.set_ylabel("share of missions")
    ax.set_title(f"{sweep.source}: {sweep.runs} missions per budget")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="lower right")
    fig.tight_layout()
    paths.append(out / "ecdf.png")
    fig.savefig(paths[-1], dpi=90)
    plt.close(fig)
    for key in numeric_keys(sweep):
        others = [k for k in sweep.grid if k != key]
        fig, ax = plt.subplots(figsize=(8, 5))
        groups: dict[str, list[dict[str, Any]]] = {}
        for x in lv:
            groups.setdefault(", ".join(f"{k}={x[k]}" for k in others) or "all", []).append(x)
        for label, xs in groups.items():
            v = np.array([float(x[key]) for x in xs])
            s = np.array([x["share"] for x in xs])
            err = np.array([[x["share"] - x["share_low"] for x in xs], [x["share_high"] - x["share"] for x in xs]])
            err = np.maximum(err, 0.0)  # (the interval's ends are rounded)
            ax.errorbar(v, s, yerr=err, marker="o", capsize=3, lw=1.0, label=label)
        ax.axhline(sweep.confidence, color="k", ls=":", lw=0.8, label=f"{sweep.confidence:.0%}")
        ax.set_xlabel(key + (" (multiplier of the nominal sigmas)" if key == "scale" else " one-sigma"))
        ax.set_ylabel(f"share with |heading error| <= {limit:.2f} deg")
        ax.set_ylim(-0.02, 1.02)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
        ax.set_title(f"{sweep.source}: goal {sweep.goal_deg_h:g} deg/h")
        fig.tight_layout()
        paths.append(out / f"share_{key}.png")
        fig.savefig(paths[-1], dpi=90)
        plt.close(fig)
    return paths
