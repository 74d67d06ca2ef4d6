"""The whole loop in-process: emulator -> DBC frames -> python-can virtual bus -> C core -> monitor -> Rerun."""

from __future__ import annotations

import json
from pathlib import Path

import can
import numpy as np
import pytest
from rerun.chunk import RrdReader

from bench import cli, emulator, viz
from bench.errors import UnitError
from bench.monitor import Monitor
from bench.runner import Runner
from bench.transport import CanLink
from bench.virtual_unit import VirtualUnit
from conftest import SCENARIOS, bad_frames, load_scenario


def run(bus: can.BusABC, scn_name: str, duration_s: float, **kw: object) -> tuple[Monitor, Runner]:
    stim = emulator.stimulus(load_scenario(scn_name, duration_s=duration_s))
    link = CanLink(bus)
    mon = Monitor(stim, link)
    runner = Runner(stim, link, mon, **kw)  # type: ignore[arg-type]
    runner.run()
    return mon, runner


def test_section4_through_the_loop(unit_bus: tuple[can.BusABC, VirtualUnit]) -> None:
    bus, _ = unit_bus
    mon, _ = run(bus, "section4", 20.0)
    s = mon.summary()
    assert s["verdict"] == "pass", s["failures"]
    assert s["replies"] == s["frames_sent"] == 2201
    assert s["max_abs_heading_error_deg"] <= 0.1
    assert s["max_tilt_error_deg"] <= 0.1
    assert s["unit_counters"]["samples_accepted"] == 2201
    assert abs(s["det_minus_one"]) < 1e-6
    assert mon.unit.mode == 0  # left in IDLE


def test_bad_frames_are_counted_by_the_unit_and_the_run_goes_on(
    unit_bus: tuple[can.BusABC, VirtualUnit],
) -> None:
    bus, _ = unit_bus
    bad_crc, short, unknown = bad_frames(3)
    extra = {300: [bad_crc], 400: [short, short], 500: [unknown]}
    mon, _ = run(bus, "section4", 8.0, extra_frames=extra)
    injected = {"rejected_checksum": 1, "rejected_length": 2, "unknown_id": 1}
    s = mon.summary(injected)
    assert s["unit_counters"]["rejected_checksum"] == 1
    assert s["unit_counters"]["rejected_length"] == 2
    assert s["unit_counters"]["unknown_id"] == 1
    assert s["missing_replies"] == 0
    assert s["verdict"] == "pass", s["failures"]
    assert mon.summary()["verdict"] == "fail"  # the same counters, not caused by the bench: the unit is blamed


def test_silent_unit_is_reported() -> None:
    bus = can.Bus(interface="virtual", channel="silent-unit-test")
    try:
        stim = emulator.stimulus(load_scenario("section4", duration_s=1.0))
        link = CanLink(bus)
        with pytest.raises(UnitError, match="no HC_HEARTBEAT"):
            Runner(stim, link, Monitor(stim, link)).run()
    finally:
        bus.shutdown()


def test_realtime_pacing_holds_the_period(unit_bus: tuple[can.BusABC, VirtualUnit]) -> None:
    bus, _ = unit_bus
    mon, runner = run(bus, "section4", 2.0, pacing="realtime")
    assert mon.summary()["verdict"] == "pass", mon.summary()["failures"]
    iv = np.array(runner.stats.send_interval_s)
    assert abs(float(np.mean(iv)) - 0.01) < 2e-4  # absolute deadlines: no drift


def test_cli_run_writes_recording_and_summary(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    rrd = tmp_path / "run.rrd"
    code = cli.main(["run", str(SCENARIOS / "section4.toml"), "--in-process", "--duration-s", "5", "--rrd", str(rrd)])
    out = capsys.readouterr().out
    assert code == 0, out
    assert "verdict: PASS" in out and str(rrd) in out
    summary = json.loads(rrd.with_suffix(".json").read_text())
    assert summary["verdict"] == "pass" and summary["frames_sent"] == 701
    paths: dict[str, int] = {}
    for chunk in RrdReader(str(rrd)).stream():
        paths[str(chunk.entity_path)] = paths.get(str(chunk.entity_path), 0) + 1
    for entity in ("/heading/truth", "/heading/unit", "/heading_error", "/tilt_error", "/world/unit/vehicle"):
        assert entity in paths, sorted(paths)
    _ = viz  # entity names are owned by bench.viz


def test_cli_rejects_bad_scenario_before_sending(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text('name = "x"\n[mission]\nduration_s = -1\n')
    assert cli.main(["run", str(bad), "--in-process", "--no-rrd"]) == 1
    err = capsys.readouterr().err
    assert f"error: {bad}: mission.duration_s: expected a positive number" in err


def test_unit_not_set_up_for_the_scenario_is_refused(
    unit_bus: tuple[can.BusABC, VirtualUnit], monkeypatch: pytest.MonkeyPatch
) -> None:
    bus, _ = unit_bus
    stim = emulator.stimulus(load_scenario("section4", duration_s=1.0))
    link = CanLink(bus)
    runner = Runner(stim, link, Monitor(stim, link))
    want = {**runner.expected_config(), "ALGORITHM": 9}  # the unit has no such algorithm
    monkeypatch.setattr(runner, "expected_config", lambda: want)
    with pytest.raises(UnitError, match=r"not set up for this scenario: ALGORITHM 1\.0 \(want 9\)"):
        runner.run()
    assert link.sent["INTEG_COUNTS"] == 0  # refused before any sample was sent
