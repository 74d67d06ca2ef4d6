"""The ``bench`` command: run, review, perf, vectors. The only place a bus is built.

    bench run SCENARIO [--channel vcan0] [--unit build/hc_unit] [--in-process] ...
    bench operate SCENARIO [--interface socketcan --channel can0 | --bus-config FILE] ...
    bench replay STEM.log
    bench review FILE.rrd [--web]
    bench perf loop [--json FILE]
    bench vectors [DIR]

Errors print ``error: ...`` and exit 1 (``--debug`` shows the traceback).
"""

from __future__ import annotations

import argparse
import json
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import can

from bench import scenario as scenario_mod
from bench.errors import BenchError, UnitError
from bench.session import write_json

ROOT = Path(__file__).resolve().parent.parent
DEFAULT_SCENARIO = ROOT / "scenarios" / "section4.toml"


class UnitProcess:
    """The unit binary on a channel, which the bench can restart (fault injection)."""

    def __init__(self, exe: Path, channel: str) -> None:
        self.exe, self.channel = exe, channel
        self.restarts = 0
        self.proc = self._start()

    def _start(self) -> subprocess.Popen[bytes]:
        proc = subprocess.Popen([str(self.exe.resolve()), self.channel])
        time.sleep(0.05)
        if proc.poll() is not None:
            raise UnitError(f"{self.exe} {self.channel}: exited at once with status {proc.returncode}")
        return proc

    def alive(self) -> bool:
        return self.proc.poll() is None

    def restart(self) -> None:
        """Kill the unit (as a power loss would) and start it again."""
        self.proc.kill()
        self.proc.wait()
        self.proc = self._start()
        self.restarts += 1

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(timeout=3)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()


@contextmanager
def unit_process(path: str | None, channel: str) -> Iterator[UnitProcess | None]:
    """Start the C unit on ``channel`` for the duration of a run (if a path is given)."""
    if path is None:
        yield None
        return
    exe = Path(path)
    if not exe.exists():
        raise UnitError(f"{exe}: no such unit binary (run make)")
    unit = UnitProcess(exe, channel)
    try:
        yield unit
    finally:
        unit.stop()


@contextmanager
def open_bus(args: argparse.Namespace) -> Iterator[can.BusABC]:
    """The bench's end of the bus: socketcan etc. by python-can, or a virtual bus with the core in-process."""
    if args.in_process:
        from bench.virtual_unit import DirectBus

        direct = DirectBus(sample_period_us=getattr(args, "sample_period_us", 10000))
        try:
            yield direct
        finally:
            direct.shutdown()
        return
    kwargs: dict[str, Any] = {"interface": args.interface, "channel": args.channel, "ignore_config": True}
    if args.bitrate:
        kwargs["bitrate"] = args.bitrate
    if getattr(args, "bus_config", None):
        if not Path(args.bus_config).is_file():
            raise BenchError(f"{args.bus_config}: no such python-can configuration file")
        kwargs = {**can.util.load_file_config(args.bus_config), "ignore_config": True}
        args.channel = kwargs.get("channel", args.channel)
    try:
        bus = can.Bus(**kwargs)
    except (can.CanError, OSError, ValueError, ImportError) as exc:
        raise BenchError(f"cannot open {args.interface} channel {args.channel}: {exc}") from exc
    try:
        yield bus
    finally:
        bus.shutdown()


def _progress(total: int, label: str) -> Any:
    tty = sys.stderr.isatty()
    t0 = time.perf_counter()

    def show(k: int) -> None:
        if tty:
            rate = k / max(time.perf_counter() - t0, 1e-9)
            sys.stderr.write(f"\r{label}: sample {k}/{total} ({100 * k / total:.0f} %, {rate:.0f}/s)   ")
            sys.stderr.flush()

    return show


