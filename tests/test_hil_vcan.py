"""HIL on vcan0: the real C process (build/hc_unit) and the bench over SocketCAN.

Needs vcan0: `make test-vcan` brings it up on a host whose kernel has CAN, or
runs this file inside a small VM where it has none (our build machines). If
vcan0 cannot be had these tests fail, saying so; they never skip.
"""

from __future__ import annotations

import json
import math
import os
import re
import signal
import socket
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import can
import numpy as np
import pytest

from bench import cli
from bench.judge.monitor import Monitor
from bench.judge.summarize import summarize
from bench.loop.clock import WallClock
from bench.loop.link import CanLink
from bench.loop.runner import Runner
from bench.paths import SCENARIOS
from bench.stimulus import emulator
from bench.unit.direct import exchange_for
from bench.unit.process import unit_process
from conftest import ROOT, bad_frames, execute, load_scenario

pytestmark = [pytest.mark.hil, pytest.mark.slow]

CHANNEL = os.environ.get("HIL_CHANNEL", "vcan0")
UNIT = ROOT / "build" / "hc_unit"
LSB_RAD = math.radians(0.06)
# SPEC 3 coning through 0.06 deg counters: the attitude error rotation is below one LSB per body
# axis, so |C_ij(unit) - C_ij(truth)| < |eps| < sqrt(3) LSB; the second-order update adds ~4e-6
# over 40 s (SPEC 3) and the reply's 2^-29-turn resolution ~2e-8.
CONING_BOUND = math.sqrt(3.0) * LSB_RAD + 1e-5


def require_vcan() -> None:
    if not Path(f"/sys/class/net/{CHANNEL}").exists():
        pytest.fail(
            f"{CHANNEL} is not available on this machine (no CAN in the kernel, or the link is not up): "
            "run these tests with `make test-vcan`, which brings vcan0 up on the host or runs them in a VM"
        )
    try:
        socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW).close()
    except OSError as exc:
        pytest.fail(f"SocketCAN is not usable here ({exc}): run `make test-vcan`")
    if not UNIT.exists():
        pytest.fail(f"{UNIT} is not built: run make")


@pytest.fixture
def unit_on_vcan() -> Iterator[can.BusABC]:
    require_vcan()
    with unit_process(str(UNIT), CHANNEL) as proc:
        bus = can.Bus(interface="socketcan", channel=CHANNEL, ignore_config=True)
        try:
            yield bus
        finally:
            bus.shutdown()
        assert proc is not None and proc.alive(), "the unit process died during the test"


def run(bus: can.BusABC, name: str, duration_s: float, blocks: bool = True, **kw: object) -> Monitor:
    """A run through the Runner: by default the samples in blocks through the bench's native exchange on
    python-can's SocketCAN socket (as `bench run` does), else frame by frame through python-can."""
    stim = emulator.stimulus(load_scenario(name, duration_s=duration_s))
    clock = WallClock()
    mon = Monitor(stim)
    exchange, threaded = exchange_for(bus) if blocks else (None, False)
    assert (exchange is not None) == blocks, "no native exchange on a SocketCAN bus: is build/libhcx.so built?"
    runner = Runner(stim, CanLink(bus, clock), mon, clock, exchange=exchange, threaded_exchange=threaded, **kw)  # type: ignore[arg-type]
    runner.run()
    return mon


def test_section4_60_s_over_vcan(unit_on_vcan: can.BusABC) -> None:
    mon = run(unit_on_vcan, "section4", 60.0)
    s = summarize(mon)
    print(s)
    assert s.verdict == "pass", s.failures
    assert s.frames_sent == s.replies == 6201
    assert s.max_abs_heading_error_deg <= 0.1
    assert s.max_tilt_error_deg <= 0.1


def test_blocks_and_frame_by_frame_get_the_same_replies_over_vcan() -> None:
    """The native exchange (window of 16 in flight) and python-can frame by frame, each against a fresh unit
    process: the same replies to the last bit (the unit is deterministic in its inputs)."""
    require_vcan()
    mons = []
    for in_blocks in (True, False):
        with unit_process(str(UNIT), CHANNEL), can.Bus(interface="socketcan", channel=CHANNEL) as bus:
            mons.append(run(bus, "section4", 10.0, blocks=in_blocks))
    blocks, frames = mons
    for field in ("heading_deg", "pitch_deg", "roll_deg", "mode", "flags"):
        np.testing.assert_array_equal(getattr(blocks, field), getattr(frames, field), err_msg=field)
    assert summarize(blocks).replies == summarize(frames).replies == 1201


