"""The whole loop in-process: emulator -> DBC frames -> python-can virtual bus -> C core -> monitor -> Rerun."""

from __future__ import annotations

import json
import zipfile
from pathlib import Path
from typing import Any

import can
import numpy as np
import pytest
from rerun.chunk import RrdReader

from bench import cli
from bench.contract.names import MODE
from bench.errors import UnitError
from bench.judge.monitor import Monitor
from bench.judge.summarize import latency_ms, service_ms, summarize
from bench.judge.verdict import EXIT_CODES, Outcome
from bench.loop.clock import Clock, SimClock, WallClock
from bench.loop.link import CanLink
from bench.loop.runner import Runner
from bench.output import viz
from bench.stimulus import emulator
from bench.unit.direct import DirectBus, VirtualUnit
from conftest import SCENARIOS, SilentBus, bad_frames, load_scenario


def run(bus: can.BusABC, clock: Clock, scn_name: str, duration_s: float, **kw: object) -> tuple[Monitor, Runner]:
    stim = emulator.stimulus(load_scenario(scn_name, duration_s=duration_s))
    mon = Monitor(stim)
    runner = Runner(stim, CanLink(bus, clock), mon, clock, **kw)  # type: ignore[arg-type]
    runner.run()
    return mon, runner


def test_section4_through_the_loop_over_python_can(unit_bus: tuple[can.BusABC, VirtualUnit]) -> None:
    bus, _ = unit_bus
    mon, _ = run(bus, WallClock(), "section4", 20.0)
    s = summarize(mon)
    assert s.verdict == "pass", s.failures
    assert s.replies == s.frames_sent == 2201
    assert s.max_abs_heading_error_deg <= 0.1
    assert s.max_tilt_error_deg <= 0.1
    assert s.unit_counters["samples_accepted"] == 2201
    assert abs(s.det_minus_one) < 1e-6
    assert mon.unit.mode == MODE.IDLE  # left in IDLE


def test_in_process_run_takes_the_unit_time_of_its_samples(direct: DirectBus) -> None:
    bus = direct
    mon, runner = run(bus, bus.clock, "section4", 20.0)
    s = summarize(mon)
    assert s.verdict == "pass", s.failures
    assert s.replies == 2201
    # a fresh heartbeat (the boot burst on the bus before the run is set aside: 0.5 s), 2201 samples of
    # 10 ms, then the final command: the unit's heartbeats (every 500 ms) say so
    assert 22.5 <= bus.clock.now() < 22.6
    assert mon.unit.uptime_ms == pytest.approx(22500.0, abs=500.0)
    assert runner.stats.wall_s != pytest.approx(bus.clock.now(), abs=0.5)  # the host's time, not the simulation's


def test_bad_frames_are_counted_by_the_unit_and_the_run_goes_on(direct: DirectBus) -> None:
    bus = direct
    bad_crc, short, unknown = bad_frames(3)
    extra = {300: [bad_crc], 400: [short, short], 500: [unknown]}
    mon, _ = run(bus, bus.clock, "section4", 8.0, extra_frames=extra)
    injected = {"rejected_checksum": 1, "rejected_length": 2, "unknown_id": 1}
    s = summarize(mon, injected=injected)
    assert s.unit_counters["rejected_checksum"] == 1
    assert s.unit_counters["rejected_length"] == 2
    assert s.unit_counters["unknown_id"] == 1
    assert s.missing_replies == 0
    assert s.verdict == "pass", s.failures
    assert summarize(mon).verdict == "fail"  # the same counters, not caused by the bench: the unit is blamed


def test_silent_unit_is_reported() -> None:
    clock = SimClock()
    stim = emulator.stimulus(load_scenario("section4", duration_s=1.0))
    bus = SilentBus(clock)
    with pytest.raises(UnitError, match="no HC_HEARTBEAT"):
        Runner(stim, CanLink(bus, clock), Monitor(stim), clock).run()
    bus.shutdown()
    assert clock.now() == pytest.approx(3.0)  # the heartbeat timeout, on the simulated clock


