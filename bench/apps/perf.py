"""Benchmarks (``bench perf``, run by ``make bench``); never timed unit tests.

* ``coning``: for each update algorithm x arithmetic (and the two-speed and
  orthonormalised variants), the heading drift under classic coning (3 deg
  half-angle, 1.5 s period, 100 Hz, exact angle increments, whole cone periods,
  45 deg latitude with earth rate; truth in closed form, SPEC 3) and the cost of
  one update in ns.

* ``loop``: lockstep throughput, samples per second, of the C core driven
  in-process by the batch API, and of the whole frame loop (DBC encode, python-can
  virtual bus, the C core behind it, decode, monitor).
* ``truth``: truth propagation and integrator counts for 3 hours at 100 Hz.
"""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np

from bench.contract.names import ALGORITHM, ARITHMETIC
from bench.contract.unit_config import UnitConfig
from bench.judge import measure
from bench.model import scenario
from bench.paths import SCENARIOS
from bench.stimulus import emulator, integrator, truth
from bench.unit import core


def _core_batch() -> dict[str, Any]:
    scn = scenario.with_duration(scenario.load(SCENARIOS / "section4.toml"), 1800.0)
    stim = emulator.stimulus(scn)
    c = core.Core()
    core.setup_for(c, scn)
    c.run_counts(stim.readings[: scn.n_align + 1], np.arange(scn.n_align + 1))
    c.command("NAVIGATE")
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

    from bench.judge.monitor import Monitor
    from bench.judge.summarize import summarize
    from bench.loop.clock import WallClock
    from bench.loop.link import CanLink
    from bench.loop.runner import Runner
    from bench.unit.direct import VirtualUnit

    scn = scenario.with_duration(scenario.load(SCENARIOS / "section4.toml"), 20.0)
    stim = emulator.stimulus(scn)
    channel = f"perf-{time.monotonic_ns()}"
    with VirtualUnit(can.Bus(interface="virtual", channel=channel)):
        bus = can.Bus(interface="virtual", channel=channel)
        clock = WallClock()
        link = CanLink(bus, clock)
        mon = Monitor(stim)
        runner = Runner(stim, link, mon, clock)
        stats = runner.run()
        bus.shutdown()
    s = summarize(mon).to_dict()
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
    integrator.counts_for(scn, tr)
    t2 = time.perf_counter()
    return {
        "benchmark": "truth + increments, 3 h at 100 Hz",
        "samples": scn.n_samples + 1,
        "seconds": t1 - t0,
        "integrator_seconds": t2 - t1,
    }


CONING_HALF_ANGLE_DEG = 3.0
CONING_PERIOD_S = 1.5
CONING_SAMPLE_S = 0.01
CONING_PERIODS = 400  # 600 s
CONING_LATITUDE_DEG = 45.0

#: The bars of the heading-computer issue: (label, predicate over rows, limit text).
ALGORITHMS = tuple(ALGORITHM.names())
ARITHMETICS = tuple(ARITHMETIC.names())


def coning_stimulus() -> tuple[Any, int]:
    b_rad_s = 2.0 * math.pi / CONING_PERIOD_S
    a_rad_s = math.radians(CONING_HALF_ANGLE_DEG) * b_rad_s
    per_period = round(CONING_PERIOD_S / CONING_SAMPLE_S)
    n = CONING_PERIODS * per_period
    return truth.coning_truth(a_rad_s, b_rad_s, CONING_LATITUDE_DEG, CONING_SAMPLE_S, n), per_period


def coning_drift(
    tr: Any,
    per_period: int,
    algorithm: str,
    arithmetic: str,
    rounding: str = "nearest",
    update_divider: int = 1,
    orthonormalize: bool = False,
    timed: bool = True,
) -> dict[str, Any]:
    """Heading drift (deg/h, least squares over whole cone periods) of one configuration."""
    cfg = UnitConfig(
        round(CONING_SAMPLE_S * 1e6), 0.06, algorithm, arithmetic, rounding, orthonormalize, update_divider
    )

    def unit() -> core.Core:
        return core.navigating(cfg, CONING_LATITUDE_DEG)

    mats = unit().run_angles(tr.increment_rad)
    n = tr.increment_rad.shape[0]
    ns = math.nan
    if timed:
        best = math.inf
        for _ in range(3):
            c = unit()
            t0 = time.perf_counter()
            c.run_angles(tr.increment_rad, with_matrices=False)
            best = min(best, time.perf_counter() - t0)
        ns = best / n * 1e9
    err = measure.heading_error_deg(measure.heading_deg(mats), np.degrees(tr.heading_rad[1:]))
    step = math.lcm(per_period, update_divider)
    k = np.arange(step, n + 1, step)
    drift = float(np.polyfit(tr.t_s[k] / 3600.0, err[k - 1], 1)[0])
    return {
        "algorithm": algorithm,
        "arithmetic": arithmetic,
        "rounding": rounding,
        "update_divider": update_divider,
        "orthonormalize": orthonormalize,
        "drift_deg_h": drift,
        "det_minus_one": float(np.linalg.det(mats[-1]) - 1.0),
        "ns_per_update": ns,
    }


