"""Constants and conversions. Names carry their unit: ``_rad``, ``_deg``, ``_s``, ``_us``, ``_bam``.

Binary angles (BAM) are unsigned 32-bit: a full turn is 2**32.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

EARTH_RATE_RAD_S = 7.292115e-5
DEG_PER_RAD = 180.0 / math.pi
RAD_PER_DEG = math.pi / 180.0
BAM_PER_TURN = 2**32
DEG_PER_BAM = 360.0 / BAM_PER_TURN

FloatArray = npt.NDArray[np.float64]


def round_away(x: float) -> int:
    """Round half away from zero, as C's ``lround`` and cantools ``--use-round`` do."""
    return int(math.copysign(math.floor(abs(x) + 0.5), x))


def wrap_deg(x: FloatArray) -> FloatArray:
    """Wrap angles in degrees into [-180, 180)."""
    return np.asarray((x + 180.0) % 360.0 - 180.0, dtype=np.float64)


def rad_to_bam(heading_rad: FloatArray) -> npt.NDArray[np.int64]:
    """Heading in radians to a 32-bit binary angle (rounded, wrapped), like the C core."""
    turns = np.asarray(heading_rad, dtype=np.float64) / (2.0 * math.pi)
    turns = turns - np.floor(turns)
    v = np.floor(turns * BAM_PER_TURN + 0.5).astype(np.int64)
    return np.asarray(v % BAM_PER_TURN, dtype=np.int64)


def bam_diff(a: npt.NDArray[np.int64], b: npt.NDArray[np.int64]) -> npt.NDArray[np.int64]:
    """Signed difference a - b of binary angles, in BAM."""
    d = (np.asarray(a, dtype=np.int64) - np.asarray(b, dtype=np.int64)) % BAM_PER_TURN
    return np.asarray(np.where(d >= BAM_PER_TURN // 2, d - BAM_PER_TURN, d), dtype=np.int64)