def test_realtime_pacing_sends_on_absolute_deadlines(direct: DirectBus) -> None:
    bus = direct
    mon, runner = run(bus, bus.clock, "section4", 2.0, pacing="realtime")
    assert summarize(mon).verdict == "pass"
    iv = np.array(runner.stats.send_interval_s)
    assert np.abs(iv - 0.01).max() < 1e-9 and runner.stats.late_sends == 0


def test_realtime_pacing_holds_the_period_on_the_wall_clock(unit_bus: tuple[can.BusABC, VirtualUnit]) -> None:
    bus, _ = unit_bus
    mon, runner = run(bus, WallClock(), "section4", 2.0, pacing="realtime")
    assert summarize(mon).verdict == "pass", summarize(mon).failures
    iv = np.array(runner.stats.send_interval_s)
    assert abs(float(np.median(iv)) - 0.01) < 1e-3  # sends on the period (the load of the host aside)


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
    # the plots are decimated to 10 points a second (peaks kept); every sample is in STEM.npz
    points = sum(c.num_rows for c in RrdReader(str(rrd)).stream() if str(c.entity_path) == "/heading_error")
    assert 0 < points <= 75  # 7 s: 70, and the last sample of a batch may stand alone
    samples = np.load(rrd.with_suffix(".npz"))
    assert len(samples["heading_error_deg"]) == 701 and len(samples["mode"]) == 701
    worst = float(np.nanmax(np.abs(samples["heading_error_deg"][201:])))
    assert worst == pytest.approx(summary["max_abs_heading_error_deg"])
    _ = viz  # entity names are owned by bench.output.viz


def test_samples_written_a_chunk_at_a_time_are_the_series_whole(tmp_path: Path) -> None:
    """STEM.npz's columns given as Parts (a chunk at a time) load as the arrays whole, those deflate would not
    shrink stored; a series whose parts come short of its length is refused, naming the file and column."""
    from bench.output import report

    rng = np.random.default_rng(3)
    series = rng.normal(size=1000)
    series[rng.integers(0, 1000, 50)] = np.nan
    report.write_samples(
        tmp_path / "s.npz",
        {
            "mode": lambda: np.arange(1000, dtype=np.int16),
            "whole": lambda: series,
            "parts": lambda: report.Parts(1000, (series[i : i + 64] for i in range(0, 1000, 64))),
        },
    )
    got = np.load(tmp_path / "s.npz")
    assert got["mode"].dtype == np.int16 and np.array_equal(got["mode"], np.arange(1000))
    assert got["parts"].dtype == np.float64 and np.array_equal(got["parts"], series, equal_nan=True)
    assert np.array_equal(got["whole"], got["parts"], equal_nan=True)
    kinds = {i.filename: i.compress_type for i in zipfile.ZipFile(tmp_path / "s.npz").infolist()}
    # noise's mantissas do not deflate: stored; a counting column does
    assert kinds == {"mode.npy": zipfile.ZIP_DEFLATED, "whole.npy": zipfile.ZIP_STORED, "parts.npy": zipfile.ZIP_STORED}
    with pytest.raises(ValueError, match=r"short\.npz: column x: 999 values, not 1000"):
        report.write_samples(tmp_path / "short.npz", {"x": lambda: report.Parts(1000, iter([series[:999]]))})


