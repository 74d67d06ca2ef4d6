"""Noise as the field measures it: the Allan deviation of the unit's heading and tilt errors over NAVIGATE,
beside the floor the integrators' quantization sets (allantools' overlapping deviation, octave taus).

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


def allan(t_s: Any, heading_error_deg: Any, tilt_error_deg: Any, lsb_deg: float, period_s: float) -> dict[str, Any]:
    """{tau_s, heading_deg_h, tilt_deg_h, floor_deg_h} over the longest stretch of consecutive replies
    (``t_s`` their scenario times); {} with fewer than MIN_SAMPLES."""
    ok = np.isfinite(heading_error_deg) & np.isfinite(tilt_error_deg)
    k = np.flatnonzero(ok)
    if k.size < MIN_SAMPLES:
        return {}
    breaks = np.flatnonzero(np.diff(k) != 1)
    starts, ends = np.r_[0, breaks + 1], np.r_[breaks, k.size - 1]
    longest = int(np.argmax(ends - starts))
    run = k[starts[longest] : ends[longest] + 1]
    if run.size < MIN_SAMPLES:
        return {}
    rate = 1.0 / period_s
    out: dict[str, Any] = {"samples": int(run.size), "from_s": float(t_s[run[0]]), "to_s": float(t_s[run[-1]])}
    for name, series in (("heading", np.unwrap(np.radians(heading_error_deg[run]))), ("tilt", None)):
        data = np.degrees(series) if series is not None else np.asarray(tilt_error_deg[run], dtype=float)
        import allantools  # (and scipy with it: a second on the command line's start, wanted only here)

        taus, adev, _, _ = allantools.oadev(data, rate=rate, data_type="phase", taus="octave")
        out["tau_s"] = [float(x) for x in taus]
        out[f"{name}_deg_h"] = [float(x) * 3600.0 for x in adev]
    out["floor_deg_h"] = [lsb_deg * 3600.0 / (2.0 * tau) for tau in out["tau_s"]]
    return out


def line(a: dict[str, Any]) -> str:
    """The summary's one line: the deviation at the shortest tau, at 1 s and at the longest, beside the floor."""
    if not a:
        return ""
    taus = a["tau_s"]
    picks = sorted({0, min(range(len(taus)), key=lambda i: abs(math.log(taus[i]))), len(taus) - 1})
    h, t, f = a["heading_deg_h"], a["tilt_deg_h"], a["floor_deg_h"]
    parts = [f"{taus[i]:g} s: heading {h[i]:.3g}, tilt {t[i]:.3g} (floor {f[i]:.3g})" for i in picks]
    return "  allan dev       deg/h at " + "; ".join(parts)
