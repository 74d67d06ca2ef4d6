"""The unit as firmware on an emulated processor (processor in the loop): ``build/fw_m3.elf`` (the core
behind an SLCAN serial link, firmware_stub/target) on QEMU's ``mps2-an385`` (Cortex-M3), its UART0 a TCP
socket on 127.0.0.1 that python-can's own ``slcan`` interface opens as ``socket://127.0.0.1:PORT``.

QEMU's socket takes one client at a time and is told ``nodelay=on`` (without it Nagle's algorithm and
delayed ACKs hold each round trip ~43 ms: ../shared/PIL.md)."""

from __future__ import annotations

import shutil
import socket
import subprocess
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from bench.errors import UnitError
from bench.paths import BUILD

FIRMWARE = BUILD / "fw_m3.elf"
BOARDS = {"m3": "mps2-an385", "m0plus": "mps2-an385", "m4f": "mps2-an386"}  # (the M3 runs Thumb-1 code too)


def board_for(elf: Path) -> str:
    """The QEMU board of a firmware image by its name (``fw_VARIANT.elf``); the M3's for any other."""
    return BOARDS.get(elf.stem.removeprefix("fw_"), BOARDS["m3"])


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def qemu_command(elf: Path, port: int) -> list[str]:
    return [
        "qemu-system-arm",
        "-M",
        board_for(elf),
        "-nographic",
        "-monitor",
        "none",
        "-kernel",
        str(elf),
        "-chardev",
        f"socket,id=link,host=127.0.0.1,port={port},server=on,wait=off,nodelay=on",
        "-serial",
        "chardev:link",
    ]


class PilUnit:
    """QEMU running the firmware, its serial link listening on ``self.url``."""

    def __init__(self, elf: Path, start_timeout_s: float = 20.0) -> None:
        if not elf.exists():
            raise UnitError(f"{elf}: no such firmware image (run make {elf.relative_to(BUILD.parent)})")
        if shutil.which("qemu-system-arm") is None:
            raise UnitError("qemu-system-arm: not installed (run make deps)")
        self.elf = elf
        self.port = free_port()
        self.url = f"socket://127.0.0.1:{self.port}"
        self.proc = subprocess.Popen(qemu_command(elf, self.port), stdin=subprocess.DEVNULL,
                                     stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)  # fmt: skip
        deadline = time.monotonic() + start_timeout_s
        while not self._listening():  # QEMU's socket is up once it accepts (that first client leaves at once)
            if self.proc.poll() is not None:
                err = self.proc.stderr.read().decode(errors="replace").strip() if self.proc.stderr else ""
                raise UnitError(f"qemu-system-arm {elf}: exited with status {self.proc.returncode}: {err}")
            if time.monotonic() > deadline:
                self.stop()
                raise UnitError(f"qemu-system-arm {elf}: its serial socket did not open in {start_timeout_s:g} s")
            time.sleep(0.02)

    def _listening(self) -> bool:
        try:
            socket.create_connection(("127.0.0.1", self.port), timeout=0.5).close()
        except OSError:
            return False
        return True

    def alive(self) -> bool:
        return self.proc.poll() is None

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=5)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        if self.proc.stderr is not None:
            self.proc.stderr.close()


@contextmanager
def pil_unit(elf: Path = FIRMWARE) -> Iterator[PilUnit]:
    unit = PilUnit(elf)
    try:
        yield unit
    finally:
        unit.stop()
