"""Scenario files: the shipped ones load; each kind of bad file gets one clear error."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from bench.errors import ScenarioError
from bench.model import scenario
from conftest import SCENARIOS

GOOD = """
name = "t"
[mission]
duration_s = 10.0
[[motion.sine]]
axis = "x"
amplitude_deg = 3.0
period_s = 1.5
"""


@pytest.mark.parametrize("path", sorted(SCENARIOS.glob("*.toml")), ids=lambda p: p.stem)
def test_shipped_scenarios_load(path: Path) -> None:
    scn = scenario.load(path)
    assert scn.n_samples > 0
    assert scn.terms or scn.gimbal


def test_section4_reads_as_spec() -> None:
    scn = scenario.load(SCENARIOS / "section4.toml")
    yaw = next(t for t in scn.terms if t.axis == 2)
    assert (yaw.amplitude, yaw.period_s, yaw.end_s) == (1.5, 384.0, 192.0)
    assert scn.pattern_s == 600.0
    assert scn.lsb_deg == 0.06 and scn.sample_period_s == 0.01


def test_degrees_become_radians(tmp_path: Path) -> None:
    p = tmp_path / "s.toml"
    p.write_text(GOOD)
    scn = scenario.load(p)
    assert scn.terms[0].amplitude == pytest.approx(math.radians(3.0))
    assert math.isinf(scn.terms[0].end_s)


@pytest.mark.parametrize(
    "text,match",
    [
        (GOOD.replace('name = "t"\n', ""), r"s\.toml: name: missing"),
        (
            GOOD.replace("duration_s = 10.0", "duration_ms = 10.0"),
            r"mission\.duration_s: missing .*unknown key 'duration_ms': the unit is part of the name",
        ),
        (
            GOOD.replace("period_s = 1.5", "period_s = -1.5"),
            r"motion\.sine\[0\]\.period_s: expected a positive",
        ),
        (GOOD.replace("amplitude_deg = 3.0", "amplitude_deg = 3.0\namplitude_rad = 0.05"), "not both"),
        (GOOD.replace('axis = "x"', 'axis = "w"'), r"axis: expected one of x, y, z"),
        (GOOD.replace("duration_s = 10.0", 'duration_s = "ten"'), r"duration_s: expected a number"),
        (GOOD.replace("duration_s = 10.0", "duration_s = 10.005"), "whole number of samples"),
        (GOOD + "start_s = 5.0\nend_s = 2.0\n", r"end_s: expected end_s > start_s"),
        (GOOD + '[unit]\nalgorithm = "fourth"\n', r"unit\.algorithm: expected one of"),
        (GOOD + "[mission2]\n", r"mission2: unknown key"),
        (GOOD.replace("period_s = 1.5", "period_s = 1.5\nperiod_ms = 3"), r"period_ms: unknown key"),
        (GOOD + "[mission\n", "not valid TOML"),
        (
            GOOD.replace("[mission]", "[mission]\nlatitude_deg = 95"),
            r"latitude_deg: expected a number <= 90, but got 95",
        ),
    ],
    ids=[
        "missing",
        "wrong-unit",
        "negative-period",
        "both-units",
        "bad-axis",
        "not-a-number",
        "fraction",
        "reversed-window",
        "bad-algorithm",
        "unknown-table",
        "extra-unit",
        "bad-toml",
        "out-of-range",
    ],
)
def test_bad_scenario_is_rejected_with_file_and_key(tmp_path: Path, text: str, match: str) -> None:
    p = tmp_path / "s.toml"
    p.write_text(text)
    with pytest.raises(ScenarioError, match=match) as exc:
        scenario.load(p)
    assert str(p) in str(exc.value)


def test_missing_file() -> None:
    with pytest.raises(ScenarioError, match=r"nope\.toml: cannot read"):
        scenario.load("nope.toml")


def test_duration_override_is_checked() -> None:
    scn = scenario.load(SCENARIOS / "coning.toml")
    assert scenario.with_duration(scn, 5.0).n_samples == 500
    with pytest.raises(ScenarioError, match="whole number"):
        scenario.with_duration(scn, 0.005)


def test_variants_override_the_base(tmp_path: Path) -> None:
    p = tmp_path / "v.toml"
    p.write_text(GOOD + "[variant.fast]\nmission.sample_period_s = 0.005\nsensor.z.bias_deg_h = 2.0\n")
    base, fast = scenario.load(p), scenario.load(f"{p}:fast")
    assert base.sample_period_s == 0.01 and fast.sample_period_s == 0.005
    assert fast.sensors.axes[2].bias_deg_h == 2.0 and fast.variant == "fast"
    assert scenario.variants(p) == ["fast"]
    with pytest.raises(ScenarioError, match="no variant 'slow'"):
        scenario.load(p, "slow")


def test_report_scenarios_have_their_cases() -> None:
    assert scenario.variants(SCENARIOS / "report_3_4_1.toml") == list("abcdefghij")
    d = scenario.load(SCENARIOS / "report_3_4_1.toml", "d")
    assert d.latitude_deg == 90.0 and d.sensors.axes[2].bias_deg_h == 1.0
    assert d.quantize is not None and d.quantize.interval_s == 1.0


@pytest.mark.parametrize(
    "extra,match",
    [
        ("[[stop]]\nstart_s = 4.0\nduration_s = 3.0\n[[stop]]\nstart_s = 4.0\nduration_s = 1.0\n", "two stops at 4 s"),
        ("[motion.quantized]\ninterval_s = 0.5\nmin_step_deg = 1.0\n", r"interval_s: expected mission.sample_period"),
        ("[sensor.x]\ncross_axis = [1, 2]\n", r"sensor\.x\.cross_axis: expected three numbers"),
        ('[sensor.vibration]\naxes = "xx"\n', r"sensor\.vibration\.axes: expected one of"),
    ],
    ids=["overlapping-stops", "quantize-interval", "cross-axis", "vibration-axes"],
)
def test_more_bad_scenarios(tmp_path: Path, extra: str, match: str) -> None:
    p = tmp_path / "s.toml"
    p.write_text(GOOD + extra)
    with pytest.raises(ScenarioError, match=match):
        scenario.load(p)


def test_the_lsb_is_rounded_once_to_what_hc_config_carries_for_the_stimulus_and_the_unit_alike() -> None:
    """An LSB off the DBC's 1e-7 deg grid was counted with as written while the unit was told it rounded."""
    from bench.contract.unit_config import carried_lsb_deg

    scn = scenario.load(SCENARIOS / "section4.toml")
    odd = scenario.load(SCENARIOS / "section4.toml", overrides={"unit": {"lsb_deg": 0.06000004}})
    assert odd.lsb_deg == carried_lsb_deg(0.06) == scn.lsb_deg
    assert odd.unit_config.signals()["INTEG_LSB"] == odd.lsb_deg
