"""``bench study``: the loop the studies share and the report's Section 4 study.

Section 3 is :mod:`bench.apps.section3`, the Monte Carlo sweep :mod:`bench.apps.sweep`.

Every study case goes through the loop: INTEG_COUNTS frames encoded from the
DBC, the C heading computer, the monitor. In-process (the default) the frames
go straight to the C core (:class:`bench.unit.direct.DirectBus`); with
``--bus CHANNEL`` they cross a SocketCAN bus to the real ``build/hc_unit``
process (the same numbers, slower). Cases run in parallel over the cores.

Heading errors are unit minus truth, in degrees. Section 3 measures as the
report does (SPEC 5): the heading error at 3 hours, less the final heading
excursion times the Z scale-factor error.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import time
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from contextlib import AbstractContextManager
from pathlib import Path
from typing import Any

import numpy as np

from bench.contract.unit_config import UnitConfig
from bench.judge import measure
from bench.judge.monitor import Monitor
from bench.loop.link import CanLink
from bench.loop.runner import Runner, Timeouts
from bench.model import scenario, sensors
from bench.paths import SCENARIOS
from bench.stimulus import emulator
from bench.unit import core
from bench.unit.direct import Loop, exchange_for, in_process

# ------------------------------------------------------------------ running one scenario through the loop


#: Opens the bench's end of a loop (a picklable callable, so that worker processes can open their own):
#: None is the C core in-process (:func:`bench.unit.direct.in_process`).
LoopFactory = Callable[[], AbstractContextManager[Loop]]


def through_loop(stim: emulator.Stimulus, loop: LoopFactory | None = None) -> Monitor:
    """The scenario of ``stim`` through the unit, unsupervised (a bad unit runs on, to be measured)."""
    with (loop or in_process)() as (bus, clock, _, _alive):
        link = CanLink(bus, clock)
        mon = Monitor(stim)
        exchange, threaded = exchange_for(bus)
        timeouts = Timeouts(reply_s=2.0)
        Runner(
            stim, link, mon, clock, timeouts=timeouts, supervised=False, exchange=exchange, threaded_exchange=threaded
        ).run()
    return mon


def describe_errors(model: sensors.SensorModel) -> str:
    default = sensors.SensorErrors()
    parts = []
    for name, ax in zip("XYZ", model.axes, strict=True):
        for f in dataclasses.fields(ax):
            v, d = getattr(ax, f.name), getattr(default, f.name)
            if v != d:
                parts.append(f"{name} {f.name} {v:g}" if isinstance(v, float) else f"{name} {f.name} {v}")
    if model.vibration.amplitude_deg:
        parts.append(f"vibration {model.vibration.amplitude_deg:g} deg at {model.vibration.frequency_hz:g} Hz")
    if not parts:
        return "none"
    same = {p.split(" ", 1)[1] for p in parts}
    if len(parts) == 3 * len(same) and all(sum(p.endswith(s) for p in parts) == 3 for s in same):
        return ", ".join(f"all {s}" for s in sorted(same))
    return ", ".join(parts) or "none"


def parallel(
    fn: Callable[[Any], dict[str, Any]],
    jobs: list[Any],
    workers: int,
    keep: Path | None = None,
    on_done: Callable[[int, int], None] | None = None,
) -> list[dict[str, Any]]:
    """Run ``fn`` over ``jobs`` on ``workers`` processes, ``on_done(jobs done, of all)`` as each finishes. With
    ``keep``, each finished row is appended to that JSON-lines file at once, so an interrupted study keeps
    them."""
    out: list[dict[str, Any]] = []
    if keep is not None:
        keep.parent.mkdir(parents=True, exist_ok=True)
        keep.write_text("")

    def done(row: dict[str, Any]) -> None:
        out.append(row)
        if keep is not None:
            with keep.open("a") as f:
                f.write(json.dumps(clean_row(row)) + "\n")
        if on_done is not None:
            on_done(len(out), len(jobs))

    if workers <= 1:
        for job in jobs:
            done(fn(job))
    else:
        with ProcessPoolExecutor(max_workers=workers) as pool:
            for row in pool.map(fn, jobs):
                done(row)
    return out


def clean_row(row: dict[str, Any]) -> dict[str, Any]:
    """A row for JSON: non-finite floats as null, the long series left out."""
    return {
        k: (None if isinstance(v, float) and not math.isfinite(v) else v)
        for k, v in row.items()
        if k not in ("series", "expanded")
    }


def write_table(out_dir: Path, name: str, rows: list[dict[str, Any]], markdown: str) -> None:
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / f"{name}.md").write_text(markdown)
    (out_dir / f"{name}.json").write_text(json.dumps([clean_row(r) for r in rows], indent=2) + "\n")
    (out_dir / f"{name}.rows.jsonl").unlink(missing_ok=True)  # the table is complete


# ------------------------------------------------------------------ Section 4

#: (label, unit settings) of the Section 4 study: the report's units, then today's.
SECTION4_CONFIGS: tuple[tuple[str, dict[str, Any]], ...] = (
    (
        "32-bit, second order, truncation",
        {"algorithm": "second_order", "arithmetic": "fixed32", "rounding": "truncate"},
    ),
    (
        "24-bit, second order, truncation",
        {"algorithm": "second_order", "arithmetic": "fixed24", "rounding": "truncate"},
    ),
    ("32-bit, first order, truncation", {"algorithm": "first_order", "arithmetic": "fixed32", "rounding": "truncate"}),
    ("double, second order", {"algorithm": "second_order", "arithmetic": "double"}),
    ("double, two-previous coning", {"algorithm": "coning_two_previous", "arithmetic": "double"}),
    (
        "32-bit, two-previous coning, two-speed 4, orthonormalised",
        {"algorithm": "coning_two_previous", "arithmetic": "fixed32", "update_divider": 4, "orthonormalize": True},
    ),
    (
        "24-bit, 1/12 coning, two-speed 8, nearest",
        {"algorithm": "coning_1_12", "arithmetic": "fixed24", "update_divider": 8},
    ),
)


#: The monitor's series kept for the figures and the recording of the Section 4 study.
FIGURE_SERIES = tuple(name for name in Monitor.COLUMNS if name != "latency_ms")


def section4_config(args: tuple[str, dict[str, Any], LoopFactory | None, float]) -> dict[str, Any]:
    label, unit, loop, duration_s = args
    scn = scenario.with_duration(scenario.load(SCENARIOS / "section4.toml"), duration_s).with_unit(**unit)
    t0 = time.perf_counter()
    stim = emulator.stimulus(scn)
    mon = through_loop(stim, loop)
    e = mon.errors()
    det = np.array(mon.det_series, dtype=np.float64).reshape(-1, 2)
    row: dict[str, Any] = {"config": label, **{k: v for k, v in unit.items()}}
    for minutes in (10, 30):
        k = min(scn.n_align + round(minutes * 60 / scn.sample_period_s), stim.n)
        after = det[det[:, 0] >= k - 1] if len(det) else det
        row[f"heading_error_{minutes}min_deg"] = float(e["heading_error_deg"][k])
        row[f"tilt_error_{minutes}min_deg"] = float(e["tilt_error_deg"][k])
        row[f"det_minus_one_{minutes}min"] = float(after[0, 1]) if len(after) else float(mon.unit.det_minus_one)
    row["heading_error_end_deg"] = float(e["heading_error_deg"][stim.n])
    row["tilt_error_end_deg"] = float(e["tilt_error_deg"][stim.n])
    row["max_abs_heading_error_deg"] = float(np.nanmax(np.abs(e["heading_error_deg"][scn.n_align + 1 :])))
    row["max_tilt_error_deg"] = float(np.nanmax(e["tilt_error_deg"][scn.n_align + 1 :]))
    row["wall_s"] = time.perf_counter() - t0
    every = max(1, round(0.1 / scn.sample_period_s))
    first_30_s = slice(scn.n_align, scn.n_align + round(30.0 / scn.sample_period_s))
    row["series"] = {k: e[k][::every].tolist() for k in FIGURE_SERIES}
    row["expanded"] = {k: e[k][first_30_s].tolist() for k in FIGURE_SERIES}
    return row


def reference_2ms(duration_s: float) -> dict[str, Any]:
    """The report's reference program: full precision, second order at 2 ms, exact increments."""
    scn = dataclasses.replace(
        scenario.with_duration(scenario.load(SCENARIOS / "section4.toml"), duration_s),
        sample_period_s=0.002,
        align_s=2.0,
    )
    from bench.stimulus import truth

    tr = truth.propagate(scn)
    c = core.navigating(UnitConfig(2000, 0.06, "second_order"), scn.latitude_deg)
    mats = c.run_angles(tr.increment_rad)
    err = measure.heading_error_deg(measure.heading_deg(mats), np.degrees(tr.heading_rad[1:]))
    return {
        "config": "reference: double, second order, 2 ms, exact increments",
        "max_abs_heading_error_deg": float(np.abs(err).max()),
        "final_heading_error_deg": float(err[-1]),
    }