def cmd_run(args: argparse.Namespace) -> int:
    """bench run / bench operate: the scenario through the unit, with its files and verdict."""
    from bench import session

    text_path = args.scenario
    if text_path is None:
        raise BenchError("operate: give the scenario to run (a TOML file, or FILE.toml:VARIANT)")
    scn = scenario_mod.load(text_path)
    if args.duration_s is not None:
        scn = scenario_mod.with_duration(scn, args.duration_s)
    scn = scenario_mod.with_limits(scn, args.limit)
    stamp = time.strftime("%Y%m%d-%H%M%S")
    stem = Path(args.rrd).with_suffix("") if args.rrd else ROOT / "runs" / f"{scn.name}{scn.variant}-{stamp}"
    channel = "in-process" if args.in_process else args.channel
    args.sample_period_us = scn.sample_period_us
    print(
        f"bench: {scn.name}{':' + scn.variant if scn.variant else ''}: {scn.n_samples + 1} samples "
        f"({scn.align_s:g} s ALIGN + {scn.duration_s:g} s motion) over {channel}, {args.pacing}",
        file=sys.stderr,
    )
    opts = session.Options(
        stem=stem,
        pacing=args.pacing,
        reply_timeout_s=args.reply_timeout_s,
        silence_timeout_s=args.silence_timeout_s,
        trace=args.trace,
        rrd=not args.no_rrd,
        spawn=args.spawn,
        connect_url=args.connect,
        channel=channel,
    )
    manifest = session.manifest_for(
        text_path.partition(".toml:")[0] + ".toml" if ".toml:" in text_path else text_path,
        scn.variant,
        args.duration_s,
        scn,
    )
    show = _progress(scn.n_samples, scn.name)
    from bench import faults

    plan = faults.parse_cli(args.fault, args.drop_rate) if (args.fault or args.drop_rate) else None
    with unit_process(None if args.in_process else args.unit, args.channel) as proc, open_bus(args) as bus:
        summary = session.execute(
            scn,
            bus,
            opts,
            manifest=manifest,
            on_progress=show,
            faults=plan,
            unit_alive=proc.alive if proc is not None else None,
            restart_unit=proc.restart if proc is not None else None,
        )
    if sys.stderr.isatty():
        sys.stderr.write("\n")
    print(format_summary_text(summary))
    for label, path in (summary.get("files") or {}).items():
        print(f"{label + ':':<11}{path}")
    if args.json:
        write_json(Path(args.json), summary)
    return 0 if summary["verdict"] == "pass" else 1


def format_summary_text(summary: dict[str, Any]) -> str:
    from bench.monitor import format_summary

    text = format_summary(summary)
    jit = summary.get("send_jitter_ms")
    if jit:
        text += (
            f"\n  send jitter     p50 {jit['p50']:.3f} ms, p99 {jit['p99']:.3f} ms, max {jit['max']:.3f} ms, "
            f"late sends {summary.get('late_sends', 0)}"
        )
    return text


def cmd_replay(args: argparse.Namespace) -> int:
    from bench import session

    trace = Path(args.trace)
    rrd = Path(args.rrd) if args.rrd else trace.with_suffix(".replay.rrd")
    summary = session.replay(trace, rrd)
    print(format_summary_text(summary))
    print(f"recording: {rrd}")
    live_path = trace.with_suffix(".json")
    if live_path.is_file():
        live = json.loads(live_path.read_text())
        same = all(session.clean(summary[k]) == live.get(k) for k in session.MONITOR_KEYS)
        print("the live run's summary: " + ("reproduced exactly" if same else "DIFFERENT"))
        if not same:
            return 1
    if args.json:
        write_json(Path(args.json), summary)
    return 0 if summary["verdict"] == "pass" else 1


def cmd_review(args: argparse.Namespace) -> int:
    path = Path(args.file)
    if not path.is_file():
        raise BenchError(f"{path}: no such recording")
    exe = shutil.which("rerun") or str(Path(sys.executable).parent / "rerun")
    cmd = [exe, str(path)]
    if args.web:
        cmd = [exe, "--serve-web", "--bind", "127.0.0.1", str(path)]
    print(" ".join(cmd), file=sys.stderr)
    return subprocess.call(cmd)


