"""The bench's end of the loop, for the commands: the one place a bus is built and a unit started.

Each yields ``(bus, clock, restart_unit)``: a python-can bus on the wall clock (with the
``hc_unit`` process when one is named), or the C core in-process on a simulated clock.
"""

from __future__ import annotations

import argparse
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import can

from bench.errors import BenchError
from bench.loop.clock import WallClock
from bench.paths import BUILD
from bench.unit.direct import Loop, in_process
from bench.unit.process import unit_process

__all__ = ["Loop", "bus_kwargs", "in_process", "python_can", "socketcan_unit"]


@contextmanager
def python_can(kwargs: dict[str, Any], unit_exe: str | None = None) -> Iterator[Loop]:
    """A python-can bus (``can.Bus(**kwargs)``), with the unit binary started on its channel if given."""
    with unit_process(unit_exe, str(kwargs.get("channel"))) as proc:
        try:
            bus = can.Bus(**kwargs)
        except (can.CanError, OSError, ValueError, ImportError) as exc:
            raise BenchError(f"cannot open {kwargs.get('interface')} channel {kwargs.get('channel')}: {exc}") from exc
        try:
            yield bus, WallClock(), proc.restart if proc is not None else None
        finally:
            bus.shutdown()


def socketcan_unit(channel: str) -> Any:
    """``build/hc_unit`` on SocketCAN ``channel`` (the studies' ``--bus``); picklable for worker processes."""
    return python_can({"interface": "socketcan", "channel": channel, "ignore_config": True}, str(BUILD / "hc_unit"))


def bus_kwargs(args: argparse.Namespace) -> dict[str, Any]:
    """python-can's keyword arguments from the command line (``--bus-config FILE``: its [default] section)."""
    kwargs: dict[str, Any] = {"interface": args.interface, "channel": args.channel, "ignore_config": True}
    if args.bitrate:
        kwargs["bitrate"] = args.bitrate
    if getattr(args, "bus_config", None):
        if not Path(args.bus_config).is_file():
            raise BenchError(f"{args.bus_config}: no such python-can configuration file")
        kwargs = {**can.util.load_file_config(args.bus_config), "ignore_config": True}
    return kwargs
