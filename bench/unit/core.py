"""The C core (``firmware_stub/src``: ``build/libhc_core.so``) in-process, through ctypes.

The same library the unit's SocketCAN shell is built from, driven by numbers
(:meth:`Core.run_counts`, for batches and studies) or by frames
(:meth:`Core.handle_frame`, :meth:`Core.poll`). Angles in rad; time in us.
"""

from __future__ import annotations

import ctypes
import math
import os
from pathlib import Path
from typing import Any

import can
import numpy as np
import numpy.typing as npt

from bench.contract.names import BIAS_ESTIMATION, ENTRY_ITEM, MODE
from bench.contract.unit_config import UnitConfig
from bench.errors import UnitError
from bench.model.scenario import Scenario
from bench.paths import BUILD

LIB_PATH = Path(os.environ.get("HC_CORE_LIB", BUILD / "libhc_core.so"))
TX_MAX = 24  # HC_TX_MAX
ID_EXTENDED = 0x80000000  # HC_ID_EXTENDED: a frame's id as the core takes it, bit 31 set for a 29-bit id


def frame_key(msg: can.Message) -> int:
    """The id of a python-can frame as the core's frame API takes it."""
    return int(msg.arbitration_id) | (ID_EXTENDED if msg.is_extended_id else 0)


class _Config(ctypes.Structure):
    _fields_ = [
        ("sample_period_us", ctypes.c_uint32),
        ("lsb_rad", ctypes.c_double),
        ("algorithm", ctypes.c_uint8),
        ("arithmetic", ctypes.c_uint8),
        ("rounding", ctypes.c_uint8),
        ("orthonormalize", ctypes.c_uint8),
        ("update_divider", ctypes.c_uint8),
        ("count_correction", ctypes.c_uint8),
    ]


class _Attitude(ctypes.Structure):
    """hc_attitude_t: three angles, the heading as BAM, two health figures."""

    _fields_ = [
        *((name, ctypes.c_double) for name in ("heading_rad", "pitch_rad", "roll_rad")),
        ("heading_bam", ctypes.c_uint32),
        *((name, ctypes.c_double) for name in ("det_minus_one", "ortho_error")),
    ]


class _Frame(ctypes.Structure):
    _fields_ = [("id", ctypes.c_uint32), ("len", ctypes.c_uint8), ("data", ctypes.c_uint8 * 8)]


#: hc_frame_t as a numpy record, for the batches of frames (checked against ``_Frame``'s layout)
FRAME_RECORD = np.dtype(
    {
        "names": ["id", "len", "data"],
        "formats": ["<u4", "u1", ("u1", (8,))],
        "offsets": [_Frame.id.offset, _Frame.len.offset, _Frame.data.offset],
        "itemsize": ctypes.sizeof(_Frame),
    }
)


_lib: ctypes.CDLL | None = None


def use(path: Path) -> None:
    """Load the core from ``path`` from now on (``bench mutate``: a mutant's build, in a process of its own)."""
    global LIB_PATH, _lib
    LIB_PATH, _lib = Path(path), None


def _signatures() -> dict[str, tuple[list[Any], Any]]:
    """The core's API (firmware_stub/include/hc_core.h) as ctypes: name -> (argument types, result type)."""
    vp, sz, i64 = ctypes.c_void_p, ctypes.c_size_t, ctypes.c_int64
    u8, u32, b = ctypes.c_uint8, ctypes.c_uint32, ctypes.c_bool
    u8p, u16p, u32p, dp = (
        ctypes.POINTER(t) for t in (ctypes.c_uint8, ctypes.c_uint16, ctypes.c_uint32, ctypes.c_double)
    )
    frame_p = ctypes.POINTER(_Frame)
    return {
        "hc_state_size": ([], sz),
        "hc_counter_name": ([u8], ctypes.c_char_p),
        "hc_init": ([vp, i64], None),
        "hc_configure": ([vp, ctypes.POINTER(_Config)], b),
        "hc_set_entry": ([vp, u8, ctypes.c_double], b),
        "hc_command": ([vp, u8, u8], b),
        "hc_attitude": ([vp, ctypes.POINTER(_Attitude)], None),
        "hc_run_counts": ([vp, sz, u16p, u8p, u32p, dp], sz),
        "hc_handle_frame": ([vp, i64, u32, u8p, sz, frame_p, sz], sz),
        "hc_poll": ([vp, i64, frame_p, sz], sz),
        "hc_handle_frames": ([vp, sz, vp, vp, vp, vp, vp, sz, ctypes.POINTER(sz)], sz),
        "hc_ingest_angles": ([vp, dp, u32], b),
        "hc_run_angles": ([vp, sz, dp, dp], sz),
        "hc_counter": ([vp, u8], u32),
    }


