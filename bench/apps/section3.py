"""The report's Section 3 sensor-error study (SPEC 5): all 29 cases under the report's letters.

Each case is a scenario file or a variant of one (``scenarios/report_3_4_*.toml``)
and is run twice:

* **the report's conditions** (:func:`bench.apps.lndnav.lndnav`): the report's LNDNAV program
  reproduced. No pulse quantisation: the true and the computed matrices are
  updated, with the exact update, only when a quantized step happens; the
  computed matrix takes the rotation its sensors reported since the previous
  step (the step, bias times the elapsed time, the true earth rate seen through
  the true matrix; the scale factor on all of it) less the earth rate through its
  own matrix.
* **through the integrators and the unit** (:func:`bench.apps.study.through_loop`): the same
  motion and sensors, counted by the 0.06 deg pulse-rebalanced integrators and
  read at the scenario's sampling interval, sent as INTEG_COUNTS frames to the
  C heading computer running the scenario's algorithm, judged by the monitor.

The heading error is read as the report does: the heading error at 3 hours
(computed minus true, deg) less the final heading excursion times the Z
scale-factor error. 3.4.2(f) has X/Y and Z scale factors of opposite errors;
its row also gives the reading with the X/Y error (``bench_xy_correction_deg``).
Times in s (printouts in min), angles in deg, frames as in SPEC 2.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from bench.apps import study
from bench.apps.lndnav import lndnav, printout, reading_deg, series_of_monitor
from bench.apps.study import LoopFactory
from bench.errors import ScenarioError
from bench.model import scenario
from bench.paths import SCENARIOS
from bench.stimulus import emulator
from bench.units import wrap_deg

#: SPEC 5's table of the report's results (heading error after 3 hours, deg).
REPORT_SECTION3 = {
    "3.4.1(b)": 2.85,
    "3.4.1(c)": 2.70,
    "3.4.1(d)": 3.00,
    "3.4.1(e)": 2.85,
    "3.4.2(a)": 2.83,
    "3.4.2(b)": 1.84,
    "3.4.2(d)": -1.07,
}

#: How far a case with a known report value may be from it, deg.
TOLERANCE_DEG = 0.1

#: The cases whose Appendix F printouts are reproduced (heading, tilt and error every print interval).
PRINTOUT_CASES = ("3.4.5(b)", "3.4.6")
#: The report's own truth at 180 min (Appendix F, SPEC 5): true heading and tilt, deg.
APPENDIX_F_TRUTH = {"3.4.5(b)": (172.53, 16.29), "3.4.6": (-2.32, 25.53)}
PRINT_INTERVAL_S = 600.0


def cases() -> list[tuple[str, Path, str | None]]:
    """(case, file, variant) of every Section 3 case, in the report's order.

    ``report_3_4_2.toml`` with variants a..j gives 3.4.2(a) .. 3.4.2(j); a file without variants is one
    case named by its section alone (``report_3_4_3.toml`` = 3.4.3).
    """
    out: list[tuple[str, Path, str | None]] = []
    for path in sorted(SCENARIOS.glob("report_3_4_*.toml"), key=lambda p: [int(x) for x in p.stem.split("_")[1:]]):
        section = ".".join(path.stem.removeprefix("report_").split("_"))
        names = scenario.variants(path)
        if not names:
            out.append((section, path, None))
        out += [(f"{section}({v})", path, v) for v in names]
    return out


def conditions(scn: scenario.Scenario) -> str:
    """The case's conditions as its scenario file states them (the description after ``CASE:``)."""
    text = scn.description.split(": ", 1)[-1]
    return text.split(" (report:")[0]


def _case_scenario(
    path: Path,
    variant: str | None,
    duration_s: float | None,
    threshold_lsb: float | None,
    count_correction: bool | None,
) -> scenario.Scenario:
    """The case's scenario with what the study changes in it (None: as the file says)."""
    import dataclasses

    scn = scenario.load(path, variant)
    if duration_s is not None:
        scn = scenario.with_duration(scn, duration_s)
    if threshold_lsb is not None:
        scn = dataclasses.replace(scn, threshold_lsb=threshold_lsb)
    if count_correction is not None:
        scn = scn.with_unit(count_correction=count_correction)
    return scn


