"""The C core in-process (ctypes), on the same vectors as firmware_stub/test_hc_core.c."""

from __future__ import annotations

import math

import numpy as np
import pytest

from bench.apps import vectors
from bench.contract import dbc
from bench.stimulus import integrator, truth
from bench.unit import core
from bench.units import bam_diff
from conftest import VECTORS


def unit_for(header: dict[str, str], algorithm: int | None = None, arithmetic: int = 0) -> core.Core:
    c = core.Core()
    alg = int(header["algorithm"]) if algorithm is None else algorithm
    assert c.configure_raw(int(header["sample_period_us"]), float(header["lsb_rad"]), alg, arithmetic)
    for item, key in enumerate(("latitude_rad", "pitch_rad", "roll_rad", "heading_rad")):
        assert c.set_entry(item, float(header[key]))
    assert c.command("ALIGN")
    return c


@pytest.mark.parametrize("arithmetic", ["double", "float", "fixed32"])
@pytest.mark.parametrize("algorithm", ["second_order", "exact", "coning_two_previous", "inertial_appendix_b"])
@pytest.mark.parametrize("name", ["coning", "section4"])
def test_core_replays_vector(name: str, algorithm: str, arithmetic: str) -> None:
    header, rows = vectors.load_scenario_vector(VECTORS / f"{name}.csv")
    c = unit_for(
        header,
        dbc.choice_value("HC_CONFIG", "ALGORITHM", algorithm),
        dbc.choice_value("HC_CONFIG", "ARITHMETIC", arithmetic),
    )
    split = int(header["navigate_after_row"]) + 1
    acc1, h1, _ = c.run_counts(rows[:split, 1:4], rows[:split, 4])
    assert c.command("NAVIGATE")
    acc2, h2, mats = c.run_counts(rows[split:, 1:4], rows[split:, 4], with_matrices=True)
    assert acc1 + acc2 == len(rows)
    err = bam_diff(np.concatenate((h1, h2)).astype(np.int64), rows[:, 5])
    assert (np.abs(err) <= rows[:, 6]).all()
    assert mats is not None
    det = np.linalg.det(mats)
    assert np.abs(det - 1.0).max() < 1e-4


def test_gaps_lose_no_angle() -> None:
    header, rows = vectors.load_scenario_vector(VECTORS / "section4.csv")
    c = unit_for(header)
    split = int(header["navigate_after_row"]) + 1
    c.run_counts(rows[:split, 1:4], rows[:split, 4])
    c.command("NAVIGATE")
    keep = np.ones(len(rows), dtype=bool)
    keep[split + 5 :: 10] = False  # drop 10 % of the navigate samples
    keep[-1] = True
    kept = rows[keep]
    acc, heading, _ = c.run_counts(kept[split:, 1:4], kept[split:, 4])
    assert acc == len(kept) - split
    lost = int((~keep).sum())
    assert c.counter(dbc.choice_value("HC_COUNTERS", "COUNTER_ID", "SAMPLES_LOST")) == lost
    assert abs(bam_diff(heading[-1:].astype(np.int64), rows[-1:, 5])[0]) <= rows[-1, 6]


def frame(name: str, **signals: float) -> tuple[int, bytes]:
    msg = dbc.load().get_message_by_name(name)
    return msg.frame_id, dbc.encode(msg, signals)


def counter(c: core.Core, name: str) -> int:
    return c.counter(dbc.choice_value("HC_COUNTERS", "COUNTER_ID", name))


def test_frame_entry_counts_bad_frames_and_goes_on() -> None:
    c = core.Core()
    fid, good = frame("INTEG_COUNTS", COUNT_X=1, COUNT_Y=2, COUNT_Z=3, SEQUENCE=0)
    replies = c.handle_frame(0, fid, good)
    assert [r[0] for r in replies] == [0x200, 0x201]
    assert c.handle_frame(0, fid, good[:6]) == []
    assert c.handle_frame(0, fid, bytes([good[0] ^ 0x80]) + good[1:]) == []
    assert c.handle_frame(0, 0x555, good) == []
    assert c.handle_frame(0, fid, good + b"\0" * 8) == []  # a CAN FD-sized frame is the wrong length
    assert (counter(c, "REJECTED_LENGTH"), counter(c, "REJECTED_CHECKSUM"), counter(c, "UNKNOWN_ID")) == (
        2,
        1,
        1,
    )
    fid2, nxt = frame("INTEG_COUNTS", COUNT_X=1, COUNT_Y=2, COUNT_Z=3, SEQUENCE=1)
    assert len(c.handle_frame(0, fid2, nxt)) == 2
    assert counter(c, "SAMPLES_ACCEPTED") == 2


