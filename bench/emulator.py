"""The rate-table emulator: scenario -> truth -> sensors -> integrator counts, per sample.

Sample k (k = 0..n) is read at t = k T; sample 0 is the baseline (all counts
0). Samples 1..n_align are the stationary alignment, the rest the motion.
Counts are free-running 16-bit readings (:mod:`bench.integrator`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from bench import integrator, truth
from bench.scenario import Scenario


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


def stimulus(scn: Scenario) -> Stimulus:
    tr = truth.propagate(scn)
    counts = integrator.counts_for(scn, tr.increment_rad)
    return Stimulus(scenario=scn, truth=tr, counts=counts, readings=integrator.wrap16(counts))
