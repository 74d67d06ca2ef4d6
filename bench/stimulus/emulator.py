"""The rate-table emulator: scenario -> truth -> sensors -> integrator counts, per sample.

Sample k (k = 0..n) is read at t = k T; sample 0 is the baseline (all counts
0). Samples 1..n_align are the stationary alignment, the rest the motion.
Counts are free-running 16-bit readings (:mod:`bench.stimulus.integrator`).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from bench import heap
from bench.model.scenario import Scenario
from bench.stimulus import integrator, truth


@dataclass(frozen=True)
class Stimulus:
    scenario: Scenario
    truth: truth.Truth
    readings: npt.NDArray[np.uint16]  # (n+1, 3) what the 16-bit counters show

    @property
    def n(self) -> int:
        """Index of the last sample."""
        return int(self.readings.shape[0] - 1)

    @property
    def counts(self) -> npt.NDArray[np.int64]:
        """(n+1, 3) unwrapped cumulative pulse counts: the readings unwrapped (a sample's counts are within
        half the counter's range, as the scenario's rate bound makes them), computed when asked."""
        return integrator.unwrap16(self.readings)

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


def stimulus(scn: Scenario, *, increments: bool = True) -> Stimulus:
    """The scenario's stimulus. ``increments=False``: without the truth's increments (a run over a bus
    needs the readings and the attitude only; a 3-hour run's increments are 26 MB)."""
    heap.large_blocks_pooled()  # the chunks' temporaries from the heap, its top kept from chunk to chunk
    tr = truth.propagate(scn)
    readings = integrator.readings_for(scn, tr)
    if not increments:
        tr = dataclasses.replace(tr, increment_rad=np.empty((0, 3)))
    heap.trim()  # the chunks' temporaries
    return Stimulus(scenario=scn, truth=tr, readings=readings)