def section4(
    out_dir: Path,
    loop: LoopFactory | None = None,
    duration_s: float = 1800.0,
    workers: int | None = None,
    rrd: bool = True,
    states: int = 0,
    on_done: Callable[[int, int], None] | None = None,
) -> tuple[list[dict[str, Any]], str]:
    """The Section 4 configurations through the loop; with ``states`` > 0 also the quantisation error at
    the end as mean and rms over that many starting integrator states (bench.apps.states)."""
    jobs = [(label, unit, loop, duration_s) for label, unit in SECTION4_CONFIGS]
    n_workers = 1 if loop else (workers or os.cpu_count() or 1)
    rows = parallel(section4_config, jobs, n_workers, out_dir / "section4.rows.jsonl", on_done)
    order = [label for label, _ in SECTION4_CONFIGS]
    rows.sort(key=lambda r: order.index(r["config"]))
    ref = reference_2ms(duration_s)
    out_dir.mkdir(parents=True, exist_ok=True)
    figures(out_dir, rows)
    if rrd:
        record_section4(out_dir / "section4.rrd", rows)
    table = [{k: v for k, v in r.items() if k not in ("series", "expanded")} for r in rows]
    text = section4_markdown(table, ref, duration_s)
    if states:
        from bench.apps import states as states_app

        base = scenario.with_duration(scenario.load(SCENARIOS / "section4.toml"), duration_s)
        q = states_app.quantisation(base, SECTION4_CONFIGS, states)
        text += states_app.markdown(q, duration_s, base.lsb_deg)
        write_table(out_dir, "section4_states", q, text)
    write_table(out_dir, "section4", [*table, ref], text)
    return [*table, ref], text


