"""The bench's end of the loop, for the commands: the one place a python-can bus is built and a unit started.

The bus options are python-can's own (``can.cli.add_bus_arguments``: ``-i/-c/-b``, ``--fd``,
``--data-bitrate``, ``--timing``, ``--bus-kwargs``), and what they leave open comes from
python-can's configuration as every python-can tool reads it (``CAN_INTERFACE``/``CAN_CHANNEL``,
``~/.canrc``, ``can.ini``), or from ``--bus-config FILE``; with nothing anywhere, the command's
default (socketcan on vcan0 for ``run``). The configuration is resolved before the unit is started,
so the unit listens where the bench talks, and the summary names what was opened.
"""

from __future__ import annotations

import argparse
import configparser
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import can
import can.cli

from bench.cli import checks
from bench.errors import BenchError, LinkError
from bench.loop.clock import WallClock
from bench.model import files, inputs
from bench.paths import BUILD
from bench.unit.direct import Loop, in_process
from bench.unit.process import unit_process

__all__ = [
    "Loop",
    "add_arguments",
    "add_unit_arguments",
    "check_unit_arguments",
    "in_process",
    "python_can",
    "resolve",
    "socketcan_unit",
]

BUS_KEYS = ("channel", "interface", "bitrate", "fd", "data_bitrate", "timing")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    can.cli.add_bus_arguments(parser)
    what = "a python-can configuration file (its [default] section) for what the options above leave open"
    parser.add_argument("--bus-config", metavar="FILE", type=checks.existing_file, help=what)


def add_unit_arguments(parser: argparse.ArgumentParser, each: str) -> None:
    """Where the unit is: python-can's bus options (and ``--unit EXE`` started on that channel for ``each``),
    ``--in-process`` (the C core on a simulated clock) or ``--pil [ELF]`` (the firmware in QEMU)."""
    add_arguments(parser)
    where = parser.add_argument_group("the unit").add_mutually_exclusive_group()
    where.add_argument(
        "--unit",
        default=None,
        metavar="EXE",
        type=checks.executable,
        help=f"start this unit binary on the channel for {each}",
    )
    where.add_argument("--in-process", action="store_true", help="no bus: the same frames to the C core in-process")
    where.add_argument(
        "--pil",
        nargs="?",
        const="build/fw_m3.elf",
        default=None,
        metavar="ELF",
        help="processor in the loop: start QEMU with this firmware (default build/fw_m3.elf, Cortex-M3) "
        "and talk to it with python-can's slcan interface",
    )


def check_unit_arguments(args: argparse.Namespace) -> None:
    """One place for the unit: refused before anything is read or sent."""
    if args.in_process and (given(args) or args.bus_config):
        raise BenchError("--in-process: no bus and no unit process; drop the bus options")
    if args.pil and (given(args) or args.bus_config):
        raise BenchError("--pil: the bus is QEMU's serial link (slcan); drop the bus options")
    if args.pil and not Path(args.pil).is_file():
        raise BenchError(f"--pil {args.pil}: no such firmware image (run make {args.pil})")
    if args.pil:
        why = arm_elf_problem(Path(args.pil))
        if why:
            raise BenchError(f"--pil {args.pil}: {why}")
    if getattr(args, "bus_config", None):
        read_bus_config(Path(args.bus_config))


def arm_elf_problem(path: Path) -> str:
    """Why ``path`` is no 32-bit little-endian ARM ELF executable QEMU's Cortex-M boards can run ("" if it is)."""
    try:
        with path.open("rb") as f:
            head = f.read(20)
    except OSError as exc:
        return f"cannot read: {exc.strerror}"
    if head[:4] != b"\x7fELF":
        return "not an ELF image (expected the firmware, e.g. build/fw_m3.elf)"
    if len(head) < 20 or head[4] != 1 or head[5] != 1:
        return "not a 32-bit little-endian ELF image (expected a Cortex-M firmware)"
    if int.from_bytes(head[16:18], "little") != 2 or int.from_bytes(head[18:20], "little") != 40:
        return "not an ARM executable (expected a Cortex-M firmware: e_type EXEC, e_machine ARM)"
    return ""