def library() -> ctypes.CDLL:
    """Load ``build/libhc_core.so`` once (``make`` builds it); UnitError if it is missing."""
    global _lib
    if _lib is None:
        if not LIB_PATH.exists():
            raise UnitError(f"{LIB_PATH}: the C core is not built (run make)")
        lib = ctypes.CDLL(str(LIB_PATH))
        for name, struct in (("hc_config_size", _Config), ("hc_attitude_size", _Attitude), ("hc_frame_size", _Frame)):
            fn = getattr(lib, name)
            fn.restype = ctypes.c_size_t
            if fn() != ctypes.sizeof(struct):
                raise UnitError(
                    f"{LIB_PATH}: {name[:-5]}_t is {fn()} bytes in C but {ctypes.sizeof(struct)} here: "
                    "bench/unit/core.py no longer matches firmware_stub/include/hc_core.h"
                )
        for name, (args, result) in _signatures().items():
            fn = getattr(lib, name)
            fn.argtypes = args
            if result is not None:
                fn.restype = result
        _lib = lib
    return _lib


def _ptr(a: npt.NDArray[np.generic], ctype: type) -> ctypes._Pointer:  # type: ignore[type-arg]
    return a.ctypes.data_as(ctypes.POINTER(ctype))


class Core:
    """One heading computer state, in-process."""

    def __init__(self, now_us: int = 0) -> None:
        self._lib = library()
        self._state = ctypes.create_string_buffer(int(self._lib.hc_state_size()))
        self._tx = (_Frame * TX_MAX)()
        self._lib.hc_init(self._state, now_us)

    # -- numbers
    def configure(self, cfg: UnitConfig) -> bool:
        """The configuration HC_CONFIG would carry (the LSB in steps of 1e-7 deg, as decoded by the unit)."""
        return self.configure_raw(*cfg.core_args())

    def configure_raw(
        self,
        sample_period_us: int,
        lsb_rad: float,
        algorithm: int,
        arithmetic: int = 0,
        rounding: int = 1,
        orthonormalize: int = 0,
        update_divider: int = 1,
        count_correction: int = 0,
    ) -> bool:
        """``hc_configure`` with the fields of ``hc_config_t`` as they are (test vectors)."""
        cfg = _Config(
            sample_period_us, lsb_rad, algorithm, arithmetic, rounding, orthonormalize, update_divider, count_correction
        )
        return bool(self._lib.hc_configure(self._state, ctypes.byref(cfg)))

    def set_entry(self, item: int, value_rad: float) -> bool:
        return bool(self._lib.hc_set_entry(self._state, item, value_rad))

    def command(self, mode: str, bias_estimation: str = "none") -> bool:
        """A mode request by the DBC's names (``"NAVIGATE"``, ``"bias_and_rate"``: any case)."""
        return bool(self._lib.hc_command(self._state, MODE.value(mode), BIAS_ESTIMATION.value(bias_estimation)))

    def align(self, entry_deg: tuple[float, float, float, float], bias_estimation: str = "none") -> None:
        """Enter latitude, pitch, roll, heading (deg) and command ALIGN; UnitError if refused."""
        for item, deg in enumerate(entry_deg):
            if not self.set_entry(item, math.radians(deg)):
                raise UnitError(f"the core refused alignment entry {ENTRY_ITEM.name(item)} = {deg} deg")
        if not self.command("ALIGN", bias_estimation):
            raise UnitError("the core refused ALIGN")

    def attitude(self) -> dict[str, float]:
        a = _Attitude()
        self._lib.hc_attitude(self._state, ctypes.byref(a))
        return {
            name: float(getattr(a, name))
            for name in ("heading_rad", "pitch_rad", "roll_rad", "heading_bam", "det_minus_one", "ortho_error")
        }

    def ingest_angles(self, dtheta_rad: npt.NDArray[np.float64], gap: int = 1) -> bool:
        """One sample of exact sensed increments (rad, body axes); NAVIGATE only."""
        d = np.ascontiguousarray(dtheta_rad, dtype=np.float64)
        return bool(self._lib.hc_ingest_angles(self._state, _ptr(d, ctypes.c_double), gap))

    def run_angles(self, dtheta_rad: npt.NDArray[np.float64], with_matrices: bool = True) -> npt.NDArray[np.float64]:
        """Feed exact increments (n, 3) one sample each; returns the matrices after each, (n, 3, 3)
        (an empty array without ``with_matrices``, for timing the update alone)."""
        d = np.ascontiguousarray(dtheta_rad, dtype=np.float64)
        n = d.shape[0]
        mats = np.empty((n, 3, 3) if with_matrices else (0, 3, 3), dtype=np.float64)
        out = _ptr(mats, ctypes.c_double) if with_matrices else None
        done = self._lib.hc_run_angles(self._state, n, _ptr(d, ctypes.c_double), out)
        if done != n:
            raise UnitError(f"the core took {done} of {n} increments (not in NAVIGATE?)")
        return mats

    def counter(self, counter_id: int) -> int:
        return int(self._lib.hc_counter(self._state, counter_id))

    @staticmethod
    def counter_name(counter_id: int) -> str:
        """The core's own name of a counter (the DBC's COUNTER_ID table, if the two agree)."""
        return str(library().hc_counter_name(counter_id).decode())

    def run_counts(
        self,
        counts: npt.NDArray[np.integer],
        seq: npt.NDArray[np.integer],
        with_matrices: bool = False,
        *,
        heading_out: npt.NDArray[np.uint32] | None = None,
        mats_out: npt.NDArray[np.float64] | None = None,
    ) -> tuple[int, npt.NDArray[np.uint32], npt.NDArray[np.float64] | None]:
        """Feed n samples (counts (n, 3) wrapped to 16 bits, seq (n,)); returns (accepted, heading_bam, mats).
        Counts already uint16 and seq uint8 (contiguous) go as they are; ``heading_out`` (n,) and
        ``mats_out`` (n, 3, 3) are buffers to fill instead of new arrays (a sweep's missions reuse them)."""
        c = counts if counts.dtype == np.uint16 and counts.flags.c_contiguous else None
        if c is None:
            c = np.ascontiguousarray(np.mod(np.asarray(counts, dtype=np.int64), 1 << 16), dtype=np.uint16)
        s = seq if seq.dtype == np.uint8 and seq.flags.c_contiguous else None
        if s is None:
            s = np.ascontiguousarray(np.mod(np.asarray(seq, dtype=np.int64), 256), dtype=np.uint8)
        n = c.shape[0]
        if c.shape != (n, 3) or s.shape != (n,):
            raise ValueError(f"run_counts: counts {c.shape} and seq {s.shape} do not make n samples")
        heading = np.empty(n, dtype=np.uint32) if heading_out is None else heading_out
        mats = mats_out if mats_out is not None else np.empty((n, 3, 3)) if with_matrices else None
        for name, a, shape, dtype in (("heading_out", heading, (n,), np.uint32), ("mats_out", mats, (n, 3, 3), None)):
            if a is not None and (a.shape != shape or not a.flags.c_contiguous or a.dtype != (dtype or np.float64)):
                raise ValueError(f"run_counts: {name} must be contiguous {shape}, got {a.shape} {a.dtype}")
        accepted = self._lib.hc_run_counts(
            self._state,
            n,
            _ptr(c, ctypes.c_uint16),
            _ptr(s, ctypes.c_uint8),
            _ptr(heading, ctypes.c_uint32),
            _ptr(mats, ctypes.c_double) if mats is not None else None,
        )
        return int(accepted), heading, mats

    # -- frames
    def _frames(self, n: int) -> list[tuple[int, bytes]]:
        return [(int(f.id), bytes(f.data[: f.len])) for f in self._tx[:n]]

    def handle_frame(self, now_us: int, frame_id: int, data: bytes) -> list[tuple[int, bytes]]:
        buf = (ctypes.c_uint8 * max(1, len(data))).from_buffer_copy(data.ljust(1, b"\0"))
        n = self._lib.hc_handle_frame(self._state, now_us, frame_id, buf, len(data), self._tx, TX_MAX)
        return self._frames(int(n))

    def handle_frames(
        self, now_us: npt.NDArray[np.int64], frame_id: npt.NDArray[np.uint32], data: npt.NDArray[np.uint8]
    ) -> tuple[npt.NDArray[np.void], npt.NDArray[np.uint32], int]:
        """n frames of 8 bytes, frame i at now_us[i], each after what fell due before it (hc_handle_frames):
        (replies as FRAME_RECORD rows, the index of the frame each came before or by, frames taken)."""
        t = np.ascontiguousarray(now_us, dtype=np.int64)
        ids = np.ascontiguousarray(frame_id, dtype=np.uint32)
        d = np.ascontiguousarray(data, dtype=np.uint8)
        n = t.shape[0]
        txs: list[npt.NDArray[np.void]] = []
        srcs: list[npt.NDArray[np.uint32]] = []
        start = 0
        while start < n:  # a block whose replies outgrow the buffer (slow sampling: many status frames each) resumes
            cap = 2 * TX_MAX + 4 * (n - start)
            tx = np.zeros(cap, dtype=FRAME_RECORD)
            src = np.zeros(cap, dtype=np.uint32)
            done = ctypes.c_size_t(0)
            m = self._lib.hc_handle_frames(
                self._state,
                n - start,
                t[start:].ctypes.data,
                ids[start:].ctypes.data,
                d[start:].ctypes.data,
                tx.ctypes.data,
                src.ctypes.data,
                cap,
                ctypes.byref(done),
            )
            txs.append(tx[:m])
            srcs.append(src[:m] + np.uint32(start))
            if done.value == 0:
                break  # the core took nothing (cannot happen with TX_MAX to spare): the caller says so
            start += int(done.value)
        return np.concatenate(txs), np.concatenate(srcs), start

    def poll(self, now_us: int) -> list[tuple[int, bytes]]:
        return self._frames(int(self._lib.hc_poll(self._state, now_us, self._tx, TX_MAX)))


def setup_for(core: Core, scn: Scenario) -> None:
    """Configure, enter the alignment and command ALIGN as the scenario says (numeric API)."""
    if not core.configure(scn.unit_config):
        raise UnitError(f"{scn.name}: the core refused the configuration {scn.unit.algorithm}/{scn.unit.arithmetic}")
    core.align((scn.latitude_deg, scn.pitch_deg, scn.roll_deg, scn.heading_deg), scn.bias_estimation)


def navigating(cfg: UnitConfig, latitude_deg: float) -> Core:
    """A core configured, aligned level and north at ``latitude_deg``, and in NAVIGATE (exact increments)."""
    c = Core()
    if not c.configure(cfg):
        raise UnitError(f"the core refused the configuration {cfg}")
    c.align((latitude_deg, 0.0, 0.0, 0.0))
    if not c.command("NAVIGATE"):
        raise UnitError("the core refused NAVIGATE")
    return c
