"""Sensor errors and pulse-rebalanced integrators: sensed increments -> free-running 16-bit counts.

Per axis (SPEC 1): the integrator holds angle; whenever it reaches +threshold or
-threshold (the report's: one LSB; the scenario's ``[integrator] threshold_lsb``)
a rebalance pulse removes exactly one LSB and the counter counts +1 or -1. What is
below the threshold stays in the integrator (the residual), so the counts times
LSB never differ from the true integral by more than one LSB. With the report's
+-1 LSB the residual's sign follows the rate: the counts lag the angle by about
1/2 LSB in the direction of motion (SPEC 1). The counter is read once per sample
and wraps at 65536. Angles in rad.
"""

from __future__ import annotations

import ctypes
import math
import os
from pathlib import Path

import numpy as np
import numpy.typing as npt

from bench.model.scenario import Scenario
from bench.model.sensors import SensorModel
from bench.paths import BUILD
from bench.stimulus import motion, sensors
from bench.stimulus.truth import Truth
from bench.units import RAD_PER_DEG, FloatArray

COUNTER_MODULUS = 1 << 16


def pulse_counts(
    increment_rad: FloatArray,
    lsb_rad: float,
    threshold_lsb: float = 1.0,
    residual0_lsb: tuple[float, float, float] = (0.0, 0.0, 0.0),
) -> npt.NDArray[np.int64]:
    """Cumulative pulse counts (n+1, 3), unwrapped, starting at 0, for increments (n, 3).

    A pulse whenever the residual r = integral - count * LSB reaches +-``threshold_lsb`` (the report's
    integrator: 1, so r stays in (-1, 1) LSB and its sign follows the rate; 0.5 rounds); a sample whose
    increment carries r past a threshold emits as many pulses as bring it back inside. The residual
    starts at ``residual0_lsb`` per axis.
    """
    n = increment_rad.shape[0]
    counts = np.zeros((n + 1, 3), dtype=np.int64)
    chunk = 1 << 16  # python lists of a chunk at a time: a long run's memory stays bounded
    th = float(threshold_lsb)
    for axis in range(3):
        r = float(residual0_lsb[axis])
        c = 0
        for k0 in range(0, n, chunk):
            inc = (increment_rad[k0 : k0 + chunk, axis] / lsb_rad).tolist()  # in LSB; a python loop is fastest
            col = [0] * len(inc)
            for k, x in enumerate(inc):
                r += x
                if r >= th:
                    p = math.floor(r - th) + 1
                    c += p
                    r -= p
                elif r <= -th:
                    p = -(math.floor(-r - th) + 1)
                    c += p
                    r -= p
                col[k] = c
            counts[k0 + 1 : k0 + 1 + len(col), axis] = col
    return counts


def wrap16(counts: npt.NDArray[np.int64]) -> npt.NDArray[np.uint16]:
    """Free-running 16-bit counter readings of unwrapped counts."""
    return np.asarray(np.mod(counts, COUNTER_MODULUS), dtype=np.uint16)


def counts_for(scn: Scenario, tr: Truth) -> npt.NDArray[np.int64]:
    """Unwrapped cumulative counts of a scenario's sensors (bench.stimulus.sensors) for its truth."""
    accel = motion.accel_n_g(scn, 0.5 * (tr.t_s[1:] + tr.t_s[:-1])) if scn.accel else None
    needs_attitude = any(any(ax.g_sensitivity_deg_h_g) for ax in scn.sensors.axes)
    sensed = sensors.sense(scn.sensors, tr.increment_rad, tr.t_s, tr.mat_nb if needs_attitude else None, accel)
    return pulse_counts(sensed, scn.lsb_deg * RAD_PER_DEG, scn.threshold_lsb, scn.residual0_lsb)


