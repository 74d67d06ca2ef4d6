"""``bench perf pil``: the cost of one update of the unit's core on the target processors.

The core as built for each target (``build/perf_CPU.elf``: firmware_stub/target/perf.c, the same sources
as the firmware) runs in Unicorn (QEMU's CPU models as a library) from its ELF, and every instruction of
``perf_update`` (one sample into hc_ingest_counts: the attitude update) and of ``perf_frame`` (one whole
INTEG_COUNTS frame: decode, CRC, update, the two replies) is counted, after ``perf_setup`` has brought the
core to NAVIGATE in the variant's algorithm and arithmetic (10 ms samples, 0.06 deg counts, truncation).

Cycles are the instruction mix weighted with the published timings, zero wait states:

* Cortex-M0+ (ARM DDI 0484C, Cortex-M0+ TRM, 3.3; the single-cycle multiplier): 1 per data-processing
  instruction and MULS, 2 per load or store, 1+N per LDM/STM/PUSH/POP of N registers (3+N with PC), 2 per
  taken branch (1 not taken), 3 per BL, 2 per BX/BLX;
* Cortex-M4 (ARM DDI 0439B, Cortex-M4 TRM, 3.3.1 and 7.2.3): 1 per data-processing instruction, MUL and
  the long multiplies, 2 per MLA/MLS, 12 per SDIV/UDIV (their worst case), 2 per load or store (LDRD 3),
  1+N for the multiples, 1+P per taken branch with the refill P = 2 (the middle of 1..3); FPU: 1 per
  VADD/VSUB/VMUL/VMOV/VCVT/VCMP, 3 per VMLA/VMLS/VFMA, 14 per VDIV/VSQRT, 2 per VLDR/VSTR, 1+N multiples.

Budget shares are of the report's 10 ms sample at 16 MHz and 48 MHz. Flash and RAM are those of the
firmware (``build/fw_CPU.elf``, arm-none-eabi-size: flash = text + data, RAM = data + bss), with the deepest
stack the measured calls reached beside them.
"""

from __future__ import annotations

import functools
import struct
import subprocess
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from bench.contract.names import ALGORITHM, ARITHMETIC
from bench.errors import BenchError
from bench.paths import BUILD

CPUS = ("m0plus", "m3", "m4f")
CPU_NAMES = {"m0plus": "Cortex-M0+", "m3": "Cortex-M3", "m4f": "Cortex-M4F"}
SAMPLE_S = 0.01
UPDATES = 16  # counted per variant (after perf_setup); the mean is given
FRAMES = 8
RET = 0x003FFF00  # a return address in mapped, never-executed memory
STACK_TOP = 0x20400000


@functools.cache
def _load(elf: Path) -> tuple[list[tuple[int, bytes]], dict[str, int]]:
    """PT_LOAD segments (address, bytes) and symbols of an ELF32 little-endian image."""
    try:
        data = elf.read_bytes()
    except OSError as e:
        raise BenchError(f"{elf}: {e.strerror} (run make {elf.relative_to(BUILD.parent)})") from None
    if data[:4] != b"\x7fELF" or data[4] != 1 or data[5] != 1:
        raise BenchError(f"{elf}: not a 32-bit little-endian ELF")
    (phoff,) = struct.unpack_from("<I", data, 28)
    phentsize, phnum = struct.unpack_from("<HH", data, 42)
    segs = []
    for i in range(phnum):
        p_type, p_offset, p_vaddr, _paddr, p_filesz, _memsz, _flags, _align = struct.unpack_from(
            "<8I", data, phoff + i * phentsize
        )
        if p_type == 1 and p_filesz:
            segs.append((p_vaddr, data[p_offset : p_offset + p_filesz]))
    out = subprocess.run(["arm-none-eabi-nm", str(elf)], capture_output=True, text=True, check=True).stdout
    syms = {}
    for line in out.splitlines():
        parts = line.split()
        if len(parts) == 3:
            syms[parts[2]] = int(parts[0], 16)
    return segs, syms


def size(elf: Path) -> dict[str, int]:
    """arm-none-eabi-size of an image: flash (text + data) and static RAM (data + bss), bytes."""
    out = subprocess.run(["arm-none-eabi-size", str(elf)], capture_output=True, text=True, check=True).stdout
    text, data, bss = (int(x) for x in out.splitlines()[1].split()[:3])
    return {"flash_bytes": text + data, "ram_bytes": data + bss}


# ------------------------------------------------------------------ the cycle model

#: what an instruction costs: (cycles, extra cycles if it branches)
Cost = tuple[int, int]


def _popcount(x: int) -> int:
    return bin(x).count("1")


