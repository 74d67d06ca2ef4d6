"""The sweep the arguments ask for (every one checked before any work), its identity for resuming and
its tasks.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from bench.apps.sweep.flight import TASK_SAMPLES, Task
from bench.apps.sweep.grid import Point, parse_grid, point_key, point_key_grid, points
from bench.apps.sweep.missions import basis_hash, with_unit
from bench.errors import BenchError
from bench.model import scenario as scenario_mod
from bench.model.faults import FaultPlan
from bench.model.scenario import Scenario
from bench.model.sensors import SensorModel
from bench.unit import core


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
        base = base.with_unit(algorithm=algorithm)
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