def readings_for(scn: Scenario, tr: Truth, out: npt.NDArray[np.uint16] | None = None) -> npt.NDArray[np.uint16]:
    """The 16-bit counter readings (n+1, 3) of a scenario's sensors for its truth: ``wrap16(counts_for())``,
    in one C pass (``build/libhcs.so``, the same bits) where the sensor model allows. ``out``: a buffer of
    at least that many rows to write into (a sweep's missions reuse one)."""
    n = tr.increment_rad.shape[0]
    axes = _native_axes(scn.sensors)
    if axes is None:
        readings = wrap16(counts_for(scn, tr))
        if out is None:
            return readings
        out[: n + 1] = readings
        return out[: n + 1]
    buf = np.empty((n + 1, 3), dtype=np.uint16) if out is None else out[: n + 1]
    if buf.shape != (n + 1, 3) or buf.dtype != np.uint16 or not buf.flags.c_contiguous:
        raise ValueError(f"readings buffer: (>= {n + 1}, 3) contiguous uint16 needed, got {buf.shape} {buf.dtype}")
    inc = np.ascontiguousarray(tr.increment_rad, dtype=np.float64)
    t_s = np.ascontiguousarray(tr.t_s, dtype=np.float64)
    lib = _library()
    assert lib is not None
    integ = _Integrator(scn.threshold_lsb, (ctypes.c_double * 3)(*scn.residual0_lsb))
    lib.hcs_readings(
        n,
        inc.ctypes.data,
        t_s.ctypes.data,
        None if axes is _PERFECT else ctypes.byref(axes),
        RAD_PER_DEG,
        scn.lsb_deg * RAD_PER_DEG,
        ctypes.byref(integ),
        buf.ctypes.data,
    )
    return buf


class _Axis(ctypes.Structure):
    """``hcs_axis_t`` (bench/native/hcs.h)."""

    _fields_ = [
        *(
            (name, ctypes.c_double)
            for name in (
                "scale_factor",
                "asymmetry",
                "nonlinearity",
                "full_scale_rad_s",
                "bias_deg_h",
                "bias_drift_deg_h_h",
            )
        ),
        ("has_nonlinearity", ctypes.c_int32),
        ("reserved", ctypes.c_int32),
    ]


class _Integrator(ctypes.Structure):
    """``hcs_integrator_t`` (bench/native/hcs.h)."""

    _fields_ = [("threshold_lsb", ctypes.c_double), ("residual0_lsb", ctypes.c_double * 3)]


LIB_PATH = Path(os.environ.get("HCS_LIB", BUILD / "libhcs.so"))
_lib: ctypes.CDLL | None = None
_PERFECT = (_Axis * 3)()


def _library() -> ctypes.CDLL | None:
    """``build/libhcs.so`` if built (and not turned off with ``HC_BENCH_NATIVE=0``), else None."""
    global _lib
    if _lib is None and LIB_PATH.exists() and os.environ.get("HC_BENCH_NATIVE", "1") != "0":
        lib = ctypes.CDLL(str(LIB_PATH))
        lib.hcs_axis_size.restype = ctypes.c_size_t
        lib.hcs_integrator_size.restype = ctypes.c_size_t
        if lib.hcs_axis_size() != ctypes.sizeof(_Axis):
            raise RuntimeError(f"{LIB_PATH}: hcs_axis_t is {lib.hcs_axis_size()} bytes, {ctypes.sizeof(_Axis)} here")
        if lib.hcs_integrator_size() != ctypes.sizeof(_Integrator):
            raise RuntimeError(f"{LIB_PATH}: hcs_integrator_t is not the size of {_Integrator.__name__}")
        vp = ctypes.c_void_p
        lib.hcs_readings.argtypes = [ctypes.c_size_t, vp, vp, vp, ctypes.c_double, ctypes.c_double, vp, vp]
        lib.hcs_readings.restype = None
        _lib = lib
    return _lib


def _native_axes(model: SensorModel) -> ctypes.Array[_Axis] | None:
    """The model as C takes it; None where C lacks one of its errors (or is not built)."""
    if _library() is None:
        return None
    if model.perfect:
        return _PERFECT
    if model.vibration.amplitude_deg:
        return None
    out = (_Axis * 3)()
    for c, ax in zip(out, model.axes, strict=True):
        if ax.hysteresis_deg_s or ax.arw_deg_rt_h or any(ax.cross_axis) or any(ax.g_sensitivity_deg_h_g):
            return None
        c.scale_factor, c.asymmetry, c.nonlinearity = ax.scale_factor, ax.asymmetry, ax.nonlinearity
        c.full_scale_rad_s = ax.full_scale_deg_s * RAD_PER_DEG  # as sensors.sense forms it
        c.bias_deg_h, c.bias_drift_deg_h_h = ax.bias_deg_h, ax.bias_drift_deg_h_h
        c.has_nonlinearity = 1 if ax.nonlinearity else 0
    return out


def unwrap16(readings: npt.NDArray[np.uint16]) -> npt.NDArray[np.int64]:
    """Unwrapped counts (from 0) of 16-bit readings whose steps are within half the counter's range."""
    step = np.diff(readings.astype(np.int64), axis=0)
    step = np.mod(step + COUNTER_MODULUS // 2, COUNTER_MODULUS) - COUNTER_MODULUS // 2
    out = np.zeros(readings.shape, dtype=np.int64)
    np.cumsum(step, axis=0, out=out[1:])
    return out