def section4_markdown(rows: list[dict[str, Any]], ref: dict[str, Any], duration_s: float) -> str:
    lines = [
        "# Report Section 4 through the bench",
        "",
        f"Section 4 motion for {duration_s / 60:.0f} min, 0.06 deg integrators read every 10 ms. Errors, deg.",
        f"Reference (the report's): {ref['config']}: max |heading error| {ref['max_abs_heading_error_deg']:.2e} deg.",
        "",
        "| unit | heading 10 min | heading 30 min | heading at the end | max abs heading | tilt 10 min "
        "| tilt 30 min | max tilt | det-1 10 min | det-1 30 min |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for r in rows:
        lines.append(
            f"| {r['config']} | {r['heading_error_10min_deg']:+.3f} | {r['heading_error_30min_deg']:+.3f} | "
            f"{r['heading_error_end_deg']:+.3f} | {r['max_abs_heading_error_deg']:.3f} | "
            f"{r['tilt_error_10min_deg']:.3f} | {r['tilt_error_30min_deg']:.3f} | {r['max_tilt_error_deg']:.3f} | "
            f"{r['det_minus_one_10min']:+.1e} | {r['det_minus_one_30min']:+.1e} |"
        )
    return "\n".join(lines) + "\n"


def figures(out_dir: Path, rows: list[dict[str, Any]]) -> list[Path]:
    """The report's figure set per unit: heading, heading error, tilt, tilt error; full and expanded time."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    paths = []
    for i, r in enumerate(rows):
        fig, axes = plt.subplots(4, 2, figsize=(12, 10), sharex="col")
        for col, key in enumerate(("series", "expanded")):
            s = {k: np.asarray(v) for k, v in r[key].items()}
            t = s["t_s"] / (60.0 if key == "series" else 1.0)
            axes[0, col].plot(t, s["truth_heading_deg"], label="truth", lw=0.8)
            axes[0, col].plot(t, s["unit_heading_deg"], label="unit", lw=0.8)
            axes[1, col].plot(t, s["heading_error_deg"], lw=0.8, color="C3")
            axes[2, col].plot(t, s["truth_tilt_deg"], label="truth", lw=0.8)
            axes[2, col].plot(t, s["unit_tilt_deg"], label="unit", lw=0.8)
            axes[3, col].plot(t, s["tilt_error_deg"], lw=0.8, color="C3")
            axes[3, col].set_xlabel("time, min" if key == "series" else "time, s")
        for row_ax, name in zip(
            axes, ("heading, deg", "heading error, deg", "tilt, deg", "tilt error, deg"), strict=True
        ):
            row_ax[0].set_ylabel(name)
            for a in row_ax:
                a.grid(alpha=0.3)
        axes[0, 0].legend(loc="upper right")
        axes[0, 0].set_title("full run")
        axes[0, 1].set_title("expanded: first 30 s of motion")
        fig.suptitle(f"Section 4: {r['config']}")
        fig.tight_layout()
        path = out_dir / f"section4_{i + 1}.png"
        fig.savefig(path, dpi=90)
        plt.close(fig)
        paths.append(path)
    return paths


def record_section4(path: Path, rows: list[dict[str, Any]]) -> None:
    import rerun as rr
    import rerun.blueprint as rrb

    from bench.output import viz

    rec = rr.RecordingStream(viz.APP_ID, recording_id=f"section4-{time.strftime('%Y%m%d-%H%M%S')}")
    rec.save(str(path))
    views = []
    for i, r in enumerate(rows):
        base = f"section4/{i + 1}"
        s = {k: np.asarray(v) for k, v in r["series"].items()}
        for key in FIGURE_SERIES[1:]:
            ok = np.isfinite(s[key])
            rr.send_columns(
                f"{base}/{key}",
                indexes=[rr.TimeColumn(viz.TIMELINE, duration=s["t_s"][ok])],
                columns=rr.Scalars.columns(scalars=s[key][ok]),
                recording=rec,
            )
        views.append(
            rrb.Vertical(
                rrb.TimeSeriesView(name=f"{r['config']}: heading error", contents=[f"{base}/heading_error_deg"]),
                rrb.TimeSeriesView(name="tilt error", contents=[f"{base}/tilt_error_deg"]),
                name=r["config"],
            )
        )
    rec.send_blueprint(rrb.Blueprint(rrb.Tabs(*views)))
    rec.flush()
