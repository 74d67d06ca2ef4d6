"""``bench run`` and ``bench operate``: a scenario through the unit, with its files and verdict.

bench run SCENARIO [--channel vcan0] [--unit build/hc_unit] [--in-process] ...
bench operate SCENARIO [--interface socketcan --channel can0 | --bus-config FILE] ...
"""

from __future__ import annotations

import argparse
import time
from contextlib import AbstractContextManager
from pathlib import Path

from bench.apps import replay as replay_mod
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


def _scenario(args: argparse.Namespace) -> tuple[scenario_mod.Scenario, faults.FaultPlan | None]:
    """The scenario with what the options change in it, and the options' fault plan (None: the scenario's)."""
    if args.rrd and args.stem and Path(args.rrd).with_suffix("") != Path(args.stem):
        raise BenchError(f"--rrd {args.rrd} and --stem {args.stem}: the recording is STEM.rrd; give one of them")
    if args.scenario is None:
        raise BenchError("operate: give the scenario to run (a TOML file, or FILE.toml:VARIANT)")
    scn = scenario_mod.load(args.scenario)
    if args.duration_s is not None:
        scn = scenario_mod.with_duration(scn, args.duration_s)
    if args.mission:
        from bench.apps import sweep

        scn = sweep.mission_from_row(scn, args.mission)
    scn = scenario_mod.with_limits(scn, args.limit)
    plan = faults.parse_cli(args.fault, args.drop_rate) if (args.fault or args.drop_rate) else None
    if plan is not None:
        scenario_mod.check_faults(scn, plan, "--fault")
    return scn, plan


def _loop(args: argparse.Namespace) -> tuple[str, str, int | None, AbstractContextManager[buses.Loop]]:
    """The bus, as python-can's configuration resolves it (the unit is started on that channel): its
    interface, channel, configured bitrate and the loop to open."""
    if args.in_process:
        return "in-process", "in-process", None, buses.in_process()
    if args.pil:
        return "slcan", f"QEMU {Path(args.pil).name}", None, buses.pil(Path(args.pil))
    config = buses.resolve(args, "can0" if args.cmd == "operate" else "vcan0")
    bitrate = int(config["bitrate"]) if config.get("bitrate") else None
    return str(config.get("interface")), str(config.get("channel")), bitrate, buses.python_can(config, args.unit)


def _stem(args: argparse.Namespace, scn: scenario_mod.Scenario) -> Path:
    if args.stem:
        return Path(args.stem)
    if args.rrd:
        return Path(args.rrd).with_suffix("")
    return RUNS / f"{scn.name}{scn.variant}-{time.strftime('%Y%m%d-%H%M%S')}"


def run(args: argparse.Namespace) -> int:
    # every option, the scenario and the bus resolved before anything is computed or sent
    buses.check_unit_arguments(args)
    scn, plan = _scenario(args)
    interface, channel, bitrate, loop = _loop(args)
    opts = session.Options(
        stem=_stem(args, scn),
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
        unit_clock="emulated" if args.pil else "own",
        identify=args.identify,
    )
    path = str(scn.path or args.scenario)
    manifest = replay_mod.manifest_for(path, scn.variant, args.duration_s, scn, plan, pacing=args.pacing)
    name = f"{scn.name}{':' + scn.variant if scn.variant else ''}"
    note(
        f"bench: {name}: {scn.n_samples + 1} samples ({scn.align_s:g} s ALIGN + {scn.duration_s:g} s motion) "
        f"over {interface} {channel}, {args.pacing}"
    )
    # the stimulus, before the bus is opened (nothing piles up unread meanwhile)
    t0 = time.perf_counter()
    note(f"bench: preparing truth, sensors and integrator counts for {scn.n_samples + 1} samples")
    stim = emulator.stimulus(scn, increments=False)
    if session.records(opts):
        from bench.output import viz  # noqa: F401  (imported now: seconds on a slow host, not with the bus open)
    note(f"bench: prepared in {time.perf_counter() - t0:.1f} s; opening the bus")
    with loop as (bus, clock, restart, alive), progress(scn.n_samples, scn.name) as show:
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
    print(report.text(summary))
    for label, file in summary.files.items():
        print(f"{label + ':':<11}{file}")
    if args.json:
        report.write_json(Path(args.json), summary.to_dict())
    return exit_code(summary.verdict)