def test_coning_closed_form_over_vcan(unit_on_vcan: can.BusABC) -> None:
    mon = run(unit_on_vcan, "coning", 40.0)
    h, p = np.radians(mon.heading_deg), np.radians(mon.pitch_deg)
    t = mon.stim.truth.t_s
    c11 = 0.9 * np.cos(0.05 * np.pi * t) + 0.1 * np.cos(0.45 * np.pi * t)
    c21 = 0.36 * np.sin(0.2 * np.pi * t) - 0.08 * np.sin(0.45 * np.pi * t) - 0.72 * np.sin(0.05 * np.pi * t)
    err11 = np.abs(np.cos(p) * np.cos(h) - c11)
    err21 = np.abs(np.cos(p) * np.sin(h) - c21)
    print(f"coning over vcan: max |C11 err| {err11.max():.3e}, |C21 err| {err21.max():.3e}, bound {CONING_BOUND:.3e}")
    assert np.isfinite(err11).all()
    assert err11.max() < CONING_BOUND
    assert err21.max() < CONING_BOUND


def test_bad_frames_over_vcan_are_counted_and_the_run_goes_on(unit_on_vcan: can.BusABC) -> None:
    bad_crc, short, unknown = bad_frames(9)
    mon = run(unit_on_vcan, "section4", 3.0, extra_frames={50: [bad_crc], 120: [short], 200: [unknown, unknown]})
    s = summarize(mon, injected={"rejected_checksum": 1, "rejected_length": 1, "unknown_id": 2})
    assert s.verdict == "pass", s.failures
    assert (
        s.unit_counters["rejected_checksum"],
        s.unit_counters["rejected_length"],
        s.unit_counters["unknown_id"],
    ) == (1, 1, 2)
    assert s.missing_replies == 0


def test_operator_real_time_run_over_vcan_and_its_replay(tmp_path: Path) -> None:
    """bench operate against the C process on vcan0: 30 s of motion in real time. What real-time pacing
    must do, with limits a loaded host cannot fail (the latency and jitter figures belong to make bench):
    every sample sent on its absolute deadline (no cumulative drift), late sends counted and reported,
    every sample answered, and the replay of its trace gives the live summary."""
    require_vcan()
    stem = tmp_path / "op"
    code = cli.main(
        [
            "operate",
            str(SCENARIOS / "section4.toml"),
            "--channel",
            CHANNEL,
            "--unit",
            str(UNIT),
            "--duration-s",
            "30",
            "--stem",
            str(stem),
            "--no-rrd",
            "--silence-timeout-s",
            "20",  # supervision still runs; a loaded VM may stall the unit for seconds
            "--limit",
            "max_latency_ms=20000",
        ]
    )
    live = json.loads(stem.with_suffix(".json").read_text())
    print("operate over vcan:", live["verdict"], "jitter ms", live["send_jitter_ms"], "late", live["late_sends"])
    assert code == 0 and live["verdict"] == "pass", live["failures"] + live["inconclusive"]
    print("operate over vcan: bench socket dropped", live["bench_rx_dropped"], "bus", live["bus"]["bus_load_pct"])
    assert live["bench_rx_dropped"] == 0  # the bench's own socket lost nothing (SO_RXQ_OVFL says so)
    assert 0.0 < live["bus"]["bus_load_pct"] < 100.0 and live["bus"]["bus_frames"]["0x100 tx"] == 3201
    assert live["frames_sent"] == live["replies"] == 3201
    assert isinstance(live["late_sends"], int) and "late sends" in stem.with_suffix(".md").read_text()
    sent = [
        m.timestamp for m in can.LogReader(str(stem.with_suffix(".log"))) if not m.is_rx and m.arbitration_id == 0x100
    ]
    assert len(sent) == 3201
    mean_interval_s = (sent[-1] - sent[201]) / (len(sent) - 1 - 201)  # the motion's samples, after ALIGN's
    assert abs(mean_interval_s - 0.01) < 1e-3  # absolute deadlines: a late send does not delay the rest
    assert cli.main(["replay", str(stem.with_suffix(".log")), "--rrd", str(tmp_path / "replay.rrd")]) == 0


