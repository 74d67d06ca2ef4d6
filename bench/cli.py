"""The ``bench`` command: run, review, perf, vectors. The only place a bus is built.

    bench run SCENARIO [--channel vcan0] [--unit build/hc_unit] [--in-process] ...
    bench review FILE.rrd [--web]
    bench perf loop [--json FILE]
    bench vectors [DIR]

Errors print ``error: ...`` and exit 1 (``--debug`` shows the traceback).
"""

from __future__ import annotations

import argparse
import json
import math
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

ROOT = Path(__file__).resolve().parent.parent
DEFAULT_SCENARIO = ROOT / "scenarios" / "section4.toml"


def _json_default(o: Any) -> Any:
    if isinstance(o, float) and not math.isfinite(o):
        return None
    raise TypeError(type(o).__name__)


def _clean(o: Any) -> Any:
    if isinstance(o, float):
        return o if math.isfinite(o) else None
    if isinstance(o, dict):
        return {k: _clean(v) for k, v in o.items()}
    if isinstance(o, list | tuple):
        return [_clean(v) for v in o]
    return o


def write_json(path: Path, data: Any) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(_clean(data), indent=2) + "\n")


@contextmanager
def unit_process(path: str | None, channel: str) -> Iterator[subprocess.Popen[bytes] | None]:
    """Start the C unit on ``channel`` for the duration of a run (if a path is given)."""
    if path is None:
        yield None
        return
    exe = Path(path)
    if not exe.exists():
        raise UnitError(f"{exe}: no such unit binary (run make)")
    proc = subprocess.Popen([str(exe.resolve()), channel])
    try:
        time.sleep(0.05)
        if proc.poll() is not None:
            raise UnitError(f"{exe} {channel}: exited at once with status {proc.returncode}")
        yield proc
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGTERM)
            try:
                proc.wait(timeout=3)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()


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
    from bench import emulator, viz
    from bench.monitor import Monitor, format_summary
    from bench.runner import Runner
    from bench.transport import CanLink

    scn = scenario_mod.load(args.scenario)
    if args.duration_s is not None:
        scn = scenario_mod.with_duration(scn, args.duration_s)
    stim = emulator.stimulus(scn)
    stamp = time.strftime("%Y%m%d-%H%M%S")
    rrd = None if args.no_rrd else Path(args.rrd or ROOT / "runs" / f"{scn.name}-{stamp}.rrd")
    rec = viz.open_recording(f"{scn.name}-{stamp}", rrd, spawn=args.spawn, connect_url=args.connect)
    channel = "in-process" if args.in_process else args.channel
    args.sample_period_us = scn.sample_period_us
    print(
        f"bench: {scn.name}: {stim.n + 1} samples ({scn.align_s:g} s ALIGN + {scn.duration_s:g} s motion) "
        f"over {channel}, {args.pacing}",
        file=sys.stderr,
    )
    with unit_process(None if args.in_process else args.unit, args.channel) as proc, open_bus(args) as bus:
        link = CanLink(bus)
        monitor = Monitor(stim, link)
        recorder = viz.Recorder(rec)
        show = _progress(stim.n, scn.name)

        def progress(k: int) -> None:
            show(k)
            if k % 100 == 0:
                recorder.log_samples(monitor, k)
            if k % 2000 == 0:
                rec.flush()

        runner = Runner(
            stim,
            link,
            monitor,
            pacing=args.pacing,
            reply_timeout_s=args.reply_timeout_s,
            on_progress=progress,
        )
        aborted: str | None = None
        try:
            stats = runner.run()
        except KeyboardInterrupt:
            aborted = "interrupted by the operator"
            runner.abort_to_idle()
        except UnitError as exc:
            aborted = str(exc)
            runner.abort_to_idle()
        if sys.stderr.isatty():
            sys.stderr.write("\n")
        summary = monitor.summary()
        summary["pacing"] = args.pacing
        summary["channel"] = channel
        if aborted is None:
            summary["wall_s"] = stats.wall_s
            summary["throughput_samples_s"] = (stim.n + 1) / stats.wall_s if stats.wall_s > 0 else math.nan
            summary["late_sends"] = stats.late_sends
        else:
            summary["failures"].insert(0, f"aborted: {aborted}")
            summary["verdict"] = "fail"
        if proc is not None and proc.poll() is not None:
            summary["failures"].append(f"the unit process exited with status {proc.returncode}")
            summary["verdict"] = "fail"
        text = format_summary(summary)
        recorder.finish(monitor, summary, text)
    rec.flush()
    print(text)
    if rrd is not None:
        summary["recording"] = str(rrd)
        write_json(rrd.with_suffix(".json"), summary)
        print(f"recording: {rrd}")
        print(f"summary:   {rrd.with_suffix('.json')}")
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
        rows = study.section3(out, args.bus, args.cases, args.duration_s, args.workers)
        print(study.section3_markdown(rows))
        bad = [r["case"] for r in rows if r["difference_deg"] is not None and abs(r["difference_deg"]) > 0.1]
        print(
            f"{len(rows)} cases in {time.perf_counter() - t0:.0f} s; "
            + (
                f"differ from the report by more than 0.1 deg: {', '.join(bad)}"
                if bad
                else "every case SPEC 5 lists is within 0.1 deg of the report"
            )
        )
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

    r = sub.add_parser("run", help="run a scenario through the unit and judge it")
    r.add_argument("scenario", nargs="?", default=str(DEFAULT_SCENARIO), help="scenario TOML (default: %(default)s)")
    r.add_argument("--interface", default="socketcan", help="python-can interface (default: %(default)s)")
    r.add_argument("--channel", default="vcan0", help="bus channel (default: %(default)s)")
    r.add_argument("--bitrate", type=int, default=None, help="bit rate, for interfaces that set it")
    r.add_argument("--unit", default=None, metavar="EXE", help="start this unit binary on the channel for the run")
    r.add_argument("--in-process", action="store_true", help="no bus: the same frames to the C core in-process")
    r.add_argument("--pacing", choices=("lockstep", "realtime"), default="lockstep")
    r.add_argument("--reply-timeout-s", type=float, default=1.0)
    r.add_argument("--duration-s", type=float, default=None, help="override the scenario's motion duration")
    r.add_argument("--rrd", default=None, help="recording path (default: runs/<scenario>-<time>.rrd)")
    r.add_argument("--no-rrd", action="store_true", help="do not save a recording")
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
    r.set_defaults(func=cmd_run)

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
