"""``bench search``: CMA-ES over a scenario's motion finds what breaks a unit, and nothing where nothing does."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from test_bad_input import refused, run_cli

from bench.apps import mutate
from bench.apps import search as search_app
from bench.cli import search as search_cli
from bench.model import scenario
from bench.paths import ROOT, SCENARIOS
from bench.unit import core

SPACE = SCENARIOS / "coning_search.toml"
#: a gentle corner of Section 3's space: the reference core's coning error is far below the limit in 20 s
VARY = (
    search_app.Vary("motion.sine.0.amplitude_deg", 0.0, 5.0),
    search_app.Vary("motion.sine.0.period_s", 2.0, 10.0),
    search_app.Vary("motion.sine.1.amplitude_deg", 0.0, 5.0),
    search_app.Vary("motion.sine.1.phase_deg", 0.0, 360.0),
)


def _base(**unit: object) -> dict[str, object]:
    base = search_app.load_base(SPACE, None)
    base["mission"] = {"duration_s": 20.0, "sample_period_s": 0.01}
    base["unit"] = {"algorithm": "second_order", **unit}
    base["limits"] = {"max_heading_error_deg": 0.25, "max_tilt_error_deg": 0.2}
    return base


def _ortho_bug(work: Path) -> Path:
    """The hand-written bug issue 33 names: the orthonormalisation's correction with its sign reversed."""
    att = "firmware_stub/src/hc_att_real.inc"  # the double (and float) arithmetic's
    lines = (ROOT / att).read_text().splitlines()
    i = next(i for i, x in enumerate(lines) if "c[k] -= (T)0.5 * t[k];" in x)
    m = mutate.Mutant("ortho-sign", att, i + 1, lines[i], lines[i].replace("-=", "+="), "")
    lib = mutate.build(m, work, mutate.objects(work))
    assert lib is not None
    return lib


def test_every_measurement_search_names_is_the_summarys() -> None:
    src = (ROOT / "bench/judge/summary.py").read_text()
    body = src[src.index("def measurements(") : src.index("def judge(")]
    named = [n for n in search_cli.MEASUREMENTS if f'("{n}",' in body]
    assert named == list(search_cli.MEASUREMENTS)


def test_keys_are_set_by_dotted_path_with_list_indices() -> None:
    doc = search_app.load_base(SPACE, None)
    search_app.set_key(doc, "motion.sine.1.period_s", 0.75)
    assert search_app.get_key(doc, "motion.sine.1.period_s") == 0.75
    with pytest.raises(KeyError):
        search_app.get_key(doc, "motion.sine.7.period_s")
    x = search_app.start_of(doc, (search_app.Vary("motion.sine.1.period_s", 0.5, 1.0),))
    assert x.tolist() == [0.5]


def test_a_tied_value_follows_its_source_in_every_candidate() -> None:
    doc = search_app.load_base(SPACE, None)
    varies = (search_app.Vary("motion.sine.0.period_s", 0.5, 10.0), search_app.Vary("motion.sine.0.phase_deg", 0, 360))
    ties = (
        search_cli.tie("motion.sine.1.period_s=motion.sine.0.period_s"),
        search_cli.tie("motion.sine.1.phase_deg=motion.sine.0.phase_deg+90"),
    )
    assert ties[1] == search_app.Tie("motion.sine.1.phase_deg", "motion.sine.0.phase_deg", 90.0)
    c = search_app.candidate(doc, varies, np.array([0.0, 0.5]), ties)
    assert search_app.get_key(c, "motion.sine.1.period_s") == search_app.get_key(c, "motion.sine.0.period_s") == 0.5
    assert search_app.get_key(c, "motion.sine.1.phase_deg") == pytest.approx(270.0)
    assert search_app.get_key(doc, "motion.sine.1.period_s") == 5.0  # the base is left as it was


@pytest.mark.slow
def test_the_search_finds_the_algorithms_coning_error_where_two_axes_share_a_period() -> None:
    """SPEC 3: an algorithm that takes each sample's rate as constant drifts under pitch and roll of one period
    out of phase, as 1290 theta^2 / Tp^3 Ts^2 deg/h. Over a minute of X and Y at one period (tied), the search
    finds such a cone: the two axes both kept by the shrinking, well out of phase, at short periods."""
    base = search_app.load_base(SPACE, None)
    base["mission"] = {"duration_s": 60.0, "sample_period_s": 0.01}
    base["motion"] = {"sine": base["motion"]["sine"][:2]}
    varies = (
        search_app.Vary("motion.sine.0.amplitude_deg", 0.0, 20.0),
        search_app.Vary("motion.sine.0.period_s", 0.5, 10.0),
        search_app.Vary("motion.sine.1.amplitude_deg", 0.0, 20.0),
        search_app.Vary("motion.sine.1.phase_deg", 0.0, 360.0),
    )
    ties = (search_app.Tie("motion.sine.1.period_s", "motion.sine.0.period_s"),)
    source = "coning_search (test)"
    objective = search_app.Objective(stl="always((truth_tilt_deg < 60.0) -> (abs(heading_error_deg) <= 1.0))")
    found = search_app.search(
        base,
        source,
        SPACE,
        varies,
        objective,
        search_app.local(source, SPACE, objective, None),
        evals=80,
        seed=1,
        ties=ties,
        stop_at_failure=True,
    )
    assert found.failed, found.best["margin"]
    sines = found.shrunk["doc"]["motion"]["sine"]
    assert [s["axis"] for s in sines] == ["x", "y"]  # neither alone fails: a cone, not a swing
    x, y = sines
    assert x["period_s"] == y["period_s"] < 2.0
    apart = math.radians(y["phase_deg"] - x["phase_deg"])
    rate_deg_h = 1290.0 * x["amplitude_deg"] * y["amplitude_deg"] * abs(math.sin(apart)) / x["period_s"] ** 3 * 1e-4
    assert rate_deg_h / 60.0 > 1.0  # SPEC 3's formula says it fails in the minute

    series = {"heading_error_deg": np.array([0.1, -0.2, 0.05]), "tilt_error_deg": np.zeros(3)}
    series["truth_tilt_deg"] = np.array([10.0, 80.0, 10.0])
    assert search_app.robustness("always(abs(heading_error_deg) <= 0.25)", series) == pytest.approx(0.05)
    # where the vehicle stands near its nose its heading is not judged: only the 0.1 and 0.05 count
    level = "always((truth_tilt_deg < 60.0) -> (abs(heading_error_deg) <= 0.12))"
    assert search_app.robustness(level, series) == pytest.approx(0.02)
    series["heading_error_deg"][1] = np.nan  # no reply: the worst there is
    assert search_app.robustness("always(abs(heading_error_deg) <= 0.25)", series) < -1e8