def cmd_perf(args: argparse.Namespace) -> int:
    from bench import perf

    text, rows = perf.report(args.what)
    print(text)
    if args.json:
        write_json(Path(args.json), rows)
    return 0


def _out_dir(args: argparse.Namespace, name: str) -> Path:
    return Path(args.out) if args.out else ROOT / "runs" / f"{name}-{time.strftime('%Y%m%d-%H%M%S')}"


def cmd_study(args: argparse.Namespace) -> int:
    from bench import study

    out = _out_dir(args, args.study)
    t0 = time.perf_counter()
    if args.study == "section3":
        from bench import section3

        rows = section3.run(out, args.bus, args.cases, args.duration_s, args.workers)
        print(section3.markdown(rows))
        bad = section3.failures(rows)
        print(
            f"{len(rows)} cases in {time.perf_counter() - t0:.0f} s; "
            + (
                f"differ from the report by more than {section3.TOLERANCE_DEG} deg: {', '.join(bad)}"
                if bad
                else f"every case SPEC 5 gives is within {section3.TOLERANCE_DEG} deg of the report"
            )
        )
        print(f"written to {out}")
        return 1 if bad else 0
    elif args.study == "section4":
        rows = study.section4(out, args.bus, args.duration_s or 1800.0, args.workers)
        print((out / "section4.md").read_text())
    else:
        if not args.scenario:
            raise BenchError("study sweep: give a scenario (e.g. scenarios/report_3_4_4.toml:a)")
        path, _, variant = args.scenario.partition(".toml:")
        path = path if path.endswith(".toml") else path + ".toml"
        result = study.sweep(
            out,
            Path(path),
            variant or None,
            args.algorithm,
            args.runs,
            args.goal_deg_h,
            args.confidence,
            duration_s=args.duration_s,
            workers=args.workers,
        )
        print((out / "sweep.md").read_text())
        _ = result
    print(f"written to {out}")
    return 0


