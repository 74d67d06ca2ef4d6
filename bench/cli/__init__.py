"""The ``bench`` command, one file per subcommand; the only place a bus is built or a process started.

    bench run SCENARIO [--channel vcan0] [--unit build/hc_unit] [--in-process] ...   (cli/run.py)
    bench operate SCENARIO [--interface socketcan --channel can0 | --bus-config FILE] ...
    bench replay STEM.log                                                              (cli/replay.py)
    bench review FILE.rrd [--web]                                                      (cli/review.py)
    bench perf [coning|loop|truth|all|vcan|sweep] [--json FILE]                        (cli/perf.py)
    bench study section3|section4|sweep ...                                            (cli/study.py)
    bench vectors [DIR]                                                                (cli/vectors.py)
    bench campaign [CAMPAIGN.toml] [--out DIR] [--quick]; bench mutate [--seeds 2,3,4]; bench coverage (cli/campaign.py)
    bench search SCENARIO --vary KEY=LO:HI ... [--requirement ID | --stl FORMULA]       (cli/search.py)
    bench schema scenario|campaign|equivalent|bus-config|manifest [--out FILE]         (cli/schema.py)

Exit codes of a run (``run``, ``operate``, ``replay``; bench.judge.verdict): 0 PASS, 1 FAIL (the unit),
3 INCONCLUSIVE (the bench could not hold a condition; it says which), 4 ERROR (the bench, bus or link
failed); 2 a refused command line or input: one ``error: ...`` line before anything is sent
(``--debug`` shows the traceback); 130 interrupted.
"""

from __future__ import annotations

import argparse
import signal
import sys
import threading

from bench.cli import campaign, perf, replay, review, run, schema, search, study, vectors
from bench.errors import BenchError, LinkError
from bench.judge.verdict import EXIT_CODES, EXIT_USAGE, Outcome


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="bench", description="HIL bench for strapdown heading computers over CAN")
    p.add_argument("--debug", action="store_true", help="show tracebacks")
    sub = p.add_subparsers(dest="cmd", required=True)
    for module in (run, replay, review, perf, study, vectors, campaign, search, schema):
        module.add_parsers(sub)
    return p


def _terminated(signum: int, frame: object) -> None:
    raise KeyboardInterrupt  # SIGTERM (a CI job cancelled, ``timeout``, kill) ends a command as Ctrl-C does


def main(argv: list[str] | None = None) -> int:
    args = parser().parse_args(argv)
    args.argv = list(sys.argv[1:] if argv is None else argv)  # the command as given (a campaign records it)
    # asked to stop, a command stops as when interrupted: a run's files closed and its summary written, a
    # campaign's or a mutation score's Dask workers shut down (killed outright they went on computing)
    before = (
        signal.signal(signal.SIGTERM, _terminated) if threading.current_thread() is threading.main_thread() else None
    )
    try:
        return _main(args)
    finally:
        if before is not None:
            signal.signal(signal.SIGTERM, before)


def _main(args: argparse.Namespace) -> int:
    try:
        return int(args.func(args))
    except LinkError as exc:  # the bus or the link failed before a run could begin
        if args.debug:
            raise
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_CODES[Outcome.ERROR]
    except BenchError as exc:
        if args.debug:
            raise
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        if args.debug:
            raise
        print("error: interrupted (what was written is kept: a run's files, a study's finished rows)", file=sys.stderr)
        return 130
    except OSError as exc:  # a file or device the bench could not use
        if args.debug:
            raise
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_CODES[Outcome.ERROR]


if __name__ == "__main__":
    raise SystemExit(main())
