"""The C programs' command lines: the unit's SocketCAN shell (build/hc_unit) and the bench's raw exchange
(build/hcx_raw) refuse bad arguments with one line naming what is wrong, before any socket is used (so
these run where the kernel has no CAN too). Both set their socket up with firmware_stub/shell/can_raw.c."""

from __future__ import annotations

import subprocess
from pathlib import Path

import pytest

from bench.paths import BUILD


def _tool(name: str) -> Path:
    path = BUILD / name
    if not path.exists():
        pytest.fail(f"{path}: not built (run make all)")
    return path


def _run(*args: str | Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run([str(a) for a in args], capture_output=True, text=True, timeout=30, check=False)


@pytest.mark.parametrize("tool", ["hc_unit", "hcx_raw"])
def test_an_interface_name_too_long_is_refused_not_cut(tool: str, tmp_path: Path) -> None:
    payloads = tmp_path / "p.bin"
    payloads.write_bytes(bytes(16))
    args: list[str | Path] = [payloads, "0", "16"] if tool == "hcx_raw" else []
    r = _run(_tool(tool), "vcan0-but-longer", *args)
    assert r.returncode == 1
    assert r.stderr.strip() == f"{tool}: vcan0-but-longer: an interface name is at most 15 characters"


@pytest.mark.parametrize(
    ("k0", "window"), [("x", "16"), ("0", "-1"), ("0", "16x"), ("4294967296", "16"), ("0", "2000000"), ("", "1")]
)
def test_hcx_raw_refuses_counts_that_are_not_whole_numbers(k0: str, window: str, tmp_path: Path) -> None:
    payloads = tmp_path / "p.bin"
    payloads.write_bytes(bytes(16))
    r = _run(_tool("hcx_raw"), "vcan0", payloads, k0, window)
    assert r.returncode == 2
    assert "K0 and WINDOW are whole numbers" in r.stderr and r.stdout == ""


@pytest.mark.parametrize("size", [0, 7, 17])
def test_hcx_raw_refuses_a_file_of_partial_payloads(size: int, tmp_path: Path) -> None:
    payloads = tmp_path / "p.bin"
    payloads.write_bytes(bytes(size))
    r = _run(_tool("hcx_raw"), "vcan0", payloads, "0", "16")
    assert r.returncode == 1
    assert r.stderr.strip() == f"hcx_raw: {payloads}: not a whole number of 8-byte payloads"


def test_hcx_raw_names_a_file_it_cannot_read(tmp_path: Path) -> None:
    r = _run(_tool("hcx_raw"), "vcan0", tmp_path / "missing.bin", "0", "16")
    assert r.returncode == 1
    assert r.stderr.strip() == f"hcx_raw: {tmp_path / 'missing.bin'}: No such file or directory"
