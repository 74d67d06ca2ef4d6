"""The verdict is about the unit: conditions the bench or its link makes are never blamed on it.

Each test puts the real C core behind a bus that does what a slow host, a slow link or a stalled bench
does, on a simulated clock, and checks the outcome (bench.judge.verdict) and what it says.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import can
import numpy as np
import numpy.typing as npt
import pytest

from bench import cli
from bench.apps import session
from bench.contract import dbc
from bench.judge.summary import RunSummary
from bench.judge.verdict import EXIT_CODES, Outcome
from bench.loop.exchange import Block, Flow
from bench.model import faults, scenario
from bench.unit.direct import ANY_FLOW, DirectBus
from conftest import SCENARIOS, load_scenario

DB = dbc.load()
COUNTS = DB.get_message_by_name("INTEG_COUNTS")
COMMAND = DB.get_message_by_name("HC_COMMAND")


def execute(scn: scenario.Scenario, bus: DirectBus, pacing: str = "lockstep", **kw: Any) -> RunSummary:
    opts = session.Options(stem=None, pacing=pacing)
    return session.execute(scn, bus, opts, clock=bus.clock, restart_unit=bus.restart, **kw)


class QueuedLink(DirectBus):
    """Every reply comes 140 ms after its sample went: a link at 115 samples/s with 16 in flight (the frames
    of a block in the order of their times, as a bus would carry them)."""

    def lockstep(
        self, k0: int, payloads: npt.NDArray[np.uint8], due_s: float, period_s: float, flow: Flow = ANY_FLOW
    ) -> Block:
        block = super().lockstep(k0, payloads, due_s, period_s, flow)
        rx = block.frames["rx"] == 1
        block.frames["t_s"][rx] += 0.14
        block.frames[:] = block.frames[np.argsort(block.frames["t_s"], kind="stable")]
        return block


def test_the_benchs_window_is_not_judged_as_the_units_latency() -> None:
    scn = load_scenario("section4", duration_s=5.0)
    lockstep = execute(scn, QueuedLink())
    assert lockstep.latency_ms["p99"] == pytest.approx(140.0, abs=1.0)
    assert lockstep.verdict == "pass", lockstep.failures
    (lat,) = (m for m in lockstep.measurements if m["name"] == "max_latency_ms")
    assert lat["outcome"] == "not judged" and "service time" in lat["note"]
    # in real time the same 140 ms are the unit's: judged, and over the 100 ms limit
    realtime = execute(scn, QueuedLink(), pacing="realtime")
    assert realtime.verdict == "fail"
    assert any(f.startswith("max_latency_ms 140") for f in realtime.failures), realtime.failures


class LateQueuedLink(QueuedLink):
    """As QueuedLink, and the bench sends a tenth of its real-time samples late (a busy host)."""

    def realtime(self, k0: int, payloads: npt.NDArray[np.uint8], t0_s: float, period_s: float) -> Block:
        block = super().realtime(k0, payloads, t0_s, period_s)
        return dataclasses.replace(block, late=block.sent // 10)


def test_a_timing_limit_missed_while_the_bench_sent_late_is_inconclusive() -> None:
    s = execute(load_scenario("section4", duration_s=5.0), LateQueuedLink(), pacing="realtime")
    assert s.late_sends > 0.05 * s.frames_sent
    assert s.verdict == "inconclusive" and not s.failures, s.failures
    assert s.inconclusive[0].startswith("max_latency_ms 140") and "did not hold the pacing" in s.inconclusive[0]
    (lat,) = (m for m in s.measurements if m["name"] == "max_latency_ms")
    assert lat["outcome"] == "inconclusive"


class StallingBench(DirectBus):
    """The bench stalls 2.5 s (250 sample periods) before a command of ``mode`` or before sample
    ``sample`` (its sequence number, the first time), as a busy host or a slow link makes it."""

    def __init__(self, *, mode: int | None = None, seq: int | None = None) -> None:
        super().__init__()
        self.mode, self.seq = mode, seq

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        if msg.arbitration_id == COMMAND.frame_id and dbc.decode(COMMAND, bytes(msg.data))["MODE_REQUEST"] == self.mode:
            self.clock.sleep(2.5)
            self.mode = None
        if msg.arbitration_id == COUNTS.frame_id and dbc.decode(COUNTS, bytes(msg.data))["SEQUENCE"] == self.seq:
            self.clock.sleep(2.5)
            self.seq = None
        super().send(msg, timeout)


@pytest.mark.parametrize("pacing", ["lockstep", "realtime"])
def test_a_pause_between_procedure_steps_fakes_no_lost_samples(pacing: str) -> None:
    s = execute(load_scenario("section4", duration_s=5.0), StallingBench(mode=2), pacing=pacing)  # NAVIGATE
    assert s.unit_counters["samples_lost"] == 0
    assert s.verdict == "pass", s.failures


def test_a_stall_in_lockstep_fakes_no_lost_samples() -> None:
    s = execute(load_scenario("section4", duration_s=5.0), StallingBench(seq=100))
    assert s.lockstep_stream and s.unit_counters["samples_lost"] == 0
    assert s.verdict == "pass", s.failures


def test_a_stall_of_a_timed_stream_is_the_benchs_not_the_units() -> None:
    s = execute(load_scenario("section4", duration_s=5.0), StallingBench(seq=100), pacing="realtime")
    assert s.unit_counters["samples_lost"] == 256  # the unit read the pause as a wrap, as the contract says
    assert s.bench_stalls and s.bench_stalls[0]["pause_s"] >= 2.5
    assert s.verdict == "inconclusive" and not s.failures, s.failures
    assert any("silence bound" in x and "the bench's, not the unit's" in x for x in s.inconclusive), s.inconclusive
    (lat,) = (m for m in s.measurements if m["name"] == "max_latency_ms")
    assert lat["outcome"] == "pass" and "the pass stands" in lat["note"]  # late sends only lengthen replies


def test_a_second_run_on_one_unit_is_judged_on_its_own_counters() -> None:
    bus = DirectBus()  # one unit, never power-cycled between runs
    scn = load_scenario("section4", duration_s=5.0)
    first = execute(scn, bus, faults=faults.FaultPlan(events=(faults.FaultEvent("drop", 3.0, 5),)))
    assert first.verdict == "pass", first.failures
    assert first.unit_counters["samples_lost"] == 5
    for _ in range(2):
        again = execute(scn, bus)
        assert again.verdict == "pass", again.failures
        assert again.unit_counters["samples_lost"] == 0
        assert again.unit_counters["samples_accepted"] == again.samples
    assert again.unit_counters_total["samples_lost"] == 5  # since power-on, as reported


class DyingLink(DirectBus):
    """The link fails for good while sending sample ``seq`` (its sequence number, after ``skip`` wraps):
    the frame reaches the unit, the send raises, and every later sample's send raises too."""

    def __init__(self, seq: int, skip: int) -> None:
        super().__init__()
        self.seq, self.skip, self.dead = seq, skip, False

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        if msg.arbitration_id == COUNTS.frame_id:
            if self.dead:
                raise can.CanOperationError("Could not write to serial device")
            if dbc.decode(COUNTS, bytes(msg.data))["SEQUENCE"] == self.seq:
                if self.skip == 0:
                    super().send(msg, timeout)
                    self.dead = True
                    raise can.CanOperationError("Could not write to serial device")
                self.skip -= 1
        super().send(msg, timeout)