@pytest.mark.parametrize(
    ("argv", "says"),
    [
        (["--vary", "motion.sine.0.amplitude_deg=5:1"], "expected KEY=LO:HI with LO < HI"),
        (["--vary", "motion.sine.9.amplitude_deg=0:1"], "motion.sine.9.amplitude_deg: the scenario has no such key"),
        (["--vary", "motion.sine.0.axis=0:1"], "not a number"),
        (["--vary", "motion.sine.0.period_s=1:2", "--stl", "always(heading <= )"], "--stl"),
        (["--vary", "motion.sine.0.period_s=1:2", "--requirement", "R-9"], "no measurement of the scenario traces"),
        (["--vary", "motion.sine.0.period_s=1:2", "--measurement", "speed"], "--measurement speed: expected one of"),
        (["--vary", "motion.sine.0.period_s=1:2", "--tie", "motion.sine.1.period_s"], "expected KEY=OTHER"),
        (["--vary", "motion.sine.0.period_s=1:2", "--tie", "motion.sine.1.period_s=x+"], "expected KEY=OTHER"),
        (
            ["--vary", "motion.sine.0.period_s=1:2", "--tie", "motion.sine.1.period_s=motion.sine.9.period_s"],
            "no key motion.sine.9.period_s",
        ),
        (
            ["--vary", "motion.sine.0.period_s=1:2", "--tie", "motion.sine.0.period_s=motion.sine.1.period_s"],
            "is varied too",
        ),
    ],
)
def test_a_bad_search_is_refused_before_anything_runs_or_is_written(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], argv: list[str], says: str
) -> None:
    out = tmp_path / "out"
    code, err = run_cli(["search", str(SPACE), "--out", str(out), "--workers", "1", *argv], capsys)
    assert code == 2
    refused(code, err, says)
    assert not out.exists()


@pytest.mark.slow
def test_the_search_finds_the_hand_written_bug_and_shrinks_it_to_a_case(tmp_path: Path) -> None:
    """Against the reference core the gentle corner passes everywhere the search looks; against the
    orthonormalisation with its sign reversed, a failing motion comes within 200 runs, shrunk to a scenario
    file that fails the bug and passes the core."""
    base = _base(orthonormalize=True)
    source = "coning_search (test)"
    objective = search_app.Objective(measurement="max_heading_error_deg")
    ref = search_app.search(
        base, source, SPACE, VARY, objective, search_app.local(source, SPACE, objective, None), evals=12, seed=3
    )
    assert not ref.failed and len(ref.history) == 12 and ref.best["margin"] > 0.1
    lib = _ortho_bug(tmp_path / "w")
    default = core.LIB_PATH
    try:
        found = search_app.search(
            base,
            source,
            SPACE,
            VARY,
            objective,
            search_app.local(source, SPACE, objective, str(lib)),
            evals=200,
            seed=3,
            stop_at_failure=True,
        )
    finally:
        core.use(default)
        search_app._LOADED.clear()
    first = found.first_failure()
    assert found.failed and first is not None and first <= 200
    text = search_app.scenario_text(found.shrunk["doc"], found, "bench search (test)")
    path = tmp_path / "found.toml"
    path.write_text(text)
    assert text.startswith("#:schema ../schemas/scenario.schema.json")
    scn = scenario.check(scenario.load(path))
    assert scn.unit.orthonormalize and found.shrunk["terms"] <= 2
    doc = search_app.load_base(path, None)
    assert search_app.evaluate(doc, str(path), path, objective, None)["margin"] > 0.0  # the core passes it


def test_bench_search_writes_its_history_plot_and_says_what_it_found(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "out"
    argv = ["search", str(SPACE), "--duration-s", "2", "--evals", "3", "--popsize", "3", "--workers", "1"]
    argv += ["--vary", "motion.sine.0.amplitude_deg=0:2", "--out", str(out), "--json", str(tmp_path / "s.json")]
    code, _ = run_cli(argv, capsys)
    printed = capsys.readouterr().out
    assert code == 0, printed  # nothing fails in 2 s of gentle motion: exit 0, no scenario written
    doc = json.loads((out / "search.json").read_text())
    assert doc["evaluations"] == 3 and doc["first_failure"] is None and len(doc["history"]) == 3
    assert doc["report_worst"]["case"] == "3.4.1(d)" and (out / "search.png").stat().st_size > 1000
    assert not (out / "found.toml").exists() and json.loads((tmp_path / "s.json").read_text())["evaluations"] == 3
