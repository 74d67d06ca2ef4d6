"""The Section 4 quantisation error over starting integrator states (``bench study section4 --states N``).

Over hours of the Section 4 motion with perfect sensors, what remains of a good unit's heading error is
the integrators' own quantisation. It is not a drift: it is a zero-mean random walk whose value depends on
the residuals the integrators start with (SPEC 5). So it is stated as the mean and rms of the heading
error at the end over N starting states (each axis's residual drawn uniformly within its threshold),
beside the floor: the exact update, in double, of the same counts. A unit's software adds nothing when
its rms is within 10 % of the floor's. Errors in deg; missions through the C core in-process (the
sweep's batch path, bench.apps.sweep.fly).
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np

from bench.model.scenario import Scenario

#: The floor's unit: the exact update in double, every sample, of the same counts.
FLOOR = {
    "algorithm": "exact",
    "arithmetic": "double",
    "rounding": "nearest",
    "update_divider": 1,
    "orthonormalize": False,
}
#: A unit adds nothing when its rms over the states is within this share of the floor's.
WITHIN = 0.10


def draw(n: int, threshold_lsb: float = 1.0, seed: int = 0) -> list[tuple[float, float, float]]:
    """N starting residuals per axis, uniform in the integrator's band (-threshold, threshold), LSB."""
    rng = np.random.default_rng(seed)
    r = rng.uniform(-threshold_lsb, threshold_lsb, (n, 3)) * (1.0 - 1e-12)
    return [(float(a), float(b), float(c)) for a, b, c in r]


def _final_errors(base: Scenario, unit: dict[str, Any], states: list[tuple[float, float, float]]) -> list[float]:
    from bench.apps import sweep

    motion = sweep.motion_of(base)  # the truth once: only the counts change with the state
    out = []
    for r0 in states:
        run = dataclasses.replace(base.with_unit(**unit), residual0_lsb=r0)
        out.append(sweep.fly(run, motion)["final_heading_error_deg"])
    return out


def _stats(errors: list[float]) -> tuple[float, float]:
    e = np.asarray(errors)
    return float(e.mean()), float(math.sqrt(float((e * e).mean())))


def quantisation(
    base: Scenario, configs: tuple[tuple[str, dict[str, Any]], ...], n_states: int, seed: int = 0
) -> list[dict[str, Any]]:
    """Per configuration: the mean and rms of the final heading error over ``n_states`` starting states, the
    floor's over the same states, and whether the configuration adds anything to it."""
    states = draw(n_states, base.threshold_lsb, seed)
    floor_mean, floor_rms = _stats(_final_errors(base, FLOOR, states))
    rows = []
    for label, unit in configs:
        mean, rms = _stats(_final_errors(base, unit, states))
        rows.append(
            {
                "config": label,
                "states": n_states,
                "mean_deg": mean,
                "rms_deg": rms,
                "floor_mean_deg": floor_mean,
                "floor_rms_deg": floor_rms,
                "rms_over_floor": rms / floor_rms if floor_rms > 0 else math.inf,
                "adds_nothing": bool(rms <= (1.0 + WITHIN) * floor_rms),
            }
        )
    return rows


def markdown(rows: list[dict[str, Any]], duration_s: float, lsb_deg: float) -> str:
    n = rows[0]["states"] if rows else 0
    lines = [
        "",
        f"## Quantisation error at the end over {n} starting integrator states",
        "",
        f"Heading error after {duration_s / 60:.0f} min through {lsb_deg:g} deg integrators, each axis's starting",
        "residual drawn uniformly within its threshold: mean and rms over the states, beside the floor (the exact",
        "update in double of the same counts). This is a random walk, not a drift: one run's fitted slope is one",
        f"draw of it. A unit adds nothing when its rms is within {WITHIN:.0%} of the floor's.",
        "",
        "| unit | mean, deg | rms, deg | floor mean | floor rms | rms / floor | adds nothing |",
        "| --- | --- | --- | --- | --- | --- | --- |",
    ]
    for r in rows:
        lines.append(
            f"| {r['config']} | {r['mean_deg']:+.4f} | {r['rms_deg']:.4f} | {r['floor_mean_deg']:+.4f} | "
            f"{r['floor_rms_deg']:.4f} | {r['rms_over_floor']:.2f} | {'yes' if r['adds_nothing'] else 'no'} |"
        )
    return "\n".join(lines) + "\n"
