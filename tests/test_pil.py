"""Processor in the loop: the firmware in QEMU on its serial link (SLCAN), python-can's own slcan
interface against it, bad input on the link, and the cost of an update on the target.

(`make pil` runs the Section 4 motion through it with `bench run --pil`; `make test-target` replays the
shared vectors on each target build.)"""

from __future__ import annotations

import socket
import subprocess
from collections.abc import Iterator
from pathlib import Path

import can
import pytest

from bench.apps import perf_pil
from bench.contract import dbc
from bench.paths import BUILD
from bench.unit.pil import FIRMWARE, PilUnit
from conftest import execute, load_scenario

pytestmark = [pytest.mark.target, pytest.mark.slow]

COUNTERS = dbc.load().get_message_by_name("HC_COUNTERS")


@pytest.fixture(autouse=True)
def built() -> None:
    """The firmware images and the cost model's builds: `make test-pil` makes them (this file needs them)."""
    missing = [
        p.name for cpu in perf_pil.CPUS for p in (BUILD / f"fw_{cpu}.elf", BUILD / f"perf_{cpu}.elf") if not p.exists()
    ]
    if missing:
        pytest.fail(f"{', '.join(missing)}: not built (run make test-pil, which builds them and runs this file)")


LINK_ERRORS = dbc.choice_value("HC_COUNTERS", "COUNTER_ID", "LINK_ERRORS")


@pytest.fixture
def unit() -> Iterator[PilUnit]:
    u = PilUnit(FIRMWARE)
    try:
        yield u
    finally:
        u.stop()


class Link:
    """The serial link as bytes: what a USB-serial adapter's host side sees."""

    def __init__(self, unit: PilUnit) -> None:
        self.sock = socket.create_connection(("127.0.0.1", unit.port), timeout=10.0)
        self.buf = b""

    def send(self, data: bytes) -> None:
        self.sock.sendall(data)

    def line(self) -> bytes:
        """The next answer: up to and with its CR, or a BEL."""
        while True:
            for i, b in enumerate(self.buf):
                if b in (0x0D, 0x07):
                    out, self.buf = self.buf[: i + 1], self.buf[i + 1 :]
                    return out
            chunk = self.sock.recv(4096)
            assert chunk, "the firmware closed the link"
            self.buf += chunk

    def answer(self, data: bytes) -> bytes:
        """Send a line and return the firmware's answer to it (its own frames in between set aside)."""
        self.send(data)
        while True:
            got = self.line()
            if not got.startswith((b"t", b"T")):
                return got

    def counter(self, counter_id: int) -> int:
        """The value of a counter as the unit reports it in its next HC_COUNTERS round (every second)."""
        while True:
            got = self.line()
            if got.startswith(b"t" + f"{COUNTERS.frame_id:03X}".encode()):
                data = bytes.fromhex(got[5:-1].decode())
                sig = dbc.decode(COUNTERS, data)
                if int(sig["COUNTER_ID"]) == counter_id:
                    return int(sig["COUNTER_VALUE"])

    def close(self) -> None:
        self.sock.close()


def test_python_cans_slcan_interface_opens_and_queries_the_firmware(unit: PilUnit) -> None:
    from can.interfaces.slcan import slcanBus

    bus = can.Bus(interface="slcan", channel=unit.url, sleep_after_open=0.0, bitrate=500000)
    try:
        assert isinstance(bus, slcanBus)
        assert bus.get_version(5.0) == (10, 13)
        assert bus.get_serial_number(5.0) == "HC01"
        heartbeat = dbc.load().get_message_by_name("HC_HEARTBEAT").frame_id
        got = [bus.recv(2.0) for _ in range(40)]  # its own frames, heartbeat among them
        assert heartbeat in {m.arbitration_id for m in got if m is not None}
    finally:
        bus.shutdown()


BAD_LINES = [
    (b"\x00\xff\x13garbage\r", "garbage bytes"),
    (b"t" + b"1" * 100 + b"\r", "an over-long line"),
    (b"t10080011223344556G\r", "a bad hex digit"),
    (b"t1008001122334455667t1008001122334455667\r", "a lost CR between two frames"),
    (b"t1009001122334455667788\r", "a DLC over 8"),
    (b"t10080011\r", "a frame shorter than its DLC"),
    (b"t8008001122334455667\r", "an 11-bit id over 0x7FF"),
    (b"Q\r", "an unknown command"),
    (b"S9\r", "a bitrate code out of range"),
]


