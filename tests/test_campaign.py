"""``bench campaign`` and ``bench mutate`` as a user runs them: a bad campaign file refused before anything
runs; the acceptance campaign's quick form passing on the reference core with JUnit a CI tool reads, an
HTML page and evidence whose hashes are the files'; a core with one bug failing the requirements that
bug breaks and no others; the mutation machinery (killed, survived, not built, equivalent, the score)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import junitparser
import pytest

from bench import cli
from bench.apps import campaign, mutate
from bench.errors import ScenarioError
from bench.judge import coverage
from bench.model import inputs
from bench.paths import ROOT
from bench.unit import transcript

ACCEPTANCE = ROOT / "campaigns" / "acceptance.toml"


def write(tmp_path: Path, text: str, name: str = "c.toml") -> Path:
    p = tmp_path / name
    p.write_text(text, encoding="utf-8")
    return p


CASE = f'[[case]]\nid = "s4"\nscenario = "{ROOT / "scenarios" / "section4.toml"}"\n'


@pytest.mark.parametrize(
    ("text", "says"),
    [
        ("name = 'x'\n", "expected at least one [[case]]"),
        (CASE + "colour = 'red'\n", "case s4: colour: unknown key"),
        (CASE + CASE, "case s4: a second case of this id"),
        ('[[case]]\nid = "a"\nscenario = "nowhere.toml"\n', "nowhere.toml: cannot read"),
        (CASE + "faults = ['melt@5']\n", "case s4: faults: fault 'melt@5': expected KIND@AT_S"),
        (CASE + "limits = { max_heading_error_deg = -1 }\n", "case s4: limits.max_heading_error_deg"),
        (CASE + "expect = 'maybe'\n", "case s4: expect: expected one of pass, fail"),
        (CASE + "set = { mission = { duration_s = -5.0 } }\n", "c.toml case s4: mission.duration_s"),
        (CASE + "unset = ['motion.nothing']\n", "unset motion.nothing: the scenario has no such key"),
    ],
)
def test_a_bad_campaign_is_refused_naming_its_file_and_case(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], text: str, says: str
) -> None:
    p = write(tmp_path, text)
    with pytest.raises(ScenarioError, match=None) as exc:
        campaign.load(p)
    assert says in str(exc.value) and str(p.name) in str(exc.value)
    out = tmp_path / "out"
    assert cli.main(["campaign", str(p), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: ") and says in err[0]
    assert not (out / "campaign.xml").exists()  # refused before anything ran


def test_a_quick_case_overrides_the_case_and_a_case_may_be_left_out(tmp_path: Path) -> None:
    p = write(
        tmp_path,
        CASE + "limits = { max_drift_deg_h = 1.0 }\nquick = { mission = { duration_s = 20.0 }, limits = "
        "{ max_drift_deg_h = 9.0 } }\n" + CASE.replace('"s4"', '"long"') + "quick = false\n",
    )
    full, quick = campaign.load(p), campaign.load(p, quick=True)
    assert [c.id for c in full.cases] == ["s4", "long"] and [c.id for c in quick.cases] == ["s4"]
    scn_full, _ = campaign.scenario_of(full, full.cases[0])
    scn_quick, _ = campaign.scenario_of(quick, quick.cases[0])
    assert scn_full.duration_s == 180.0 and scn_full.limits.max_drift_deg_h == 1.0
    assert scn_quick.duration_s == 20.0 and scn_quick.limits.max_drift_deg_h == 9.0


@pytest.mark.slow
def test_the_quick_acceptance_campaign_passes_on_the_reference_core_with_its_evidence(tmp_path: Path) -> None:
    out = tmp_path / "out"
    # the traces of three cases (a fault, a restart, the default scenario) and the rest without
    assert cli.main(["campaign", str(ACCEPTANCE), "--quick", "--out", str(out), "--workers", "1", "--no-trace"]) == 0
    camp = campaign.load(ACCEPTANCE, quick=True)
    xml = junitparser.JUnitXml.fromfile(str(out / "campaign.xml"))
    suites = list(xml)
    cases = [c for s in suites for c in s]
    assert {c.name for c in cases} == {c.id for c in camp.cases}  # one testcase per scenario
    assert all(c.is_passed for c in cases), [c.name for c in cases if not c.is_passed]
    assert suites[0].tests == len(camp.cases) and suites[0].failures == 0 and suites[0].errors == 0
    doc = (out / "campaign.html").read_text(encoding="utf-8")
    assert doc.count("<section class='case'") == len(camp.cases) and "http" not in doc.replace("http://www.w3", "")
    assert doc.count('<polyline class="series"') >= 2 * (len(camp.cases) - 1)
    results = json.loads((out / "campaign.json").read_text())
    assert results["totals"] == {"tests": len(camp.cases), "failures": 0, "errors": 0, "skipped": 0}
    files = [p for r in results["results"] for p in r["files"].values()]
    assert len(set(files)) == len(files)  # each case its own files (ids like section3-3.4.1 have dots)
    ev = json.loads((out / "evidence.json").read_text())
    assert len(ev["git"]["commit"]) == 40 and ev["unit"]["protocol_version"] == 2
    assert ev["unit"]["config_report"]["ALGORITHM"] in range(6) and len(ev["unit"]["sha256"]) == 64
    assert ev["packages"]["python-can"] and ev["campaign_sha256"] == campaign.sha256(ACCEPTANCE)
    zero = [f for f, seen in results["coverage"].items() if not seen and f not in coverage.BY_THE_SHELL]
    assert zero == [] and (out / "coverage.md").read_text().startswith("# Contract coverage")


@pytest.mark.slow
def test_the_evidence_hashes_each_trace_as_written(tmp_path: Path) -> None:
    out = tmp_path / "out"
    args = ["campaign", str(ACCEPTANCE), "--quick", "--out", str(out), "--workers", "1"]
    assert cli.main([*args, "--case", "fault-drop", "--case", "fault-restart"]) == 0
    ev = json.loads((out / "evidence.json").read_text())
    files = ev["files"]["fault-drop"]
    assert {"trace_blf", "trace_mf4", "summary", "samples"} <= set(files)  # BLF and MF4 unless asked
    for f in files.values():
        assert campaign.sha256(out / f["path"]) == f["sha256"]
    suite = next(iter(junitparser.JUnitXml.fromfile(str(out / "campaign.xml"))))
    said = {c.name: c.system_out for c in suite}
    assert "verdict FAIL (expected FAIL)" in said["fault-restart"]
    props = {p.name: p.value for p in suite.properties()}  # type: ignore[no-untyped-call]
    assert props["fault-drop.missing_replies"].endswith("[CONTRACT-replies]")


def bias_never_estimated(tmp_path: Path) -> Path:
    """The core with one bug: ALIGN's observation gives a bias of zero (the unit never removes one)."""
    src = ROOT / "firmware_stub" / "src" / "hc_core.c"
    lines = src.read_text().splitlines()
    i = next(i for i, x in enumerate(lines) if "s->bias_rad_s[i] = s->obs_angle_rad[i] / s->obs_time_s;" in x)
    m = mutate.Mutant("bias-zero", str(src.relative_to(ROOT)), i + 1, lines[i], "s->bias_rad_s[i] = 0.0;", "")
    lib = mutate.build(m, tmp_path / "mutants", mutate.objects(tmp_path / "mutants"))
    assert lib is not None
    return lib