def test_after_an_abort_no_reply_is_paired_with_a_sample_it_did_not_answer() -> None:
    # sample 2200 + 201 is sent but not recorded; its reply names sequence 2401 % 256, which the 8 bits
    # share with sample 2145: answered long before, under other motion
    s = execute(load_scenario("section4", duration_s=30.0), DyingLink(seq=2401 % 256, skip=2401 // 256))
    assert s.verdict == "error", (s.failures, s.errors)
    assert s.errors[0].startswith("aborted: ") and "the link refused it for 2 s" in s.errors[0]
    assert s.max_abs_heading_error_deg < 0.1
    assert s.unpaired_replies == 1  # the stray reply, counted and kept apart


class StallingLink(DirectBus):
    """python-can's slcan write timeout, once, on sample ``seq``: nothing went out; the next try does."""

    def __init__(self, seq: int) -> None:
        super().__init__()
        self.seq: int | None = seq

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        if msg.arbitration_id == COUNTS.frame_id and dbc.decode(COUNTS, bytes(msg.data))["SEQUENCE"] == self.seq:
            self.seq = None
            raise can.CanOperationError("Could not write to serial device")
        super().send(msg, timeout)


def test_a_link_that_stalls_a_moment_is_waited_out_not_blamed() -> None:
    s = execute(load_scenario("section4", duration_s=5.0), StallingLink(seq=77))
    assert s.link_stalls == 1 and s.aborted is None
    assert s.verdict == "pass", (s.failures, s.errors)


def test_a_measurement_carries_its_limit_margin_and_requirement(tmp_path: Path) -> None:
    text = (SCENARIOS / "section4.toml").read_text()
    path = tmp_path / "req.toml"
    path.write_text(text + '\n[limits.requirements]\nmax_heading_error_deg = "HDL-4.2"\nmissing_replies = "BUS-1"\n')
    scn = scenario.with_duration(scenario.load(path), 5.0)
    scn = dataclasses.replace(scn, limits=dataclasses.replace(scn.limits, max_heading_error_deg=0.01))
    s = execute(scn, DirectBus())
    m = {x["name"]: x for x in s.measurements}
    assert m["max_heading_error_deg"]["requirement"] == "HDL-4.2" and m["missing_replies"]["requirement"] == "BUS-1"
    assert m["max_heading_error_deg"]["outcome"] == "fail"
    assert m["max_heading_error_deg"]["margin"] == pytest.approx(0.01 - s.max_abs_heading_error_deg)
    assert m["max_tilt_error_deg"]["margin"] > 0 and m["max_tilt_error_deg"]["outcome"] == "pass"
    assert any("(requirement HDL-4.2)" in f for f in s.failures)


def test_exit_codes_are_distinct_and_the_cli_returns_them(tmp_path: Path) -> None:
    codes = [EXIT_CODES[o] for o in Outcome]
    assert len(set(codes)) == 4 and 2 not in codes and EXIT_CODES[Outcome.PASS] == 0
    args = ["run", "--in-process", "--duration-s", "3", "--no-rrd", "--stem", str(tmp_path / "r")]
    assert cli.main(args) == 0
    assert cli.main([*args, "--limit", "max_heading_error_deg=0.001"]) == EXIT_CODES[Outcome.FAIL]


class DroppingBench(DirectBus):
    """The bench's own socket drops two replies of a block, and the kernel says so (SO_RXQ_OVFL): 3 frames
    dropped before the samples (a slow start), 2 more during them."""

    def lockstep(
        self, k0: int, payloads: npt.NDArray[np.uint8], due_s: float, period_s: float, flow: Flow = ANY_FLOW
    ) -> Block:
        block = super().lockstep(k0, payloads, due_s, period_s, flow)
        if k0 < 300 <= k0 + payloads.shape[0]:
            rows = np.flatnonzero((block.frames["rx"] == 1) & (block.frames["can_id"] == 0x200))[:2]
            keep = np.ones(block.frames.shape[0], dtype=bool)
            keep[rows] = False
            return dataclasses.replace(block, frames=block.frames[keep], rx_overflow=5, rx_overflow_first=3)
        return dataclasses.replace(block, rx_overflow=3 if k0 < 300 else 5, rx_overflow_first=3 if k0 < 300 else 5)


def test_replies_the_benchs_own_socket_dropped_are_not_the_units() -> None:
    s = execute(load_scenario("section4", duration_s=5.0), DroppingBench())
    assert s.bench_rx_dropped == 2  # counted from the first block: the 3 before are a slow start's
    assert s.missing_replies == 2
    assert s.verdict == "inconclusive" and not s.failures, s.failures
    assert "the bench's own socket dropped 2 frames" in s.inconclusive[0]
