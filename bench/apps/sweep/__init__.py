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

The package, one file a job: :mod:`.grid` (the budgets), :mod:`.missions` (a mission's draw),
:mod:`.flight` (flying missions on a worker), :mod:`.plan` (the sweep asked for, its tasks),
:mod:`.cluster` (the Dask client), :mod:`.parts` (running it into Parquet parts, resuming),
:mod:`.report` (shares, Wilson intervals, Markdown, JSON, plots). Its public names are here.
"""

from __future__ import annotations

from bench.apps.sweep.cluster import connect, reachable
from bench.apps.sweep.flight import (
    CHUNK,
    NUMERIC_FAULT_DET,
    RESULTS,
    TASK_SAMPLES,
    Motion,
    Task,
    fly,
    fly_batch,
    motion_of,
)
from bench.apps.sweep.grid import (
    CHOICE_KEYS,
    DEFAULT_GRID,
    DRAWN,
    GRID_KEYS,
    NOMINAL_SIGMA,
    NUMERIC_KEYS,
    Point,
    parse_grid,
    point_key,
    point_key_grid,
    points,
    sigmas,
)
from bench.apps.sweep.missions import (
    basis_hash,
    draw,
    mission_from_row,
    mission_scenario,
    mission_seed,
    sensor_model,
    with_unit,
)
from bench.apps.sweep.parts import Outcome, prepare_out, run, table, write_part, write_table
from bench.apps.sweep.plan import Sweep, make
from bench.apps.sweep.report import levels, loosest, numeric_keys, plots, report, wilson

__all__ = [
    "CHOICE_KEYS",
    "CHUNK",
    "DEFAULT_GRID",
    "DRAWN",
    "GRID_KEYS",
    "NOMINAL_SIGMA",
    "NUMERIC_FAULT_DET",
    "NUMERIC_KEYS",
    "RESULTS",
    "TASK_SAMPLES",
    "Motion",
    "Outcome",
    "Point",
    "Sweep",
    "Task",
    "basis_hash",
    "connect",
    "draw",
    "fly",
    "fly_batch",
    "levels",
    "loosest",
    "make",
    "mission_from_row",
    "mission_scenario",
    "mission_seed",
    "motion_of",
    "numeric_keys",
    "parse_grid",
    "plots",
    "point_key",
    "point_key_grid",
    "points",
    "prepare_out",
    "reachable",
    "report",
    "run",
    "sensor_model",
    "sigmas",
    "table",
    "wilson",
    "with_unit",
    "write_part",
    "write_table",
]
