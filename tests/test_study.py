"""Short versions of the studies (a few cases, shortened runs), with asserted results."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from bench import cli
from bench.apps import lndnav, section3, study
from bench.judge import measure
from bench.model import scenario

pytestmark = pytest.mark.slow

SPEC5_CASES = [
    *(f"3.4.1({x})" for x in "abcdefghij"),
    *(f"3.4.2({x})" for x in "abcdefghij"),
    "3.4.3",
    *(f"3.4.4({x})" for x in "abcd"),
    *(f"3.4.5({x})" for x in "abc"),
    "3.4.6",
]


def test_section3_has_the_report_cases_under_its_letters() -> None:
    assert [c for c, _, _ in section3.cases()] == SPEC5_CASES
    assert len(SPEC5_CASES) == 29


@pytest.mark.parametrize("case", sorted(section3.REPORT_SECTION3))
def test_report_conditions_reproduce_spec5(case: str) -> None:
    path, variant = next((p, v) for c, p, v in section3.cases() if c == case)
    scn = scenario.load(path, variant)
    got = lndnav.reading_deg(lndnav.lndnav(scn), scn.sensors.axes[2].scale_factor - 1.0)
    assert got == pytest.approx(section3.REPORT_SECTION3[case], abs=0.02)  # the bar is 0.1; measured <= 0.009


def test_conditions_of_the_cases_are_the_reports() -> None:
    by = {c: scenario.load(p, v) for c, p, v in section3.cases()}
    assert by["3.4.1(g)"].quantize is not None and by["3.4.1(g)"].quantize.min_step_rad == pytest.approx(
        math.radians(0.1)
    )
    assert [t.amplitude for t in by["3.4.1(g)"].terms] == [pytest.approx(math.radians(5.0))]
    assert [a.bias_deg_h for a in by["3.4.2(c)"].sensors.axes] == [-1.0, -1.0, 1.0]
    assert [a.scale_factor for a in by["3.4.2(f)"].sensors.axes] == [0.95, 0.95, 1.05]
    assert by["3.4.2(j)"].sample_period_s == 0.5 and by["3.4.1(c)"].latitude_deg == 0.0
    assert len(by["3.4.5(c)"].terms) == len(by["3.4.5(b)"].terms) - 1  # no steering wander
    for case in ("3.4.3", "3.4.6", "3.4.4(d)", "3.4.5(b)"):
        assert all(a.scale_factor == 1.02 and a.bias_deg_h == 1.0 for a in by[case].sensors.axes), case


def test_section3_short(tmp_path: Path) -> None:
    rows = section3.run(tmp_path, wanted=["3.4.1(d)", "3.4.2(f)"], duration_s=3600.0, workers=1)
    by = {r["case"]: r for r in rows}
    # one hour at the pole: all the Z bias of 1 deg/h goes into heading, in both conditions
    assert by["3.4.1(d)"]["bench_deg"] == pytest.approx(1.00, abs=0.005)
    assert by["3.4.1(d)"]["integrators_deg"] == pytest.approx(1.00, abs=0.06)
    assert by["3.4.1(d)"]["conditions"] == "Z bias 1 deg/h, latitude 90"
    f = by["3.4.2(f)"]
    assert f["bench_xy_correction_deg"] - f["bench_deg"] == pytest.approx(0.1 * f["final_excursion_deg"])
    saved = json.loads((tmp_path / "section3.json").read_text())
    assert [r["case"] for r in saved] == ["3.4.1(d)", "3.4.2(f)"]
    assert {"case", "conditions", "report_deg", "bench_deg", "integrators_deg"} <= saved[0].keys()
    assert saved[0]["report_deg"] == 3.00 and saved[1]["report_deg"] is None
    assert "| 3.4.1(d) |" in (tmp_path / "section3.md").read_text()
    assert (tmp_path / "section3.png").stat().st_size > 10_000
    assert section3.failures(saved) == ["3.4.1(d) (+1.000 deg, report +3.00)"]  # a 1-hour run is not the 3-hour case


def test_section3_printout_of_appendix_f(tmp_path: Path) -> None:
    (row,) = section3.run(tmp_path, wanted=["3.4.6"], duration_s=1800.0, workers=1)
    times = [p["t_min"] for p in row["printout"]]
    assert times == [0.0, 10.0, 20.0, 30.0]
    assert row["printout"][-1]["printed_error_deg"] == pytest.approx(row["bench_deg"])
    assert "Appendix F printout of 3.4.6" in (tmp_path / "section3.md").read_text()


def test_cli_section3_fails_a_case_off_the_report(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code = cli.main(["study", "section3", "--cases", "3.4.1(b)", "--duration-s", "600", "--out", str(tmp_path)])
    assert code == 1
    assert "differ from the report by more than 0.1 deg: 3.4.1(b)" in capsys.readouterr().out


def test_section4_short(tmp_path: Path) -> None:
    rows, _ = study.section4(tmp_path, duration_s=600.0, workers=2)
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
    assert "heading at the end" in (tmp_path / "section4.md").read_text()  # a long study shows its end
    assert abs(fixed32["heading_error_end_deg"]) <= fixed32["max_abs_heading_error_deg"]
    assert fixed32["max_tilt_error_deg"] >= fixed32["tilt_error_10min_deg"]


def _second_job_is_interrupted(job: int) -> dict[str, int]:
    if job == 2:
        raise KeyboardInterrupt
    return {"case": job, "value": 10 * job}


def test_an_interrupted_study_keeps_its_finished_rows(tmp_path: Path) -> None:
    keep = tmp_path / "s.rows.jsonl"
    with pytest.raises(KeyboardInterrupt):
        study.parallel(_second_job_is_interrupted, [1, 2, 3], 1, keep)
    assert [json.loads(line) for line in keep.read_text().splitlines()] == [{"case": 1, "value": 10}]


@pytest.mark.parametrize("case", sorted(section3.APPENDIX_F_TRUTH))
def test_the_reports_conditions_give_its_appendix_f_truth(case: str) -> None:
    """The motion applied as the report applies it: the true attitude at 180 min is the report's printout."""
    from bench.stimulus import truth

    (_, path, variant), *_ = [k for k in section3.cases() if k[0] == case]
    tr = truth.propagate(scenario.load(path, variant))
    assert tr.t_s[-1] == pytest.approx(10800.0)
    mat = tr.mat_nb_at(slice(-1, None))[0]
    heading, tilt = section3.APPENDIX_F_TRUTH[case]
    assert measure.heading_deg(mat) == pytest.approx(heading, abs=0.1)
    assert measure.tilt_deg(mat) == pytest.approx(tilt, abs=0.1)


