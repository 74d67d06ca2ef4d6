"""``bench replay STEM.log``: the monitor again, offline, on a run's trace; the live summary compared."""

from __future__ import annotations

import argparse
from pathlib import Path

from bench.apps import replay as replay_mod
from bench.cli import checks
from bench.errors import ScenarioError
from bench.judge.verdict import exit_code
from bench.model import files
from bench.output import report


def replay(args: argparse.Namespace) -> int:
    """The replay's summary, judged like the live run's; a live summary beside the trace that is damaged, or
    that the replay does not reproduce, makes the verdict ERROR (the evidence does not hold: the bench's)."""
    trace = Path(args.trace)
    rrd = Path(args.rrd) if args.rrd else trace.with_suffix(".replay.rrd")
    summary = replay_mod.replay(trace, rrd)
    live_path = trace.with_suffix(".json")
    said = ""
    if live_path.exists():
        try:
            live = files.read_json(live_path, "the live run's summary (JSON)")
            if not isinstance(live, dict):
                raise ScenarioError(f"{live_path}: expected a run's summary (a JSON object)")
            differ = summary.differences(live)
        except (ScenarioError, TypeError, ValueError) as exc:
            summary.errors.insert(0, f"the live run's summary is damaged: {exc}")
            said = "the live run's summary: DAMAGED"
        else:
            said = "the live run's summary: " + (f"DIFFERENT in {', '.join(differ)}" if differ else "reproduced")
            if differ:
                summary.errors.insert(0, f"the replay does not reproduce the live run's summary in {', '.join(differ)}")
        summary.settle()
    print(report.text(summary))
    print(f"recording: {rrd}")
    if said:
        print(said)
    if args.json:
        report.write_json(Path(args.json), summary.to_dict())
    return exit_code(summary.verdict)


def add_parsers(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    rp = sub.add_parser("replay", help="re-run the monitor offline from a run's trace")
    rp.add_argument("trace", help="STEM.log, STEM.blf or STEM.mf4 of a run (STEM.manifest.json beside it)")
    rp.add_argument(
        "--rrd", type=checks.writable_file, default=None, help="recording of the replay (default: STEM.replay.rrd)"
    )
    rp.add_argument("--json", type=checks.writable_file, default=None, help="write the replay's summary here")
    rp.set_defaults(func=replay)