def test_config_report_and_refusal_over_frames() -> None:
    c = core.Core()
    fid, cfg = frame(
        "HC_CONFIG",
        SAMPLE_PERIOD=10000,
        INTEG_LSB=0.04,
        ALGORITHM=2,
        ARITHMETIC=0,
        ROUNDING=1,
        ORTHONORMALIZE=0,
        UPDATE_DIVIDER=1,
        COUNT_CORRECTION=0,
    )
    ((rid, data),) = c.handle_frame(0, fid, cfg)
    report = dbc.decode(dbc.load().get_message_by_frame_id(rid), data)
    assert report["ALGORITHM"] == 2 and math.isclose(report["INTEG_LSB"], 0.04)
    _, bad = frame(
        "HC_CONFIG",
        SAMPLE_PERIOD=10000,
        INTEG_LSB=0.06,
        ALGORITHM=9,  # no such algorithm
        ARITHMETIC=3,
        ROUNDING=0,
        ORTHONORMALIZE=0,
        UPDATE_DIVIDER=1,
        COUNT_CORRECTION=0,
    )
    ((_, data2),) = c.handle_frame(0, fid, bad)
    report2 = dbc.decode(dbc.load().get_message_by_frame_id(rid), data2)
    assert (
        report2["ALGORITHM"] == 2 and report2["ARITHMETIC"] == 0 and math.isclose(report2["INTEG_LSB"], 0.04)
    )  # the old one stays
    assert counter(c, "CONFIGS_REFUSED") == 1


def test_vehicle_stop_refreshes_the_bias_and_keeps_the_attitude() -> None:
    header, rows = vectors.load_scenario_vector(VECTORS / "section4.csv")
    c = unit_for(header)
    split = int(header["navigate_after_row"]) + 1
    c.run_counts(rows[:split, 1:4], rows[:split, 4])
    assert c.command("NAVIGATE")
    c.run_counts(rows[split:, 1:4], rows[split:, 4])
    before = c.attitude()
    assert c.command("STOP", "bias")  # observe the bias
    # stationary: earth rate as the unit expects it, plus a Z bias of 36 deg/h, counted by a residual-keeping
    # integrator from the last counter reading
    lat = float(header["latitude_rad"])
    mat = np.array(
        truth.quat_to_mat(truth.euler_to_quat(before["heading_rad"], before["pitch_rad"], before["roll_rad"]))
    )
    rate_b = mat.T @ truth.earth_rate_n_rad_s(math.degrees(lat)) + np.array([0.0, 0.0, math.radians(36.0 / 3600.0)])
    inc = np.tile(rate_b * 0.01, (6000, 1))
    counts = rows[-1, 1:4] + integrator.pulse_counts(inc, float(header["lsb_rad"]))[1:]
    seq = rows[-1, 4] + 1 + np.arange(6000)
    c.run_counts(counts, seq)
    held = c.attitude()
    assert held["heading_rad"] == before["heading_rad"] and held["pitch_rad"] == before["pitch_rad"]
    assert c.command("NAVIGATE", "bias")
    bias_state = dbc.choice_value("HC_BIAS", "BIAS_STATE", "VALID")
    msg = dbc.load().get_message_by_name("HC_COMMAND")
    replies = c.handle_frame(
        0,
        msg.frame_id,
        dbc.encode(
            msg,
            {
                "MODE_REQUEST": 2,
                "BIAS_ESTIMATION": 1,
                "REPORT_REQUEST": 1,
                "RESET_COUNTERS": 0,
                "LOCKSTEP": 0,
                "COMMAND_COUNTER": 0,
            },
        ),
    )
    bias = next(dbc.decode(dbc.load().get_message_by_frame_id(i), d) for i, d in replies if i == 0x301)
    assert bias["BIAS_STATE"] == bias_state
    # the estimate is within 2 LSB / 60 s of the 36 deg/h on Z, and near zero on X and Y
    bound_deg_h = 2 * math.degrees(float(header["lsb_rad"])) / 60.0 * 3600.0
    assert abs(bias["BIAS_Z"] - 36.0) < bound_deg_h
    assert abs(bias["BIAS_X"]) < bound_deg_h and abs(bias["BIAS_Y"]) < bound_deg_h
