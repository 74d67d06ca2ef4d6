"""``bench perf vcan``: the speed of the bench over a SocketCAN bus, against the raw C<->C limit beside it.

In one run, on the same frames (the Section 4 scenario's NAVIGATE samples) and the same unit binary:

* raw: ``build/hcx_raw`` (C, the bench's own exchange loop without Python) replays the precomputed
  INTEG_COUNTS payloads to ``hc_unit`` with the bench's window, and with one sample in flight;
* lockstep: ``bench run``'s lockstep path (trace and recording on) over the NAVIGATE phase;
* candidates side by side: the bench frame by frame through python-can (the frame exchange of every
  other interface, one sample in flight), and the native exchange with one sample in flight;
* realtime: 100 Hz for ``realtime_s`` with the live recording on: send jitter (|interval - period|)
  and reply latency percentiles; and the C sender on the same deadlines, the host's own floor.

The lockstep figures are the medians of ``repeat`` pairs, each the raw exchange and the bench measured one right
after the other (a VM's speed moves by half within minutes: a ratio of runs minutes apart says as much of
the host as of the bench); every pair's values are kept in ``pairs``.

Samples per second are samples / host seconds of the NAVIGATE phase. Runs where a SocketCAN bus
exists (``scripts/with_vcan.sh`` gives one: ``make bench``).
"""

from __future__ import annotations

import json
import statistics
import subprocess
import tempfile
import time
from pathlib import Path
from typing import Any

import can

from bench.apps import session
from bench.errors import BenchError, UnitError
from bench.judge.monitor import Monitor
from bench.loop.clock import WallClock
from bench.loop.link import CanLink
from bench.loop.runner import LOCKSTEP_WINDOW, Runner
from bench.model import scenario
from bench.paths import BUILD, SCENARIOS
from bench.stimulus import emulator
from bench.unit.process import unit_process

RAW = BUILD / "hcx_raw"


def _bus(channel: str) -> can.BusABC:
    return can.Bus(interface="socketcan", channel=channel)


def _raw(channel: str, unit: Path, stim: emulator.Stimulus, window: int, work: Path) -> dict[str, Any]:
    """The NAVIGATE samples by the C sender, after the bench's own procedure up to NAVIGATE."""
    if not RAW.exists():
        raise BenchError(f"{RAW}: not built (run make)")
    (mode_a, a0, a1), (mode_n, n0, n1) = stim.phases()
    with unit_process(str(unit), channel), _bus(channel) as bus:
        clock = WallClock()
        link = CanLink(bus, clock)
        mon = Monitor(stim)
        runner = Runner(stim, link, mon, clock)
        if not runner.wait_for(lambda: mon.unit.heartbeats > 0, 3.0):
            raise UnitError(f"no heartbeat from {unit} on {channel}")
        runner.configure()
        runner.enter_alignment()
        runner.command(mode_a)
        payloads = work / "payloads.bin"

        def send(k0: int, k1: int) -> dict[str, Any]:
            payloads.write_bytes(runner.packer.payloads(k0, k1).tobytes())
            out = subprocess.run(
                [str(RAW), channel, str(payloads), str(k0), str(window)], capture_output=True, text=True, check=False
            )
            if out.returncode != 0:
                raise BenchError(f"{RAW}: {out.stderr.strip()}")
            result: dict[str, Any] = json.loads(out.stdout)
            return result

        send(a0, a1)
        runner.command(mode_n)
        return send(n0, n1)


def _bench(
    channel: str, unit: Path, scn: scenario.Scenario, work: Path, stim: emulator.Stimulus | None = None, **options: Any
) -> dict[str, Any]:
    stim = stim if stim is not None else emulator.stimulus(scn)
    with unit_process(str(unit), channel) as proc, _bus(channel) as bus:
        opts = session.Options(stem=work / f"run-{time.monotonic_ns()}", channel=channel, interface="socketcan")
        for key, value in options.items():
            setattr(opts, key, value)
        s = session.execute(scn, bus, opts, clock=WallClock(), unit_alive=proc.alive if proc else None, stim=stim)
    d = s.to_dict()
    if d["aborted"]:
        raise UnitError(f"perf vcan: the run aborted: {d['aborted']}")
    return {"samples_per_s": d["phase_samples_s"]["NAVIGATE"], "summary": d}


def _pairs(
    channel: str, unit: Path, scn: scenario.Scenario, stim: emulator.Stimulus, work: Path, window: int, repeat: int
) -> tuple[list[float], list[float], dict[str, Any]]:
    """The raw exchange and the bench's lockstep with ``window`` in flight, one right after the other,
    ``repeat`` times: (raw samples/s, bench samples/s, the last bench run). A VM's speed moves by half within
    minutes; each ratio is of a pair measured together."""
    raws, benches, last = [], [], {}
    for _ in range(repeat):
        raws.append(float(_raw(channel, unit, stim, window, work)["samples_per_s"]))
        last = _bench(channel, unit, scn, work, stim, window=window)
        benches.append(float(last["samples_per_s"]))
    return raws, benches, last


