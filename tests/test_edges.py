"""The edges a real unit, a real toolchain and an operator touch: stale frames, traces that other tools read,
replays of damaged or cut traces, the recording's event times."""

from __future__ import annotations

import json
import re
from collections.abc import Callable
from datetime import datetime
from pathlib import Path
from typing import Any

import can
import numpy as np
import pytest

from bench.apps import replay as replay_mod
from bench.apps import session
from bench.contract import dbc
from bench.errors import UnitError
from bench.judge.monitor import Monitor
from bench.judge.summary import RunSummary
from bench.loop.link import CanLink
from bench.loop.runner import Runner
from bench.paths import SCENARIOS
from bench.stimulus import emulator
from bench.unit.core import Core
from bench.unit.direct import DirectBus
from conftest import execute, load_scenario

CONFIG_ID = dbc.load().get_message_by_name("HC_CONFIG").frame_id


def old_frames(scn_algorithm: str) -> list[can.Message]:
    """What a unit set up for ``scn_algorithm`` said on the bus a while ago: a heartbeat and config reports."""
    scn = load_scenario("section4", duration_s=1.0).with_unit(algorithm=scn_algorithm)
    core = Core(0)
    assert core.configure(scn.unit_config)
    frames = core.poll(0) + core.poll(1_000_000)
    return [can.Message(arbitration_id=i, data=d, is_extended_id=False, timestamp=1.0) for i, d in frames]


class ForgetfulUnit(DirectBus):
    """Ignores HC_CONFIG: it stays in its default configuration (second order)."""

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        if msg.arbitration_id != CONFIG_ID:
            super().send(msg, timeout)


def test_a_configuration_report_left_on_the_bus_does_not_satisfy_the_check() -> None:
    bus = ForgetfulUnit()
    scn = load_scenario("section4", duration_s=1.0).with_unit(algorithm="exact")
    bus._queue.extend(old_frames("exact"))  # the unit answered an earlier HC_CONFIG for this scenario
    stim = emulator.stimulus(scn)
    mon = Monitor(stim)
    with pytest.raises(UnitError, match=r"not set up for this scenario: ALGORITHM 1\.0 \(want 2\)"):
        Runner(stim, CanLink(bus, bus.clock), mon, bus.clock).run()
    assert any("set aside unread" in text for _, text in mon.events)
    bus.shutdown()


class MuteUnit(DirectBus):
    """A unit that has stopped: what it said before is on the bus, nothing new comes."""

    def _push(self, frames: list[tuple[int, bytes]], t: float | None = None) -> None:
        pass


def test_a_heartbeat_left_on_the_bus_does_not_satisfy_the_check() -> None:
    bus = MuteUnit()
    bus._queue.extend(old_frames("second_order"))
    stim = emulator.stimulus(load_scenario("section4", duration_s=1.0))
    with pytest.raises(UnitError, match="no HC_HEARTBEAT"):
        Runner(stim, CanLink(bus, bus.clock), Monitor(stim), bus.clock).run()
    bus.shutdown()


def run_with_trace(tmp_path: Path, duration_s: float = 5.0) -> tuple[Path, dict[str, Any]]:
    scn = load_scenario("section4", duration_s=duration_s)
    stem = tmp_path / "run"
    manifest = replay_mod.manifest_for(str(SCENARIOS / "section4.toml"), None, duration_s, scn)
    opts = session.Options(stem=stem, channel="in-process", rrd=True)
    live = execute(scn, DirectBus(), opts, manifest=manifest)
    assert live.verdict == "pass", live.failures
    return stem, json.loads(stem.with_suffix(".json").read_text())


def test_trace_is_on_one_channel_in_three_formats_that_read_back_equal(tmp_path: Path) -> None:
    stem, _ = run_with_trace(tmp_path)
    log = list(can.LogReader(str(stem.with_suffix(".log"))))
    asc = list(can.LogReader(str(stem.with_suffix(".asc"))))
    blf = list(can.LogReader(str(stem.with_suffix(".blf"))))
    assert {m.channel for m in log} == {"inproc"}
    assert {m.is_rx for m in log} == {True, False}
    assert len(log) == len(asc) == len(blf) > 1000
    t0 = log[0].timestamp  # ASC times are relative to the measurement's start
    for a, b, c in zip(log, asc, blf, strict=True):
        assert a.arbitration_id == b.arbitration_id == c.arbitration_id
        assert bytes(a.data) == bytes(b.data) == bytes(c.data)
        assert a.is_rx == b.is_rx == c.is_rx
        assert abs((a.timestamp - t0) - b.timestamp) < 1e-5 and abs(a.timestamp - c.timestamp) < 1e-5