def test_unit_restart_over_vcan(tmp_path: Path) -> None:
    """The bench kills and restarts the real unit process mid-run: it comes back in IDLE saying RESTARTED,
    and the run ends with that reason, the new unit left in IDLE, the trace intact."""
    require_vcan()
    rrd = tmp_path / "restart.rrd"
    code = cli.main(
        [
            "run",
            str(SCENARIOS / "section4.toml"),
            "--channel",
            CHANNEL,
            "--unit",
            str(UNIT),
            "--duration-s",
            "8",
            "--stem",
            str(rrd.with_suffix("")),
            "--no-rrd",
            "--trace",
            "--fault",
            "restart@5",
        ]
    )
    s = json.loads(rrd.with_suffix(".json").read_text())
    assert code == 1 and s["verdict"] == "fail"
    assert "the unit restarted" in s["aborted"], s["aborted"]
    assert s["unit_left_in_idle"] is True
    frames = list(can.LogReader(str(rrd.with_suffix(".log"))))
    assert any(m.is_rx and m.arbitration_id == 0x310 for m in frames)
    assert "bench fault: restart" in rrd.with_suffix(".asc").read_text()


def test_bus_silence_over_vcan(tmp_path: Path) -> None:
    """Two seconds of silence (200 samples, past the 8-bit sequence): the real unit tells the gap from its
    clock, counts every lost sample, and keeps its heading."""
    require_vcan()
    import dataclasses

    from bench.apps import session
    from bench.model import faults
    from bench.model.scenario import SineTerm

    scn = load_scenario("section4", duration_s=8.0)
    scn = dataclasses.replace(scn, terms=(SineTerm(axis=2, amplitude=0.5, period_s=200.0),))
    plan = faults.FaultPlan(events=(faults.FaultEvent("silence", 4.0, 200),))
    with unit_process(str(UNIT), CHANNEL):
        bus = can.Bus(interface="socketcan", channel=CHANNEL, ignore_config=True)
        try:
            s = execute(
                scn,
                bus,
                session.Options(stem=tmp_path / "silence", rrd=False, channel=CHANNEL, silence_timeout_s=5.0),
                faults=plan,
            )
        finally:
            bus.shutdown()
    print("silence over vcan:", s.unit_counters, s.max_abs_heading_error_deg)
    assert s.unit_counters["samples_lost"] == 200
    assert s.verdict == "pass", s.failures
    assert "bench fault: silence" in (tmp_path / "silence.asc").read_text()


def test_canplayer_replays_a_bench_trace_to_a_fresh_unit_byte_for_byte(tmp_path: Path) -> None:
    """A trace the bench wrote (in-process, channel "inproc"), replayed unmodified by can-utils' canplayer
    to a fresh hc_unit on vcan0: the unit answers every sample with the very bytes it answered then; and
    can-utils' log2asc and python-can's LogReader read the trace with every frame on one channel."""
    require_vcan()
    import collections
    import subprocess

    from bench.apps import session
    from bench.unit.direct import DirectBus

    stem = tmp_path / "run"
    scn = load_scenario("section4", duration_s=3.0)
    live = execute(scn, DirectBus(), session.Options(stem=stem, rrd=False, channel="in-process"))
    assert live.verdict == "pass", live.failures
    trace = stem.with_suffix(".log")
    frames = list(can.LogReader(str(trace)))
    assert {m.channel for m in frames} == {"inproc"}
    asc = tmp_path / "log2asc.asc"
    subprocess.run(["log2asc", "-I", str(trace), "-O", str(asc), "inproc"], check=True, timeout=60)
    assert sum(1 for line in asc.read_text().splitlines() if " d 8 " in line) == len(frames)

    replies = (0x200, 0x201)  # ATTITUDE, ATTITUDE_TILT: what the unit answers to each sample
    recorded = collections.Counter(
        bytes(m.data) + bytes([m.arbitration_id & 1]) for m in frames if m.is_rx and m.arbitration_id in replies
    )
    capture = tmp_path / "capture.log"
    with unit_process(str(UNIT), CHANNEL), capture.open("w") as out:
        dump = subprocess.Popen(["candump", "-L", CHANNEL], stdout=out)
        try:
            time.sleep(0.5)
            subprocess.run(["canplayer", "-I", str(trace), f"{CHANNEL}=inproc"], check=True, timeout=120)
            time.sleep(0.5)
        finally:
            dump.terminate()
            dump.wait(timeout=5)
    seen = collections.Counter(
        bytes(m.data) + bytes([m.arbitration_id & 1])
        for m in can.LogReader(str(capture))
        if m.arbitration_id in replies
    )
    # on the bus: each recorded reply once as canplayer replays it, and once more from the fresh unit
    assert seen == collections.Counter({k: 2 * v for k, v in recorded.items()}), (
        sum(seen.values()),
        sum(recorded.values()),
    )


