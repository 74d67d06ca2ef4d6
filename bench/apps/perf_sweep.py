"""``bench perf sweep``: the Monte Carlo sweep's speed on Dask (bench.apps.sweep), in one run.

* scaling (without Dask's dashboard): the same missions of ``report_3_4_4`` (3 h at 0.3 s: 36,001 samples
  each) on a LocalCluster of one worker, then of two; missions/s from the first task submitted to the last
  part written, each worker warmed first (its motion computed), the better of two runs each; scaling
  efficiency = rate(2) / (2 x rate(1)).
* goals, as a user runs them (cluster start, Parquet, report and plots included): 10,000 missions of
  ``report_3_4_4`` (goal: 2 minutes), and 1,000 three-hour missions of the Section 4 motion at 100 Hz through
  the 0.06 deg integrators and the unit's algorithm (1.08 M samples each; goal: 5 minutes).
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path
from typing import Any

from bench.apps import sweep
from bench.paths import SCENARIOS


def _timed(sw: sweep.Sweep, workers: int, warm: bool, repeats: int = 1) -> dict[str, Any]:
    """The sweep on a new LocalCluster, ``repeats`` times (the best rate kept: the host's noise only slows)."""
    t0 = time.perf_counter()
    client = sweep.connect(None, workers, None)  # (the dashboard's server would take CPU from the workers)
    rates = []
    try:
        if warm:  # each worker computes the motion before the clock starts
            client.run(sweep.motion_of, sw.base)
        for _ in range(repeats):
            with tempfile.TemporaryDirectory() as tmp:
                out = Path(tmp) / "sweep"
                outcome = sweep.run(sw, out, client)
                t = sweep.write_table(sw, out)
                sweep.report(sw, out, t, outcome)
                rows = t.num_rows
            rates.append(outcome.computed / outcome.wall_s)
    finally:
        client.close()
        if client.cluster is not None:
            client.cluster.close()
    return {
        "workers": workers,
        "missions": rows,
        "missions_per_s": max(rates),
        "rates": rates,
        "wall_s": time.perf_counter() - t0,
    }


def rows(missions: int = 1500, goals: bool = True) -> dict[str, Any]:
    src = str(SCENARIOS / "report_3_4_4.toml")
    sw = sweep.make(src, ["scale=1"], missions, 1, 0.8, 0.95)
    one = _timed(sw, 1, warm=True, repeats=2)
    two = _timed(sw, 2, warm=True, repeats=2)
    out: dict[str, Any] = {
        "scenario": "report_3_4_4 (3 h, 0.3 s)",
        "scaling_missions": missions,
        "one_worker_missions_per_s": one["missions_per_s"],
        "two_workers_missions_per_s": two["missions_per_s"],
        "one_worker_runs_missions_per_s": one["rates"],
        "two_workers_runs_missions_per_s": two["rates"],
        "scaling_efficiency": two["missions_per_s"] / (2.0 * one["missions_per_s"]),
    }
    if goals:
        g1 = _timed(sweep.make(src, ["scale=0.25,0.5,1,2"], 2500, 2, 0.8, 0.95), 2, warm=False)
        out.update(
            goal_report_3_4_4_missions=g1["missions"],
            goal_report_3_4_4_wall_s=g1["wall_s"],
            goal_report_3_4_4_met=g1["wall_s"] <= 120.0,
        )
        s4 = sweep.make(str(SCENARIOS / "section4.toml"), ["scale=0.25,0.5"], 500, 3, 0.8, 0.95, duration_s=10800.0)
        g2 = _timed(s4, 2, warm=False)
        out.update(
            goal_section4_3h_missions=g2["missions"],
            goal_section4_3h_wall_s=g2["wall_s"],
            goal_section4_3h_missions_per_s=g2["missions_per_s"],
            goal_section4_3h_met=g2["wall_s"] <= 300.0,
        )
    return out


def table(r: dict[str, Any]) -> str:
    lines = [
        "# Monte Carlo sweep on Dask (LocalCluster, one thread per worker process)",
        "",
        "| measure | value |",
        "| --- | --- |",
        f"| {r['scenario']}, {r['scaling_missions']} missions: 1 worker | {r['one_worker_missions_per_s']:.1f} "
        "missions/s |",
        f"| the same, 2 workers | {r['two_workers_missions_per_s']:.1f} missions/s |",
        f"| scaling efficiency (2-worker rate / 2 x 1-worker rate; goal >= 0.8) | {r['scaling_efficiency']:.2f} |",
    ]
    if "goal_report_3_4_4_wall_s" in r:
        lines += [
            f"| {r['goal_report_3_4_4_missions']} missions of report_3_4_4, 2 workers, all in (goal <= 120 s) "
            f"| {r['goal_report_3_4_4_wall_s']:.1f} s |",
            f"| {r['goal_section4_3h_missions']} three-hour Section 4 missions at 100 Hz, 2 workers, all in "
            f"(goal <= 300 s) | {r['goal_section4_3h_wall_s']:.1f} s |",
        ]
    return "\n".join(lines) + "\n"
