"""``bench perf goals`` and ``bench perf compare``: each figure beside its goal, and two measurements compared
figure by figure (the figures themselves are measured by make bench, not here)."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest
from test_bad_input import refused, run_cli

from bench import cli
from bench.apps import perf_goals


def test_a_figure_says_whether_it_meets_its_goal_either_way() -> None:
    slow = perf_goals.figure("run_3h_traced_wall_s", 31.5)
    assert slow["ratio"] == pytest.approx(2.1) and slow["met"] is False and slow["unit"] == "s"
    fast = perf_goals.figure("vcan_lockstep_ratio", 0.55)
    assert fast["ratio"] == pytest.approx(1.1) and fast["met"] is True
    assert "| run_3h_traced_wall_s | 31.5 s | <= 15 s | 2.10 | NO |" in perf_goals.table([slow])


def test_a_child_is_timed_with_its_own_peak_memory() -> None:
    child = "import time; x = bytearray(80_000_000); x[::4096] = b'1' * len(x[::4096]); time.sleep(0.5)"
    wall, peak_mb, code = perf_goals._timed([sys.executable, "-c", child])
    assert code == 0 and wall > 0.5 and 75 < peak_mb < 200, peak_mb  # the child's 80 MB, not its parent's


def test_compare_prints_both_and_says_which_way(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    old, new = tmp_path / "old.json", tmp_path / "new.json"
    a = [perf_goals.figure("run_3h_traced_wall_s", 36.1), perf_goals.figure("vcan_lockstep_ratio", 0.30)]
    b = [perf_goals.figure("run_3h_traced_wall_s", 31.5), perf_goals.figure("vcan_lockstep_ratio", 0.27)]
    old.write_text(json.dumps({"figures": a}))
    new.write_text(json.dumps({"figures": b}))
    assert cli.main(["perf", "compare", str(old), str(new)]) == 0
    out = capsys.readouterr().out
    assert "| run_3h_traced_wall_s | 36.1 s | 31.5 s | 0.873 | better |" in out
    assert "| vcan_lockstep_ratio | 0.3 of raw | 0.27 of raw | 0.900 | worse |" in out
    old.write_text("[1, 2]")
    code, err = run_cli(["perf", "compare", str(old), str(new)], capsys)
    refused(code, err, "old.json: expected")
    code, err = run_cli(["perf", "compare", str(new)], capsys)
    refused(code, err, "expected OLD.json NEW.json")