def run_case(
    case: str,
    path: Path,
    variant: str | None,
    loop: LoopFactory | None = None,
    duration_s: float | None = None,
    *,
    threshold_lsb: float | None = None,
    count_correction: bool | None = None,
) -> dict[str, Any]:
    """One case in both conditions; the row of the table, with the series for the figures. The integrator
    column takes the integrators' threshold (``threshold_lsb``: the report's 1 LSB, or 0.5 to round) and the
    unit's count correction as given, else the scenario's."""
    import time

    scn = _case_scenario(path, variant, duration_s, threshold_lsb, count_correction)
    t0 = time.perf_counter()
    stim = emulator.stimulus(scn)
    report_cond = lndnav(scn, stim.truth)
    mon = study.through_loop(stim, loop)
    via_unit = series_of_monitor(mon.errors())
    sf_z = scn.sensors.axes[2].scale_factor - 1.0
    sf_x = scn.sensors.axes[0].scale_factor - 1.0
    bench_deg = reading_deg(report_cond, sf_z)
    integrators_deg = reading_deg(via_unit, sf_z)
    report = REPORT_SECTION3.get(case)
    every = max(1, round(PRINT_INTERVAL_S / scn.sample_period_s))
    row: dict[str, Any] = {
        "case": case,
        "scenario": f"{path.name}:{variant}" if variant else path.name,
        "conditions": conditions(scn),
        "errors": study.describe_errors(scn.sensors),
        "report_deg": report,
        "bench_deg": bench_deg,
        "integrators_deg": integrators_deg,
        "integrator_contribution_deg": integrators_deg - bench_deg,
        "difference_deg": None if report is None else bench_deg - report,
        "raw_heading_error_deg": float(report_cond.heading_error_deg[-1]),
        "true_heading_deg_end": float(report_cond.truth_heading_deg[-1]),
        "true_tilt_deg_end": float(report_cond.truth_tilt_deg[-1]),
        "computed_heading_deg_end": float(report_cond.unit_heading_deg[-1]),
        "computed_tilt_deg_end": float(report_cond.unit_tilt_deg[-1]),
        "threshold_lsb": scn.threshold_lsb,
        "count_correction": scn.unit.count_correction,
        "final_excursion_deg": float(
            wrap_deg(np.array(report_cond.truth_heading_deg[-1] - report_cond.truth_heading_deg[0]))
        ),
        "samples": stim.n + 1,
        "wall_s": time.perf_counter() - t0,
    }
    if sf_x not in (0.0, sf_z):  # 3.4.2(f): X/Y and Z scale factors differ
        row["bench_xy_correction_deg"] = reading_deg(report_cond, sf_x)
    row["series"] = {
        "t_s": report_cond.t_s[::every].tolist(),
        "bench_error_deg": [reading_deg(report_cond, sf_z, k) for k in range(0, stim.n + 1, every)],
        "integrators_error_deg": [reading_deg(via_unit, sf_z, k) for k in range(0, stim.n + 1, every)],
    }
    if case in PRINTOUT_CASES:
        row["printout"] = printout(report_cond, sf_z, every)
    return row


def _job(
    args: tuple[str, str, str | None, LoopFactory | None, float | None, float | None, bool | None],
) -> dict[str, Any]:
    case, path, variant, loop, duration_s, threshold_lsb, count_correction = args
    return run_case(
        case, Path(path), variant, loop, duration_s, threshold_lsb=threshold_lsb, count_correction=count_correction
    )


def run(
    out_dir: Path,
    loop: LoopFactory | None = None,
    wanted: list[str] | None = None,
    duration_s: float | None = None,
    workers: int | None = None,
    *,
    threshold_lsb: float | None = None,
    count_correction: bool | None = None,
    on_done: Callable[[int, int], None] | None = None,
) -> list[dict[str, Any]]:
    """Every case (or the ``wanted`` ones), in parallel in-process; writes section3.json/.md/.png, and
    section3_integrators.png (3.4.4(a) through the three integrator designs) when that case is run."""
    import os

    known = cases()
    if wanted:
        unknown = [c for c in wanted if c not in {k for k, _, _ in known}]
        if unknown:
            raise ScenarioError(
                f"section3: unknown case {', '.join(unknown)}; known: {', '.join(c for c, _, _ in known)}"
            )
    jobs = [
        (c, str(p), v, loop, duration_s, threshold_lsb, count_correction)
        for c, p, v in known
        if not wanted or c in wanted
    ]
    for _, p, v, _, d, th, cc in jobs:  # every case's scenario checked before a worker starts or a row is written
        _case_scenario(Path(p), v, d, th, cc)
    n_workers = 1 if loop else (workers or os.cpu_count() or 1)
    rows = study.parallel(_job, jobs, n_workers, out_dir / "section3.rows.jsonl", on_done)
    order = {c: i for i, (c, _, _) in enumerate(known)}
    rows.sort(key=lambda r: order[r["case"]])
    out_dir.mkdir(parents=True, exist_ok=True)
    figure(out_dir / "section3.png", rows)
    if any(r["case"] == DESIGN_CASE for r in rows):
        design_figure(out_dir / "section3_integrators.png", rows, duration_s)
    table = [{k: v for k, v in r.items() if k != "series"} for r in rows]
    study.write_table(out_dir, "section3", table, markdown(table))
    return table


