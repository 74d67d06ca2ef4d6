"""Noise as the field measures it: the Allan deviation of the unit's heading and tilt errors over NAVIGATE,
beside the floor the integrators' quantization sets (the overlapping deviation at octave taus, NIST SP 1065
eq. 11: allantools' ``oadev(..., data_type="phase", taus="octave")``, which tests/test_allan.py holds it to;
computed here a chunk at a time, since allantools would bring scipy, 60 MB and a second of import, for
one sum, and a 3-hour run's temporaries at full length).

The errors are angles (allantools' "phase" data, deg) sampled every sample period; their Allan deviation is
of the rate, said in deg/h. An angle quantized to q (one INTEG_LSB) is white angle noise of q / sqrt(12) per
sample, whose rate's Allan deviation is sqrt(3) (q / sqrt(12)) / tau = q / (2 tau) (IEEE Std 952, the
quantization term): a unit limited by its sensors sits on that line at short taus.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

MIN_SAMPLES = 1000  # a shorter NAVIGATE says little at any tau
CHUNK = 1 << 16  # second differences summed this many at a time


def oadev(phase: Any, rate_hz: float) -> tuple[list[float], list[float]]:
    """Overlapping Allan deviation of phase data (one unit of ``phase`` per sample, sampled at ``rate_hz``)
    at the octave averaging factors m = 1, 2, 4 ... with more than one second difference: (taus s, devs in
    units of phase per second), sigma^2(m tau0) = sum (x[i+2m] - 2 x[i+m] + x[i])^2 / (2 (m tau0)^2 (N-2m))."""
    x = np.asarray(phase, dtype=np.float64)
    n_x = x.shape[0]
    taus, devs = [], []
    for k in range(n_x.bit_length()):
        m = 1 << k
        n = n_x - 2 * m
        if n <= 1:
            break
        s = 0.0
        for i in range(0, n, CHUNK):
            j = min(i + CHUNK, n)
            d = x[i + 2 * m : j + 2 * m] - 2.0 * x[i + m : j + m] + x[i:j]
            s += float(np.dot(d, d))
        taus.append(m / rate_hz)
        devs.append(math.sqrt(s / (2.0 * n)) / m * rate_hz)
    return taus, devs


def unwrap_deg(angle_deg: Any, chunk: int = CHUNK, *, in_place: bool = False) -> Any:
    """``numpy.unwrap(angle_deg, period=360)`` (the same numbers, bit for bit, which tests/test_allan.py holds
    it to) a chunk at a time: numpy's makes five full-length temporaries, 43 MB for a 3-hour run's errors.
    ``in_place``: written over ``angle_deg`` (a float64 array), 8.6 MB fewer."""
    x = np.asarray(angle_deg, dtype=np.float64)
    out = x if in_place else np.empty_like(x)
    if x.shape[0] == 0:
        return out
    out[0] = x[0]
    carry = 0.0  # the correction summed so far
    before = float(x[0])  # the angle before the chunk's first, as given
    for i in range(1, x.shape[0], chunk):
        j = min(i + chunk, x.shape[0])
        dd = np.diff(x[i - 1 : j])
        dd[0] = x[i] - before
        before = float(x[j - 1])
        ddmod = np.mod(dd + 180.0, 360.0) - 180.0
        ddmod[(ddmod == -180.0) & (dd > 0)] = 180.0
        correct = ddmod - dd
        correct[np.abs(dd) < 180.0] = 0.0
        summed = np.cumsum(np.concatenate(([carry], correct)))[1:]  # in one sequence, as numpy's cumsum
        carry = float(summed[-1])
        np.add(x[i:j], summed, out=out[i:j])
    return out


def longest_run(ok: Any) -> tuple[int, int]:
    """[first, last + 1) of the longest stretch of True in ``ok`` (the first of equals); (0, 0) if none."""
    edges = np.flatnonzero(np.diff(np.concatenate(([0], np.asarray(ok, dtype=np.int8), [0]))))
    if edges.size == 0:
        return 0, 0
    starts, ends = edges[0::2], edges[1::2]
    i = int(np.argmax(ends - starts))
    return int(starts[i]), int(ends[i])


def stretch(ok: Any) -> tuple[int, int] | None:
    """[k0, k1): the longest stretch of consecutive True in ``ok`` (the samples with both errors, within the
    mask asked for), or None if it is shorter than MIN_SAMPLES."""
    k0, k1 = longest_run(ok)
    return (k0, k1) if k1 - k0 >= MIN_SAMPLES else None


def deviation(
    error_deg: Any, period_s: float, *, unwrap: bool = False, consume: bool = False
) -> tuple[list[float], list[float]]:
    """(taus s, Allan deviation deg/h) of one error series over a stretch (``unwrap``: a heading's, unwrapped
    first; ``consume``: in place)."""
    data = unwrap_deg(error_deg, in_place=consume) if unwrap else np.asarray(error_deg, dtype=np.float64)
    taus, adev = oadev(data, 1.0 / period_s)
    return taus, [x * 3600.0 for x in adev]


def table(
    t_s: Any, k0: int, k1: int, lsb_deg: float, taus: list[float], heading: list[float], tilt: list[float]
) -> dict[str, Any]:
    """The summary's ``allan``: {samples, from_s, to_s, tau_s, heading_deg_h, tilt_deg_h, floor_deg_h}."""
    return {
        "samples": k1 - k0,
        "from_s": float(t_s[k0]),
        "to_s": float(t_s[k1 - 1]),
        "tau_s": taus,
        "heading_deg_h": heading,
        "tilt_deg_h": tilt,
        "floor_deg_h": [lsb_deg * 3600.0 / (2.0 * tau) for tau in taus],
    }


def allan(
    t_s: Any,
    heading_error_deg: Any,
    tilt_error_deg: Any,
    lsb_deg: float,
    period_s: float,
    within: Any = None,
    *,
    consume: bool = False,
) -> dict[str, Any]:
    """{tau_s, heading_deg_h, tilt_deg_h, floor_deg_h} over the longest stretch of consecutive replies
    (``t_s`` their scenario times; only samples where ``within`` is True, if given); {} with fewer than
    MIN_SAMPLES. The stretch is taken as a slice: nothing of a 3-hour run is copied but the heading
    error unwrapped (``consume``: unwrapped in place, the caller's series left unwrapped over the stretch).
    (The run's summary holds one error series at a time: :func:`stretch`, :func:`deviation`, :func:`table`.)"""
    ok = np.isfinite(heading_error_deg) & np.isfinite(tilt_error_deg)
    if within is not None:
        ok &= within
    span = stretch(ok)
    del ok
    if span is None:
        return {}
    k0, k1 = span
    taus, heading = deviation(heading_error_deg[k0:k1], period_s, unwrap=True, consume=consume)
    _, tilt = deviation(tilt_error_deg[k0:k1], period_s)
    return table(t_s, k0, k1, lsb_deg, taus, heading, tilt)


def line(a: dict[str, Any]) -> str:
    """The summary's one line: the deviation at the shortest tau, at 1 s and at the longest, beside the floor."""
    if not a:
        return ""
    taus = a["tau_s"]
    picks = sorted({0, min(range(len(taus)), key=lambda i: abs(math.log(taus[i]))), len(taus) - 1})
    h, t, f = a["heading_deg_h"], a["tilt_deg_h"], a["floor_deg_h"]
    parts = [f"{taus[i]:g} s: heading {h[i]:.3g}, tilt {t[i]:.3g} (floor {f[i]:.3g})" for i in picks]
    return "  allan dev       deg/h at " + "; ".join(parts)