def test_asc_header_gives_the_start_to_the_millisecond(tmp_path: Path) -> None:
    stem, _ = run_with_trace(tmp_path, 1.0)
    text = stem.with_suffix(".asc").read_text()
    m = re.search(r"^Begin Triggerblock (.+)$", text, re.M)
    assert m is not None
    start = datetime.strptime(m.group(1).strip(), "%a %b %d %H:%M:%S.%f %Y").timestamp()
    first = next(iter(can.LogReader(str(stem.with_suffix(".log"))))).timestamp
    assert abs(start - first) < 0.0015  # python-can 4.6 alone can be off by up to 0.9 s here


def test_asc_header_milliseconds_are_zero_padded(tmp_path: Path) -> None:
    from bench.output.trace import ASCWriter

    w = ASCWriter(str(tmp_path / "x.asc"))
    assert w._format_header_datetime(datetime(2026, 12, 15, 12, 0, 0, 73_000)) == "Tue Dec 15 12:00:00.073 2026"
    w.stop()


def replay_of(tmp_path: Path, stem: Path, edit: Callable[[list[str]], list[str]]) -> RunSummary:
    lines = stem.with_suffix(".log").read_text().splitlines(keepends=True)
    out = tmp_path / "edited"
    out.mkdir(exist_ok=True)
    trace = out / "run.log"
    trace.write_text("".join(edit(lines)))
    trace.with_suffix(".manifest.json").write_text(stem.with_suffix(".manifest.json").read_text())
    return replay_mod.replay(trace)


