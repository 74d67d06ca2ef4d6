"""One mission's draw: its seed, the sensor errors drawn for a budget, the scenario it flies (and one
rebuilt from a results row).
"""

from __future__ import annotations

import dataclasses
import hashlib
import zlib
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from bench.apps.sweep.grid import CHOICE_KEYS, DRAWN, NOMINAL_SIGMA, Point, sigmas
from bench.errors import BenchError
from bench.model.scenario import Scenario
from bench.model.sensors import SensorErrors, SensorModel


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
    u = base.unit
    return base.with_unit(
        algorithm=str(point.get("algorithm", u.algorithm)), arithmetic=str(point.get("arithmetic", u.arithmetic))
    )


def mission_from_row(base: Scenario, spec: str) -> Scenario:
    """The scenario of one mission of a sweep, ``FILE.parquet:ROW`` (a row of ``missions.parquet`` or of a
    part): the base (the scenario and duration the sweep flew) with the row's errors, seed and unit.
    BenchError naming the file for a file that is not a sweep's or a row it does not have."""
    import pyarrow.parquet as pq

    path, sep, row_text = spec.rpartition(":")
    if not sep or not row_text.isdigit():
        raise BenchError(f"--mission {spec}: expected FILE.parquet:ROW (a row of a sweep's missions.parquet)")
    if not Path(path).is_file():
        raise BenchError(f"--mission {path}: no such file (expected a sweep's missions.parquet)")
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


def basis_hash(scn: Scenario) -> str:
    """A scenario's identity for resuming (its numbers, not where its file is)."""
    return hashlib.sha256(repr(dataclasses.replace(scn, path=None)).encode()).hexdigest()[:16]