def test_a_flood_is_counted_frame_for_frame(tmp_path: Path) -> None:
    """can-utils' cangen floods vcan0 with 20,000 frames of an id the unit does not know while the unit is
    stalled (SIGSTOP): every one is either taken (UNKNOWN_ID) or dropped by the unit's full socket queue
    and counted (RX_OVERFLOW, from SO_RXQ_OVFL); none is lost uncounted. The kernel tells the drops with
    the next frame the unit receives, so one more frame follows the flood."""
    require_vcan()
    import subprocess

    log = tmp_path / "unit.err"
    with log.open("w") as err:
        unit = subprocess.Popen([str(UNIT), CHANNEL], stderr=err)
        try:
            time.sleep(0.5)
            unit.send_signal(signal.SIGSTOP)  # a stalled unit: its receive queue fills and overflows
            subprocess.run(
                ["cangen", CHANNEL, "-g", "0", "-n", "20000", "-I", "6AB", "-L", "8", "-p", "10"],
                check=True,
                timeout=120,
            )
            unit.send_signal(signal.SIGCONT)
            time.sleep(1.0)  # it reads what its queue kept; the drops come with the next frame it gets
            subprocess.run(["cansend", CHANNEL, "6AB#00"], check=True, timeout=10)
            time.sleep(0.5)
        finally:
            unit.send_signal(signal.SIGCONT)
            unit.terminate()
            unit.wait(timeout=10)
    text = log.read_text()
    counts = {m.group(1): int(m.group(2)) for m in re.finditer(r"\b([A-Z_]+) (\d+)", text.split("counters:")[-1])}
    print("flood:", {k: counts[k] for k in ("UNKNOWN_ID", "RX_OVERFLOW")})
    assert counts["RX_OVERFLOW"] > 0, text  # the queue did overflow
    assert counts["UNKNOWN_ID"] + counts["RX_OVERFLOW"] == 20001, text


def test_the_benchs_own_socket_counts_every_frame_it_drops(monkeypatch: pytest.MonkeyPatch) -> None:
    """The bench's socket (python-can's, with the bench's SO_RXQ_OVFL on and, here, a small receive buffer)
    stalled while can-utils' cangen floods vcan0 with 20,000 frames; then one block of the native exchange
    (no unit: one sample, given up after its timeout) reads what the queue kept. Every frame is either
    taken or counted dropped: none is lost uncounted. One frame follows the flood (the kernel tells the
    drops with the next frame queued)."""
    require_vcan()
    import subprocess

    from bench.loop import exchange

    monkeypatch.setattr(exchange, "RCVBUF_BYTES", 1 << 16)
    with can.Bus(interface="socketcan", channel=CHANNEL) as bus:
        native = exchange.NativeExchange(bus, 0x100, 0x201)  # what the runner builds on a SocketCAN bus
        subprocess.run(
            ["cangen", CHANNEL, "-g", "0", "-n", "20000", "-I", "6AB", "-L", "8", "-p", "10"], check=True, timeout=120
        )
        one = np.zeros((1, 8), dtype=np.uint8)
        kept = native.lockstep(0, one, 0.0, 0.01, exchange.Flow(1, 0.3, 1))  # what the queue kept
        subprocess.run(["cansend", CHANNEL, "6AB#00"], check=True, timeout=10)  # carries the drop count
        time.sleep(0.3)
        after = native.lockstep(1, one, 0.0, 0.01, exchange.Flow(1, 0.3, 1))
    taken = sum(int(np.count_nonzero((b.frames["rx"] == 1) & (b.frames["can_id"] == 0x6AB))) for b in (kept, after))
    print("bench flood:", {"taken": taken, "dropped": after.rx_overflow, "rcvbuf": native.rcvbuf})
    assert after.rx_overflow > 0  # the queue did overflow
    assert taken + after.rx_overflow == 20001


def test_a_campaign_over_vcan_runs_its_cases_one_after_another_against_the_unit_process(tmp_path: Path) -> None:
    """``bench campaign`` on a bus: each case against ``build/hc_unit`` started on vcan0, with its evidence."""
    import junitparser

    out = tmp_path / "campaign"
    cases = ("fault-drop", "fault-corrupt")
    args = ["campaign", "--quick", "--out", str(out), "-c", CHANNEL, "--unit", str(UNIT), "--no-trace"]
    assert cli.main([*args, *(a for c in cases for a in ("--case", c))]) == 0
    found = {c.name: c.is_passed for s in junitparser.JUnitXml.fromfile(str(out / "campaign.xml")) for c in s}
    assert found == dict.fromkeys(cases, True)
    ev = json.loads((out / "evidence.json").read_text())
    assert ev["unit"]["path"] == str(UNIT) and len(ev["unit"]["sha256"]) == 64
    assert ev["unit"]["bus"] == f"socketcan {CHANNEL}" and ev["unit"]["protocol_version"] == 2