def cost(cpu: str, hw1: int, hw2: int) -> Cost:
    """Cycles of one Thumb instruction (its first and second halfword), per the module's timings."""
    m4 = cpu != "m0plus"  # (the M3's timings are the M4's without its FPU)
    refill = 2 if m4 else 1  # a taken branch: 1 + P on the M4, 2 on the M0+
    if (hw1 >> 11) in (0b11101, 0b11110, 0b11111):  # 32-bit
        if (hw1 & 0xF800) == 0xF000 and (hw2 & 0x8000):  # B.W, BL
            if (hw2 & 0x5000) == 0x5000:
                return (1 + refill, 0) if m4 else (3, 0)
            return (1, refill)
        if (hw1 & 0xFE40) == 0xE800:  # LDM, STM
            return (1 + _popcount(hw2 & 0xDFFF), refill if hw2 & 0x8000 else 0)
        if (hw1 & 0xFE40) == 0xE840:  # LDRD, STRD, LDREX...
            return (3, 0)
        if (hw1 & 0xFE00) == 0xF800:  # loads and stores
            return (2, 0)
        if (hw1 & 0xFF80) == 0xFB00:  # MUL (1), MLA, MLS (2)
            return (1 if (hw2 & 0xF0F0) == 0xF000 else 2, 0)
        if (hw1 & 0xFF80) == 0xFB80:  # long multiplies (1), SDIV, UDIV (2..12)
            return (12 if (hw2 & 0x00F0) == 0x00F0 else 1, 0)
        if (hw1 & 0xFFE0) == 0xEC40:  # VMOV of two core registers
            return (2, 0)
        if (hw1 & 0xFE00) == 0xEC00:  # VLDR, VSTR, VLDM, VSTM, VPUSH, VPOP
            if (hw1 & 0xFF00) == 0xED00 and (hw1 & 0x0020) == 0:  # VLDR, VSTR
                return (2, 0)
            return (1 + (hw2 & 0xFF if (hw2 & 0x0F00) == 0x0A00 else (hw2 & 0xFF) // 2), 0)
        if (hw1 & 0xFF00) == 0xEE00 and (hw2 & 0x0E10) == 0x0A00:  # VFP data processing
            opc1 = (hw1 >> 4) & 0xB  # (D masked out)
            if opc1 == 0x8 or ((hw1 & 0x00BF) == 0x00B1 and (hw2 & 0x00C0) == 0x00C0):  # VDIV, VSQRT
                return (14, 0)
            if opc1 in (0x0, 0x1, 0x9, 0xA):  # VMLA, VMLS, VNMLA, VNMLS, VFNMA, VFNMS, VFMA, VFMS
                return (3, 0)
            return (1, 0)
        return (1, 0)
    if (hw1 & 0xF800) == 0x4800 or (hw1 & 0xF000) in (0x5000, 0x8000, 0x9000) or (hw1 & 0xE000) == 0x6000:
        return (2, 0)  # LDR literal, loads and stores
    if (hw1 & 0xF000) == 0xC000:  # LDM, STM
        return (1 + _popcount(hw1 & 0xFF), 0)
    if (hw1 & 0xFE00) == 0xB400:  # PUSH
        return (1 + _popcount(hw1 & 0x1FF), 0)
    if (hw1 & 0xFE00) == 0xBC00:  # POP (with PC: a branch)
        return (1 + _popcount(hw1 & 0x1FF), refill if m4 else 2) if hw1 & 0x100 else (1 + _popcount(hw1 & 0xFF), 0)
    if (hw1 & 0xFF00) == 0x4700:  # BX, BLX
        return (1 + refill, 0) if m4 else (2, 0)
    if (hw1 & 0xF000) == 0xD000 and (hw1 & 0x0E00) != 0x0E00:  # B<cond>
        return (1, refill)
    if (hw1 & 0xF800) == 0xE000:  # B
        return (1 + refill, 0) if m4 else (2, 0)
    if (hw1 & 0xF500) == 0xB100:  # CBZ, CBNZ
        return (1, refill)
    return (1, 0)


# ------------------------------------------------------------------ the emulator


@dataclass
class Counted:
    instructions: float  # per call
    cycles: float
    calls: int


class Target:
    """One image in Unicorn: its functions called with up to four arguments, instructions counted."""

    def __init__(self, cpu: str) -> None:
        import importlib

        uc: Any = importlib.import_module("unicorn")  # (its typing is partial: used untyped)
        arm: Any = importlib.import_module("unicorn.arm_const")

        self.cpu = cpu
        self.elf = BUILD / f"perf_{cpu}.elf"
        segs, self.syms = _load(self.elf)
        model = {"m0plus": arm.UC_CPU_ARM_CORTEX_M0, "m3": arm.UC_CPU_ARM_CORTEX_M3, "m4f": arm.UC_CPU_ARM_CORTEX_M4}
        self.uc: Any = uc.Uc(uc.UC_ARCH_ARM, uc.UC_MODE_THUMB | uc.UC_MODE_MCLASS)
        self.uc.ctl_set_cpu_model(model[cpu])
        self.uc.mem_map(0x00000000, 4 << 20)
        self.uc.mem_map(0x20000000, 4 << 20)
        for addr, blob in segs:
            self.uc.mem_write(addr, blob)
        self.arm: Any = arm
        self.counting = False
        self.instructions = 0
        self.cycles = 0
        self.min_sp = STACK_TOP
        self._costs: dict[int, Cost] = {}
        self._pending = 0  # the extra cycles of the previous instruction if it branched
        self._next = -1  # where the previous instruction falls through to
        # (the hook from the start: Unicorn instruments only what it translates after a hook is added)
        self.uc.hook_add(uc.UC_HOOK_CODE, self._hook)

    def _hook(self, uc: Any, address: int, size_: int, _user: Any) -> None:
        if not self.counting:
            return
        if address != self._next:
            self.cycles += self._pending
        c = self._costs.get(address)
        if c is None:
            raw = bytes(uc.mem_read(address, 4))
            hw1, hw2 = struct.unpack("<HH", raw)
            c = cost(self.cpu, hw1, hw2 if size_ == 4 else 0)
            self._costs[address] = c
        self.instructions += 1
        self.cycles += c[0]
        self._pending = c[1]
        self._next = address + size_
        sp = uc.reg_read(self.arm.UC_ARM_REG_SP)
        self.min_sp = min(self.min_sp, sp)

    def call(self, fn: str, *args: int) -> int:
        arm = self.arm
        for reg, v in zip(
            (arm.UC_ARM_REG_R0, arm.UC_ARM_REG_R1, arm.UC_ARM_REG_R2, arm.UC_ARM_REG_R3)[: len(args)], args, strict=True
        ):
            self.uc.reg_write(reg, v & 0xFFFFFFFF)
        self.uc.reg_write(arm.UC_ARM_REG_SP, STACK_TOP)
        self.uc.reg_write(arm.UC_ARM_REG_LR, RET | 1)
        self._next = -1
        self.uc.emu_start(self.syms[fn] | 1, RET)
        self.cycles += self._pending  # the return branched
        self._pending = 0
        return int(self.uc.reg_read(arm.UC_ARM_REG_R0))

    def count(self, fn: str, k0: int, n: int, check: Callable[[int], bool]) -> Counted:
        """Calls fn(k) for samples k0 .. k0 + n - 1, counted; BenchError unless check(result)."""
        self.instructions = self.cycles = 0
        self.counting = True
        try:
            for k in range(k0, k0 + n):
                r = self.call(fn, k)
                if not check(r):
                    raise BenchError(f"{self.elf}: {fn}({k}) returned {r}")
        finally:
            self.counting = False
        return Counted(self.instructions / n, self.cycles / n, n)


def rows(cpus: tuple[str, ...] = CPUS) -> list[dict[str, Any]]:
    """A row per CPU, algorithm and arithmetic the core builds."""
    out = []
    for cpu in cpus:
        fw = size(BUILD / f"fw_{cpu}.elf")
        for arith in ARITHMETIC.names():
            for alg in ALGORITHM.names():
                t = Target(cpu)
                if t.call("perf_setup", ALGORITHM.value(alg), ARITHMETIC.value(arith)) != 0:
                    raise BenchError(f"{t.elf}: perf_setup refused {alg}/{arith}")
                upd = t.count("perf_update", 0, UPDATES, lambda r: r == 1)
                frm = t.count("perf_frame", UPDATES, FRAMES, lambda r: r == 2)
                out.append(
                    {
                        "cpu": CPU_NAMES[cpu],
                        "algorithm": alg,
                        "arithmetic": arith,
                        "instructions_per_update": round(upd.instructions, 1),
                        "cycles_per_update": round(upd.cycles, 1),
                        "budget_share_16mhz": upd.cycles / (16e6 * SAMPLE_S),
                        "budget_share_48mhz": upd.cycles / (48e6 * SAMPLE_S),
                        "instructions_per_frame": round(frm.instructions, 1),
                        "cycles_per_frame": round(frm.cycles, 1),
                        "frame_budget_share_16mhz": frm.cycles / (16e6 * SAMPLE_S),
                        **fw,
                        "stack_bytes": STACK_TOP - t.min_sp,
                    }
                )
    return out


def table(rs: list[dict[str, Any]]) -> str:
    lines = [
        "# One update of the core on the target (instructions counted in Unicorn; cycles by the published timings)",
        "",
        "| cpu | algorithm | arithmetic | instructions / update | cycles / update | 10 ms at 16 MHz | at 48 MHz "
        "| cycles / frame | frame at 16 MHz | flash | RAM + stack |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for r in rs:
        lines.append(
            f"| {r['cpu']} | {r['algorithm']} | {r['arithmetic']} | {r['instructions_per_update']:,.0f} "
            f"| {r['cycles_per_update']:,.0f} | {r['budget_share_16mhz']:.1%} | {r['budget_share_48mhz']:.1%} "
            f"| {r['cycles_per_frame']:,.0f} | {r['frame_budget_share_16mhz']:.1%} | {r['flash_bytes']:,} "
            f"| {r['ram_bytes']:,} + {r['stack_bytes']:,} |"
        )
    return "\n".join(lines) + "\n"
