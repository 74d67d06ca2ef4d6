"""The attitude measures, each defined once: heading, pitch, roll and tilt of a matrix, the heading error,
the tilt error as the unit reports it, the drift (a least-squares slope), the determinant. The monitor,
the summary, the diagnoses, the studies, the sweep, perf and the tests all measure through these.

Conventions (docs/CONTRACT.md): ``mat_nb`` (..., 3, 3) maps body to NAV (north, east, down); heading =
atan2(C21, C11), pitch = asin(-C31), roll = atan2(C32, C33), tilt = acos(C33); the third row of ``mat_nb``
is NAV down in body axes. Angles in deg unless a name says rad; errors are unit - truth, headings wrapped
to [-180, 180).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import numpy.typing as npt

from bench.contract import dbc
from bench.stimulus.truth import attitude_angles
from bench.units import FloatArray, wrap_deg

_DB = dbc.load()
#: ATTITUDE.HEADING's step: a 32-bit binary angle
HEADING_DEG_PER_BAM = float(_DB.get_message_by_name("ATTITUDE").get_signal_by_name("HEADING").scale)
#: ATTITUDE_TILT's step, and its PITCH and ROLL words' ranges (28 and 29 bits)
TILT_DEG_PER_RAW = float(_DB.get_message_by_name("ATTITUDE_TILT").get_signal_by_name("PITCH").scale)
PITCH_LIMIT_RAW = 1 << 27
ROLL_LIMIT_RAW = 1 << 28
_RAD_TO_DEG = 180.0 / math.pi  # the unit's k_rad_to_deg (firmware_stub/src/hc_state.h)


def heading_deg(mat_nb: FloatArray) -> FloatArray:
    return np.degrees(np.arctan2(mat_nb[..., 1, 0], mat_nb[..., 0, 0]))


def angles_deg(mat_nb: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    """(heading, pitch, roll) of matrices, deg."""
    h, p, r = attitude_angles(mat_nb)
    return np.degrees(h), np.degrees(p), np.degrees(r)


def tilt_deg(mat_nb: FloatArray) -> FloatArray:
    """The angle between body Z and NAV down."""
    return tilt_deg_of_down(mat_nb[..., 2, :])


def tilt_deg_of_down(down_b: FloatArray) -> FloatArray:
    """:func:`tilt_deg` of NAV down in body axes (the third row of mat_nb, (..., 3))."""
    return np.degrees(np.arccos(np.clip(down_b[..., 2], -1.0, 1.0)))


def heading_error_deg(unit_heading_deg: npt.ArrayLike, truth_heading_deg: npt.ArrayLike) -> FloatArray:
    return wrap_deg(np.asarray(unit_heading_deg, dtype=np.float64) - np.asarray(truth_heading_deg, dtype=np.float64))


def down_b(pitch_deg: FloatArray, roll_deg: FloatArray) -> FloatArray:
    """NAV down in body axes of a pitch and roll (k, 3): the third row of C = Rz Ry(pitch) Rx(roll)."""
    p, r = np.radians(pitch_deg), np.radians(roll_deg)
    return np.stack((-np.sin(p), np.sin(r) * np.cos(p), np.cos(r) * np.cos(p)), axis=-1)


def tilt_error_deg(pitch_deg: FloatArray, roll_deg: FloatArray, truth_down_b: FloatArray) -> FloatArray:
    """The angle between the vertical of the unit's pitch and roll and the true one (truth's NAV down in
    body axes, (k, 3)): NaN where the unit gave none."""
    cos_err = np.clip(np.einsum("kj,kj->k", down_b(pitch_deg, roll_deg), truth_down_b), -1.0, 1.0)
    return np.asarray(np.degrees(np.arccos(cos_err)))


def as_reported_tilt_deg(angle_rad: FloatArray, limit_raw: int) -> FloatArray:
    """A pitch or roll as the unit sends it in ATTITUDE_TILT and the bench decodes it: llround to the
    signal's step, clamped to its word (hc_frames.c, emit_attitude), deg."""
    x = angle_rad * _RAD_TO_DEG / TILT_DEG_PER_RAW
    raw = np.clip(np.copysign(np.floor(np.abs(x) + 0.5), x), -limit_raw, limit_raw - 1)
    return np.asarray(raw * TILT_DEG_PER_RAW)


def reported_tilt_error_deg(mats: FloatArray, truth_down_b: FloatArray) -> FloatArray:
    """The tilt error of the unit's matrices against the true down as a run's monitor measures it: from
    the pitch and roll the unit would report (rounded and clamped as ATTITUDE_TILT carries them)."""
    _, pitch_rad, roll_rad = attitude_angles(mats)
    pitch = as_reported_tilt_deg(pitch_rad, PITCH_LIMIT_RAW)
    roll = as_reported_tilt_deg(roll_rad, ROLL_LIMIT_RAW)
    return tilt_error_deg(pitch, roll, truth_down_b)


def slope(x: Any, y: Any, mask: Any, chunk: int = 1 << 16, x_per: float = 1.0) -> float:
    """Least-squares slope of y on x / ``x_per`` over ``mask`` (np.polyfit's degree 1), a chunk at a time
    (x divided a chunk at a time too). Sums are numpy's pairwise ones, not BLAS's (whose threads would make
    the last bits depend on the process): a sweep's mission (bench.apps.sweep) calls this on the same arrays
    and gets the same bits."""

    def xs(i: int) -> Any:
        return x[i : i + chunk] / x_per if x_per != 1.0 else x[i : i + chunk]

    n = int(np.count_nonzero(mask))
    x_mean = sum(float(xs(i)[mask[i : i + chunk]].sum()) for i in range(0, len(x), chunk)) / n
    sxy = sxx = 0.0
    for i in range(0, len(x), chunk):
        m = mask[i : i + chunk]
        dx = xs(i)[m] - x_mean
        sxy += float((dx * y[i : i + chunk][m]).sum())
        sxx += float((dx * dx).sum())
    return sxy / sxx


def det(mats: FloatArray) -> FloatArray:
    """det C of matrices (k, 3, 3), written out (np.linalg.det's LU is slower on 3 x 3 blocks)."""
    a = mats
    return np.asarray(
        a[:, 0, 0] * (a[:, 1, 1] * a[:, 2, 2] - a[:, 1, 2] * a[:, 2, 1])
        - a[:, 0, 1] * (a[:, 1, 0] * a[:, 2, 2] - a[:, 1, 2] * a[:, 2, 0])
        + a[:, 0, 2] * (a[:, 1, 0] * a[:, 2, 1] - a[:, 1, 1] * a[:, 2, 0])
    )
