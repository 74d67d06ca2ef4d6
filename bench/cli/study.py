"""``bench study section3|section4|sweep``: the report's studies and a Monte Carlo sweep, through the loop."""

from __future__ import annotations

import argparse
import functools
import time
from pathlib import Path

from bench.apps import section3
from bench.apps import study as study_app
from bench.cli import checks
from bench.cli.bus import socketcan_unit
from bench.cli.progress import note, progress
from bench.contract.names import ALGORITHM
from bench.judge.verdict import EXIT_CODES, Outcome
from bench.model import scenario
from bench.paths import RUNS, SCENARIOS


def _out(args: argparse.Namespace, name: str) -> Path:
    return Path(args.out) if args.out else RUNS / f"{name}-{time.strftime('%Y%m%d-%H%M%S')}"


def _loop(args: argparse.Namespace) -> study_app.LoopFactory | None:
    return functools.partial(socketcan_unit, args.bus) if args.bus else None


def _check_duration(duration_s: float | None, scenario_file: str = "section4.toml") -> None:
    """A --duration-s the scenario takes (whole samples), checked before any worker or file."""
    if duration_s is not None:
        scenario.with_duration(scenario.load(SCENARIOS / scenario_file), duration_s)


def section3_study(args: argparse.Namespace) -> int:
    out = _out(args, "section3")
    t0 = time.perf_counter()
    with progress(0, "section3", "case") as show:
        rows = section3.run(
            out,
            _loop(args),
            args.cases,
            args.duration_s,
            args.workers,
            threshold_lsb=args.threshold_lsb,
            count_correction=args.count_correction or None,
            on_done=show,
        )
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
    return EXIT_CODES[Outcome.FAIL] if bad else EXIT_CODES[Outcome.PASS]  # the reproduction's verdict


def section4_study(args: argparse.Namespace) -> int:
    _check_duration(args.duration_s)
    out = _out(args, "section4")
    with progress(0, "section4", "configuration") as show:
        _, text = study_app.section4(
            out, _loop(args), args.duration_s or 1800.0, args.workers, states=args.states, on_done=show
        )
    print(text)
    print(f"written to {out}")
    return 0


def sweep(args: argparse.Namespace) -> int:
    """Every argument checked and the scheduler reached before a mission is flown."""
    from bench.apps import sweep as sweep_app

    sw = sweep_app.make(
        args.scenario,
        args.grid or [],
        args.runs,
        args.seed,
        args.goal_deg_h,
        args.confidence,
        duration_s=args.duration_s,
        algorithm=args.algorithm,
        batch=args.batch,
    )
    out = Path(args.out) if args.out else sw.default_out(RUNS)
    sweep_app.prepare_out(sw, out, write=False)  # a folder of another sweep is refused now
    client = sweep_app.connect(args.scheduler, args.workers, args.dashboard)
    try:
        with progress(0, "sweep", "mission", quiet=args.quiet) as show:
            outcome = sweep_app.run(sw, out, client, on_progress=show, note=note)
    except KeyboardInterrupt:
        note(f"sweep: the finished tasks' missions are kept in {out}/parts: the same command resumes")
        raise
    finally:
        _close(client)
    t = sweep_app.write_table(sw, out)
    print(sweep_app.report(sw, out, t, outcome))
    print(f"written to {out} (missions.parquet, sweep.md, sweep.json, PNGs)")
    return 0


def _close(client: object) -> None:
    cluster = getattr(client, "cluster", None)
    client.close()  # type: ignore[attr-defined]
    if cluster is not None:
        cluster.close()


def _common(p: argparse.ArgumentParser, duration: str) -> None:
    p.add_argument("--out", default=None, help="output folder (default: a new one under runs/)")
    p.add_argument("--duration-s", type=checks.POSITIVE, default=None, help=duration)
    p.add_argument("--workers", type=checks.whole(1, 256), default=None, help="processes (default: the cores)")


def _through_the_bus(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "-c",
        "--channel",
        "--bus",
        dest="bus",
        default=None,
        metavar="CHANNEL",
        help="over SocketCAN to build/hc_unit on this channel (e.g. vcan0; default: the core in-process)",
    )


def _add_section3(studies: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = studies.add_parser("section3", help="the report's 29 Section 3 cases, beside its figures (SPEC 5)")
    _common(p, "shorten each case (tests, quick looks)")
    _through_the_bus(p)
    p.add_argument("--cases", nargs="+", default=None, help="only these cases, e.g. 3.4.1(b)")
    p.add_argument(
        "--threshold-lsb",
        type=checks.number(0.05, 1.0),
        default=None,
        help="the integrators' pulse threshold for the integrator column (the report's 1; 0.5 rounds)",
    )
    p.add_argument(
        "--count-correction",
        action="store_true",
        help="the unit reads its counts 1/2 LSB ahead in the direction of each axis's last pulse",
    )
    p.set_defaults(func=section3_study)


def _add_section4(studies: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = studies.add_parser("section4", help="Section 4's configurations through the loop (30 min each)")
    _common(p, "shorten the mission (tests, quick looks)")
    _through_the_bus(p)
    p.add_argument(
        "--states",
        type=checks.whole(0, 1000),
        default=0,
        help="also the error at the end as mean and rms over N starting integrator states",
    )
    p.set_defaults(func=section4_study)


def _add_sweep(studies: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = studies.add_parser("sweep", help="a Monte Carlo sweep of sensor errors on Dask")
    p.add_argument("scenario", help="scenario file[:variant], e.g. scenarios/report_3_4_4.toml")
    _common(p, "shorten the mission (tests, quick looks)")
    p.add_argument("--algorithm", default=None, choices=ALGORITHM.names(), help="the unit's algorithm")
    p.add_argument("--runs", type=checks.whole(1), default=200, help="missions per grid point")
    p.add_argument(
        "--grid",
        action="append",
        default=None,
        metavar="KEY=V1,V2,...",
        help="a grid axis (repeat for more); keys: one-sigmas bias_deg_h, scale_factor, asymmetry, "
        "nonlinearity, bias_drift_deg_h_h, their multiplier scale, and algorithm, arithmetic "
        "(default: scale=0.1,0.25,0.5,1,2)",
    )
    p.add_argument("--seed", type=checks.whole(0), default=0, help="the seed missions' seeds derive from")
    p.add_argument("--batch", type=checks.whole(1), default=None, help="missions per task")
    p.add_argument("--goal-deg-h", type=checks.POSITIVE, default=0.8, help="drift goal (SPEC 1: 0.8 deg/h)")
    p.add_argument("--confidence", type=checks.number(0.0, 1.0, lo_open=True, hi_open=True), default=0.95)
    cluster = p.add_argument_group("the Dask cluster")
    where = cluster.add_mutually_exclusive_group()
    where.add_argument("--scheduler", default=None, metavar="ADDRESS", help="a running scheduler (tcp://HOST:8786)")
    where.add_argument(
        "--dashboard", default=":8787", help="the local cluster's dashboard address (none: no dashboard)"
    )
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=sweep)


def add_parsers(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    st = sub.add_parser("study", help="the report's studies and a Monte Carlo sweep, through the loop")
    studies = st.add_subparsers(dest="study", required=True, metavar="section3|section4|sweep")
    _add_section3(studies)
    _add_section4(studies)
    _add_sweep(studies)