FREEZE_S = 3.0


def frozen_run(tmp_path: Path, *, bench: bool, unit: bool) -> dict[str, Any]:
    """`bench run` (a process of its own, lockstep with 4 samples in flight, 120 s of Section 4's motion) against
    the unit process on vcan0; once 3,000 samples have gone, the bench, the unit or both are SIGSTOPped for 3 s
    (as a loaded host or an unscheduled VM holds them), then continued. Returns the run's summary."""
    import subprocess
    import sys

    require_vcan()
    stem = tmp_path / "frozen"
    listener = can.Bus(interface="socketcan", channel=CHANNEL, ignore_config=True)
    listener.set_filters([{"can_id": 0x100, "can_mask": 0x7FF}])
    unit_proc = subprocess.Popen([str(UNIT), CHANNEL])
    cmd = [sys.executable, "-m", "bench.cli", "run", str(SCENARIOS / "section4.toml"), "--channel", CHANNEL]
    cmd += ["--duration-s", "120", "--window", "4", "--stem", str(stem), "--no-rrd", "--no-trace"]
    bench_proc = subprocess.Popen(cmd, cwd=ROOT)
    try:
        seen, deadline = 0, time.monotonic() + 120
        while seen < 3000 and time.monotonic() < deadline and bench_proc.poll() is None:
            seen += listener.recv(1.0) is not None
        listener.shutdown()
        assert seen >= 3000, f"the run sent only {seen} samples before it ended or the wait ran out"
        held = ([bench_proc.pid] if bench else []) + ([unit_proc.pid] if unit else [])
        for pid in held:
            os.kill(pid, signal.SIGSTOP)
        time.sleep(FREEZE_S)
        for pid in reversed(held):
            os.kill(pid, signal.SIGCONT)
        bench_proc.wait(timeout=300)
    finally:
        for p in (bench_proc, unit_proc):
            if p.poll() is None:
                os.kill(p.pid, signal.SIGCONT)
                p.terminate()
                p.wait(timeout=10)
    summary: dict[str, Any] = json.loads(stem.with_suffix(".json").read_text())
    print(
        f"frozen bench={bench} unit={unit}: wall {summary['wall_s']:.1f} s,",
        summary["verdict"],
        summary["failures"],
        summary["inconclusive"],
    )
    print("  bench watchdog:", {k: v for k, v in summary["bench_watchdog"].items() if k != "stalls"})
    return summary


def test_bench_and_unit_frozen_together_is_inconclusive_naming_the_stall(tmp_path: Path) -> None:
    s = frozen_run(tmp_path, bench=True, unit=True)
    assert s["verdict"] == "inconclusive" and not s["failures"], (s["failures"], s["inconclusive"])
    assert any(re.match(r"the bench itself was not scheduled for 3\.\d s", str(x)) for x in s["inconclusive"])


def test_the_unit_frozen_alone_fails_as_silent(tmp_path: Path) -> None:
    s = frozen_run(tmp_path, bench=False, unit=True)
    assert s["verdict"] == "fail"
    assert any(re.match(r"the unit was silent 3\.\d s", str(x)) for x in s["failures"]), s["failures"]


def test_the_bench_frozen_alone_passes_the_kernel_stamped_the_units_frames_on_time(tmp_path: Path) -> None:
    """PASS where the kernel stamped the unit's frames on time while the bench slept (a quiet host: measured so).
    On a loaded host the unit's frames of those seconds have come stamped late, in a burst after the stall
    (measured once with four `yes` and a second make test beside it): then INCONCLUSIVE, every reason naming
    the bench's stall; never a FAIL."""
    s = frozen_run(tmp_path, bench=True, unit=False)
    assert not s["failures"], s["failures"]
    assert s["verdict"] == "pass" or all("the bench itself was not scheduled" in x for x in s["inconclusive"])
    watchdog = s["bench_watchdog"]
    assert isinstance(watchdog, dict) and watchdog["source"] == "host" and watchdog["longest_s"] >= FREEZE_S - 0.2
