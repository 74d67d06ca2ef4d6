"""``bench study section3|section4|sweep``: the report's studies and a Monte Carlo sweep, through the loop."""

from __future__ import annotations

import argparse
import functools
import sys
import time
from pathlib import Path

from bench.apps import section3
from bench.apps import study as study_app
from bench.cli import checks
from bench.cli.bus import socketcan_unit
from bench.contract.names import ALGORITHM
from bench.errors import BenchError
from bench.judge.verdict import EXIT_CODES, Outcome
from bench.paths import RUNS


def study(args: argparse.Namespace) -> int:
    if args.study == "sweep":
        return sweep(args)
    out = Path(args.out) if args.out else RUNS / f"{args.study}-{time.strftime('%Y%m%d-%H%M%S')}"
    loop = functools.partial(socketcan_unit, args.bus) if args.bus else None
    t0 = time.perf_counter()
    code = 0
    if args.study != "sweep" and args.scenario:
        raise BenchError(f"study {args.study}: takes no scenario (got {args.scenario!r})")
    if args.study == "section3":
        rows = section3.run(
            out,
            loop,
            args.cases,
            args.duration_s,
            args.workers,
            threshold_lsb=args.threshold_lsb,
            count_correction=args.count_correction or None,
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
        code = EXIT_CODES[Outcome.FAIL] if bad else EXIT_CODES[Outcome.PASS]  # the reproduction's verdict
    elif args.study == "section4":
        _, text = study_app.section4(out, loop, args.duration_s or 1800.0, args.workers, states=args.states)
        print(text)
    print(f"written to {out}")
    return code


def sweep(args: argparse.Namespace) -> int:
    """Every argument checked and the scheduler reached before a mission is flown."""
    from bench.apps import sweep as sweep_app

    if not args.scenario:
        raise BenchError("study sweep: give a scenario (e.g. scenarios/report_3_4_4.toml)")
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
        outcome = sweep_app.run(sw, out, client, progress=not args.quiet)
    except KeyboardInterrupt:
        print(f"sweep: the finished tasks' missions are kept in {out}/parts: the same command resumes", file=sys.stderr)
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


def add_parsers(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    st = sub.add_parser("study", help="the report's studies and a Monte Carlo sweep, through the loop")
    st.add_argument("study", choices=("section3", "section4", "sweep"))
    st.add_argument("scenario", nargs="?", default=None, help="sweep: scenario file[:variant]")
    st.add_argument("--out", default=None, help="output folder (default: a new one under runs/)")
    st.add_argument(
        "-c",
        "--channel",
        "--bus",
        dest="bus",
        default=None,
        metavar="CHANNEL",
        help="over SocketCAN to build/hc_unit on this channel (e.g. vcan0)",
    )
    st.add_argument("--cases", nargs="+", default=None, help="section3: only these cases, e.g. 3.4.1(b)")
    st.add_argument(
        "--threshold-lsb",
        type=checks.number(0.05, 1.0),
        default=None,
        help="section3: the integrators' pulse threshold for the integrator column (the report's 1; 0.5 rounds)",
    )
    st.add_argument(
        "--states",
        type=checks.whole(0, 1000),
        default=0,
        help="section4: also the error at the end as mean and rms over N starting integrator states",
    )
    st.add_argument(
        "--count-correction",
        action="store_true",
        help="section3: the unit reads its counts 1/2 LSB ahead in the direction of each axis's last pulse",
    )
    st.add_argument("--duration-s", type=checks.POSITIVE, default=None, help="shorten the mission (tests, quick looks)")
    st.add_argument("--workers", type=checks.whole(1, 256), default=None, help="processes (default: the cores)")
    st.add_argument("--algorithm", default=None, choices=ALGORITHM.names(), help="sweep: the unit's algorithm")
    st.add_argument("--runs", type=checks.whole(1), default=200, help="sweep: missions per grid point")
    st.add_argument(
        "--grid",
        action="append",
        default=None,
        metavar="KEY=V1,V2,...",
        help="sweep: a grid axis (repeat for more); keys: one-sigmas "
        "bias_deg_h, scale_factor, asymmetry, nonlinearity, bias_drift_deg_h_h, their multiplier scale, "
        "and algorithm, arithmetic (default: scale=0.1,0.25,0.5,1,2)",
    )
    st.add_argument("--seed", type=checks.whole(0), default=0, help="sweep: the seed missions' seeds derive from")
    st.add_argument(
        "--scheduler", default=None, metavar="ADDRESS", help="sweep: a running Dask scheduler (tcp://HOST:8786)"
    )
    st.add_argument(
        "--dashboard", default=":8787", help="sweep: the local cluster's dashboard address (none: no dashboard)"
    )
    st.add_argument("--batch", type=checks.whole(1), default=None, help="sweep: missions per task")
    st.add_argument("--quiet", action="store_true", help="sweep: no progress bar")
    st.add_argument("--goal-deg-h", type=checks.POSITIVE, default=0.8, help="sweep: drift goal (SPEC 1: 0.8 deg/h)")
    st.add_argument("--confidence", type=checks.number(0.0, 1.0, lo_open=True, hi_open=True), default=0.95)
    st.set_defaults(func=study)
