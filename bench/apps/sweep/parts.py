"""Running a sweep: its output folder, one Parquet part per finished task (written whole or not at
all), resuming, and the table of all missions.
"""

from __future__ import annotations

import json
import os
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from bench.apps.sweep.flight import RESULTS, Task, fly_batch
from bench.apps.sweep.grid import CHOICE_KEYS, DRAWN, GRID_KEYS
from bench.apps.sweep.plan import Sweep
from bench.errors import BenchError


def prepare_out(sweep: Sweep, out: Path, write: bool = True) -> set[str]:
    """The output folder, checked against the sweep (BenchError if it holds another's parts); the names
    of the parts already there. ``write=False``: only the check (nothing made)."""
    parts = out / "parts"
    ident_path = out / "sweep.identity.json"
    if ident_path.exists():
        try:
            have = json.loads(ident_path.read_text())
        except (OSError, ValueError) as e:
            raise BenchError(f"{ident_path}: unreadable ({e}); give another --out") from None
        if have != sweep.identity():
            raise BenchError(
                f"{out}: holds the sweep of {have.get('scenario')} seed {have.get('seed')}, not of these "
                "arguments; give another --out"
            )
    elif out.exists() and any(out.iterdir()):
        raise BenchError(f"{out}: not empty and not a sweep's folder; give another --out")
    if not write:
        return set()
    parts.mkdir(parents=True, exist_ok=True)
    ident_path.write_text(json.dumps(sweep.identity(), indent=2) + "\n")
    for tmp in parts.glob("*.tmp"):
        tmp.unlink()  # a part a killed sweep was writing
    return {p.stem for p in parts.glob("*.parquet")}


def write_part(out: Path, task: Task, cols: Mapping[str, Sequence[Any]]) -> None:
    """One task's missions as OUT/parts/NAME.parquet, whole or not at all (written aside, then renamed)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    n = len(cols["run"])
    table = pa.table(
        {
            "point": pa.array([task.key] * n, pa.string()),
            **{k: pa.array([task.point.get(k)] * n, _arrow_type(k)) for k in GRID_KEYS if k in task.point},
            "seed": pa.array([task.seed] * n, pa.int64()),
            "run": pa.array(cols["run"], pa.int64()),
            "mission_seed": pa.array(cols["mission_seed"], pa.uint64()),
            **{k: pa.array(cols[k], pa.float64()) for k in (*DRAWN, *RESULTS)},
        }
    )
    final = out / "parts" / f"{task.name}.parquet"
    tmp = final.with_suffix(".tmp")
    pq.write_table(table, tmp)
    with tmp.open("rb") as f:
        os.fsync(f.fileno())
    tmp.replace(final)


def _arrow_type(key: str) -> Any:
    import pyarrow as pa

    return pa.string() if key in CHOICE_KEYS else pa.float64()


@dataclass
class Outcome:
    computed: int  # missions computed by this call
    kept: int  # missions found already done
    wall_s: float


def run(
    sweep: Sweep,
    out: Path,
    client: Any,
    on_progress: Callable[[int, int], None] | None = None,
    note: Callable[[str], None] | None = None,
) -> Outcome:
    """Compute the missing parts on ``client``'s cluster as tasks finish; then the whole table and report.
    ``on_progress(missions done, of total)`` as tasks finish; ``note`` takes what the sweep says it does."""
    from dask.distributed import as_completed

    done = prepare_out(sweep, out)
    tasks = sweep.tasks()
    todo = [t for t in tasks if t.name not in done]
    kept = sum(t.i1 - t.i0 for t in tasks if t.name in done)
    total = sum(t.i1 - t.i0 for t in tasks)
    t0 = time.perf_counter()
    link = getattr(client, "dashboard_link", None)
    say = note or (lambda _: None)
    say(
        f"sweep: {len(sweep.points)} grid points x {sweep.runs} missions of {sweep.source} "
        f"({sweep.mission_h:.2f} h, {sweep.base.n_samples + 1} samples each) in {len(tasks)} tasks; "
        + (f"resuming: {kept} of {total} done in {out}" if kept else f"into {out}")
    )
    say(f"sweep: Dask dashboard {link}" if link else "sweep: no Dask dashboard")
    computed = 0
    if on_progress is not None:
        on_progress(kept, total)
    futures = [client.submit(fly_batch, t, key=f"sweep-{out.name}-{t.name}", pure=False) for t in todo]
    by_key = {f.key: t for f, t in zip(futures, todo, strict=True)}
    for fut in as_completed(futures):  # type: ignore[no-untyped-call]
        task = by_key[fut.key]
        try:
            cols = fut.result()
        except Exception as e:
            raise BenchError(f"sweep: task {task.name} ({task.key}) failed: {type(e).__name__}: {e}") from None
        write_part(out, task, cols)
        fut.release()
        computed += task.i1 - task.i0
        if on_progress is not None:
            on_progress(kept + computed, total)
    return Outcome(computed, kept, time.perf_counter() - t0)


def table(sweep: Sweep, out: Path) -> Any:
    """Every mission of the sweep, in grid order then run (pyarrow Table), from its parts."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    parts = [pq.read_table(out / "parts" / f"{t.name}.parquet") for t in sweep.tasks()]
    return pa.concat_tables(parts)


def write_table(sweep: Sweep, out: Path) -> Any:
    import pyarrow.parquet as pq

    t = table(sweep, out)
    tmp = out / "missions.parquet.tmp"
    pq.write_table(t, tmp)
    tmp.replace(out / "missions.parquet")
    return t