def test_every_row_carries_the_truth_and_the_computed_attitude_at_the_end(tmp_path: Path) -> None:
    (row,) = section3.run(tmp_path, wanted=["3.4.1(b)"], duration_s=600.0, workers=1)
    for key in ("true_heading_deg_end", "true_tilt_deg_end", "computed_heading_deg_end", "computed_tilt_deg_end"):
        assert np.isfinite(row[key]), key
    assert row["raw_heading_error_deg"] == pytest.approx(row["computed_heading_deg_end"] - row["true_heading_deg_end"])


def test_section4_states_give_the_quantisation_error_beside_its_floor(tmp_path: Path) -> None:
    """The error at the end over starting integrator states: the double second-order unit adds nothing to
    the exact update of the same counts; first-order updating does (SPEC 5: not a drift, a random walk of
    the states)."""
    from bench.apps import states

    r0 = states.draw(50, 1.0, seed=4)
    assert all(-1.0 < x < 1.0 for r in r0 for x in r) and len(set(r0)) == 50
    _, text = study.section4(tmp_path, duration_s=120.0, workers=1, rrd=False, states=3)
    rows = {r["config"]: r for r in json.loads((tmp_path / "section4_states.json").read_text())}
    assert rows["double, second order"]["adds_nothing"] is True
    assert rows["double, second order"]["rms_over_floor"] == pytest.approx(1.0, abs=0.1)
    assert rows["32-bit, first order, truncation"]["adds_nothing"] is False
    assert "over 3 starting integrator states" in text and "not a drift" in text