def test_bad_lines_are_answered_with_bel_and_counted_and_the_link_goes_on(unit: PilUnit) -> None:
    link = Link(unit)
    try:
        assert link.answer(b"t1000\r") == b"\x07"  # a frame while closed is refused
        assert link.answer(b"O\r") == b"\r"
        for line, what in BAD_LINES:
            assert link.answer(line) == b"\x07", what
            assert link.answer(b"V\r") == b"V1013\r", f"after {what}"  # the firmware still answers at once
        assert link.answer(b"t6AB0\r") == b"z\r"  # a good frame (an id the unit does not take) is acknowledged
        assert link.answer(b"r1238\r") == b"z\r"  # a remote frame too (counted by the unit as on a bus)
        assert link.counter(LINK_ERRORS) == 1 + len(BAD_LINES)
        assert link.counter(dbc.choice_value("HC_COUNTERS", "COUNTER_ID", "UNKNOWN_ID")) == 1
        assert link.counter(dbc.choice_value("HC_COUNTERS", "COUNTER_ID", "REJECTED_REMOTE")) == 1
        assert link.answer(b"C\r") == b"\r"
    finally:
        link.close()
    assert unit.alive()


def test_the_firmware_has_no_heap_and_fits_a_small_part() -> None:
    for cpu in perf_pil.CPUS:
        elf = BUILD / f"fw_{cpu}.elf"
        out = subprocess.run(["arm-none-eabi-nm", str(elf)], capture_output=True, text=True, check=True).stdout
        names = {line.split()[-1] for line in out.splitlines()}
        assert not names & {"malloc", "_malloc_r", "free", "_sbrk", "_sbrk_r", "printf"}, cpu
        size = perf_pil.size(elf)
        assert size["flash_bytes"] < 64 * 1024 and size["ram_bytes"] < 4 * 1024, (cpu, size)


def test_cycle_model_of_known_instructions() -> None:
    c = perf_pil.cost
    assert c("m0plus", 0x4340, 0) == (1, 0)  # MULS: the single-cycle multiplier
    assert c("m0plus", 0x6808, 0) == (2, 0)  # LDR r0, [r1]
    assert c("m0plus", 0xB5F0, 0) == (6, 0)  # PUSH {r4-r7, lr}: 1 + 5
    assert c("m0plus", 0xBDF0, 0) == (6, 2)  # POP {r4-r7, pc}: 1 + 5, and the branch
    assert c("m0plus", 0xD001, 0) == (1, 1)  # BEQ: 2 if taken
    assert c("m0plus", 0xF000, 0xF800) == (3, 0)  # BL
    assert c("m4f", 0xFBB0, 0xF0F1) == (12, 0)  # UDIV: its worst case
    assert c("m4f", 0xEE20, 0x0A01) == (1, 0)  # VMUL.F32
    assert c("m4f", 0xEE80, 0x0A01) == (14, 0)  # VDIV.F32
    assert c("m4f", 0xEEB1, 0x0AC0) == (14, 0)  # VSQRT.F32
    assert c("m4f", 0xEE00, 0x0A01) == (3, 0)  # VMLA.F32
    assert c("m4f", 0xED90, 0x0A00) == (2, 0)  # VLDR


def test_the_reports_unit_on_a_16_bit_class_part_fits_a_quarter_of_its_10_ms() -> None:
    """Second order in 32-bit fixed point on a Cortex-M0+ at 16 MHz: at most 25 % of the sample, counted
    the same twice (instructions, not time)."""
    counts = []
    for _ in range(2):
        t = perf_pil.Target("m0plus")
        assert t.call("perf_setup", 1, 2) == 0  # second_order, fixed32
        counts.append(t.count("perf_update", 0, 8, lambda r: r == 1))
    assert counts[0] == counts[1]
    share = counts[0].cycles / (16e6 * perf_pil.SAMPLE_S)
    assert 0.05 < share <= 0.25, share


def test_the_firmware_computes_what_the_host_core_computes(tmp_path: Path) -> None:
    """The Section 4 motion over the serial link to the M3 firmware and in-process to the host's core:
    the same errors to the bit (soft-float double on the target is IEEE double)."""
    from bench.apps import session
    from bench.cli import bus as buses
    from bench.unit.direct import DirectBus

    scn = load_scenario("section4", 10.0)
    with buses.pil(FIRMWARE) as (bus, clock, _restart, alive):
        target = session.execute(scn, bus, session.Options(stem=tmp_path / "pil", rrd=False), clock=clock,
                                 unit_alive=alive)  # fmt: skip
    host = execute(scn, DirectBus(), session.Options(stem=None, channel="in-process", rrd=False))
    assert target.verdict == host.verdict == "pass", target.failures
    assert target.replies == target.frames_sent == scn.n_samples + 1
    for name in ("final_heading_error_deg", "max_abs_heading_error_deg", "final_tilt_error_deg", "drift_deg_h"):
        assert getattr(target, name) == getattr(host, name), name
    assert (tmp_path / "pil.log").stat().st_size > 0  # the trace of the serial run
