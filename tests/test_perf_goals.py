"""``bench perf goals`` and ``bench perf compare``: each figure beside its goal, and two measurements compared
figure by figure (the figures themselves are measured by make bench, not here)."""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path

import pytest
from test_bad_input import refused, run_cli

from bench import cli
from bench.apps import perf_goals
from bench.errors import BenchError


def test_a_figure_says_whether_it_meets_its_goal_either_way() -> None:
    slow = perf_goals.figure("run_3h_traced_wall_s", 31.5)
    assert slow["ratio"] == pytest.approx(2.1) and slow["met"] is False and slow["unit"] == "s"
    fast = perf_goals.figure("vcan_lockstep_ratio", 0.55)
    assert fast["ratio"] == pytest.approx(1.1) and fast["met"] is True
    assert "| run_3h_traced_wall_s | 31.5 s | <= 15 s | 2.10 | NO |" in perf_goals.table([slow])


def test_a_child_is_timed_with_its_own_peak_memory() -> None:
    """The peak is the child's own address space's (its VmHWM), not the pages its fork copied from the parent:
    a child holding 80 MB reads as about 80 MB whatever this test process holds. The child waits on its stdin,
    so nothing here depends on how fast the host runs it."""
    hold = "import sys; x = bytearray(80_000_000); x[::4096] = b'1' * len(x[::4096]); sys.stdin.read()"
    child = subprocess.Popen([sys.executable, "-c", hold], stdin=subprocess.PIPE)
    try:
        while perf_goals._hwm_kb(child.pid) < 75_000 and child.poll() is None:
            time.sleep(0.01)
        peak_mb = perf_goals._hwm_kb(child.pid) / 1024.0
    finally:
        assert child.stdin is not None
        child.stdin.close()
        child.wait()
    assert 73 < peak_mb < 200, peak_mb
    wall, _, code = perf_goals._timed([sys.executable, "-c", "raise SystemExit(3)"])
    assert code == 3 and wall > 0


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


def test_each_figure_is_the_median_of_its_runs_every_run_noted(monkeypatch: pytest.MonkeyPatch) -> None:
    """The host's speed moves within minutes: a figure is the median of ``repeat`` runs, each one's value in
    its note; a run that fails stops the measurement."""
    times = iter([(16.0, 350.0, 0), (11.0, 349.0, 0), (13.0, 352.0, 0), (40.0, 300.0, 0), (30.0, 300.0, 0)])
    monkeypatch.setattr(perf_goals, "_timed", lambda argv: next(times))
    monkeypatch.setattr(perf_goals, "RUNS", Path("/nonexistent"))
    rows = {r["name"]: r for r in perf_goals.measure(repeat=3, campaign=False)}
    assert rows["run_3h_traced_wall_s"]["value"] == 13.0 and rows["run_3h_traced_peak_mb"]["value"] == 350.0
    assert "median of 3: 16, 11, 13 s" in rows["run_3h_traced_wall_s"]["note"]
    monkeypatch.setattr(perf_goals, "_timed", lambda argv: (1.0, 1.0, 2))
    with pytest.raises(BenchError, match="the 3-hour run ended with status 2"):
        perf_goals.measure(repeat=3, campaign=False)


def test_the_vcan_ratios_are_the_medians_of_pairs_measured_one_after_the_other(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """bench perf vcan: raw and bench alternate, each ratio is of a pair (the VM's speed moves within minutes:
    here the host halves its speed after the first pair, the ratio stays), every pair's values kept."""
    from bench.apps import perf_vcan

    order: list[str] = []
    speeds = iter([10_000.0, 5_000.0, 5_000.0, 12_000.0, 6_000.0, 6_000.0])  # raw w16 x3, then one in flight x3
    host = {"raw": 1.0}  # the host's speed as the last raw run found it
    jitter = {f"send_jitter_{q}_ms": 0.0 for q in ("p50", "p99", "max")}

    def raw(channel: str, unit: Path, stim: object, window: int, work: Path) -> dict[str, object]:
        order.append(f"raw{window}")
        if window == 0:  # the real-time sender
            return {"samples_per_s": 100.0, "late": 0, **jitter}
        host["raw"] = next(speeds)
        return {"samples_per_s": host["raw"]}

    def bench(
        channel: str, unit: Path, scn: object, work: Path, stim: object = None, **kw: object
    ) -> dict[str, object]:
        order.append(f"bench{kw.get('window', '')}")
        share = {16: 0.4, 1: 0.6}.get(int(str(kw.get("window", 0))), 0.5)
        summary = {"verdict": "pass", "samples": 3000, "late_sends": 0, "latency_ms": {"p50": 0.1, "p99": 0.2}}
        summary["send_jitter_ms"] = {"p50": 0.0, "p99": 0.0, "max": 0.0}
        return {"samples_per_s": share * host["raw"], "summary": summary}

    monkeypatch.setattr(perf_vcan, "_raw", raw)
    monkeypatch.setattr(perf_vcan, "_bench", bench)
    r = perf_vcan.rows("vcan0", Path("hc_unit"), duration_s=2.0, realtime_s=1.0, repeat=3)
    assert order[:12] == ["raw16", "bench16"] * 3 + ["raw1", "bench1"] * 3
    assert r["lockstep_ratio"] == pytest.approx(0.4) and r["lockstep_strict_ratio"] == pytest.approx(0.6)
    assert r["raw_samples_per_s"] == 5_000.0 and r["pairs"]["raw_samples_per_s"] == [10_000.0, 5_000.0, 5_000.0]
    assert "each pair (bench/raw, one after the other): 4000/10000 = 40.0%" in perf_vcan.table(r)
