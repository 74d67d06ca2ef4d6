"""Short versions of the studies (a few cases, shortened runs), with asserted results."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from bench import study


def test_section3_cases_are_numbered_as_the_report() -> None:
    cases = [c for c, _, _ in study.section3_cases()]
    for case in study.REPORT_SECTION3:
        assert case in cases
    assert "3.4.5(c)" in cases and len(cases) == len(set(cases))


def test_section3_short(tmp_path: Path) -> None:
    rows = study.section3(tmp_path, cases=["3.4.1(d)", "3.4.2(d)"], duration_s=3600.0, workers=1)
    by = {r["case"]: r for r in rows}
    # one hour at the pole: all the Z bias of 1 deg/h goes into heading
    assert by["3.4.1(d)"]["bench_deg"] == pytest.approx(1.00, abs=0.005)
    assert by["3.4.1(d)"]["errors"] == "Z bias_deg_h 1"
    assert by["3.4.2(d)"]["errors"] == "all scale_factor 1.02"
    assert by["3.4.2(d)"]["verdict"] == "pass"
    saved = json.loads((tmp_path / "section3.json").read_text())
    assert [r["case"] for r in saved] == ["3.4.1(d)", "3.4.2(d)"]
    assert {"case", "errors", "report_deg", "bench_deg"} <= saved[0].keys()
    assert saved[0]["report_deg"] == 3.00  # the report's 3-hour value, kept beside the shortened run
    assert "| 3.4.1(d) |" in (tmp_path / "section3.md").read_text()


def test_section4_short(tmp_path: Path) -> None:
    rows = study.section4(tmp_path, duration_s=600.0, workers=2)
    by = {r["config"]: r for r in rows}
    fixed32 = by["32-bit, second order, truncation"]
    fixed24 = by["24-bit, second order, truncation"]
    first = by["32-bit, first order, truncation"]
    assert abs(fixed32["heading_error_10min_deg"]) < 0.1 and fixed32["tilt_error_10min_deg"] < 0.2
    assert fixed24["tilt_error_10min_deg"] > 0.5 and abs(fixed24["det_minus_one_10min"]) > 0.01
    assert abs(first["det_minus_one_10min"]) > 0.1
    assert by["double, two-previous coning"]["max_abs_heading_error_deg"] < 0.1
    pngs = sorted(tmp_path.glob("section4_*.png"))
    assert len(pngs) == len(study.SECTION4_CONFIGS) and all(p.stat().st_size > 10_000 for p in pngs)
    assert (tmp_path / "section4.rrd").stat().st_size > 100_000
    assert "32-bit, second order, truncation" in (tmp_path / "section4.md").read_text()


def test_sweep_short(tmp_path: Path) -> None:
    result = study.sweep(
        tmp_path,
        study.SCENARIOS / "report_3_4_1.toml",
        None,
        None,
        runs=12,
        goal_deg_h=0.8,
        scales=(0.1, 3.0),
        duration_s=3600.0,
        workers=1,
    )
    low, high = result["levels"]
    assert low["runs"] == high["runs"] == 12
    assert high["std_deg"] > 5 * low["std_deg"]  # errors scale with the specification
    assert low["meets_goal"] and not high["meets_goal"]
    assert result["requirement_scale"] == 0.1
    assert (tmp_path / "sweep.md").exists()