def test_cli_rejects_bad_scenario_before_sending(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text('name = "x"\n[mission]\nduration_s = -1\n')
    assert cli.main(["run", str(bad), "--in-process", "--no-rrd"]) == 2
    err = capsys.readouterr().err
    assert f"error: {bad}: mission.duration_s: expected a positive number" in err


class StubbornUnit(DirectBus):
    """Answers every HC_CONFIG, but keeps its own algorithm (second order)."""

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        if msg.arbitration_id == CanLink(None).message("HC_CONFIG").frame_id:
            data = bytearray(msg.data)
            data[5] = (data[5] & 0x0F) | (MODE.ALIGN << 4)  # ALGORITHM (bits 44..47) = 1, second order
            msg = CanLink(None).frame("HC_CONFIG", **{**_signals(bytes(data)), "CRC": 0})
        super().send(msg, timeout)


def _signals(data: bytes) -> dict[str, float]:
    return {
        k: v for k, v in CanLink(None).message("HC_CONFIG").decode(data, decode_choices=False).items() if k != "CRC"
    }


def test_unit_not_set_up_for_the_scenario_is_refused() -> None:
    bus = StubbornUnit()
    scn = load_scenario("section4", duration_s=1.0).with_unit(algorithm="exact")
    stim = emulator.stimulus(scn)
    link = CanLink(bus, bus.clock)
    with pytest.raises(UnitError, match=r"not set up for this scenario: ALGORITHM 1\.0 \(want 2\)"):
        Runner(stim, link, Monitor(stim), bus.clock).run()
    assert link.sent["INTEG_COUNTS"] == 0  # refused before any sample was sent


def test_a_run_asked_to_stop_stops_as_when_interrupted_its_files_whole(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """SIGTERM (a CI job cancelled, ``timeout``) mid-run: the summary says so and every trace reads back whole,
    as with Ctrl-C (before, the process died with its BLF unfinished and a campaign's Dask workers running on).
    The signal comes from the run itself, at its 20th block: no waiting on the host's clock."""
    import os
    import signal

    blocks = [0]
    handle = Monitor.handle_block

    def handle_block(self: Monitor, frames: Any, decoded: Any) -> None:
        handle(self, frames, decoded)
        blocks[0] += 1
        if blocks[0] == 20:
            os.kill(os.getpid(), signal.SIGTERM)

    monkeypatch.setattr(Monitor, "handle_block", handle_block)
    before = signal.getsignal(signal.SIGTERM)
    stem = tmp_path / "run"
    args = ["run", str(SCENARIOS / "section4.toml"), "--in-process", "--duration-s", "600", "--trace", "--no-rrd"]
    rc = cli.main([*args, "--stem", str(stem)])
    assert signal.getsignal(signal.SIGTERM) == before  # the command's handler is its own
    s = json.loads(stem.with_suffix(".json").read_text())
    assert s["aborted"] == "interrupted by the operator" and 0 < s["frames_sent"] < s["samples"]
    assert s["verdict"] == "inconclusive" and rc == EXIT_CODES[Outcome.INCONCLUSIVE]  # as a run stopped by Ctrl-C
    blf = sum(1 for _ in can.BLFReader(str(stem.with_suffix(".blf"))))
    log = sum(1 for _ in can.LogReader(str(stem.with_suffix(".log"))))
    assert blf == log > s["frames_sent"]


@pytest.mark.parametrize("chunk", [1, 7, 64, 1 << 16])
def test_latency_and_service_made_a_chunk_at_a_time_are_the_whole_array_s_numbers(chunk: int) -> None:
    """The 3-hour run's latency and service series are made a chunk at a time (not three full-length copies):
    the same numbers, bit for bit, as the whole arrays' arithmetic, with gaps and chunks without a reply."""
    stim = emulator.stimulus(load_scenario("section4", duration_s=2.0), increments=False)
    mon = Monitor(stim)
    rng = np.random.default_rng(7)
    n1 = stim.n + 1
    mon.sent_wall_s[:] = 1000.0 + np.arange(n1) * 0.01 + rng.uniform(0.0, 2e-3, n1)
    mon.reply_wall_s[:] = mon.sent_wall_s + rng.uniform(1e-4, 3e-2, n1)
    timed = rng.random(n1) < 0.9
    timed[20:200] = False  # whole chunks of the smaller sizes without a reply
    k = np.flatnonzero(timed)
    whole_latency = (mon.reply_wall_s[timed] - mon.sent_wall_s[timed]) * 1e3
    free_from = np.maximum(mon.sent_wall_s[k[1:]], mon.reply_wall_s[k[:-1]])
    whole_service = (mon.reply_wall_s[k[1:]] - free_from) * 1e3
    assert np.array_equal(latency_ms(mon, timed, chunk), whole_latency)
    assert np.array_equal(service_ms(mon, timed, chunk), whole_service)
    assert service_ms(mon, np.zeros(n1, dtype=bool), chunk).shape == (0,)