def failures(rows: list[dict[str, Any]]) -> list[str]:
    """Cases with a known report value that the bench misses by more than the tolerance."""
    return [
        f"{r['case']} ({r['bench_deg']:+.3f} deg, report {r['report_deg']:+.2f})"
        for r in rows
        if r["difference_deg"] is not None and not abs(r["difference_deg"]) <= TOLERANCE_DEG
    ]


def _notes(rows: list[dict[str, Any]]) -> list[str]:
    """What the table's integrator column means, and the designs that remove its contribution."""
    design = {(r.get("threshold_lsb", 1.0), r.get("count_correction", False)) for r in rows}
    return [
        "",
        "Notes:",
        "",
        "* The integrator contribution is the integrators' column less the report's conditions. It is the",
        "  report's integrator itself: with thresholds at +-1 LSB the residual stays in (-1, +1) LSB and its",
        "  sign follows the rate, so the counts lag the angle by about 1/2 LSB in the direction of motion.",
        "  Under in-phase pitch and roll of unequal amplitudes A and B (3.4.4: 10 and 5 deg at 2.5 s) the two",
        "  axes' lags are not parallel to the motion, and the counted path encloses an area every cycle,",
        "  which becomes heading: 2 LSB (A - B) cos(phase) per cycle (the closed form; 3.4.4's continuous",
        "  motion gains +45 deg in 3 hours through 0.06 deg integrators, the quantized steps about +30).",
        "  Per-axis counts alone never show it: each axis still loses no angle. Equal amplitudes give none,",
        "  antiphase or swapped amplitudes flip its sign (tests/test_integrator_design.py); it is",
        "  proportional to the LSB.",
        "* Two designs remove it: integrators that round (thresholds at +-1/2 LSB: `bench study section3",
        "  --threshold-lsb 0.5`, a scenario's `[integrator] threshold_lsb`), or a unit that reads each axis's",
        "  counts 1/2 LSB ahead in the direction of its last pulse (HC_CONFIG COUNT_CORRECTION:",
        "  `--count-correction`, `[unit] count_correction`). section3_integrators.png shows 3.4.4(a) through",
        "  all three. This table: "
        + ", ".join(
            f"threshold +-{th:g} LSB{', the unit correcting its counts' if corr else ''}" for th, corr in sorted(design)
        )
        + ".",
        "* 3.4.2(f): the report prints -2.60, which is the reading with the X/Y scale-factor error (-0.05)",
        "  in the excursion correction; with the Z error (+0.05), as SPEC 5 defines it, the reading is the",
        "  first figure.",
    ]


def _printouts(rows: list[dict[str, Any]]) -> list[str]:
    """The Appendix F printouts of the cases that have one, beside the report's true attitude."""
    lines: list[str] = []
    for r in rows:
        if r.get("printout"):
            lines += ["", f"## Appendix F printout of {r['case']} (report's conditions)", ""]
            lines += [
                "| t, min | true heading | computed heading | true tilt | computed tilt | heading error "
                "| printed error |",
                "| --- | --- | --- | --- | --- | --- | --- |",
            ]
            for p in r["printout"]:
                lines.append(
                    f"| {p['t_min']:.0f} | {p['truth_heading_deg']:+.3f} | {p['unit_heading_deg']:+.3f} | "
                    f"{p['truth_tilt_deg']:.3f} | {p['unit_tilt_deg']:.3f} | {p['heading_error_deg']:+.3f} | "
                    f"{p['printed_error_deg']:+.3f} |"
                )
            lines.append("")
            want = APPENDIX_F_TRUTH.get(r["case"])
            if want is not None:
                lines.append(
                    f"True attitude at the end: heading {r['true_heading_deg_end']:+.2f} deg, tilt "
                    f"{r['true_tilt_deg_end']:.2f} deg; the report's Appendix F at 180 min: heading {want[0]:+.2f} "
                    f"deg, tilt {want[1]:.2f} deg."
                )
    return lines


