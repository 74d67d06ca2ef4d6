"""Every input file a typed model with a JSON Schema, and every surface refusing bad input before any work:
campaign, mutate, replay, bus configuration, PIL image, study. Each refusal is one ``error:`` line, no
traceback, exit 2, and nothing written or started (bench.model.files, bench.model.inputs)."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import pytest
from test_bad_input import refused, run_cli

from bench import cli
from bench.cli import schema as schema_cli
from bench.errors import ScenarioError
from bench.model import files, scenario
from bench.paths import ROOT, SCENARIOS
from conftest import load_scenario

CAMPAIGNS = ROOT / "campaigns"
SCHEMAS = ROOT / "schemas"
SECTION4 = SCENARIOS / "section4.toml"
CASE = f'[[case]]\nid = "s4"\nscenario = "{SECTION4}"\n'


# ---------------------------------------------------------------- schemas


@pytest.mark.parametrize("kind", sorted(schema_cli.MODELS))
def test_the_shipped_schemas_are_the_models(kind: str) -> None:
    """schemas/KIND.schema.json is what ``bench schema KIND`` writes (``make schemas`` rewrites them)."""
    assert (SCHEMAS / f"{kind}.schema.json").read_text() == schema_cli.text(kind), f"run make schemas ({kind})"


@pytest.mark.parametrize(
    ("kind", "paths"),
    [
        ("scenario", sorted(SCENARIOS.glob("*.toml"))),
        ("campaign", [CAMPAIGNS / "acceptance.toml"]),
        ("equivalent", sorted(CAMPAIGNS.glob("*.equivalent.toml"))),
    ],
)
def test_every_shipped_file_declares_its_schema_and_check_jsonschema_accepts_it(kind: str, paths: list[Path]) -> None:
    assert paths
    for p in paths:
        first = p.read_text().splitlines()[0]
        assert first == f"#:schema ../schemas/{kind}.schema.json", (p, first)  # taplo's directive, for editors
    exe = Path(sys.executable).with_name("check-jsonschema")
    r = subprocess.run(
        [str(exe), "--schemafile", str(SCHEMAS / f"{kind}.schema.json"), *map(str, paths)],
        capture_output=True,
        text=True,
        check=False,
    )
    assert r.returncode == 0, r.stdout + r.stderr


def test_check_jsonschema_refuses_what_the_bench_refuses(tmp_path: Path) -> None:
    """The schema is the model's: a misspelt key and a bad choice fail both the editor's check and the bench."""
    bad = tmp_path / "bad.toml"
    bad.write_text(SECTION4.read_text().replace('algorithm = "second_order"', 'algoritm = "second_order"'))
    exe = Path(sys.executable).with_name("check-jsonschema")
    r = subprocess.run(
        [str(exe), "--schemafile", str(SCHEMAS / "scenario.schema.json"), str(bad)], capture_output=True, check=False
    )
    assert r.returncode == 1
    with pytest.raises(ScenarioError, match=r"unit\.algoritm: unknown key \(did you mean 'algorithm'\?"):
        scenario.load(bad)


def test_bench_schema_writes_a_json_schema(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "s.json"
    assert cli.main(["schema", "scenario", "--out", str(out)]) == 0
    s = json.loads(out.read_text())
    assert s["$schema"].startswith("https://json-schema.org/") and "mission" in s["required"]
    assert s["$defs"]["Unit"]["properties"]["algorithm"]["enum"][:2] == ["first_order", "second_order"]


# ---------------------------------------------------------------- files read bounded


def test_a_file_nested_2000_deep_is_refused(tmp_path: Path) -> None:
    p = tmp_path / "deep.toml"
    p.write_text('name = "x"\n' + "a = " + "[" * 2000 + "]" * 2000 + "\n")
    with pytest.raises(ScenarioError, match="nested more than 12 deep"):
        scenario.load(p)
    p.write_text('name = "x"\n' + "a = " + "{ b = " * 30 + "1" + " }" * 30 + "\n")
    with pytest.raises(ScenarioError, match="nested more than 12 deep"):
        scenario.load(p)


def test_a_device_or_a_huge_file_is_not_read(tmp_path: Path) -> None:
    with pytest.raises(ScenarioError, match="/dev/zero: not a regular file"):
        scenario.load("/dev/zero")
    big = tmp_path / "big.toml"
    big.write_text("# " + "x" * files.MAX_BYTES + "\n")
    with pytest.raises(ScenarioError, match="bytes, expected a scenario file"):
        scenario.load(big)


def test_a_huge_bad_value_is_quoted_short(tmp_path: Path) -> None:
    p = tmp_path / "s.toml"
    p.write_text(SECTION4.read_text().replace('name = "section4"', f'name = "{"x/" * 500_000}"'))
    with pytest.raises(ScenarioError) as exc:
        scenario.load(p)
    assert len(str(exc.value)) <= files.MAX_MESSAGE and "name: expected a name" in str(exc.value)


def test_messages_name_the_near_miss_and_the_range(tmp_path: Path) -> None:
    text = SECTION4.read_text()
    p = tmp_path / "s.toml"
    p.write_text(text.replace("[mission]", "[misson]"))
    with pytest.raises(ScenarioError, match=r"mission: missing \(the table has an unknown key 'misson': did you mean"):
        scenario.load(p)
    p.write_text(text + '\n[limits.requirements]\nmax_heding_error_deg = "SPEC-1"\n')
    with pytest.raises(ScenarioError, match=r"limits\.requirements\.max_heding_error_deg: unknown key \(did you mean"):
        scenario.load(p)
    p.write_text(text.replace("lsb_deg = 0.06", "lsb_deg = 5"))
    with pytest.raises(ScenarioError, match=r"unit\.lsb_deg: expected a number <= 1\.67772, but got 5"):
        scenario.load(p)


@pytest.mark.parametrize(
    ("requirement", "says"),
    [("SPEC\\u0007bell", "expected a name of letters"), ("", "expected a name of letters"), ("../x", "no '..'")],
)
def test_a_requirement_id_is_a_name(tmp_path: Path, requirement: str, says: str) -> None:
    p = tmp_path / "s.toml"
    p.write_text(SECTION4.read_text() + f'\n[limits.requirements]\nmax_heading_error_deg = "{requirement}"\n')
    with pytest.raises(ScenarioError, match=says):
        scenario.load(p)


@pytest.mark.parametrize(
    ("align", "says"),
    [
        (
            'duration_s = 0.0\nbias_estimation = "bias"',
            "0 s is too short for bias_estimation = 'bias': expected at least",
        ),
        ('duration_s = 0.01\nbias_estimation = "bias"', "expected at least 0.02 s (2 samples"),
        ('duration_s = 0.02\nbias_estimation = "bias_and_rate"', "expected at least 0.04 s (4 samples"),
    ],
)
def test_an_align_too_short_for_its_bias_estimation_is_refused_naming_the_minimum(
    tmp_path: Path, align: str, says: str
) -> None:
    p = tmp_path / "s.toml"
    p.write_text(SECTION4.read_text().replace('duration_s = 2.0\nbias_estimation = "none"', align))
    with pytest.raises(ScenarioError, match=rf"align\.duration_s: .*{re.escape(says)}"):
        scenario.load(p)
    assert load_scenario("section4").align_s == 2.0  # the shipped one is long enough


# ---------------------------------------------------------------- campaign


@pytest.mark.parametrize(
    ("text", "says"),
    [
        ("name = [1, 2]\n" + CASE, "name: expected a string"),
        ('name = "../../etc"\n' + CASE, "name: expected a name"),
        (CASE + 'requirements = { max_heading_error_deg = "A\\u0001B" }\n', "requirements.max_heading_error_deg"),
        (CASE + 'requirements = { max_heading_error_deg = "" }\n', "requirements.max_heading_error_deg"),
        (CASE.replace(str(SECTION4), "/dev/zero"), "scenario: expected a string matching"),
        ('[[case]]\nid = "z"\nscenario = "/dev/zero.toml"\n', "/dev/zero.toml: cannot read"),
        (CASE + "quick = true\n", "quick"),
        (CASE + "limits = { max_heading_error_deg = -1 }\n", "limits.max_heading_error_deg: expected a positive"),
    ],
)
def test_a_campaign_is_refused_before_out_is_made(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], text: str, says: str
) -> None:
    p = tmp_path / "c.toml"
    p.write_text(text)
    out = tmp_path / "out"
    code, err = run_cli(["campaign", str(p), "--out", str(out)], capsys)
    refused(code, err, says)
    assert not out.exists()


def test_a_campaign_with_a_bad_bus_config_leaves_no_out(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    conf = tmp_path / "bus.ini"
    for text, says in (
        ("garbage\n", "not a python-can configuration file"),
        (
            "[default]\ninterface = socketcan\nbitrate = fast\n",
            "[default]: bitrate: expected a whole number, but got 'fast'",
        ),
    ):
        conf.write_text(text)
        out = tmp_path / "out"
        code, err = run_cli(["campaign", "--bus-config", str(conf), "--out", str(out)], capsys)
        refused(code, err, says)
        assert not out.exists()


def test_an_out_that_cannot_be_written_is_refused(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("")
    code, err = run_cli(["campaign", "--out", str(blocker)], capsys)
    refused(code, err, "not a folder")
    code, err = run_cli(["mutate", "--json", str(blocker / "x.json")], capsys)
    refused(code, err, "cannot write there")


# ---------------------------------------------------------------- mutate


def test_mutate_refuses_its_inputs_before_a_mutant_is_made(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    work = tmp_path / "work"
    code, err = run_cli(["mutate", "--equivalent", str(tmp_path / "none.toml"), "--work", str(work)], capsys)
    refused(code, err, "none.toml: no such file")
    code, err = run_cli(["mutate", "--id", "nosuch", "--work", str(work)], capsys)
    refused(code, err, "expected FILE:LINE:HASH")
    bad = tmp_path / "e.toml"
    bad.write_text("[[mutant]]\nid = 5\n")
    code, err = run_cli(["mutate", "--equivalent", str(bad), "--work", str(work)], capsys)
    refused(code, err, "e.toml: mutant[0].id: expected a string, but got 5")
    assert not work.exists()


@pytest.mark.parametrize(
    ("text", "says"),
    [
        (
            '[[mutants]]\nid = "firmware_stub/src/hc_core.c:1:0000aaaa"\nwhy = "x"\n',
            "mutants: unknown key (did you mean",
        ),
        ('[[mutant]]\nid = "hc_core.c:1"\nwhy = "x"\n', "mutant[0].id: expected a string matching"),
        ('[[mutant]]\nid = "firmware_stub/src/hc_core.c:1:0000aaaa"\n', "mutant[0].why: missing"),
    ],
)
def test_an_equivalence_list_is_a_typed_file(tmp_path: Path, text: str, says: str) -> None:
    from bench.apps import mutate

    p = tmp_path / "e.toml"
    p.write_text(text)
    with pytest.raises(ScenarioError, match=re.escape(says)):
        mutate.equivalents(p)


# ---------------------------------------------------------------- replay


def _run_with_trace(tmp_path: Path) -> Path:
    """A traced in-process run as a user makes it: STEM.log, STEM.json and STEM.manifest.json."""
    stem = tmp_path / "run"
    argv = ["run", str(SECTION4), "--in-process", "--duration-s", "3", "--stem", str(stem), "--no-rrd", "--trace"]
    assert cli.main(argv) == 0
    return stem


@pytest.mark.parametrize(
    ("change", "says"),
    [
        (lambda m: m["faults"]["events"].append({"kind": "explode", "at_s": 2.5}), "faults.events[0].kind"),
        (lambda m: m["limits"].update(max_heading_error_deg=-1), "limits.max_heading_error_deg: expected a positive"),
        (lambda m: m.update(scenario="/dev/zero"), "/dev/zero: not a regular file"),
        (lambda m: m.update(unit_clock="atomic"), "unit_clock: expected one of own, emulated, simulated"),
        (lambda m: m.update(pacing=3), "pacing: expected a string"),
    ],
)
def test_a_manifest_is_judged_with_a_live_runs_checks(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], change: object, says: str
) -> None:
    stem = _run_with_trace(tmp_path)
    path = stem.with_suffix(".manifest.json")
    m = json.loads(path.read_text())
    m["faults"] = m.get("faults") or {"drop_rate": 0.0, "seed": 0, "events": []}
    change(m)  # type: ignore[operator]
    path.write_text(json.dumps(m))
    code, err = run_cli(["replay", str(stem.with_suffix(".log"))], capsys)
    refused(code, err, says)
    assert not stem.with_suffix(".replay.rrd").exists()


def test_a_replay_beside_a_damaged_or_different_summary_is_error(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    stem = _run_with_trace(tmp_path)
    capsys.readouterr()  # the live run's own output
    live = stem.with_suffix(".json")
    good = live.read_text()
    live.write_text(good[: len(good) // 2])
    assert cli.main(["replay", str(stem.with_suffix(".log")), "--rrd", str(tmp_path / "r.rrd")]) == 4
    out = capsys.readouterr().out
    assert "verdict: ERROR" in out and "the live run's summary is damaged" in out and "verdict: PASS" not in out
    summary = json.loads(good)
    summary["max_abs_heading_error_deg"] += 0.5
    live.write_text(json.dumps(summary))
    assert cli.main(["replay", str(stem.with_suffix(".log")), "--rrd", str(tmp_path / "r.rrd")]) == 4
    out = capsys.readouterr().out
    assert "verdict: ERROR" in out and "does not reproduce the live run's summary in max_abs_heading_error_deg" in out


def test_a_trace_with_every_line_twice_is_error(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    stem = _run_with_trace(tmp_path)
    log = stem.with_suffix(".log")
    lines = log.read_text().splitlines(keepends=True)
    log.write_text("".join(x + x for x in lines))
    stem.with_suffix(".json").unlink()
    assert cli.main(["replay", str(log), "--rrd", str(tmp_path / "r.rrd")]) == 4
    assert "repeat the line before them" in capsys.readouterr().out


# ---------------------------------------------------------------- PIL, study


def test_a_pil_image_that_is_no_arm_elf_is_refused_before_qemu(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    fake = tmp_path / "fw.elf"
    for data, says in (
        (b"not an elf at all", "not an ELF image"),
        (Path(sys.executable).resolve().read_bytes()[:64], "not a 32-bit little-endian ELF image"),
    ):
        fake.write_bytes(data)
        code, err = run_cli(["run", "--pil", str(fake), "--no-rrd", "--stem", str(tmp_path / "x")], capsys)
        refused(code, err, says)
        assert not list(tmp_path.glob("x*"))  # refused before the manifest, and before QEMU started


def test_a_study_refuses_its_duration_before_a_row_is_written(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "s3"
    code, err = run_cli(["study", "section3", "--duration-s", "0.005", "--out", str(out)], capsys)
    refused(code, err, "whole number")
    assert not (out / "section3.rows.jsonl").exists()


def test_a_missing_mission_file_is_said_missing(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code, err = run_cli(["run", "--in-process", "--mission", f"{tmp_path}/none.parquet:0", "--no-rrd"], capsys)
    refused(code, err, "none.parquet: no such file (expected a sweep's missions.parquet)")
