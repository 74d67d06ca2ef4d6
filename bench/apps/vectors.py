"""Shared golden vectors (``tests/vectors``), one set for the C and the Python tests.

``python -m bench.apps.vectors DIR`` (``make vectors``) writes:

* ``frames.csv``: ``message,SIGNAL=raw;...,payload_hex``: raw signal values and
  the payload (CRC sealed) that Python cantools encodes them to; the generated
  C must pack the same bytes and unpack the same values.
* ``<scenario>.csv``: a scenario's samples (``t_us,count_x,count_y,count_z,seq``)
  with the truth heading (``heading_bam``) and the tolerance the unit's heading
  must meet (``tol_bam``), preceded by ``# key=value`` lines that set the unit up.
  The tolerance is derived from quantisation: the attitude error rotation is
  below one LSB per body axis, |eps| < sqrt(3) LSB, so each element of C errs by
  less than that and heading = atan2(C21, C11) by less than
  2 sqrt(3) LSB / sqrt(C11^2 + C21^2); 1e-5 rad is added for the algorithm.
"""

from __future__ import annotations

import dataclasses
import math
import sys
from pathlib import Path
from typing import Any

import numpy as np

from bench.contract import dbc
from bench.model import scenario
from bench.paths import SCENARIOS
from bench.stimulus import integrator, truth
from bench.units import BAM_PER_TURN, RAD_PER_DEG, rad_to_bam

#: (scenario file, simulated seconds of motion kept)
SCENARIO_VECTORS = (("coning.toml", 40.0), ("section4.toml", 20.0))

#: Frames both sides must agree on: (message, physical signal values).
FRAME_CASES: tuple[tuple[str, dict[str, float]], ...] = (
    ("INTEG_COUNTS", {"COUNT_X": 0, "COUNT_Y": 0, "COUNT_Z": 0, "SEQUENCE": 0}),
    ("INTEG_COUNTS", {"COUNT_X": 65535, "COUNT_Y": 1, "COUNT_Z": 32768, "SEQUENCE": 255}),
    ("INTEG_COUNTS", {"COUNT_X": 4660, "COUNT_Y": 65000, "COUNT_Z": 7, "SEQUENCE": 17}),
    (
        "HC_COMMAND",
        {
            "MODE_REQUEST": 2,
            "BIAS_ESTIMATION": 1,
            "REPORT_REQUEST": 1,
            "RESET_COUNTERS": 0,
            "LOCKSTEP": 0,
            "COMMAND_COUNTER": 9,
        },
    ),
    ("ALIGN_ENTRY", {"ENTRY_ITEM": 0, "LATITUDE": -45.1234567, "ENTRY_COUNTER": 1}),
    ("ALIGN_ENTRY", {"ENTRY_ITEM": 2, "ROLL": -179.9999999, "ENTRY_COUNTER": 3}),
    ("ALIGN_ENTRY", {"ENTRY_ITEM": 3, "HEADING": 359.9999999, "ENTRY_COUNTER": 4}),
    (
        "HC_CONFIG",
        {
            "SAMPLE_PERIOD": 10000,
            "INTEG_LSB": 0.06,
            "ALGORITHM": 1,
            "ARITHMETIC": 0,
            "ROUNDING": 1,
            "ORTHONORMALIZE": 0,
            "UPDATE_DIVIDER": 1,
            "COUNT_CORRECTION": 0,
        },
    ),
    (
        "ATTITUDE",
        {
            "HEADING": 359.99999991618097,
            "SEQUENCE_ECHO": 200,
            "MODE": 2,
            "ATTITUDE_VALID": 1,
            "BIAS_APPLIED": 0,
            "CONFIG_ERROR": 0,
            "NUMERIC_FAULT": 0,
            "GAP_BEFORE": 1,
            "ATTITUDE_COUNTER": 77,
        },
    ),
    ("ATTITUDE_TILT", {"PITCH": -90.0, "ROLL": 179.99999932944775, "SEQUENCE_ECHO_LOW": 127}),
    ("ATTITUDE_TILT", {"PITCH": 3.4377467707849396, "ROLL": -0.0000006705522537, "SEQUENCE_ECHO_LOW": 5}),
)


