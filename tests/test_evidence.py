"""A campaign's evidence as a reviewer takes it away: each case replayable from its own manifest, what was run
said in the title, the XML and the JSON, requirements rolled up from a catalogue, JUnit that the Jenkins xUnit
plugin's schema accepts (xmlschema) and junitparser reads, the failures first on the page."""

from __future__ import annotations

import json
import re
import tomllib
from pathlib import Path
from typing import Any

import junitparser
import pytest
import xmlschema

from bench import cli
from bench.apps import campaign
from bench.model.limits import DEFAULT_REQUIREMENTS
from bench.paths import ROOT, SCENARIOS

ACCEPTANCE = ROOT / "campaigns" / "acceptance.toml"
XSD = Path(__file__).parent / "data" / "junit-xunit.xsd"
CASES = ("section4", "fault-drop", "fault-restart", "first-order-numeric-fault", "align-bias")
TOTAL = len(campaign.load(ACCEPTANCE).cases)  # the file's cases, however many it has


@pytest.fixture(scope="module")
def subset(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Five cases of the quick acceptance campaign, with their traces (BLF and MF4, the default)."""
    out = tmp_path_factory.mktemp("evidence") / "out"
    args = ["campaign", str(ACCEPTANCE), "--quick", "--out", str(out), "--workers", "1"]
    assert cli.main([*args, *(a for c in CASES for a in ("--case", c))]) == 0
    return out


def results(out: Path) -> dict[str, Any]:
    doc: dict[str, Any] = json.loads((out / "campaign.json").read_text())
    return doc


def test_the_junit_is_valid_against_the_xunit_schema_and_read_by_junitparser(subset: Path) -> None:
    xml = subset / "campaign.xml"
    xmlschema.XMLSchema(str(XSD)).validate(str(xml))
    assert xml.read_text().splitlines()[1].startswith("<testsuite ")  # one suite, the campaign, as the root
    suites = list(junitparser.JUnitXml.fromfile(str(xml)))
    assert len(suites) == 1
    suite = suites[0]
    cases = list(suite)
    in_file = [c.id for c in campaign.load(ACCEPTANCE, quick=True, only=CASES).cases]
    assert [c.name for c in cases] == in_file and {c.classname for c in cases} == {"acceptance"}
    assert suite.tests == len(CASES) and suite.failures == suite.errors == 0
    doc = results(subset)
    started = doc["run"]["started"][:19]
    assert suite.timestamp == started or abs(int(suite.timestamp[-2:]) - int(started[-2:])) <= 1  # the start
    out = {c.name: c.system_out for c in cases}
    assert "rerun: bench campaign" in out["section4"] and "--case section4 --quick" in out["section4"]
    assert "[[ATTACHMENT|cases/section4.blf]]" in out["section4"]
    assert re.search(r"max_heading_error_deg = [0-9.e-]+ deg <= 0\.1 deg, margin [0-9.e-]+ deg: pass", out["section4"])
    props = {p.name: p.value for p in suite.properties()}  # type: ignore[no-untyped-call]
    assert props["campaign.quick"] == "True" and props["campaign.cases"] == f"{len(CASES)} of {TOTAL}"
    assert (
        props["section4.max_tilt_error_deg"].endswith("[SPEC-5-section4]")
        and " deg <= " in props["section4.max_tilt_error_deg"]
    )


def test_a_quick_subset_says_so_in_the_title_the_xml_and_the_json(subset: Path) -> None:
    doc = results(subset)
    # (a working copy whose campaign file is edited says that too: "— campaign file edited")
    assert doc["title"].startswith(f"Campaign acceptance — quick — subset: 5 of {TOTAL} cases")
    assert (
        doc["run"]["quick"] is True and set(doc["run"]["subset"]) == set(CASES) and doc["run"]["cases_total"] == TOTAL
    )
    assert doc["run"]["command"].startswith("bench campaign ") and doc["run"]["duration_s"] > 0
    assert next(iter(junitparser.JUnitXml.fromfile(str(subset / "campaign.xml")))).name == doc["title"]
    page = (subset / "campaign.html").read_text()
    assert f"<title>{doc['title']}</title>" in page and "campaign.sha256" not in page
    ev = json.loads((subset / "evidence.json").read_text())
    assert ev["campaign_sha256"] == campaign.sha256(ACCEPTANCE) and ev["packages"]["pydantic"]


def test_every_case_replays_from_its_own_manifest_to_its_live_summary(
    subset: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    for case in CASES:
        trace = subset / "cases" / f"{case.replace('.', '_')}.blf"
        manifest = json.loads(trace.with_suffix(".manifest.json").read_text())
        assert manifest["campaign"]["case"] == case and manifest["campaign"]["quick"] is True
        assert Path(manifest["scenario"]).parent == SCENARIOS
        code = cli.main(["replay", str(trace), "--rrd", str(subset / "replay.rrd")])
        out = capsys.readouterr().out
        assert "the live run's summary: reproduced" in out, (case, out[-600:])
        assert code == (1 if case in ("fault-restart", "first-order-numeric-fault") else 0), case


def test_traces_are_blf_and_mf4_unless_asked(subset: Path) -> None:
    suffixes = {p.suffix for p in (subset / "cases").iterdir()}
    assert {".blf", ".mf4"} <= suffixes and not suffixes & {".log", ".asc"}


def test_every_requirement_id_is_in_the_catalogue_and_every_measurement_names_one(subset: Path) -> None:
    catalogue = tomllib.loads((ROOT / "campaigns" / "requirements.toml").read_text())["requirement"]
    used = set(DEFAULT_REQUIREMENTS.values())
    for f in [*SCENARIOS.glob("*.toml"), ACCEPTANCE]:
        used |= set(re.findall(r'"((?:SPEC|CONTRACT)-[A-Za-z0-9_.-]+)"', f.read_text()))
    assert used - set(catalogue) == set(), used - set(catalogue)
    for r in results(subset)["results"]:
        for m in r["summary"]["measurements"]:
            assert m["requirement"] in catalogue, (r["id"], m["name"])


def test_the_roll_up_labels_expected_failures_and_colours_them_by_the_case(subset: Path) -> None:
    rows = {r["requirement"]: r for r in results(subset)["requirements"]}
    assert rows["SPEC-5-section4-precision"]["outcome"] == "fail (expected)"  # first-order-numeric-fault
    assert rows["SPEC-5-section4"]["outcome"] == "pass" and rows["SPEC-5-section4"]["cases"] == ["section4"]
    assert rows["SPEC-3-coning"]["outcome"] == "not judged"
    page = (subset / "campaign.html").read_text()
    assert "fail (expected)" in page and ">fail<" not in page.split("id='requirements'")[1].split("</table>")[0]


def test_a_failure_is_the_first_thing_on_the_page(tmp_path: Path) -> None:
    camp = tmp_path / "tight.toml"
    camp.write_text(
        f'name = "tight"\n[[case]]\nid = "ok"\nscenario = "{SCENARIOS / "section4.toml"}"\n'
        "set = { mission = { duration_s = 10.0 } }\n"
        f'[[case]]\nid = "tight"\nscenario = "{SCENARIOS / "section4.toml"}"\n'
        "set = { mission = { duration_s = 10.0 } }\nlimits = { max_heading_error_deg = 0.001 }\n"
    )
    out = tmp_path / "out"
    assert cli.main(["campaign", str(camp), "--out", str(out), "--workers", "1"]) == 1
    page = (out / "campaign.html").read_text()
    body = page.split("<body>", 1)[1]
    assert body.index("class='banner'") < body.index("id='run'")
    banner = body.split("class='banner'", 1)[1].split("</div>", 1)[0]
    assert "FAIL: 2 cases, 1 passed, 1 failed" in banner and "#case-tight" in banner
    matrix = body.split("id='matrix'", 1)[1]
    assert matrix.index("#case-tight") < matrix.index("#case-ok")  # failures first
    assert body.index("id='case-tight'") < body.index("id='case-ok'")
    assert "Campaign tight — campaign file outside the repository" in page
    tight = body.split("id='case-tight'", 1)[1].split("</section>", 1)[0]
    assert "<th>limit</th>" in tight and "max_heading_error_deg" in tight and "limit 0.001 deg" in tight
    assert 'class="mode"' in tight and "run it again: <code>bench campaign" in tight
    assert "@media print" in page and "break-before: page" in page
    xmlschema.XMLSchema(str(XSD)).validate(str(out / "campaign.xml"))


def test_the_plot_marks_t0_navigate_stops_and_faults(subset: Path) -> None:
    doc = results(subset)
    drop = next(r for r in doc["results"] if r["id"] == "fault-drop")
    assert drop["marks"]["navigate_s"] == 2.0 and drop["marks"]["faults_s"][0] == pytest.approx(5.0)
    section = (subset / "campaign.html").read_text().split("id='case-fault-drop'", 1)[1].split("</section>", 1)[0]
    assert section.count('class="fault"') >= 2 and "t = 0, ALIGN" in section and "NAVIGATE" in section


def test_a_restart_is_seen_where_it_happened(subset: Path) -> None:
    r = next(r for r in results(subset)["results"] if r["id"] == "fault-restart")
    assert "near sample 500)" in r["summary"]["aborted"], r["summary"]["aborted"]