def cmd_vectors(args: argparse.Namespace) -> int:
    from bench import vectors

    for p in vectors.write(Path(args.dir)):
        print(p)
    return 0


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="bench", description="HIL bench for strapdown heading computers over CAN")
    p.add_argument("--debug", action="store_true", help="show tracebacks")
    sub = p.add_subparsers(dest="cmd", required=True)

    for name in ("run", "operate"):
        operate = name == "operate"
        r = sub.add_parser(
            name,
            help="an operator's real-time run against a unit on a bus, with trace and report"
            if operate
            else "run a scenario through the unit and judge it",
        )
        r.add_argument(
            "scenario",
            nargs="?",
            default=None if operate else str(DEFAULT_SCENARIO),
            help="scenario TOML, or FILE.toml:VARIANT" + ("" if operate else " (default: %(default)s)"),
        )
        r.add_argument("--interface", default="socketcan", help="python-can interface (default: %(default)s)")
        r.add_argument("--channel", default="can0" if operate else "vcan0", help="bus channel (default: %(default)s)")
        r.add_argument("--bitrate", type=int, default=None, help="bit rate, for interfaces that set it")
        r.add_argument(
            "--bus-config",
            default=None,
            metavar="FILE",
            help="a python-can configuration file (its [default] section) instead of the options above",
        )
        r.add_argument("--unit", default=None, metavar="EXE", help="start this unit binary on the channel for the run")
        r.add_argument("--in-process", action="store_true", help="no bus: the same frames to the C core in-process")
        r.add_argument("--pacing", choices=("lockstep", "realtime"), default="realtime" if operate else "lockstep")
        r.add_argument("--reply-timeout-s", type=float, default=1.0)
        r.add_argument(
            "--silence-timeout-s", type=float, default=2.0, help="stop the run when the unit is silent this long"
        )
        r.add_argument("--duration-s", type=float, default=None, help="override the scenario's motion duration")
        r.add_argument(
            "--rrd",
            default=None,
            help="recording path; the other files share its stem (default: runs/<scenario>-<time>.rrd)",
        )
        r.add_argument("--no-rrd", action="store_true", help="do not save a recording")
        r.add_argument(
            "--trace",
            action=argparse.BooleanOptionalAction,
            default=operate,
            help="log every frame to STEM.log (candump) and STEM.asc",
        )
        r.add_argument("--spawn", action="store_true", help="also stream live to a new Rerun viewer")
        r.add_argument(
            "--connect",
            nargs="?",
            const="",
            default=None,
            metavar="URL",
            help="also stream live to a running Rerun viewer",
        )
        r.add_argument("--json", default=None, help="also write the summary here")
        r.add_argument(
            "--fault",
            action="append",
            default=[],
            metavar="KIND@AT_S[xCOUNT]",
            help="inject a fault (bench.faults lists the kinds); repeatable; replaces the scenario's",
        )
        r.add_argument("--drop-rate", type=float, default=0.0, help="drop this fraction of samples at random")
        r.add_argument(
            "--limit",
            action="append",
            default=[],
            metavar="NAME=VALUE",
            help="override a pass criterion of the scenario's [limits], e.g. max_latency_ms=250",
        )
        r.set_defaults(func=cmd_run)

    rp = sub.add_parser("replay", help="re-run the monitor offline from a run's trace")
    rp.add_argument("trace", help="STEM.log of a run (STEM.manifest.json beside it)")
    rp.add_argument("--rrd", default=None, help="recording of the replay (default: STEM.replay.rrd)")
    rp.add_argument("--json", default=None)
    rp.set_defaults(func=cmd_replay)

    v = sub.add_parser("review", help="open a recording in the Rerun viewer")
    v.add_argument("file")
    v.add_argument("--web", action="store_true", help="serve the web viewer on 127.0.0.1 instead")
    v.set_defaults(func=cmd_review)

    f = sub.add_parser("perf", help="benchmarks")
    f.add_argument("what", choices=("coning", "loop", "truth", "all"), nargs="?", default="all")
    f.add_argument("--json", default=None)
    f.set_defaults(func=cmd_perf)

    st = sub.add_parser("study", help="the report's studies and a Monte Carlo sweep, through the loop")
    st.add_argument("study", choices=("section3", "section4", "sweep"))
    st.add_argument("scenario", nargs="?", default=None, help="sweep: scenario file[:variant]")
    st.add_argument("--out", default=None, help="output folder (default: a new one under runs/)")
    st.add_argument("--bus", default=None, metavar="CHANNEL", help="over SocketCAN to build/hc_unit (e.g. vcan0)")
    st.add_argument("--cases", nargs="*", default=None, help="section3: only these cases, e.g. 3.4.1(b)")
    st.add_argument("--duration-s", type=float, default=None, help="shorten the mission (tests, quick looks)")
    st.add_argument("--workers", type=int, default=None, help="processes (default: the machine's cores)")
    st.add_argument("--algorithm", default=None, help="sweep: the unit's algorithm (default: the scenario's)")
    st.add_argument("--runs", type=int, default=200, help="sweep: runs per scale of the specification")
    st.add_argument("--goal-deg-h", type=float, default=0.8, help="sweep: drift goal (SPEC 1: 0.8 deg/h)")
    st.add_argument("--confidence", type=float, default=0.95)
    st.set_defaults(func=cmd_study)

    g = sub.add_parser("vectors", help="write the shared test vectors")
    g.add_argument("dir", nargs="?", default=str(ROOT / "tests" / "vectors"))
    g.set_defaults(func=cmd_vectors)
    return p


def main(argv: list[str] | None = None) -> int:
    args = parser().parse_args(argv)
    try:
        return int(args.func(args))
    except BenchError as exc:
        if args.debug:
            raise
        print(f"error: {exc}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    raise SystemExit(main())