def coning_rows() -> list[dict[str, Any]]:
    tr, per_period = coning_stimulus()
    rows = []
    for arith in ARITHMETICS:
        roundings = ("nearest", "truncate") if arith.startswith("fixed") else ("nearest",)
        for alg in ALGORITHMS:
            for rnd in roundings:
                rows.append(coning_drift(tr, per_period, alg, arith, rnd))
        if arith != "double":
            for alg in ("coning_1_12", "coning_two_previous"):
                for div in (2, 4, 8):
                    for ortho in (False, True):
                        rows.append(coning_drift(tr, per_period, alg, arith, "nearest", div, ortho))
    return rows


def coning_bars(rows: list[dict[str, Any]]) -> list[tuple[str, float, str, bool]]:
    """(bar, measured, limit, met) for the issue's bars."""

    def best(arith: str, two_speed: bool = False) -> float:
        vals = [
            abs(r["drift_deg_h"])
            for r in rows
            if r["arithmetic"] == arith and (not two_speed or r["update_divider"] > 1)
        ]
        return float(min(vals))

    def one(alg: str) -> float:
        return float(next(r["drift_deg_h"] for r in rows if r["algorithm"] == alg and r["arithmetic"] == "double"))

    second = one("second_order")
    return [
        ("second order, double: 0.34 +/- 5 %", second, "0.323..0.357", 0.323 <= second <= 0.357),
        (
            "exact + 1/12 previous-sample term, double",
            abs(one("coning_1_12")),
            "<= 2e-4",
            abs(one("coning_1_12")) <= 2e-4,
        ),
        (
            "two-previous-sample coning term, double",
            abs(one("coning_two_previous")),
            "<= 1e-6",
            abs(one("coning_two_previous")) <= 1e-6,
        ),
        ("best two-speed variant, float", best("float", True), "<= 1e-3", best("float", True) <= 1e-3),
        ("best two-speed variant, fixed32", best("fixed32", True), "<= 1e-3", best("fixed32", True) <= 1e-3),
        ("best variant, fixed24", best("fixed24"), "<= 0.6", best("fixed24") <= 0.6),
    ]


def coning_table(rows: list[dict[str, Any]]) -> str:
    head = (
        f"{'algorithm':<22}{'arithmetic':<10}{'rounding':<10}{'N':>2}{'ortho':>6}{'drift deg/h':>14}"
        f"{'det(C)-1':>11}{'ns/update':>11}"
    )
    lines = [
        f"classic coning: {CONING_HALF_ANGLE_DEG} deg half-angle, {CONING_PERIOD_S} s period, "
        f"{1 / CONING_SAMPLE_S:.0f} Hz, {CONING_PERIODS} periods, latitude {CONING_LATITUDE_DEG} deg, "
        "exact increments",
        head,
    ]
    for r in rows:
        lines.append(
            f"{r['algorithm']:<22}{r['arithmetic']:<10}{r['rounding']:<10}{r['update_divider']:>2}"
            f"{'yes' if r['orthonormalize'] else '':>6}{r['drift_deg_h']:>+14.3e}{r['det_minus_one']:>+11.1e}"
            f"{r['ns_per_update']:>11.0f}"
        )
    lines.append("bars:")
    for label, value, limit, ok in coning_bars(rows):
        lines.append(f"  {'met ' if ok else 'MISSED'} {label}: {value:.3e} deg/h ({limit})")
    return "\n".join(lines)


def run(what: str) -> list[dict[str, Any]]:
    rows = []
    if what in ("loop", "all"):
        rows += [_core_batch(), _frame_loop()]
    if what in ("truth", "all"):
        rows.append(_truth())
    return rows


def report(what: str) -> tuple[str, list[dict[str, Any]]]:
    """(printable text, rows) of the benchmarks named by ``what`` (loop, truth, coning, all)."""
    texts, rows = [], []
    if what in ("coning", "all"):
        coning = coning_rows()
        texts.append(coning_table(coning))
        rows += coning
    if what in ("loop", "truth", "all"):
        other = run(what)
        texts.append(table(other))
        rows += other
    return "\n\n".join(texts), rows


def table(rows: list[dict[str, Any]]) -> str:
    out = []
    for r in rows:
        extra = ", ".join(
            f"{k} {v:.4g}" if isinstance(v, float) else f"{k} {v}" for k, v in r.items() if k not in ("benchmark",)
        )
        out.append(f"{r['benchmark']}: {extra}")
    return "\n".join(out)