def frame_rows() -> list[str]:
    rows = []
    db = dbc.load()
    for name, values in FRAME_CASES:
        msg = db.get_message_by_name(name)
        data = dbc.encode(msg, values)
        raw = dbc.raw_signals(msg, data, scaling=False)
        fields = ";".join(f"{k}={int(v)}" for k, v in raw.items())
        rows.append(f"{name},{fields},{data.hex()}")
    return rows


def scenario_vector(scn: scenario.Scenario) -> tuple[dict[str, Any], np.ndarray]:
    """Header and integer rows (t_us, counts, seq, heading_bam, tol_bam) for a scenario."""
    tr = truth.propagate(scn)
    counts = integrator.wrap16(integrator.counts_for(scn, tr))
    n = counts.shape[0]
    lsb_rad = scn.lsb_deg * RAD_PER_DEG
    horiz = np.hypot(tr.mat_nb[:, 0, 0], tr.mat_nb[:, 1, 0])
    tol_rad = 2.0 * math.sqrt(3.0) * lsb_rad / np.maximum(horiz, 1e-3) + 1e-5
    tol_bam = np.minimum(np.ceil(tol_rad / (2 * math.pi) * BAM_PER_TURN), BAM_PER_TURN // 2).astype(np.int64)
    rows = np.column_stack(
        (
            np.arange(n, dtype=np.int64) * scn.sample_period_us,
            counts.astype(np.int64),
            np.arange(n, dtype=np.int64) % 256,
            rad_to_bam(tr.heading_rad),
            tol_bam,
        )
    )
    header = {
        "scenario": scn.name,
        "sample_period_us": scn.sample_period_us,
        "lsb_rad": repr(lsb_rad),
        "algorithm": dbc.choice_value("HC_CONFIG", "ALGORITHM", scn.unit.algorithm),
        "latitude_rad": repr(scn.latitude_deg * RAD_PER_DEG),
        "pitch_rad": repr(scn.pitch_deg * RAD_PER_DEG),
        "roll_rad": repr(scn.roll_deg * RAD_PER_DEG),
        "heading_rad": repr(scn.heading_deg * RAD_PER_DEG),
        "navigate_after_row": scn.n_align,
    }
    return header, rows


COLUMNS = "t_us,count_x,count_y,count_z,seq,heading_bam,tol_bam"


def write(out_dir: Path) -> list[Path]:
    out_dir.mkdir(parents=True, exist_ok=True)
    written = [out_dir / "frames.csv"]
    written[0].write_text(
        "# message,SIGNAL=raw;...,payload_hex (written by make vectors)\n" + "\n".join(frame_rows()) + "\n"
    )
    for file, seconds in SCENARIO_VECTORS:
        scn = scenario.load(SCENARIOS / file)
        scn = dataclasses.replace(scn, duration_s=seconds)
        header, rows = scenario_vector(scn)
        path = out_dir / f"{scn.name}.csv"
        lines = [f"# {k}={v}" for k, v in header.items()] + [COLUMNS]
        lines += [",".join(str(int(v)) for v in row) for row in rows]
        path.write_text("\n".join(lines) + "\n")
        written.append(path)
    return written


def load_scenario_vector(path: Path) -> tuple[dict[str, str], np.ndarray]:
    """Read a scenario vector: (header, int64 rows)."""
    header: dict[str, str] = {}
    with path.open() as f:
        for line in f:
            if not line.startswith("#"):
                break
            key, _, value = line[1:].strip().partition("=")
            header[key] = value
    rows = np.loadtxt(path, delimiter=",", dtype=np.int64, skiprows=len(header) + 1)
    return header, rows


class _Records:
    """The fuzz harness's records (selector, length, ms, payload) of DBC frames."""

    def __init__(self) -> None:
        self.db = dbc.load()
        self.order = [m.name for m in sorted(self.db.messages, key=lambda m: m.frame_id)]

    def rec(self, name: str, values: dict[str, float], dt_ms: int = 10) -> bytes:
        data = dbc.encode(self.db.get_message_by_name(name), values)
        i = self.order.index(name)
        return bytes([i if i % 2 else i + len(self.order), len(data), dt_ms]) + data

    def any_frame(self, name: str) -> bytes:
        """The message with every signal at its minimum (one multiplexed item of ALIGN_ENTRY)."""
        msg = self.db.get_message_by_name(name)
        values = {s.name: float(s.minimum if s.minimum is not None else 0.0) for s in msg.signals if s.name != "CRC"}
        if msg.is_multiplexed():
            values = {k: v for k, v in values.items() if k in ("ENTRY_ITEM", "LATITUDE", "ENTRY_COUNTER")}
        return self.rec(name, values)


def _seeds(r: _Records) -> dict[str, bytes]:
    align = b"".join(
        r.rec("ALIGN_ENTRY", {"ENTRY_ITEM": i, name: v, "ENTRY_COUNTER": i})
        for i, (name, v) in enumerate((("LATITUDE", 45.0), ("PITCH", 0.0), ("ROLL", 0.0), ("HEADING", 10.0)))
    )
    cmd = {"BIAS_ESTIMATION": 1, "REPORT_REQUEST": 1, "RESET_COUNTERS": 0, "LOCKSTEP": 0, "COMMAND_COUNTER": 0}
    align_nav = r.rec("HC_COMMAND", {**cmd, "MODE_REQUEST": 1}), r.rec("HC_COMMAND", {**cmd, "MODE_REQUEST": 2})
    samples = b"".join(
        r.rec("INTEG_COUNTS", {"COUNT_X": 7 * k % 65536, "COUNT_Y": 65535 - k, "COUNT_Z": k, "SEQUENCE": k % 256})
        for k in range(40)
    )
    config = {"SAMPLE_PERIOD": 10000, "INTEG_LSB": 0.06, "ROUNDING": 0, "ORTHONORMALIZE": 1}
    config |= {"UPDATE_DIVIDER": 4, "COUNT_CORRECTION": 1}
    seeds = {
        "navigate": align + align_nav[0] + samples[:120] + align_nav[1] + samples[120:],
        "every_frame": b"".join(r.any_frame(name) for name in r.order),
        # a silence of 2^40 us (12.7 days) in NAVIGATE: an empty raw frame whose time step is the far jump
        "far_time": align + b"".join(align_nav) + samples[:24] + bytes([0xC0, 0, 255]) + samples[24:],
    }
    for alg in range(6):
        for arith in range(4):
            cfg = r.rec("HC_CONFIG", {**config, "ALGORITHM": alg, "ARITHMETIC": arith})
            seeds[f"config_{alg}_{arith}"] = cfg + align + b"".join(align_nav) + samples
    return seeds


def fuzz_corpus(out_dir: Path) -> list[Path]:
    """Seed inputs for build/fuzz_hc_frame: records (selector, length, ms, payload) of real frame sequences,
    and one frame of every message the DBC defines (selector i, or i + 12, odd: the harness's frame i with
    its CRC kept)."""
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = []
    for name, blob in _seeds(_Records()).items():
        path = out_dir / f"seed_{name}"
        path.write_bytes(blob)
        paths.append(path)
    return paths


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    if args and args[0] == "--fuzz-corpus":
        for p in fuzz_corpus(Path(args[1])):
            print(p)
        return 0
    out = Path(args[0] if args else "tests/vectors")
    for p in write(out):
        print(p)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