def rows(
    channel: str, unit: Path, duration_s: float = 60.0, realtime_s: float = 30.0, repeat: int = 3
) -> dict[str, Any]:
    """Every figure: the lockstep ones the median of ``repeat`` interleaved pairs (each pair's values kept)."""
    scn = scenario.with_duration(scenario.load(SCENARIOS / "section4.toml"), duration_s)
    stim = emulator.stimulus(scn)
    with tempfile.TemporaryDirectory(prefix="perf-vcan-") as tmp:
        work = Path(tmp)
        raw, bench, lockstep = _pairs(channel, unit, scn, stim, work, LOCKSTEP_WINDOW, repeat)
        raw_strict, strict, _ = _pairs(channel, unit, scn, stim, work, 1, repeat)
        frames = _bench(channel, unit, scn, work, stim, blocks=False)
        rt_scn = scenario.with_duration(scn, realtime_s)
        raw_rt = _raw(channel, unit, emulator.stimulus(rt_scn), 0, work)
        rt = _bench(channel, unit, rt_scn, work, pacing="realtime")
    s = rt["summary"]
    ratios = [b / r for b, r in zip(bench, raw, strict=True)]
    strict_ratios = [b / r for b, r in zip(strict, raw_strict, strict=True)]
    return {
        "channel": channel,
        "samples": stim.phases()[1][2] - stim.phases()[1][1] + 1,  # NAVIGATE's
        "window": LOCKSTEP_WINDOW,
        "repeat": repeat,
        "raw_samples_per_s": statistics.median(raw),
        "raw_strict_samples_per_s": statistics.median(raw_strict),
        "lockstep_samples_per_s": statistics.median(bench),
        "lockstep_ratio": statistics.median(ratios),
        "lockstep_strict_samples_per_s": statistics.median(strict),
        "lockstep_strict_ratio": statistics.median(strict_ratios),
        "pairs": {
            "raw_samples_per_s": raw,
            "lockstep_samples_per_s": bench,
            "lockstep_ratio": ratios,
            "raw_strict_samples_per_s": raw_strict,
            "lockstep_strict_samples_per_s": strict,
            "lockstep_strict_ratio": strict_ratios,
        },
        "frame_by_frame_samples_per_s": frames["samples_per_s"],
        "lockstep_verdict": lockstep["summary"]["verdict"],
        "lockstep_failures": lockstep["summary"].get("failures", []),
        "realtime_samples": s["samples"],
        "raw_realtime_send_jitter_p50_ms": raw_rt["send_jitter_p50_ms"],
        "raw_realtime_send_jitter_p99_ms": raw_rt["send_jitter_p99_ms"],
        "raw_realtime_send_jitter_max_ms": raw_rt["send_jitter_max_ms"],
        "raw_realtime_late_sends": raw_rt["late"],
        "realtime_send_jitter_p50_ms": s["send_jitter_ms"]["p50"],
        "realtime_send_jitter_p99_ms": s["send_jitter_ms"]["p99"],
        "realtime_send_jitter_max_ms": s["send_jitter_ms"]["max"],
        "realtime_late_sends": s["late_sends"],
        "realtime_latency_p50_ms": s["latency_ms"]["p50"],
        "realtime_latency_p99_ms": s["latency_ms"]["p99"],
        "realtime_verdict": s["verdict"],
    }


def table(r: dict[str, Any]) -> str:
    raw = r["raw_samples_per_s"]
    strict = r["raw_strict_samples_per_s"]
    lines = [
        f"speed over {r['channel']}: {r['samples']} NAVIGATE samples of scenarios/section4.toml, samples/s",
        f"  raw C<->C, window {r['window']:<3}             {raw:10.0f}",
        f"  raw C<->C, one in flight            {strict:10.0f}",
        f"  bench lockstep, window {r['window']:<3}         {r['lockstep_samples_per_s']:10.0f}"
        f"   {r['lockstep_ratio']:6.1%} of raw  ({r['lockstep_verdict']})",
        f"  bench lockstep, one in flight       {r['lockstep_strict_samples_per_s']:10.0f}"
        f"   {r['lockstep_strict_ratio']:6.1%} of raw one in flight",
        f"  bench frame by frame (python-can)   {r['frame_by_frame_samples_per_s']:10.0f}"
        f"   {r['frame_by_frame_samples_per_s'] / strict:6.1%} of raw one in flight",
        f"realtime 100 Hz, {r['realtime_samples']} samples, live recording on ({r['realtime_verdict']}):",
        f"  send jitter ms  p50 {r['realtime_send_jitter_p50_ms']:.3f}  p99 {r['realtime_send_jitter_p99_ms']:.3f}"
        f"  max {r['realtime_send_jitter_max_ms']:.3f}  late sends {r['realtime_late_sends']}",
        f"  reply latency ms  p50 {r['realtime_latency_p50_ms']:.3f}  p99 {r['realtime_latency_p99_ms']:.3f}",
        f"  raw C<->C, the same deadlines: send jitter ms  p50 {r['raw_realtime_send_jitter_p50_ms']:.3f}"
        f"  p99 {r['raw_realtime_send_jitter_p99_ms']:.3f}  max {r['raw_realtime_send_jitter_max_ms']:.3f}"
        f"  late sends {r['raw_realtime_late_sends']}",
    ]
    pairs = r.get("pairs")
    if pairs:
        for name, key in (("window " + str(r["window"]), "lockstep_ratio"), ("one in flight", "lockstep_strict_ratio")):
            raws = pairs["raw_strict_samples_per_s" if "strict" in key else "raw_samples_per_s"]
            benches = pairs["lockstep_strict_samples_per_s" if "strict" in key else "lockstep_samples_per_s"]
            each = ", ".join(f"{b:.0f}/{a:.0f} = {x:.1%}" for a, b, x in zip(raws, benches, pairs[key], strict=True))
            lines.append(f"  {name}, each pair (bench/raw, one after the other): {each}")
    lines += [f"  lockstep run {r['lockstep_verdict']}: {why}" for why in r.get("lockstep_failures", [])[:5]]
    return "\n".join(lines)
