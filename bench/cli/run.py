"""``bench run`` and ``bench operate``: a scenario through the unit, with its files and verdict.

bench run SCENARIO [--channel vcan0] [--unit build/hc_unit] [--in-process] ...
bench operate SCENARIO [--interface socketcan --channel can0 | --bus-config FILE] ...
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Callable
from contextlib import AbstractContextManager
from pathlib import Path

from bench.apps import session
from bench.cli import bus as buses
from bench.cli import checks
from bench.cli.progress import note, progress
from bench.errors import BenchError
from bench.judge.verdict import exit_code
from bench.model import faults
from bench.model import scenario as scenario_mod
from bench.output import report
from bench.paths import DEFAULT_SCENARIO, RUNS
from bench.stimulus import emulator


def run(args: argparse.Namespace) -> int:
    operate = args.cmd == "operate"
    # 1. every option, before anything is read, computed or sent
    buses.check_unit_arguments(args)
    if args.rrd and args.no_rrd:
        raise BenchError(
            "--rrd names a recording and --no-rrd asks for none: give one of them (--stem names the files)"
        )
    if args.rrd and args.stem and Path(args.rrd).with_suffix("") != Path(args.stem):
        raise BenchError(f"--rrd {args.rrd} and --stem {args.stem}: the recording is STEM.rrd; give one of them")
    text_path = args.scenario
    if text_path is None:
        raise BenchError("operate: give the scenario to run (a TOML file, or FILE.toml:VARIANT)")
    # 2. the scenario, with what the options change in it
    scn = scenario_mod.load(text_path)
    if args.duration_s is not None:
        scn = scenario_mod.with_duration(scn, args.duration_s)
    if args.mission:
        from bench.apps import sweep

        scn = sweep.mission_from_row(scn, args.mission)
    scn = scenario_mod.with_limits(scn, args.limit)
    plan = faults.parse_cli(args.fault, args.drop_rate) if (args.fault or args.drop_rate) else None
    if plan is not None:
        scenario_mod.check_faults(scn, plan, "--fault")
    # 3. the bus, as python-can's configuration resolves it (the unit is started on that channel)
    loop: AbstractContextManager[buses.Loop]
    bitrate: int | None = None
    if args.in_process:
        interface, channel, loop = "in-process", "in-process", buses.in_process()
    elif args.pil:
        interface, channel, loop = "slcan", f"QEMU {Path(args.pil).name}", buses.pil(Path(args.pil))
    else:
        config = buses.resolve(args, "can0" if operate else "vcan0")
        interface, channel = str(config.get("interface")), str(config.get("channel"))
        bitrate = int(config["bitrate"]) if config.get("bitrate") else None
        loop = buses.python_can(config, args.unit)
    stamp = time.strftime("%Y%m%d-%H%M%S")
    if args.stem:
        stem = Path(args.stem)
    elif args.rrd:
        stem = Path(args.rrd).with_suffix("")
    else:
        stem = RUNS / f"{scn.name}{scn.variant}-{stamp}"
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
        interface=interface,
        window=args.window,
        bitrate=bitrate,
    )
    manifest = session.manifest_for(
        str(scn.path or text_path), scn.variant, args.duration_s, scn, plan, pacing=args.pacing
    )
    print(
        f"bench: {scn.name}{':' + scn.variant if scn.variant else ''}: {scn.n_samples + 1} samples "
        f"({scn.align_s:g} s ALIGN + {scn.duration_s:g} s motion) over {interface} {channel}, {args.pacing}",
        file=sys.stderr,
    )
    # 4. the stimulus, before the bus is opened (nothing piles up unread meanwhile)
    t0 = time.perf_counter()
    note(f"bench: preparing truth, sensors and integrator counts for {scn.n_samples + 1} samples")
    stim = emulator.stimulus(scn, increments=False)
    if session.records(opts):
        from bench.output import viz  # noqa: F401  (imported now: seconds on a slow host, not with the bus open)
    note(f"bench: prepared in {time.perf_counter() - t0:.1f} s; opening the bus")
    show: Callable[[int], None] = progress(scn.n_samples, scn.name)
    with loop as (bus, clock, restart, alive):
        summary = session.execute(
            scn,
            bus,
            opts,
            clock=clock,
            manifest=manifest,
            on_progress=show,
            faults=plan,
            restart_unit=restart,
            unit_alive=alive,
            stim=stim,
        )
    if sys.stderr.isatty():
        sys.stderr.write("\n")
    print(report.text(summary))
    for label, path in summary.files.items():
        print(f"{label + ':':<11}{path}")
    if args.json:
        report.write_json(Path(args.json), summary.to_dict())
    return exit_code(summary.verdict)


def add_parsers(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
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
        buses.add_unit_arguments(r, "the run")
        r.add_argument("--pacing", choices=("lockstep", "realtime"), default="realtime" if operate else "lockstep")
        r.add_argument(
            "--window",
            type=checks.whole(1, 64),
            default=16,
            metavar="N",
            help="lockstep: samples in flight (1: strict, one at a time; default %(default)s)",
        )
        r.add_argument("--reply-timeout-s", type=checks.POSITIVE, default=1.0)
        r.add_argument(
            "--silence-timeout-s",
            type=checks.POSITIVE,
            default=2.0,
            help="stop the run when the unit is silent this long",
        )
        r.add_argument(
            "--duration-s", type=checks.POSITIVE, default=None, help="override the scenario's motion duration"
        )
        r.add_argument(
            "--mission",
            default=None,
            metavar="FILE.parquet:ROW",
            help="fly one mission of a sweep (bench study sweep): that row's sensor errors, seed and unit over "
            "the scenario (give the sweep's scenario and --duration-s)",
        )
        r.add_argument(
            "--rrd",
            default=None,
            type=checks.writable_file,
            help="recording path; the other files share its stem (default: runs/<scenario>-<time>.rrd)",
        )
        r.add_argument(
            "--stem",
            default=None,
            type=checks.writable_file,
            help="the run's files are STEM.rrd, STEM.log, STEM.json ... (default: runs/<scenario>-<time>)",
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
            type=checks.rerun_url,
            help="also stream live to a running Rerun viewer",
        )
        r.add_argument("--json", default=None, type=checks.writable_file, help="also write the summary here")
        r.add_argument(
            "--fault",
            action="append",
            default=[],
            metavar="KIND@AT_S[xCOUNT]",
            help="inject a fault (bench.model.faults lists the kinds); repeatable; replaces the scenario's",
        )
        r.add_argument(
            "--drop-rate", type=checks.number(0.0, 0.5), default=0.0, help="drop this fraction of samples at random"
        )
        r.add_argument(
            "--limit",
            action="append",
            default=[],
            metavar="NAME=VALUE",
            help="override a pass criterion of the scenario's [limits], e.g. max_latency_ms=250",
        )
        r.set_defaults(func=run)