def test_replay_of_a_cut_trace_fails_and_says_so(tmp_path: Path) -> None:
    stem, _ = run_with_trace(tmp_path)
    s = replay_of(tmp_path, stem, lambda lines: lines[: len(lines) // 5])  # a SIGKILLed run's trace
    assert s.verdict == "error"  # the evidence is damaged: nothing is said about the unit
    assert s.errors[0].startswith("the trace is incomplete: it holds ")


def test_replay_counts_a_damaged_line_and_keeps_the_samples_aligned(tmp_path: Path) -> None:
    stem, live = run_with_trace(tmp_path)

    def damage(lines: list[str]) -> list[str]:
        k = len(lines) // 2
        return [*lines[:k], "(garbage line) \x00\x01 not a frame\n", *lines[k:]]

    s = replay_of(tmp_path, stem, damage)
    assert s.verdict == "error" and "could not be read" in s.errors[0]
    assert s.max_abs_heading_error_deg == pytest.approx(live["max_abs_heading_error_deg"], rel=1e-9)
    assert s.replies == live["replies"]


def test_replay_pairs_samples_sent_out_of_order(tmp_path: Path) -> None:
    stem, live = run_with_trace(tmp_path)

    def swap_two_samples(lines: list[str]) -> list[str]:
        idx = [i for i, line in enumerate(lines) if " 100#" in line and line.rstrip().endswith("T")]
        i, j = idx[300], idx[301]
        out = list(lines)
        out[i], out[j] = lines[j], lines[i]
        return out

    s = replay_of(tmp_path, stem, swap_two_samples)
    # the later sample seen first: the earlier one then counts as stale, as the unit would have it
    assert s.max_abs_heading_error_deg == pytest.approx(live["max_abs_heading_error_deg"], rel=1e-9)
    assert s.frames_sent == live["frames_sent"] - 1


def test_recording_events_are_at_their_own_times(tmp_path: Path) -> None:
    from rerun.chunk import RrdReader

    stem, _ = run_with_trace(tmp_path)
    times: list[float] = []
    for chunk in RrdReader(str(stem.with_suffix(".rrd"))).stream():
        if str(chunk.entity_path) != "/events":
            continue
        batch = chunk.to_record_batch()
        if "sim_time" in batch.schema.names:
            times += [
                t.total_seconds() if hasattr(t, "total_seconds") else t / 1e9 for t in batch["sim_time"].to_pylist()
            ]
    assert times and min(times) < 1.0  # the procedure's first events come at the start, not at a batch's end


@pytest.mark.parametrize(
    "kind", ["drop", "duplicate", "reorder", "corrupt", "corrupt_valid_crc", "truncate", "unknown_id"]
)
def test_replay_of_a_run_with_faults_gives_its_summary(tmp_path: Path, kind: str) -> None:
    from bench.model.faults import FaultEvent, FaultPlan

    scn = load_scenario("section4", duration_s=5.0)
    plan = FaultPlan(events=(FaultEvent(kind, 4.0, 3),))
    stem = tmp_path / "run"
    manifest = replay_mod.manifest_for(str(SCENARIOS / "section4.toml"), None, 5.0, scn, plan)
    live = execute(
        scn, DirectBus(), session.Options(stem=stem, rrd=False, channel="test"), manifest=manifest, faults=plan
    )
    assert live.verdict == "pass", live.failures
    again = replay_mod.replay(stem.with_suffix(".log"))
    assert again.verdict == "pass", again.failures  # the unit's counters show what the plan caused
    assert again.differences(json.loads(stem.with_suffix(".json").read_text())) == []


def test_mf4_keeps_every_kind_of_frame_in_order(tmp_path: Path) -> None:
    """The MF4 trace's classic group (8 bytes wide) and python-can's own (CAN FD's 64, error and remote
    frames): python-can's reader gives back each frame as written, in time order, whatever its kind."""
    from bench.output.trace import MF4Writer
    from bench.paths import DBC_PATH

    t0 = 1.8e9
    kinds = [
        can.Message(
            timestamp=t0 + 0.001, arbitration_id=0x100, is_extended_id=False, data=bytes(range(8)), is_rx=False
        ),
        can.Message(timestamp=t0 + 0.002, arbitration_id=0x101, is_extended_id=False, data=b"\x01\x02\x03"),
        can.Message(timestamp=t0 + 0.003, arbitration_id=0x1ABCDE, is_extended_id=True, data=b"\xff" * 8),
        can.Message(timestamp=t0 + 0.004, arbitration_id=0x102, is_extended_id=False, is_remote_frame=True, dlc=4),
        can.Message(timestamp=t0 + 0.005, is_error_frame=True, arbitration_id=0x4, is_extended_id=False, data=bytes(8)),
        can.Message(
            timestamp=t0 + 0.006, arbitration_id=0x103, is_extended_id=False, is_fd=True, data=bytes(range(12))
        ),
        can.Message(timestamp=t0 + 0.007, arbitration_id=0x104, is_extended_id=False, data=b""),
    ]
    w = MF4Writer(str(tmp_path / "t.mf4"), database=DBC_PATH, compression_level=1)
    w.write_block(
        np.array([t0]), np.array([0x200], dtype=np.uint32), np.array([True]), np.arange(8, dtype=np.uint8)[None], 0
    )
    for m in kinds:
        w.on_message_received(m)
    w.stop()
    back = list(can.MF4Reader(str(tmp_path / "t.mf4")))

    def key(m: can.Message) -> tuple[Any, ...]:
        data = b"" if m.is_remote_frame else bytes(m.data)
        return (
            round(m.timestamp, 6),
            m.arbitration_id,
            m.is_extended_id,
            m.is_remote_frame,
            m.is_error_frame,
            m.is_fd,
            data,
        )

    want = [can.Message(timestamp=t0, arbitration_id=0x200, is_extended_id=False, data=bytes(range(8))), *kinds]
    assert [key(m) for m in back] == [key(m) for m in want]
    assert [m.is_rx for m in back[:2]] == [True, False]


def test_a_traced_run_writes_an_mf4_that_asammdf_decodes_with_the_dbc(tmp_path: Path) -> None:
    """STEM.mf4 beside the BLF: the same frames (python-can and asammdf read it), the DBC attached, and
    asammdf's bus-logging decode of it gives each INTEG_COUNTS signal for every sample sent."""
    from asammdf import MDF

    from bench.paths import DBC_PATH

    stem, live = run_with_trace(tmp_path)
    blf = list(can.BLFReader(str(stem.with_suffix(".blf"))))
    mf4 = list(can.MF4Reader(str(stem.with_suffix(".mf4"))))
    assert len(mf4) == len(blf) > 1000
    assert [(m.arbitration_id, bytes(m.data)) for m in mf4] == [(m.arbitration_id, bytes(m.data)) for m in blf]
    mdf = MDF(str(stem.with_suffix(".mf4")))
    assert [a.file_name for a in mdf.attachments] == ["heading.dbc"]
    assert "timestamps: received frames the simulated clock" in mdf.header.comment  # the source, in the header
    assert "timestamps: received frames" in stem.with_suffix(".asc").read_text().splitlines()[6]
    assert live["bus"]["timestamps"]["rx"].startswith("the simulated clock")
    decoded = mdf.extract_bus_logging({"CAN": [(str(DBC_PATH), 0)]})
    seq = decoded.get("SEQUENCE").samples
    counts_id = dbc.load().get_message_by_name("INTEG_COUNTS").frame_id
    sent = [m for m in blf if m.arbitration_id == counts_id and not m.is_rx]
    assert len(seq) == len(sent) == live["frames_sent"]
    assert [int(s) for s in seq[:300]] == [k % 256 for k in range(300)]


@pytest.mark.parametrize(
    "k",
    [[3, 4, 7, 9], [5], [], [3, 3, 4], [4, 2, 4, 2, 9], [-1, -1, 0, 1, 1, 5], [1, 2, 3, 2], [9, 8, 7]],
)
def test_the_first_reply_to_each_sample_is_the_first_occurrence_of_its_number(k: list[int]) -> None:
    """The monitor's first-of-each (rising echoes, as they nearly always come, and any other order)."""
    from bench.judge.monitor import _first_of_each

    ks = np.array(k, dtype=np.int64)
    want = [v not in k[:i] for i, v in enumerate(k)]
    assert _first_of_each(ks).tolist() == want
