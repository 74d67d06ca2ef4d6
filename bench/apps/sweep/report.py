"""The sweep's report: each budget's share of missions meeting the goal with Wilson's interval, the
loosest budgets that do, Markdown, JSON and plots.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from bench.apps.sweep.flight import NUMERIC_FAULT_DET, RESULTS
from bench.apps.sweep.grid import CHOICE_KEYS, NOMINAL_SIGMA, NUMERIC_KEYS, point_key, sigmas
from bench.apps.sweep.parts import Outcome
from bench.apps.sweep.plan import Sweep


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


def _table(sweep: Sweep, lv: list[dict[str, Any]]) -> list[str]:
    """The Markdown table: a row per grid point."""
    q = round(sweep.confidence * 100)
    keys = list(sweep.grid)
    lines = [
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
    return lines


def _loosest_lines(sweep: Sweep, best: list[dict[str, Any]]) -> list[str]:
    if not best:
        return ["**No budget of the grid meets the goal.**"]
    return [
        f"**Loosest budget meeting the goal**: {b['point']}: one-sigma per axis "
        + ", ".join(f"{k} {v:.3g}" for k, v in b["sigma"].items())
        + f" ({b['meeting']} of {b['missions']} missions, share {b['share']:.3f}, interval "
        f"{b['share_low']:.3f}-{b['share_high']:.3f}"
        + ("" if b["demonstrated"] else f"; more missions needed to show it at {sweep.confidence:.0%}")
        + ")."
        for b in best
    ]


def _json(sweep: Sweep, lv: list[dict[str, Any]], best: list[dict[str, Any]]) -> dict[str, Any]:
    return {
        "scenario": sweep.source,
        "algorithm": sweep.base.unit.algorithm,
        "arithmetic": sweep.base.unit.arithmetic,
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


def report(sweep: Sweep, out: Path, t: Any, outcome: Outcome | None = None) -> str:
    """sweep.md, sweep.json and the figures in ``out``; returns the Markdown."""
    lv = levels(sweep, t)
    best = loosest(sweep, lv)
    limit = sweep.goal_deg_h * sweep.mission_h
    lines = [
        f"# Monte Carlo sweep: {sweep.source}, {sweep.base.unit.algorithm}/{sweep.base.unit.arithmetic}, "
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
        *_table(sweep, lv),
        "",
        *_loosest_lines(sweep, best),
        "",
        "To fly a mission over a bus (here the worst of the last budget's): `bench run "
        f"{sweep.source} --duration-s {sweep.base.duration_s:g} "
        f"--mission {out / 'missions.parquet'}:{lv[-1]['worst_row']}` (any row; `bench operate` takes it too).",
    ]
    if outcome is not None:
        rate = outcome.computed / outcome.wall_s if outcome.wall_s > 0 else math.nan
        kept = f", {outcome.kept} kept from before" if outcome.kept else ""
        lines += ["", f"Computed {outcome.computed} missions in {outcome.wall_s:.1f} s ({rate:.1f} missions/s){kept}."]
    lines += ["", "Figures: ecdf.png" + "".join(f", share_{k}.png" for k in numeric_keys(sweep)), ""]
    text = "\n".join(lines)
    (out / "sweep.md").write_text(text)
    (out / "sweep.json").write_text(json.dumps(_json(sweep, lv, best), indent=2) + "\n")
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
