"""``bench replay STEM.log``: the monitor again, offline, on a run's trace; the live summary compared."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from bench.apps import replay as replay_mod
from bench.judge.verdict import EXIT_CODES, Outcome, exit_code
from bench.output import report


def replay(args: argparse.Namespace) -> int:
    trace = Path(args.trace)
    rrd = Path(args.rrd) if args.rrd else trace.with_suffix(".replay.rrd")
    summary = replay_mod.replay(trace, rrd)
    print(report.text(summary))
    print(f"recording: {rrd}")
    live_path = trace.with_suffix(".json")
    if live_path.is_file():
        differ = summary.differences(json.loads(live_path.read_text()))
        print("the live run's summary: " + (f"DIFFERENT in {', '.join(differ)}" if differ else "reproduced"))
        if differ:
            return EXIT_CODES[Outcome.ERROR]  # the evidence does not hold: the bench's failure
    if args.json:
        report.write_json(Path(args.json), summary.to_dict())
    return exit_code(summary.verdict)


def add_parsers(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    rp = sub.add_parser("replay", help="re-run the monitor offline from a run's trace")
    rp.add_argument("trace", help="STEM.log of a run (STEM.manifest.json beside it)")
    rp.add_argument("--rrd", default=None, help="recording of the replay (default: STEM.replay.rrd)")
    rp.add_argument("--json", default=None)
    rp.set_defaults(func=replay)