def markdown(rows: list[dict[str, Any]]) -> str:
    lines = [
        "# Report Section 3 through the bench",
        "",
        "Heading error after the run, deg, read as the report does: computed minus true heading, less the",
        "final heading excursion times the Z scale-factor error. *Report's conditions*: the report's LNDNAV",
        "program reproduced (no pulse quantisation; exact update at each quantized step of what the sensors",
        "reported since the previous one, earth rate through the computer's own matrix). *Integrators*: the",
        "same motion and sensors through 0.06 deg pulse-rebalanced integrators read at the sampling interval,",
        "INTEG_COUNTS frames to the C heading computer (the scenario's algorithm), through the monitor.",
        "Report values are SPEC 5's; blank where SPEC 5 does not give them.",
        "",
        "| case | conditions | report | report's conditions | integrators | integrator contribution |",
        "| --- | --- | --- | --- | --- | --- |",
    ]
    for r in rows:
        rep = "" if r["report_deg"] is None else f"{r['report_deg']:+.2f}"
        bench = f"{r['bench_deg']:+.3f}"
        if "bench_xy_correction_deg" in r:
            bench += f" ({r['bench_xy_correction_deg']:+.3f} with the X/Y error)"
        lines.append(
            f"| {r['case']} | {r['conditions']} | {rep} | {bench} | {r['integrators_deg']:+.3f} | "
            f"{r['integrator_contribution_deg']:+.3f} |"
        )
    lines += _notes(rows)
    lines += _printouts(rows)
    return "\n".join(lines) + "\n"


#: The case section3_integrators.png shows through each integrator design.
DESIGN_CASE = "3.4.4(a)"
DESIGNS = (
    ("the report's: thresholds at +-1 LSB", 1.0, False),
    ("rounding: thresholds at +-1/2 LSB", 0.5, False),
    ("+-1 LSB, the unit reads its counts 1/2 LSB ahead", 1.0, True),
)


def design_figure(path: Path, rows: list[dict[str, Any]], duration_s: float | None = None) -> None:
    """Heading error against time for 3.4.4(a) through each integrator design, with the report's
    conditions (no pulse quantisation) for reference."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    (case, file, variant), *_ = [k for k in cases() if k[0] == DESIGN_CASE]
    base = next(r for r in rows if r["case"] == DESIGN_CASE)
    fig, ax = plt.subplots(figsize=(9, 4.5))
    t_min = np.asarray(base["series"]["t_s"]) / 60.0
    for i, (label, th, corr) in enumerate(DESIGNS):
        r = run_case(case, file, variant, None, duration_s, threshold_lsb=th, count_correction=corr)
        ax.plot(t_min, r["series"]["integrators_error_deg"], color=f"C{i}", marker=".", label=f"{label}")
    ax.plot(
        t_min, base["series"]["bench_error_deg"], color="k", ls="--", lw=1.2, label="report's conditions (no pulses)"
    )
    ax.set_title(f"{DESIGN_CASE}: heading error through 0.06 deg integrators of three designs")
    ax.set_xlabel("time, min")
    ax.set_ylabel("heading error, deg (as the report reads it)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def figure(path: Path, rows: list[dict[str, Any]]) -> None:
    """Per scenario, the heading error (as the report reads it) against time for each of its cases:
    solid in the report's conditions, dashed through the integrators."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    groups: dict[str, list[dict[str, Any]]] = {}
    for r in rows:
        groups.setdefault(r["case"].split("(")[0], []).append(r)
    fig, axes = plt.subplots(len(groups), 1, figsize=(11, 3.2 * len(groups)), squeeze=False)
    for ax, (section, members) in zip(axes[:, 0], groups.items(), strict=True):
        for i, r in enumerate(members):
            s = r["series"]
            t_min = np.asarray(s["t_s"]) / 60.0
            color = f"C{i % 10}"
            ax.plot(t_min, s["bench_error_deg"], color=color, lw=1.2, marker=".", ms=3, label=r["case"])
            ax.plot(t_min, s["integrators_error_deg"], color=color, lw=0.8, ls="--")
        ax.set_title(
            f"{section}: heading error every {PRINT_INTERVAL_S / 60:.0f} min (dashed: through the integrators)"
        )
        ax.set_ylabel("heading error, deg")
        ax.grid(alpha=0.3)
        ax.legend(loc="upper left", fontsize=7, ncol=5)
    axes[-1, 0].set_xlabel("time, min")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