def _add_files(r: argparse.ArgumentParser, operate: bool) -> None:
    g = r.add_argument_group("the run's files")
    g.add_argument(
        "--stem",
        default=None,
        type=checks.writable_file,
        help="the run's files are STEM.rrd, STEM.log, STEM.json ... (default: runs/<scenario>-<time>)",
    )
    rrd = g.add_mutually_exclusive_group()
    rrd.add_argument(
        "--rrd",
        default=None,
        type=checks.writable_file,
        help="recording path; the other files share its stem (default: runs/<scenario>-<time>.rrd)",
    )
    rrd.add_argument("--no-rrd", action="store_true", help="do not save a recording")
    g.add_argument(
        "--trace",
        action=argparse.BooleanOptionalAction,
        default=operate,
        help="log every frame to STEM.log (candump), STEM.asc, STEM.blf and STEM.mf4",
    )
    g.add_argument("--json", default=None, type=checks.writable_file, help="also write the summary here")
    g.add_argument(
        "--identify",
        action="store_true",
        help="identify the unit's error model whatever the verdict (a failed run's always is); "
        "scenarios/identify.toml is the motion made for it",
    )
    live = r.add_argument_group("live viewing")
    live.add_argument("--spawn", action="store_true", help="also stream live to a new Rerun viewer")
    live.add_argument(
        "--connect", nargs="?", const="", metavar="URL", type=checks.rerun_url, help="also stream to a running viewer"
    )


def _add_pacing(r: argparse.ArgumentParser, operate: bool) -> None:
    g = r.add_argument_group("pacing and supervision")
    g.add_argument("--pacing", choices=("lockstep", "realtime"), default="realtime" if operate else "lockstep")
    g.add_argument(
        "--window",
        type=checks.whole(1, 64),
        default=16,
        metavar="N",
        help="lockstep: samples in flight (1: strict, one at a time; default %(default)s)",
    )
    g.add_argument("--reply-timeout-s", type=checks.POSITIVE, default=1.0)
    g.add_argument(
        "--silence-timeout-s", type=checks.POSITIVE, default=2.0, help="stop the run when the unit is silent this long"
    )


def _add_scenario(r: argparse.ArgumentParser, operate: bool) -> None:
    r.add_argument(
        "scenario",
        nargs="?",
        default=None if operate else str(DEFAULT_SCENARIO),
        help="scenario TOML, or FILE.toml:VARIANT" + ("" if operate else " (default: %(default)s)"),
    )
    g = r.add_argument_group("what the scenario is given")
    g.add_argument("--duration-s", type=checks.POSITIVE, default=None, help="override the scenario's motion duration")
    g.add_argument(
        "--mission",
        default=None,
        metavar="FILE.parquet:ROW",
        help="fly one mission of a sweep (bench study sweep): that row's sensor errors, seed and unit over "
        "the scenario (give the sweep's scenario and --duration-s)",
    )
    g.add_argument(
        "--fault",
        action="append",
        default=[],
        metavar="KIND@AT_S[xCOUNT]",
        help="inject a fault (bench.model.faults lists the kinds); repeatable; replaces the scenario's",
    )
    g.add_argument(
        "--drop-rate", type=checks.number(0.0, 0.5), default=0.0, help="drop this fraction of samples at random"
    )
    g.add_argument(
        "--limit",
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="override a pass criterion of the scenario's [limits], e.g. max_latency_ms=250",
    )


def add_parsers(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    for name, text in (
        ("run", "run a scenario through the unit and judge it"),
        ("operate", "an operator's real-time run against a unit on a bus, with trace and report"),
    ):
        operate = name == "operate"
        r = sub.add_parser(name, help=text, description=text)
        _add_scenario(r, operate)
        buses.add_unit_arguments(r, "the run")
        _add_pacing(r, operate)
        _add_files(r, operate)
        r.set_defaults(func=run)
