"""The exchanges of the one sample path (bench.loop.exchange): the in-process core's blocks and python-can
frame by frame give the same trace, byte for byte, the same pairing of replies, the same verdict; a
block of one frame is taken as a frame in a large block is."""

from __future__ import annotations

import itertools
from pathlib import Path

import can
import numpy as np
import pytest

from bench.apps import session
from bench.errors import UnitError
from bench.judge.monitor import Monitor
from bench.loop.exchange import FRAME_DTYPE, NO_SAMPLE, Block, Flow, as_message
from bench.loop.link import CanLink
from bench.loop.pacing import BLOCK_SAMPLES
from bench.loop.runner import Runner
from bench.output.trace import BLFWriter, Trace
from bench.stimulus import emulator
from bench.unit import direct
from conftest import load_scenario


def _run(tmp_path: Path, name: str, blocks: bool) -> dict[str, object]:
    scn = load_scenario("section4", duration_s=30.0)
    bus = direct.DirectBus()
    bus.clock.epoch_s = 1.75e9
    opts = session.Options(stem=tmp_path / name, blocks=blocks, channel="in-process", rrd=False)
    return session.execute(scn, bus, opts, clock=bus.clock, restart_unit=bus.restart).to_dict()


@pytest.mark.parametrize("threaded", [False, True])
def test_blocks_give_the_frame_by_frame_run_byte_for_byte(
    tmp_path: Path, threaded: bool, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The in-process core's exchange, in the bench's thread and (as a real bus's) in a thread of its own."""
    frames = _run(tmp_path, "frames", blocks=False)
    if threaded:
        monkeypatch.setattr(session, "exchange_for", lambda bus: (bus, True))
    blocks = _run(tmp_path, "blocks", blocks=True)
    assert (frames["sample_path"], blocks["sample_path"]) == ("FrameExchange", "DirectBus")
    assert frames["verdict"] == "pass" and frames["replies"] == 3201
    skip = {"files", "wall_s", "throughput_samples_s", "phase_samples_s", "sample_path"}
    assert {k: v for k, v in blocks.items() if k not in skip} == {k: v for k, v in frames.items() if k not in skip}
    for suffix in (".log", ".blf"):
        assert (tmp_path / f"blocks{suffix}").read_bytes() == (tmp_path / f"frames{suffix}").read_bytes(), suffix
    a = (tmp_path / "frames.asc").read_text().splitlines()
    b = (tmp_path / "blocks.asc").read_text().splitlines()
    assert a[0].startswith("date ") and a[1:] == b[1:]  # the first line is the file's creation date


def _records(rng: np.random.Generator, n: int, t0: float) -> np.ndarray:
    rec = np.zeros(n, dtype=FRAME_DTYPE)
    steps = rng.choice([0.0, 1e-6, 3.3e-4, 0.01, 7.0], size=n, p=[0.2, 0.2, 0.3, 0.29, 0.01])
    rec["t_s"] = np.round(t0 + np.cumsum(steps), 6)
    rec["can_id"] = rng.choice([0x100, 0x200, 0x201, 0x300, 0x7FF, 0x001], size=n)
    rec["rx"] = rng.integers(0, 2, n)
    rec["dlc"] = 8
    rec["data"] = rng.integers(0, 256, (n, 8))
    rec["k"] = NO_SAMPLE
    return rec


@pytest.mark.parametrize("t0", [1.75e9, 3.0])
def test_bulk_trace_writes_what_python_can_writes(tmp_path: Path, t0: float) -> None:
    """Blocks crossing 10 s and 100 s (the ASC time's width), tx and rx, ids of 1 to 3 hex digits."""
    rng = np.random.default_rng(5)
    rec = _records(rng, 2538, t0)
    blocks = [rec[a:b] for a, b in itertools.pairwise([0, 1, 38, 538, 2538])]
    bulk, single = Trace(tmp_path / "bulk", "vcan0"), Trace(tmp_path / "single", "vcan0")
    for b in blocks:
        bulk.write_block(b)
        for row in b:
            single.on_message_received(as_message(row, "vcan0"))
    bulk.stop()
    single.stop()
    assert bulk.frames == single.frames == sum(len(b) for b in blocks)
    for suffix in (".log", ".blf"):
        assert (tmp_path / f"bulk{suffix}").read_bytes() == (tmp_path / f"single{suffix}").read_bytes(), suffix
    asc = [(tmp_path / f"{name}.asc").read_text().splitlines()[1:] for name in ("bulk", "single")]
    assert asc[0] == asc[1]
    replayed = list(can.LogReader(str(tmp_path / "bulk.log")))
    assert len(replayed) == bulk.frames
    # MF4: the same frames either way, as python-can reads them back (the files' headers carry their dates)
    m4 = [list(can.MF4Reader(str(tmp_path / f"{name}.mf4"))) for name in ("bulk", "single")]
    assert len(m4[0]) == len(m4[1]) == bulk.frames
    for a, b in zip(*m4, strict=True):
        assert (a.arbitration_id, bytes(a.data), a.is_rx) == (b.arbitration_id, bytes(b.data), b.is_rx)
        assert a.timestamp == pytest.approx(b.timestamp, abs=2e-6)


def test_blf_containers_compressed_on_their_thread_are_python_cans_bytes(tmp_path: Path) -> None:
    """Many containers (a small container size), each compressed on the writer's thread: the same file."""
    rng = np.random.default_rng(8)
    msgs = [as_message(row, "vcan0") for row in _records(rng, 3000, 1.75e9)]
    ours = BLFWriter(str(tmp_path / "ours.blf"), compression_level=1, max_container_size=4096)
    theirs = can.BLFWriter(str(tmp_path / "theirs.blf"), compression_level=1, max_container_size=4096)
    for m in msgs:
        ours.on_message_received(m)
        theirs.on_message_received(m)
    ours.stop()
    theirs.stop()
    assert (tmp_path / "ours.blf").read_bytes() == (tmp_path / "theirs.blf").read_bytes()
    assert len(list(can.BLFReader(str(tmp_path / "ours.blf")))) == 3000


def _frame_records(link: CanLink, frames: list[tuple[str, dict[str, float], int, float]]) -> np.ndarray:
    rec = np.zeros(len(frames), dtype=FRAME_DTYPE)
    for i, (name, signals, k, t) in enumerate(frames):
        m = link.frame(name, **signals)
        rec[i]["t_s"], rec[i]["can_id"], rec[i]["dlc"] = t, m.arbitration_id, 8
        rec[i]["data"] = np.frombuffer(bytes(m.data), dtype=np.uint8)
        rec[i]["rx"] = 0 if name == "INTEG_COUNTS" else 1
        rec[i]["k"] = k if name == "INTEG_COUNTS" else NO_SAMPLE
    return rec


def test_monitor_pairs_a_block_as_it_pairs_blocks_of_one() -> None:
    """Replies late, lost, duplicated, out of step and across block boundaries; status frames between."""
    stim = emulator.stimulus(load_scenario("section4", duration_s=5.0))
    rng = np.random.default_rng(9)
    link = CanLink(None)
    frames: list[tuple[str, dict[str, float], int, float]] = []
    pending: list[int] = []
    t = 100.0
    for k in range(stim.n + 1):
        t += 0.001
        counts: dict[str, float] = {"COUNT_X": 1, "COUNT_Y": 2, "COUNT_Z": 3, "SEQUENCE": k % 256}
        frames.append(("INTEG_COUNTS", counts, k, t))
        pending.append(k)
        while pending and rng.random() < 0.7:
            j = pending.pop(0)
            fate = rng.random()
            if fate < 0.05:
                continue  # lost
            echo = (j + 3) % 256 if fate < 0.07 else j % 256  # out of step
            att: dict[str, float] = {"HEADING": float(j % 360), "SEQUENCE_ECHO": echo, "MODE": 2, "ATTITUDE_VALID": 1}
            att |= {"BIAS_APPLIED": 0, "CONFIG_ERROR": 0, "NUMERIC_FAULT": 0, "GAP_BEFORE": j % 2}
            att["ATTITUDE_COUNTER"] = j % 256
            for _ in range(2 if fate > 0.97 else 1):  # duplicated
                frames.append(("ATTITUDE", att, -1, t))
                if rng.random() < 0.95:
                    tilt: dict[str, float] = {"PITCH": 0.001 * (j % 50), "ROLL": -0.002 * (j % 40)}
                    tilt["SEQUENCE_ECHO_LOW"] = j % 128
                    frames.append(("ATTITUDE_TILT", tilt, -1, t))
        if k % 37 == 0:
            hb: dict[str, float] = {"UPTIME": k * 10, "MODE": 2, "RESTARTED": 0, "SATURATED": 0, "PROTOCOL_VERSION": 1}
            frames.append(("HC_HEARTBEAT", hb | {"HEARTBEAT_COUNTER": k % 256}, -1, t))
    rec = _frame_records(link, frames)
    one, bulk = Monitor(stim), Monitor(stim)
    link_one, link_bulk = CanLink(None), CanLink(None)
    for i in range(len(rec)):
        row = rec[i : i + 1].copy()  # a block of one, as the procedure's frames go
        one.handle_block(row, link_one.take(row))
    cuts = sorted(rng.choice(len(rec), 20, replace=False))
    for a, b in itertools.pairwise([0, *cuts, len(rec)]):
        block = rec[a:b].copy()
        bulk.handle_block(block, link_bulk.take(block))
    for field in ("heading_deg", "pitch_deg", "roll_deg", "mode", "flags", "sent_wall_s", "reply_wall_s"):
        np.testing.assert_array_equal(getattr(bulk, field), getattr(one, field), err_msg=field)
    assert (bulk.duplicates, bulk.unpaired, bulk.last_reply, bulk.last_sent) == (
        one.duplicates,
        one.unpaired,
        one.last_reply,
        one.last_sent,
    )
    assert one.duplicates > 0 and one.unpaired >= 0 and bulk.unit.heartbeats == one.unit.heartbeats > 0


class _Stopping:
    """The in-process core's exchange, but the unit goes quiet after the first block of NAVIGATE."""

    def __init__(self, bus: direct.DirectBus) -> None:
        self.bus, self.blocks = bus, 0

    def lockstep(self, k0: int, payloads: np.ndarray, due_s: float, period_s: float, flow: Flow) -> Block:
        self.blocks += 1
        if self.blocks <= 2:  # ALIGN, and NAVIGATE's first block
            return self.bus.lockstep(k0, payloads, due_s, period_s, flow)
        return Block(np.zeros(0, dtype=FRAME_DTYPE), sent=20, missing=20, stopped=True)

    def realtime(self, k0: int, payloads: np.ndarray, t0_s: float, period_s: float) -> Block:
        raise AssertionError("not used")


@pytest.mark.parametrize("threaded", [False, True])
def test_a_unit_that_stops_replying_stops_the_block_path(threaded: bool) -> None:
    stim = emulator.stimulus(load_scenario("section4", duration_s=60.0))
    bus = direct.DirectBus()
    mon = Monitor(stim)
    ex = _Stopping(bus)
    runner = Runner(stim, CanLink(bus, bus.clock), mon, bus.clock, exchange=ex, threaded_exchange=threaded)
    with pytest.raises(UnitError, match=r"the unit stopped replying: no reply to samples \d+\.\.\d+"):
        runner.run()
    assert ex.blocks == 3  # and the worker sent no block after the one that stopped
    assert mon.last_reply == 200 + BLOCK_SAMPLES
