"""``bench study sweep`` on Dask distributed: a mission is a bench run, seeds do not depend on the cluster,
a real scheduler losing a worker and a killed sweep both end with the same Parquet as a clean run."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from bench import cli
from bench.apps import session, sweep
from bench.paths import ROOT, SCENARIOS
from bench.unit.direct import DirectBus
from bench.unit.pil import free_port
from conftest import execute

pytestmark = [pytest.mark.cluster, pytest.mark.slow]

PY = sys.executable
#: a small sweep for the cluster tests: 2 budgets x 24 missions of 20 min at 100 Hz, 2 missions a task
#: (24 tasks of ~0.1 s: a worker killed after the first part has most of its work still to do)
SMALL = [
    str(SCENARIOS / "section4.toml"),
    "--duration-s",
    "1200",
    "--runs",
    "24",
    "--batch",
    "2",
    "--grid",
    "scale=0.5,2",
    "--seed",
    "11",
    "--quiet",
]


def test_a_sweep_row_is_the_bench_run_of_its_mission() -> None:
    """The row's errors are those the run's summary gives for the same scenario and seed, to the bit: the
    same sensors, integrators, unit and measures, one through the batch path, one frame by frame."""
    # 700 s: 70,201 samples, more than a chunk of the summary's drift fit (65,536)
    sw = sweep.make(str(SCENARIOS / "section4.toml"), ["scale=2", "algorithm=second_order,coning_two_previous"], 1, 5,
                    0.8, 0.95, duration_s=700.0)  # fmt: skip
    for task in sw.tasks():
        cols = sweep.fly_batch(task)
        for j in range(task.i1 - task.i0):
            run = sweep.mission_scenario(sw.base, task.point, cols["mission_seed"][j])
            assert run.unit.algorithm == task.point["algorithm"]
            assert run.sensors.axes[0].bias_deg_h == cols["x_bias_deg_h"][j] != 0.0
            s = execute(run, DirectBus(), session.Options(stem=None, channel="in-process", rrd=False))
            assert s.replies == s.frames_sent == sw.base.n_samples + 1  # (no numeric fault stopped it)
            for name in sweep.RESULTS[:-1]:
                assert cols[name][j] == getattr(s, name), (task.key, j, name)
            # (the run's is the last DET frame, float32 on the bus)
            assert abs(s.det_minus_one) <= cols["max_abs_det_minus_one"][j] * (1 + 1e-6) < sweep.NUMERIC_FAULT_DET


def test_results_depend_on_the_seed_and_mission_not_on_the_tasks() -> None:
    def rows(batch: int, seed: int = 3) -> dict[tuple[str, int], tuple[Any, ...]]:
        sw = sweep.make(str(SCENARIOS / "report_3_4_1.toml"), ["scale=1,3"], 7, seed, 0.8, 0.95,
                        duration_s=600.0, batch=batch)  # fmt: skip
        out = {}
        for task in reversed(sw.tasks()):  # in another order, too
            cols = sweep.fly_batch(task)
            for j, i in enumerate(cols["run"]):
                out[(task.key, i)] = tuple(v[j] for v in cols.values())
        return out

    a = rows(2)
    assert len(a) == 14 and a == rows(7)
    assert len({row[1] for row in a.values()}) == 14  # every mission its own seed
    other = rows(2, seed=4)
    assert all(other[k] != a[k] for k in a)
    # the drawn errors scale with the budget
    x_bias = sweep.DRAWN.index("x_bias_deg_h") + 2
    spread = {p: np.std([a[(p, i)][x_bias] for i in range(7)]) for p in ("scale=1.0", "scale=3.0")}
    assert spread["scale=3.0"] > spread["scale=1.0"]


def test_grid_and_points_and_wilson() -> None:
    grid = sweep.parse_grid(["bias_deg_h=0.5,1", "scale=2", "algorithm=first_order,second_order"])
    pts = sweep.points(grid)
    assert len(pts) == 4 and pts[0] == {"bias_deg_h": 0.5, "scale": 2.0, "algorithm": "first_order"}
    assert sweep.sigmas(pts[0])["bias_deg_h"] == 1.0 and sweep.sigmas(pts[0])["scale_factor"] == 0.01
    assert sweep.point_key(pts[0]) == "algorithm=first_order,bias_deg_h=0.5,scale=2.0"
    assert sweep.parse_grid([]) == sweep.DEFAULT_GRID
    lo, hi = sweep.wilson(19, 20, 0.95)  # the textbook case: 0.7639 to 0.9911
    assert lo == pytest.approx(0.7639, abs=1e-4) and hi == pytest.approx(0.9911, abs=1e-4)
    assert sweep.wilson(0, 10, 0.95)[0] == 0.0 and sweep.wilson(10, 10, 0.95)[1] == 1.0


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--grid", "noise=1"], "unknown key 'noise'"),
        (["--grid", "scale="], "an empty value"),
        (["--grid", "bias_deg_h=1,x"], "'x' is not a number"),
        (["--grid", "bias_deg_h=-1"], "must be >= 0"),
        (["--grid", "scale=1", "--grid", "scale=2"], "scale given twice"),
        (["--grid", "arithmetic=float128"], "no arithmetic 'float128'"),
        (["--scheduler", "tcp://127.0.0.1:1"], "no Dask scheduler answers there"),
        (["--scheduler", "8786"], "expected tcp://HOST:PORT"),
    ],
)
def test_bad_arguments_are_refused_before_any_work(
    args: list[str], message: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "sweep"
    code = cli.main(["study", "sweep", str(SCENARIOS / "section4.toml"), "--out", str(out), *args])
    err = capsys.readouterr().err
    assert code == 2
    assert err.startswith("error: ") and err.count("\n") == 1 and message in err, err
    assert not out.exists()


def test_runs_zero_is_a_usage_error(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as e:
        cli.main(["study", "sweep", str(SCENARIOS / "section4.toml"), "--runs", "0"])
    assert e.value.code == 2
    assert "--runs: expected a whole number in [1" in capsys.readouterr().err


def test_another_sweeps_folder_is_refused(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    (tmp_path / "sweep.identity.json").write_text(json.dumps({"scenario": "other.toml", "seed": 1}))
    code = cli.main(["study", "sweep", str(SCENARIOS / "section4.toml"), "--out", str(tmp_path)])
    assert code == 2 and "holds the sweep of other.toml seed 1" in capsys.readouterr().err
    (tmp_path / "sweep.identity.json").unlink()
    (tmp_path / "notes.txt").write_text("mine")
    code = cli.main(["study", "sweep", str(SCENARIOS / "section4.toml"), "--out", str(tmp_path)])
    assert code == 2 and "not empty and not a sweep's folder" in capsys.readouterr().err


# ------------------------------------------------------------------ on real Dask clusters


def _env() -> dict[str, str]:
    return {**os.environ, "PYTHONPATH": str(ROOT)}


def _sweep(out: Path, *extra: str) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [PY, "-m", "bench.cli", "study", "sweep", *SMALL, "--out", str(out), *extra],
        cwd="/",
        env=_env(),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )


def _parts(out: Path) -> int:
    return len(list((out / "parts").glob("*.parquet"))) if (out / "parts").exists() else 0


def _wait_for_parts(out: Path, proc: subprocess.Popen[str], at_least: int) -> int:
    """Until the sweep has written ``at_least`` parts (or ended), looking every 5 ms."""
    import time

    while _parts(out) < at_least and proc.poll() is None:
        time.sleep(0.005)
    return _parts(out)


@pytest.fixture(scope="module")
def reference(tmp_path_factory: pytest.TempPathFactory) -> pa.Table:
    """The small sweep on a LocalCluster of two processes, undisturbed."""
    out = tmp_path_factory.mktemp("reference") / "sweep"
    proc = _sweep(out, "--workers", "2", "--dashboard", ":0")
    stdout, stderr = proc.communicate(timeout=300)
    assert proc.returncode == 0, stderr
    assert "Dask dashboard http://" in stderr
    assert "Loosest budget meeting the goal" in stdout or "No budget of the grid" in stdout
    for name in ("sweep.md", "sweep.json", "ecdf.png", "share_scale.png", "missions.parquet"):
        assert (out / name).stat().st_size > 0, name
    t = pq.read_table(out / "missions.parquet")
    assert t.num_rows == 48
    assert t.column("point").to_pylist() == ["scale=0.5"] * 24 + ["scale=2.0"] * 24
    assert t.column("run").to_pylist() == list(range(24)) * 2
    return t


@pytest.fixture
def cluster() -> Iterator[tuple[str, list[subprocess.Popen[bytes]]]]:
    """A real ``dask scheduler`` and two ``dask worker`` processes (no nanny: a killed worker stays dead)."""
    port = free_port()
    address = f"tcp://127.0.0.1:{port}"
    dask = str(Path(PY).parent / "dask")
    devnull = subprocess.DEVNULL
    procs = [
        subprocess.Popen(
            [dask, "scheduler", "--host", "127.0.0.1", "--port", str(port), "--no-dashboard"],
            env=_env(),
            stdout=devnull,
            stderr=devnull,
            cwd="/",
        )
    ]
    try:
        for _ in range(2):
            procs.append(
                subprocess.Popen(
                    [dask, "worker", address, "--nthreads", "1", "--no-nanny", "--no-dashboard"],
                    env=_env(),
                    stdout=devnull,
                    stderr=devnull,
                    cwd="/",
                )
            )
        from dask.distributed import Client

        with Client(address, timeout="60s") as client:  # type: ignore[no-untyped-call]
            client.wait_for_workers(2, timeout=120)
        yield address, procs
    finally:
        for p in reversed(procs):
            p.kill()
            p.wait(timeout=30)


def test_a_scheduler_that_loses_a_worker_gives_the_same_parquet(
    cluster: tuple[str, list[subprocess.Popen[bytes]]], reference: pa.Table, tmp_path: Path
) -> None:
    address, procs = cluster
    out = tmp_path / "sweep"
    proc = _sweep(out, "--scheduler", address)
    try:
        at_kill = _wait_for_parts(out, proc, 1)
        procs[1].send_signal(signal.SIGKILL)  # a worker dies midway, with the tasks it held
        procs[1].wait(timeout=30)
        _, stderr = proc.communicate(timeout=300)
    finally:
        proc.kill()
    assert proc.returncode == 0, stderr
    assert 1 <= at_kill < 24, at_kill  # the kill came with most of the sweep still to do
    assert procs[2].poll() is None  # the other worker finished it
    assert pq.read_table(out / "missions.parquet").equals(reference)


def test_a_killed_sweep_resumes_and_computes_only_what_is_missing(reference: pa.Table, tmp_path: Path) -> None:
    out = tmp_path / "sweep"
    proc = _sweep(out, "--workers", "2", "--dashboard", ":0")
    try:
        _wait_for_parts(out, proc, 5)
        os.killpg(proc.pid, signal.SIGKILL)  # the sweep, its cluster and its workers, as a crash would
        proc.wait(timeout=30)
    finally:
        proc.kill()
    kept = _parts(out)
    assert 5 <= kept < 24, kept
    assert not (out / "missions.parquet").exists()
    proc = _sweep(out, "--workers", "2", "--dashboard", ":0")
    stdout, stderr = proc.communicate(timeout=300)
    assert proc.returncode == 0, stderr
    assert f"resuming: {2 * kept} of 48 done" in stderr
    assert f"Computed {48 - 2 * kept} missions" in stdout and f"{2 * kept} kept from before" in stdout
    assert pq.read_table(out / "missions.parquet").equals(reference)


def test_bench_run_flies_a_row_of_missions_parquet(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """`bench run --mission FILE:ROW` (the command sweep.md gives): the run's summary is the row's."""
    sw = sweep.make(str(SCENARIOS / "section4.toml"), ["scale=2"], 3, 9, 0.8, 0.95, duration_s=30.0)
    out = tmp_path / "sweep"
    sweep.prepare_out(sw, out)
    for task in sw.tasks():
        sweep.write_part(out, task, sweep.fly_batch(task))
    t = sweep.write_table(sw, out)
    row = 2
    summary = tmp_path / "run.json"
    code = cli.main(["run", str(SCENARIOS / "section4.toml"), "--duration-s", "30", "--in-process", "--no-rrd",
                     "--stem", str(tmp_path / "run"), "--mission", f"{out / 'missions.parquet'}:{row}",
                     "--json", str(summary)])  # fmt: skip
    assert code in (0, 1)  # (scale 2 errors may fail the scenario's limits: the numbers are what count)
    got = json.loads(summary.read_text())
    want = t.slice(row, 1).to_pylist()[0]
    for name in sweep.RESULTS[:-1]:
        assert got[name] == want[name], name
    for bad, message in (
        (f"{out / 'missions.parquet'}:3", "the file has 3 missions"),
        (f"{out / 'missions.parquet'}", "expected FILE.parquet:ROW"),
        (f"{tmp_path / 'run.json'}:0", "not a readable Parquet file"),
    ):
        capsys.readouterr()
        code = cli.main(["run", str(SCENARIOS / "section4.toml"), "--in-process", "--no-rrd", "--mission", bad])
        err = capsys.readouterr().err
        assert code == 2 and message in err and err.count("\n") == 1, err
