"""The committed vectors are what `make vectors` writes now (as cantools checks its generated C)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from bench.apps import vectors
from bench.units import bam_diff
from conftest import VECTORS


def test_vectors_are_current(tmp_path: Path) -> None:
    vectors.write(tmp_path)
    assert (tmp_path / "frames.csv").read_text() == (VECTORS / "frames.csv").read_text()
    for file, _ in vectors.SCENARIO_VECTORS:
        name = Path(file).stem
        h_new, new = vectors.load_scenario_vector(tmp_path / f"{name}.csv")
        h_old, old = vectors.load_scenario_vector(VECTORS / f"{name}.csv")
        assert h_new == h_old
        assert np.array_equal(new[:, :5], old[:, :5]), f"{name}: counts differ: run make vectors"
        # truth heading may move by a BAM across numpy builds; more means the truth changed
        assert np.abs(bam_diff(new[:, 5], old[:, 5])).max() <= 2, f"{name}: truth differs: run make vectors"
        assert np.abs(new[:, 6] - old[:, 6]).max() <= 2, f"{name}: tolerance differs: run make vectors"
