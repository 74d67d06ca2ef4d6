"""Benchmarks (``bench perf``, run by ``make bench``); never timed unit tests.

* ``loop``: lockstep throughput, samples per second, of the C core driven
  in-process by the batch API, and of the whole frame loop (DBC encode, python-can
  virtual bus, the C core behind it, decode, monitor).
* ``truth``: truth propagation and integrator counts for 3 hours at 100 Hz.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import numpy as np

from bench import core, emulator, integrator, scenario, truth

SCENARIOS = Path(__file__).resolve().parent.parent / "scenarios"


def _core_batch() -> dict[str, Any]:
    scn = scenario.with_duration(scenario.load(SCENARIOS / "section4.toml"), 1800.0)
    stim = emulator.stimulus(scn)
    c = core.Core()
    core.setup_for(c, scn)
    c.run_counts(stim.readings[: scn.n_align + 1], np.arange(scn.n_align + 1))
    c.command(2)
    rest = stim.readings[scn.n_align + 1 :]
    seq = np.arange(scn.n_align + 1, stim.n + 1)
    t0 = time.perf_counter()
    c.run_counts(rest, seq)
    dt = time.perf_counter() - t0
    return {
        "benchmark": "core batch (ctypes, second order, double)",
        "samples": len(rest),
        "seconds": dt,
        "samples_per_s": len(rest) / dt,
        "ns_per_update": dt / len(rest) * 1e9,
    }


def _frame_loop() -> dict[str, Any]:
    import can

    from bench.monitor import Monitor
    from bench.runner import Runner
    from bench.transport import CanLink
    from bench.virtual_unit import VirtualUnit

    scn = scenario.with_duration(scenario.load(SCENARIOS / "section4.toml"), 20.0)
    stim = emulator.stimulus(scn)
    channel = f"perf-{time.monotonic_ns()}"
    with VirtualUnit(can.Bus(interface="virtual", channel=channel)):
        bus = can.Bus(interface="virtual", channel=channel)
        link = CanLink(bus)
        mon = Monitor(stim, link)
        runner = Runner(stim, link, mon)
        stats = runner.run()
        bus.shutdown()
    s = mon.summary()
    return {
        "benchmark": "lockstep frame loop (python-can virtual bus, C core in-process)",
        "samples": stim.n + 1,
        "seconds": stats.wall_s,
        "samples_per_s": (stim.n + 1) / stats.wall_s,
        "latency_p50_ms": s["latency_ms"]["p50"],
        "verdict": s["verdict"],
    }


def _truth() -> dict[str, Any]:
    scn = scenario.with_duration(scenario.load(SCENARIOS / "section4.toml"), 3 * 3600.0)
    t0 = time.perf_counter()
    tr = truth.propagate(scn)
    t1 = time.perf_counter()
    integrator.counts_for(scn, tr.increment_rad)
    t2 = time.perf_counter()
    return {
        "benchmark": "truth + increments, 3 h at 100 Hz",
        "samples": scn.n_samples + 1,
        "seconds": t1 - t0,
        "integrator_seconds": t2 - t1,
    }


def run(what: str) -> list[dict[str, Any]]:
    rows = []
    if what in ("loop", "all"):
        rows += [_core_batch(), _frame_loop()]
    if what in ("truth", "all"):
        rows.append(_truth())
    return rows


def table(rows: list[dict[str, Any]]) -> str:
    out = []
    for r in rows:
        extra = ", ".join(
            f"{k} {v:.4g}" if isinstance(v, float) else f"{k} {v}" for k, v in r.items() if k not in ("benchmark",)
        )
        out.append(f"{r['benchmark']}: {extra}")
    return "\n".join(out)
