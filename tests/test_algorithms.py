"""The heading computer's update algorithms and arithmetics against closed-form truth (SPEC 3).

Exact angle increments (no quantisation) go into the C core in-process; truth is
SPEC 3's closed form, with earth rate at 45 deg in the increments. The drift
bars are those of ``bench perf coning`` (which also times the updates).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from bench.apps import perf
from bench.contract.unit_config import UnitConfig
from bench.stimulus import truth
from bench.unit import core

SPEC3_A_RAD_S, SPEC3_B_RAD_S = 0.15 * math.pi, 0.2 * math.pi


def unit(algorithm: str, arithmetic: str = "double", **cfg: int) -> core.Core:
    return core.navigating(
        UnitConfig(
            10000,
            0.06,
            algorithm,
            arithmetic,
            ("truncate", "nearest")[cfg.get("rounding", 1)],
            bool(cfg.get("orthonormalize", 0)),
            cfg.get("update_divider", 1),
        ),
        45.0,
    )


@pytest.fixture(scope="module")
def spec3() -> truth.Truth:
    return truth.coning_truth(SPEC3_A_RAD_S, SPEC3_B_RAD_S, 45.0, 0.01, 40000)


def c_error(c: core.Core, tr: truth.Truth, n: int) -> float:
    m = c.run_angles(tr.increment_rad[:n])
    return float(
        max(
            np.abs(m[:, 0, 0] - tr.mat_nb[1 : n + 1, 0, 0]).max(), np.abs(m[:, 1, 0] - tr.mat_nb[1 : n + 1, 1, 0]).max()
        )
    )


# Max |C11|, |C21| error, measured (see the closing note): bounds about twice the figures.
SPEC3_BOUNDS_400_S = {
    "first_order": (0.1, 1.0),
    "second_order": (1e-5, 1e-4),
    "exact": (1e-4, 1e-3),
    "coning_1_12": (1e-9, 3e-8),
    "coning_two_previous": (1e-9, 3e-8),
    "inertial_appendix_b": (1e-5, 1e-4),
}


@pytest.mark.parametrize("algorithm", perf.ALGORITHMS)
def test_spec3_closed_form_400_s(spec3: truth.Truth, algorithm: str) -> None:
    lo, hi = SPEC3_BOUNDS_400_S[algorithm]
    err = c_error(unit(algorithm), spec3, 40000)
    assert lo <= err <= hi, f"{algorithm}: {err:.3e}"


def test_second_order_over_the_first_40_s_is_a_few_parts_in_a_million(spec3: truth.Truth) -> None:
    err = c_error(unit("second_order"), spec3, 4000)
    assert 2e-6 <= err <= 1e-5, err  # SPEC 3: "about 4e-6"; 6.3e-6 measured with earth rate included


@pytest.fixture(scope="module")
def classic_coning() -> tuple[truth.Truth, int]:
    return perf.coning_stimulus()


def drift(stim: tuple[truth.Truth, int], algorithm: str, arithmetic: str = "double", **kw: object) -> float:
    return float(perf.coning_drift(stim[0], stim[1], algorithm, arithmetic, timed=False, **kw)["drift_deg_h"])  # type: ignore[arg-type]


def test_second_order_drift_is_spec3_formula(classic_coning: tuple[truth.Truth, int]) -> None:
    formula = 1290.0 * 3.0**2 / 1.5**3 * 0.01**2  # SPEC 3: 0.344 deg/h
    assert drift(classic_coning, "second_order") == pytest.approx(formula, rel=0.05)


def test_coning_compensation_drifts(classic_coning: tuple[truth.Truth, int]) -> None:
    one_previous = drift(classic_coning, "coning_1_12")
    # theta^2 x^5 / 60 rad per sample, x = w h (hc_attitude.h): 1.21e-4 deg/h
    predicted = math.radians(3.0) ** 2 * (2 * math.pi * 0.01 / 1.5) ** 5 / 60 * 100 * 3600 * 180 / math.pi
    assert one_previous == pytest.approx(predicted, rel=0.02)
    assert abs(one_previous) <= 2e-4
    assert abs(drift(classic_coning, "coning_two_previous")) <= 1e-6


def test_low_precision_two_speed_bars(classic_coning: tuple[truth.Truth, int]) -> None:
    assert abs(drift(classic_coning, "coning_two_previous", "float", update_divider=4, orthonormalize=True)) <= 1e-3
    assert abs(drift(classic_coning, "coning_1_12", "fixed32", update_divider=4, orthonormalize=True)) <= 1e-3
    assert abs(drift(classic_coning, "coning_1_12", "fixed24", update_divider=8)) <= 0.6
    # two-speed is what makes 24 bits usable with coning terms: every-sample updates drift ~1 deg/h
    assert abs(drift(classic_coning, "coning_1_12", "fixed24")) > 0.6


def test_appendix_b_output_rotation_follows_the_earth() -> None:
    # Stationary for an hour: the inertial matrix turns with the sensed earth rate, the output
    # rotation takes it back, and the heading stays the entered one.
    c = core.Core()
    assert c.configure(UnitConfig(10000, 0.06, "inertial_appendix_b"))
    c.align((45.0, 2.0, -3.0, 30.0))
    assert c.command("NAVIGATE")
    mat0 = truth.quat_to_mat(truth.euler_to_quat(math.radians(30.0), math.radians(2.0), math.radians(-3.0)))
    earth_b = mat0.T @ truth.earth_rate_n_rad_s(45.0) * 0.01
    mats = c.run_angles(np.tile(earth_b, (360000, 1)))
    assert np.abs(mats[-1] - mat0).max() < 1e-9
