"""The rate-table emulator: scenario -> truth -> sensors -> integrator counts, per sample.

Sample k (k = 0..n) is read at t = k T; sample 0 is the baseline (all counts
0). Samples 1..n_align are the stationary alignment, the rest the motion.
Counts are free-running 16-bit readings (:mod:`bench.integrator`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from bench.model.scenario import Scenario
from bench.stimulus import integrator, truth


@dataclass(frozen=True)
class Stimulus:
    scenario: Scenario
    truth: truth.Truth
    counts: npt.NDArray[np.int64]  # (n+1, 3) unwrapped cumulative pulse counts
    readings: npt.NDArray[np.uint16]  # (n+1, 3) what the 16-bit counters show

    @property
    def n(self) -> int:
        """Index of the last sample."""
        return int(self.counts.shape[0] - 1)

    def seq(self, k: int) -> int:
        return k % 256

    def phases(self) -> list[tuple[str, int, int]]:
        """(mode, first sample, last sample) of the run: ALIGN, then NAVIGATE with a STOP per vehicle stop."""
        scn = self.scenario
        period = scn.sample_period_s
        out = [("ALIGN", 0, scn.n_align)]
        k = scn.n_align + 1
        stopped_s = 0.0
        for stop in scn.stops:
            k_stop = scn.n_align + round((stop.start_s + stopped_s) / period)
            k_end = k_stop + round(stop.duration_s / period)
            if k_stop >= k:
                out.append(("NAVIGATE", k, k_stop))
            out.append(("STOP", k_stop + 1, min(k_end, self.n)))
            k = k_end + 1
            stopped_s += stop.duration_s
        if k <= self.n:
            out.append(("NAVIGATE", k, self.n))
        return out


def stimulus(scn: Scenario) -> Stimulus:
    tr = truth.propagate(scn)
    counts = integrator.counts_for(scn, tr)
    return Stimulus(scenario=scn, truth=tr, counts=counts, readings=integrator.wrap16(counts))