def read_bus_config(path: Path) -> dict[str, Any]:
    """A python-can configuration file's [default] section, checked as a
    :class:`~bench.model.inputs.BusSection` (read bounded, as every input file is)."""
    text = files.read_text(path, "a python-can configuration file (INI)")
    parser = configparser.ConfigParser(interpolation=None)
    try:
        parser.read_string(text, source=str(path))
    except configparser.Error as exc:
        raise BenchError(files.bounded(f"{path}: not a python-can configuration file ({exc})")) from None
    if not parser.has_section("default"):
        raise BenchError(f"{path}: no [default] section (python-can reads the bus from there)")
    section = dict(parser["default"])
    files.validate(inputs.BusSection, section, f"{path} [default]")
    return section


def given(args: argparse.Namespace) -> dict[str, Any]:
    """The bus options given on the command line (None and False left out)."""
    out: dict[str, Any] = {k: getattr(args, k) for k in BUS_KEYS if getattr(args, k, None) not in (None, False)}
    out.update(getattr(args, "bus_kwargs", None) or {})
    return out


def resolve(args: argparse.Namespace, default_channel: str) -> dict[str, Any]:
    """python-can's configuration for this command line: the options, then the environment and the
    configuration files (or ``--bus-config``), then ``socketcan`` on ``default_channel``."""
    config = given(args)
    path = getattr(args, "bus_config", None)
    if path is not None:
        read_bus_config(Path(path))
    try:
        resolved = dict(can.util.load_config(path=path, config=config))
    except can.CanInterfaceNotImplementedError as exc:
        if "interface" in config or path is not None:
            raise BenchError(f"{path or 'the bus options'}: {exc}") from exc
        resolved = dict(can.util.load_config(config={"interface": "socketcan", "channel": default_channel, **config}))
    except (ValueError, KeyError, OSError) as exc:
        raise BenchError(f"{path or 'python-can configuration'}: {exc}") from exc
    if resolved.get("channel") is None:
        resolved["channel"] = default_channel
    return resolved


@contextmanager
def python_can(config: dict[str, Any], unit_exe: str | None = None) -> Iterator[Loop]:
    """A python-can bus (``can.Bus(**config)``), with the unit binary started on its channel if given."""
    with unit_process(unit_exe, str(config.get("channel"))) as proc:
        try:
            bus = can.Bus(**config, ignore_config=True)
        except (can.CanError, OSError, ValueError, ImportError, TypeError) as exc:
            raise LinkError(f"cannot open {config.get('interface')} channel {config.get('channel')}: {exc}") from exc
        if config.get("interface") == "socketcan":
            from bench.loop.exchange import watch_drops

            watch_drops(bus.fileno())  # from the start: the bench's socket says what it drops, and holds more
        try:
            if proc is None:
                yield bus, WallClock(), None, None
            else:
                yield bus, WallClock(), proc.restart, proc.alive
        finally:
            bus.shutdown()


@contextmanager
def pil(elf: Path) -> Iterator[Loop]:
    """The firmware on QEMU (bench.unit.pil), reached through python-can's ``slcan`` interface."""
    from bench.unit.pil import pil_unit

    with pil_unit(elf) as unit:
        config = {"interface": "slcan", "channel": unit.url, "sleep_after_open": 0.0}
        with python_can(config) as (bus, clock, _restart, _alive):
            yield bus, clock, None, unit.alive


def socketcan_unit(channel: str) -> Any:
    """``build/hc_unit`` on SocketCAN ``channel`` (the studies' ``--bus``); picklable for worker processes."""
    return python_can({"interface": "socketcan", "channel": channel}, str(BUILD / "hc_unit"))
