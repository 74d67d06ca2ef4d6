"""Where a run's time goes, part by part: ``bench run``'s arguments, each sample phase's wall and the main
thread's CPU, the C exchange thread's (wall and CPU), the unit process's CPU (``hc_unit``), and the seconds
spent in each part of the intake (trace, decode, monitor, coverage, bus statistics, recording). Light enough
to run in the VM, where py-spy's sampling costs more than the run:

    scripts/with_vcan.sh $PWD/.venv/bin/python $PWD/scripts/intake_times.py run scenarios/section4.toml \
        --unit $PWD/build/hc_unit -i socketcan -c vcan0 --duration-s 120 --trace --stem $PWD/runs/it/run
"""

import collections
import functools
import os
import sys
import time
from pathlib import Path
from typing import Any

import rerun as _rr

from bench.cli import main
from bench.judge import coverage as cov_mod
from bench.judge import monitor as mon_mod
from bench.loop import bus_stats
from bench.loop import exchange as ex_mod
from bench.loop import intake as intake_mod
from bench.loop import link as link_mod
from bench.loop import runner as runner_mod
from bench.output import trace as trace_mod
from bench.output import viz

tot: collections.Counter[str] = collections.Counter()
calls: collections.Counter[str] = collections.Counter()


def timed(cls: Any, name: str, label: str, clock: Any = time.perf_counter) -> None:
    f = getattr(cls, name)

    @functools.wraps(f)
    def g(*a: Any, **k: Any) -> Any:
        t = clock()
        try:
            return f(*a, **k)
        finally:
            tot[label] += clock() - t
            calls[label] += 1

    setattr(cls, name, g)


timed(trace_mod.Trace, "write_block", "trace")
timed(cov_mod.Coverage, "write_block", "coverage")
timed(bus_stats.BusStats, "write_block", "bus_stats")
timed(mon_mod.Monitor, "handle_block", "monitor")
timed(link_mod.CanLink, "_decode", "decode")
timed(link_mod.CanLink, "take", "link.take (all)")
timed(viz.Recorder, "keep_up", "recording")
timed(viz.Recorder, "log_samples", "  rec.log_samples")
timed(viz.Recorder, "log_unit_report", "  rec.log_unit_report")
timed(viz.Recorder, "_scalars", "  rec._scalars")
timed(mon_mod.Monitor, "errors", "  monitor.errors")
timed(_rr.Transform3D, "columns", "  rr.Transform3D.columns")
timed(viz, "euler_to_mat", "  euler_to_mat")
timed(trace_mod.MF4Writer, "write_block", "  trace.mf4")
timed(trace_mod.Trace, "_write_blf", "  trace.blf")
timed(trace_mod, "_write_ascii", "  trace.ascii")
timed(intake_mod.Intake, "take", "intake (all)")
timed(ex_mod.NativeExchange, "lockstep", "exchange thread cpu", clock=time.thread_time)
timed(ex_mod.NativeExchange, "lockstep", "exchange thread wall")


def unit_cpu() -> float:
    """User and system seconds of every hc_unit process (utime, stime of /proc/PID/stat)."""
    s = 0
    for p in (Path("/proc") / d for d in os.listdir("/proc") if d.isdigit()):
        try:
            if (p / "comm").read_text().strip() == "hc_unit":
                f = (p / "stat").read_text().rsplit(")", 1)[1].split()
                s += int(f[11]) + int(f[12])
        except OSError:
            pass
    return s / os.sysconf("SC_CLK_TCK")


orig = runner_mod.Runner.samples


def samples(self: Any, k0: int, k1: int) -> None:
    t, c, u = time.perf_counter(), time.thread_time(), unit_cpu()
    tot.clear()
    calls.clear()
    orig(self, k0, k1)
    w = time.perf_counter() - t
    print(
        f"phase {k0}..{k1}: {k1 - k0 + 1} samples in {w:.2f} s = {(k1 - k0 + 1) / w:.0f}/s; "
        f"main thread cpu {time.thread_time() - c:.2f} s; unit cpu {unit_cpu() - u:.2f} s",
        file=sys.stderr,
    )
    for k, v in tot.most_common():
        print(f"   {k:24s} {v:7.2f} s  {calls[k]:6d} calls", file=sys.stderr)


runner_mod.Runner.samples = samples  # type: ignore[method-assign]
sys.exit(main(sys.argv[1:]))