@pytest.mark.slow
def test_a_broken_unit_fails_the_requirements_its_bug_breaks_and_no_others(tmp_path: Path) -> None:
    lib = bias_never_estimated(tmp_path)
    out = tmp_path / "out"
    picked = ("section4", "align-bias", "vehicle-stop", "fault-corrupt")
    p = subprocess.run(
        [
            sys.executable,
            "-m",
            "bench.cli",
            "campaign",
            str(ACCEPTANCE),
            "--quick",
            "--out",
            str(out),
            "--workers",
            "1",
            "--no-trace",
            *(a for c in picked for a in ("--case", c)),
        ],
        env=os.environ | {"HC_CORE_LIB": str(lib)},
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert p.returncode == 1, p.stderr
    verdicts = {c.name: c.is_passed for s in junitparser.JUnitXml.fromfile(str(out / "campaign.xml")) for c in s}
    assert verdicts == {"section4": True, "align-bias": False, "vehicle-stop": False, "fault-corrupt": True}
    results = json.loads((out / "campaign.json").read_text())["results"]
    failed = {m["requirement"] for r in results for m in r["summary"]["measurements"] if m["outcome"] == "fail"}
    assert "SPEC-1-ALIGN-bias" in failed and "SPEC-1-STOP-bias" in failed
    assert not any(x.startswith(("SPEC-5", "CONTRACT")) for x in failed)
    doc = (out / "campaign.html").read_text()
    assert "SPEC-1-ALIGN-bias" in doc and "failure" in doc


@pytest.mark.slow
def test_the_mutation_machinery_kills_counts_and_scores(tmp_path: Path) -> None:
    camp_path = write(
        tmp_path,
        CASE
        + "set = { mission = { duration_s = 10.0 } }\n"
        + CASE.replace('"s4"', '"bias"').replace("section4.toml", "bias_estimation.toml")
        + "set = { mission = { duration_s = 10.0 } }\n",
    )
    camp = campaign.load(camp_path)
    made = mutate.generate(tmp_path / "w")
    assert len(made) > 2000 and len({m.id for m in made}) == len(made)
    assert mutate.draw(made, 5, 7) == mutate.draw(made, 5, 7) != mutate.draw(made, 5, 8)
    drawn = mutate.draw(made, 5, 7)  # a mutant's draw is its own: others gone (an edit elsewhere) change nothing
    assert mutate.draw([m for m in made if m in drawn or int(m.id.rsplit(":", 1)[1], 16) % 3], 5, 7) == drawn
    ref = mutate.objects(tmp_path / "w")
    tr = tmp_path / "w" / "transcripts"
    base = mutate.check(camp, None, 600, record=tr)
    assert base["status"] == "survived" and sorted(base["digests"]) == ["bias", "s4"]
    assert sorted(p.stem for p in tr.glob("*.npz")) == ["bias", "s4"]
    assert all(transcript.replay(transcript.load(p)) is None for p in tr.glob("*.npz"))  # the core answers alike
    src = "firmware_stub/src/hc_core.c"
    lines = (ROOT / src).read_text().splitlines()
    bias = next(i for i, x in enumerate(lines) if "s->bias_rad_s[i] = s->obs_angle_rad[i] / s->obs_time_s;" in x)
    frames = "firmware_stub/src/hc_frames.c"  # HC_BIAS's raw values written one past their array
    flines = (ROOT / frames).read_text().splitlines()
    raw = next(i for i, x in enumerate(flines) if "raw[i] = hc_clamp_i32(" in x) - 1
    head = next(i for i, x in enumerate(flines) if "a.heading = att.heading_bam;" in x)
    att = "firmware_stub/src/hc_attitude.c"  # the orthonormalisation's correction, its sign reversed
    alines = (ROOT / att).read_text().splitlines()
    ortho = next(i for i, x in enumerate(alines) if "c[k] = q_sat(a, c[k] - t[k]);" in x)
    mutants = [
        mutate.Mutant("killed", src, bias + 1, lines[bias], "s->bias_rad_s[i] = 0.0;", ""),
        mutate.Mutant("not-built", src, bias + 1, lines[bias], "s->bias_rad_s[i] = = 0.0;", ""),
        mutate.Mutant("same-code", src, bias + 1, lines[bias], lines[bias] + " /* the same */", ""),
        mutate.Mutant("out-of-bounds", frames, raw + 1, flines[raw], flines[raw].replace("i < 3", "i < 4"), ""),
        mutate.Mutant("same-frames", att, ortho + 1, alines[ortho], alines[ortho].replace("- t[k]", "+ t[k]"), ""),
        mutate.Mutant("survives", frames, head + 1, flines[head], flines[head].replace(";", " + 1u;"), ""),
    ]
    assert "for (int i = 0; i < 3; i++)" in flines[raw]
    digests = base["digests"]
    rows = [mutate._evaluate(camp, m, tmp_path / "w", ref, 600, digests, transcripts=tr) for m in mutants]
    tested = inputs.Mutant(id="firmware_stub/src/hc_frames.c:1:0123abcd", why="1 BAM", test="tests/t.py::test_x")
    w = tmp_path / "w"
    rows.append(mutate._evaluate(camp, replace(mutants[5], id="tested"), w, ref, 600, digests, tested, transcripts=tr))
    untested = tested.model_copy(update={"test": None})  # argued, its frames differ, no test: a survivor, and said so
    rows.append(mutate._evaluate(camp, replace(mutants[5], id="untested"), w, ref, 600, digests, untested, None, tr))
    status = ["killed", "not_built", "equivalent", "killed", "equivalent", "survived", "equivalent", "survived"]
    assert [r["status"] for r in rows] == status
    assert [r.get("shown") for r in rows] == [None, None, "code", None, "frames", None, "argued", None]
    assert rows[0]["killed_by"] == "bias"
    assert rows[3]["killed_by"] == "(AddressSanitizer)" and "stack-buffer-overflow" in rows[3]["why"]
    assert rows[5]["differs_at"] in ("bias", "s4") and rows[7]["argued"] == "1 BAM"
    result = mutate.summary(camp, rows, len(made), 1, 1.0, 1.0, 1)
    assert (result["mutants"], result["killed"], result["not_built"], result["equivalent"]) == (8, 2, 1, 3)
    assert result["equivalent_shown"] == {"code": 1, "frames": 1, "argued": 1}
    assert result["score"] == 2 / 4 and [s["id"] for s in result["survivors"]] == ["survives", "untested"]
    assert result["argued_but_differ"] == ["untested"]
    never: dict[tuple[str, int], str | None] = {(att, ortho + 1): None}  # never executed, no reason: survives
    unrun = mutate._evaluate(camp, mutants[4], tmp_path / "w", ref, 600, digests, None, never, tr)
    assert unrun["status"] == "survived" and unrun["unexecuted"] and unrun["wall_s"] < rows[4]["wall_s"]
    # the replay stands for the run: the mutant that answers every call alike, and the one that does not,
    # judged the same with the transcripts as by running every case in full
    for m in (mutants[4], mutants[5], mutants[0]):
        lib = mutate.build(m, tmp_path / "w", ref)
        assert lib is not None
        full, replayed = mutate.check(camp, lib, 600), mutate.check(camp, lib, 600, transcripts=tr)
        assert {k: v for k, v in full.items() if k != "wall_s"} == {k: v for k, v in replayed.items() if k != "wall_s"}
    eq = write(tmp_path, '[[mutant]]\nid = "firmware_stub/src/hc_core.c:1:0123abcd"\nwhy = "the same"\n', "e.toml")
    assert {k: v.why for k, v in mutate.equivalents(eq).items()} == {
        "firmware_stub/src/hc_core.c:1:0123abcd": "the same"
    }


def test_a_scenario_sampled_slowly_runs_in_process(tmp_path: Path) -> None:
    """1-s samples bring the unit's status frames by the dozen each: the core's batch resumes, never
    'the core took 164 of 1024 frames' (a crash before)."""
    out = tmp_path / "run"
    scn = ROOT / "scenarios" / "report_3_4_1.toml"
    rc = cli.main(["run", str(scn), "--in-process", "--no-rrd", "--duration-s", "1200", "--stem", str(out)])
    assert rc == 0
    s = json.loads(out.with_suffix(".json").read_text())
    assert s["replies"] == s["samples"] == 1201 and s["missing_replies"] == 0


@pytest.mark.slow
def test_a_core_that_breaks_its_batch_call_is_a_failed_unit_not_a_crashed_bench(tmp_path: Path) -> None:
    """Found by bench mutate: a core whose hc_handle_frames takes no frame made the bench raise."""
    src = "firmware_stub/src/hc_frames.c"
    lines = (ROOT / src).read_text().splitlines()
    i = next(i for i, x in enumerate(lines) if "for (; i < n && tx_max - out >= room; ++i) {" in x)
    m = mutate.Mutant("batch", src, i + 1, lines[i], lines[i].replace("i < n", "i > n"), "")
    lib = mutate.build(m, tmp_path / "w", mutate.objects(tmp_path / "w"))
    assert lib is not None
    stem = tmp_path / "run"
    p = subprocess.run(
        [
            sys.executable,
            "-m",
            "bench.cli",
            "run",
            "--in-process",
            "--no-rrd",
            "--duration-s",
            "5",
            "--stem",
            str(stem),
        ],
        env=os.environ | {"HC_CORE_LIB": str(lib)},
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert p.returncode == 1 and "Traceback" not in p.stderr, p.stderr
    s = json.loads(stem.with_suffix(".json").read_text())
    assert s["verdict"] == "fail" and "the core took 0 of" in s["failures"][0]
