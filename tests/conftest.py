"""Shared fixtures: the database, scenarios, an in-process unit on a virtual bus, a leak check."""

from __future__ import annotations

import dataclasses
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import can
import pytest

from bench.contract.unit_config import UnitConfig
from bench.judge.summary import RunSummary
from bench.loop.clock import SimClock, WallClock
from bench.model import scenario
from bench.unit.direct import DirectBus, VirtualUnit

ROOT = Path(__file__).resolve().parent.parent
SCENARIOS = ROOT / "scenarios"
VECTORS = ROOT / "tests" / "vectors"
UNIT_FIELDS = {f.name for f in dataclasses.fields(UnitConfig)}


def load_scenario(name: str, duration_s: float | None = None, **changes: Any) -> scenario.Scenario:
    scn = scenario.load(SCENARIOS / f"{name}.toml")
    if duration_s is not None:
        scn = scenario.with_duration(scn, duration_s)
    unit = {k: v for k, v in changes.items() if k in UNIT_FIELDS}  # [unit]'s keys change scn.unit
    scn = scn.with_unit(**unit) if unit else scn
    rest = {k: v for k, v in changes.items() if k not in UNIT_FIELDS}
    return dataclasses.replace(scn, **rest) if rest else scn


def bad_frames(seq: int) -> tuple[can.Message, can.Message, can.Message]:
    """An INTEG_COUNTS frame with a bad CRC, one too short, and a frame of an id the unit does not know."""
    from bench.loop.link import CanLink

    good = CanLink(None).frame("INTEG_COUNTS", COUNT_X=0, COUNT_Y=0, COUNT_Z=0, SEQUENCE=seq)
    data = bytes(good.data)
    bad_crc = can.Message(
        arbitration_id=good.arbitration_id, data=data[:7] + bytes([data[7] ^ 0x5A]), is_extended_id=False
    )
    short = can.Message(arbitration_id=good.arbitration_id, data=data[:5], is_extended_id=False)
    unknown = can.Message(arbitration_id=0x6AB, data=bytes(8), is_extended_id=False)
    return bad_crc, short, unknown


class SilentBus(can.BusABC):
    """A bus where nobody answers: each receive lets its timeout pass on ``clock``."""

    def __init__(self, clock: SimClock) -> None:
        super().__init__(channel="silent")
        self.clock = clock
        self.channel_info = "a silent bus"

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        pass

    def recv(self, timeout: float | None = None) -> can.Message | None:
        self.clock.sleep(timeout or 0.0)
        return None

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        return self.recv(timeout), False


@pytest.fixture(autouse=True)
def no_leaked_threads() -> Iterator[None]:
    """Every test must stop the threads it starts (python-can's conftest does the same for buses)."""
    before = {t.ident for t in threading.enumerate()}
    yield
    deadline = time.monotonic() + 2.0
    while time.monotonic() < deadline:
        leaked = [t for t in threading.enumerate() if t.ident not in before and t.is_alive()]
        if not leaked:
            return
        time.sleep(0.01)
    pytest.fail(f"threads leaked: {[t.name for t in leaked]}")


@pytest.fixture
def unit_bus() -> Iterator[tuple[can.BusABC, VirtualUnit]]:
    """The bench's end of a virtual bus, with the C core answering in-process on the other end."""
    channel = f"test-{time.monotonic_ns()}"
    unit = VirtualUnit(can.Bus(interface="virtual", channel=channel)).start()
    bus = can.Bus(interface="virtual", channel=channel)
    try:
        yield bus, unit
    finally:
        bus.shutdown()
        unit.stop()
    assert not unit.errors, unit.errors


@pytest.fixture
def direct() -> Iterator[DirectBus]:
    """The C core in-process behind a bus, on a simulated clock (``direct.clock``)."""
    bus = DirectBus()
    try:
        yield bus
    finally:
        bus.shutdown()


def execute(scn: scenario.Scenario, bus: can.BusABC, opts: Any, **kw: Any) -> RunSummary:
    """``session.execute`` on the clock of ``bus`` (simulated for an in-process or silent bus), which it
    then shuts down; a :class:`DirectBus` can be restarted by the restart fault."""
    from bench.apps import session

    if isinstance(bus, DirectBus):
        kw.setdefault("clock", bus.clock)
        kw.setdefault("restart_unit", bus.restart)
    elif isinstance(bus, SilentBus):
        kw.setdefault("clock", bus.clock)
    else:
        kw.setdefault("clock", WallClock())
    try:
        return session.execute(scn, bus, opts, **kw)
    finally:
        bus.shutdown()
