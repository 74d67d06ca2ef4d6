"""docs/CONTRACT.md's rules, one test each, on the project's unit (the C core, frame by frame, in-process):
what a unit's developer would otherwise have to guess. Each test is named in the contract beside its rule
(tests/test_contract_rules.py::NAME); test_every_test_the_contract_names_exists keeps the names true.

Frames are the bench's, made with the DBC (cantools); times are the unit's, us; angles in deg."""

from __future__ import annotations

import math
import re
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from bench.apps import session
from bench.contract import dbc
from bench.contract.names import BIAS_ESTIMATION, COUNTER, MODE
from bench.model import faults
from bench.unit.core import Core
from bench.unit.direct import DirectBus
from conftest import ROOT, execute, load_scenario

DB = dbc.load()
MSG = {m.name: m for m in DB.messages}
EARTH_RATE_DEG_S = math.degrees(7.2921150e-5)
T_US = 10_000  # the sample period of every test here


class Unit:
    """The core behind its frame API, fed the bench's frames; keeps each axis's true angle, deg, so that
    :meth:`samples` sends counts of whatever rates a test asks for (earth rate is the test's to add)."""

    def __init__(self, lsb_deg: float = 1e-6, count_correction: int = 0) -> None:
        self.core = Core(0)
        self.t_us = 0
        self.seq = 0
        self.lsb_deg = lsb_deg
        self.angle_deg = np.zeros(3)
        self.last: dict[str, dict[str, float]] = {}  # the newest frame of each name the unit sent
        self.config(lsb_deg, count_correction)

    def send(self, name: str, **signals: float) -> list[str]:
        """One bench frame; returns the names of the unit's frames it answered with (kept in ``last``)."""
        return self.take(self.core.handle_frame(self.t_us, MSG[name].frame_id, dbc.encode(MSG[name], signals)))

    def take(self, frames: list[tuple[int, bytes]]) -> list[str]:
        names = []
        for fid, data in frames:
            m = DB.get_message_by_frame_id(fid)
            self.last[m.name] = dbc.decode(m, data)
            names.append(m.name)
        return names

    def config(self, lsb_deg: float, count_correction: int = 0, **over: float) -> list[str]:
        cfg = dict(
            SAMPLE_PERIOD=T_US,
            INTEG_LSB=lsb_deg,
            ALGORITHM=1,
            ARITHMETIC=0,
            COUNT_CORRECTION=count_correction,
            ROUNDING=1,
            ORTHONORMALIZE=0,
            UPDATE_DIVIDER=1,
        )
        return self.send("HC_CONFIG", **(cfg | over))

    def command(self, mode: str, bias: str = "none", lockstep: int = 1, reset: int = 0, report: int = 0) -> None:
        self.send(
            "HC_COMMAND",
            MODE_REQUEST=MODE.value(mode),
            BIAS_ESTIMATION=BIAS_ESTIMATION.value(bias),
            REPORT_REQUEST=report,
            RESET_COUNTERS=reset,
            LOCKSTEP=lockstep,
            COMMAND_COUNTER=0,
        )

    def entry(self, latitude: float = 0.0, pitch: float = 0.0, roll: float = 0.0, heading: float = 0.0) -> None:
        for item, (name, v) in enumerate(
            (("LATITUDE", latitude), ("PITCH", pitch), ("ROLL", roll), ("HEADING", heading))
        ):
            self.send("ALIGN_ENTRY", ENTRY_ITEM=item, **{name: v}, ENTRY_COUNTER=item)

    def sample(self, counts: tuple[int, int, int] | None = None, seq: int | None = None, dt_us: int = T_US) -> bool:
        """One INTEG_COUNTS (the counts of the true angles unless given); True if the unit answered it."""
        self.t_us += dt_us
        self.seq = (self.seq + 1) % 256 if seq is None else seq
        c = counts if counts is not None else tuple(int(x) % 65536 for x in np.round(self.angle_deg / self.lsb_deg))
        self.take(self.core.poll(self.t_us))
        out = self.send("INTEG_COUNTS", COUNT_X=c[0], COUNT_Y=c[1], COUNT_Z=c[2], SEQUENCE=self.seq)
        return "ATTITUDE" in out

    def samples(self, n: int, rate_deg_s: tuple[float, float, float]) -> None:
        for _ in range(n):
            self.angle_deg += np.asarray(rate_deg_s) * T_US * 1e-6
            assert self.sample()

    def counter(self, name: str) -> int:
        return self.core.counter(COUNTER.value(name))

    def heading_deg(self) -> float:
        return self.last["ATTITUDE"]["HEADING"]

    def bias(self) -> dict[str, float]:
        """HC_BIAS and HC_BIAS_RATE as the unit's next health frames say them (deg/h, deg/h/h)."""
        self.t_us += 100_000
        self.take(self.core.poll(self.t_us))
        return self.last["HC_BIAS"] | self.last["HC_BIAS_RATE"] | {"HEALTH": self.last["HC_HEALTH"]["BIAS_STATE"]}


def aligned(bias: str = "none", lsb_deg: float = 1e-6, latitude: float = 0.0, **kw: Any) -> Unit:
    u = Unit(lsb_deg, **kw)
    u.command("IDLE")
    u.entry(latitude=latitude)
    u.command("ALIGN", bias)
    return u


def with_z(rate_z_deg_s: float) -> tuple[float, float, float]:
    """Earth rate as a level unit heading north on the equator senses it, and ``rate_z_deg_s`` about Z."""
    return (EARTH_RATE_DEG_S, 0.0, rate_z_deg_s)


# ---------------------------------------------------------------- modes and commands


def test_after_idle_only_the_first_sample_is_a_baseline() -> None:
    u = Unit(lsb_deg=0.01)  # 1000 deg/s: 1000 counts a period
    u.command("IDLE")
    assert u.sample((30000, 0, 0), seq=10)  # the baseline: any counts, any sequence
    assert not u.sample((60000, 0, 0), seq=11)  # not a baseline: 30000 counts in 10 ms, implausible
    assert u.counter("REJECTED_IMPLAUSIBLE") == 1
    assert u.sample((30001, 0, 0), seq=14)  # counted like any sample: 11 (rejected), 12, 13 lost
    assert u.counter("SAMPLES_LOST") == 3
    u.entry()
    u.command("ALIGN")
    assert u.sample((5, 5, 5), seq=200)  # ALIGN: a baseline again
    assert u.counter("SAMPLES_LOST") == 3 and u.counter("REJECTED_IMPLAUSIBLE") == 1


def test_a_repeated_navigate_or_stop_is_accepted_and_changes_nothing() -> None:
    u = aligned("bias")
    u.samples(1000, with_z(0.01))  # 36 deg/h about Z
    u.command("NAVIGATE")
    u.command("NAVIGATE")
    u.samples(100, with_z(0.01))
    u.command("STOP", "bias")
    u.samples(1000, with_z(0.02))
    u.command("STOP", "bias")  # not a new observation: the window goes on
    u.samples(1000, with_z(0.0))
    u.command("NAVIGATE")
    assert u.counter("COMMANDS_REFUSED") == 0
    assert u.bias()["BIAS_Z"] == pytest.approx(36.0, abs=0.01)  # (72 + 0) / 2 over the one window of 20 s


def test_align_from_navigate_rebuilds_the_matrix_and_discards_the_estimate() -> None:
    u = aligned("bias")
    u.samples(1000, with_z(0.01))
    u.command("NAVIGATE")
    assert u.bias()["HEALTH"] == 2 and u.bias()["BIAS_Z"] == pytest.approx(36.0, abs=0.01)
    u.samples(500, with_z(1.0))  # turning: 5 deg less the 0.05 deg of the removed bias
    assert u.heading_deg() == pytest.approx(4.95, abs=1e-3)
    assert u.last["ATTITUDE"]["BIAS_APPLIED"] == 1
    u.entry(heading=45.0)
    u.command("ALIGN")  # from NAVIGATE, estimating nothing
    assert u.sample((9, 9, 9))  # a baseline: the counts say nothing
    assert u.heading_deg() == pytest.approx(45.0, abs=1e-6)
    assert u.last["ATTITUDE"]["BIAS_APPLIED"] == 0
    b = u.bias()
    assert (b["HEALTH"], b["BIAS_STATE"], b["BIAS_Z"], b["RATE_Z"]) == (0, 0, 0.0, 0.0)


def test_a_stop_that_estimates_nothing_keeps_the_estimate_and_its_drift_runs_on() -> None:
    """ALIGN with BIAS_AND_RATE on a bias drifting 100 deg/h/h about Z; NAVIGATE 30 s; a STOP of 60 s with
    BIAS_ESTIMATION NONE; NAVIGATE 60 s. The estimate is kept (VALID, BIAS_APPLIED) and the correction's time
    since the observation runs through the stop: the heading holds to 1e-3 deg (without the stop's 60 s in it
    the correction would lag the bias by 1.7 deg/h, 0.028 deg over the last minute)."""
    drift = 100.0 / 3600.0 / 3600.0  # deg/s^2
    u = aligned("bias_and_rate")
    t = 0.0
    for n, mode in ((6000, None), (3000, "NAVIGATE"), (6000, "STOP"), (6000, "NAVIGATE")):
        if mode == "STOP":
            u.command("STOP", "none")
            assert u.bias()["HEALTH"] == 2  # still VALID: nothing observed
        elif mode:
            u.command(mode)
        for _ in range(n):
            t += T_US * 1e-6
            u.angle_deg += np.array(with_z(drift * (t - 0.005))) * T_US * 1e-6
            assert u.sample()
        if mode == "NAVIGATE":
            assert u.last["ATTITUDE"]["BIAS_APPLIED"] == 1
    b = u.bias()
    assert b["BIAS_Z"] == pytest.approx(drift * 60.0 * 3600.0, abs=0.01)  # the estimate of ALIGN's end, kept
    assert b["RATE_Z"] == pytest.approx(100.0, abs=0.5)
    assert abs(((u.heading_deg() + 180.0) % 360.0) - 180.0) < 1e-3


def test_bias_and_rate_reports_the_bias_at_the_windows_end_and_corrects_from_there() -> None:
    """A bias b(t) = 20 deg/h + 100 deg/h/h t over a 60-s ALIGN: HC_BIAS is b(60 s) = 21.67 deg/h (not the
    intercept b(0)), HC_BIAS_RATE 100; NAVIGATE's correction at time tau after the window is HC_BIAS + rate tau."""
    b0, r = 20.0 / 3600.0, 100.0 / 3600.0 / 3600.0  # deg/s, deg/s^2
    u = aligned("bias_and_rate")
    t = 0.0
    for _ in range(6000):
        t += T_US * 1e-6
        u.angle_deg += np.array(with_z(b0 + r * (t - 0.005))) * T_US * 1e-6
        assert u.sample()
    u.command("NAVIGATE")
    b = u.bias()
    assert b["BIAS_Z"] == pytest.approx((b0 + r * 60.0) * 3600.0, abs=0.005)
    assert b["RATE_Z"] == pytest.approx(100.0, abs=0.5)
    for _ in range(6000):
        t += T_US * 1e-6
        u.angle_deg += np.array(with_z(b0 + r * (t - 0.005))) * T_US * 1e-6
        assert u.sample()
    assert abs(((u.heading_deg() + 180.0) % 360.0) - 180.0) < 2e-4


def test_the_observation_window_starts_with_the_sample_after_the_command() -> None:
    """ALIGN's first sample is the baseline (its counts are not in the window); STOP's first sample carries the
    angle since the last NAVIGATE sample, and that increment is in STOP's window; NAVIGATE's first sample is
    navigated."""
    u = aligned("bias")
    assert u.sample((40000, 40000, 40000))  # the baseline, whatever it says
    u.angle_deg[:] = np.array([40000, 40000, 40000]) * u.lsb_deg
    u.samples(999, with_z(0.01))
    u.command("NAVIGATE")
    assert u.bias()["BIAS_Z"] == pytest.approx(36.0, abs=0.01)  # 999 periods of 36 deg/h: nothing of the baseline
    u.samples(10, with_z(0.01))
    u.command("STOP", "bias")
    u.angle_deg[2] += 500 * u.lsb_deg  # the straddling sample: 500 counts beyond the bias
    u.samples(1000, with_z(0.01))
    u.command("NAVIGATE")
    assert u.bias()["BIAS_Z"] == pytest.approx(36.0 + 500e-6 / 10.0 * 3600.0, abs=0.01)  # 36.18: it is in
    before = u.heading_deg()
    u.angle_deg[2] += 0.01
    u.samples(1, with_z(0.0))
    assert u.heading_deg() - before == pytest.approx(0.01 - 0.0101 * 0.01, abs=1e-5)  # navigated, less its bias


# ---------------------------------------------------------------- samples: gaps, silences, plausibility


def test_a_silence_is_told_from_the_units_clock_to_the_nearest_wrap() -> None:
    """Real time (LOCKSTEP 0): past 128 periods since the last accepted sample, the gap is d + 256 m, m the
    integer nearest to (elapsed periods - d) / 256; at 128 periods or less, the sequence alone."""
    u = aligned()
    u.command("NAVIGATE", lockstep=0)
    assert u.sample()  # the first after a command: by sequence alone
    lost = u.counter("SAMPLES_LOST")
    cases = [(3, 3 + 256, 258), (3, 3 + 256 + 127, 258), (3, 3 + 256 + 129, 258 + 256), (5, 128, 4), (1, 120, 0)]
    for d, periods, want_lost in cases:
        assert u.sample(seq=(u.seq + d) % 256, dt_us=periods * T_US)
        assert u.counter("SAMPLES_LOST") - lost == want_lost, (d, periods)
        lost = u.counter("SAMPLES_LOST")
        assert u.sample()


def test_lockstep_is_in_force_from_its_command_refused_or_not_and_hc_config_is_no_command() -> None:
    u = Unit()
    u.command("IDLE", lockstep=0)
    assert u.sample()
    assert u.sample(seq=(u.seq + 1) % 256, dt_us=300 * T_US)  # real time: 300 periods are 299 lost past the wrap
    assert u.counter("SAMPLES_LOST") == 256
    u.command("NAVIGATE", lockstep=1)  # refused in IDLE: counted; its LOCKSTEP is in force all the same
    assert u.counter("COMMANDS_REFUSED") == 1
    assert u.sample()
    assert u.sample(seq=(u.seq + 1) % 256, dt_us=300 * T_US)
    assert u.counter("SAMPLES_LOST") == 256  # lockstep: by sequence alone
    u.command("IDLE", lockstep=0)
    assert u.sample()
    u.config(1e-6)  # HC_CONFIG: no command; the next sample is not "the first after a command"
    assert u.sample(seq=(u.seq + 1) % 256, dt_us=300 * T_US)
    assert u.counter("SAMPLES_LOST") == 512


def test_a_gap_is_spread_over_at_most_256_updates_and_bounded_gaps_are_counted() -> None:
    u = aligned(lsb_deg=1e-3)  # 1 deg: 1000 counts
    u.command("NAVIGATE")
    assert u.sample()
    for d, bounded in ((128, 0), (100, 0)):
        u.angle_deg[2] += 1.0
        assert u.sample(seq=(u.seq + d) % 256)
        assert u.counter("GAPS_BOUNDED") == bounded
    assert u.heading_deg() == pytest.approx(2.0, abs=2e-3)  # the angle of the gaps is all there
    u.command("NAVIGATE", lockstep=0)
    assert u.sample()
    u.angle_deg[2] += 1.0
    assert u.sample(seq=(u.seq + 1) % 256, dt_us=257 * T_US)  # 257 periods, told by the clock: over 256 updates
    assert u.counter("GAPS_BOUNDED") == 1
    assert u.heading_deg() == pytest.approx(3.0, abs=3e-3)


def test_implausible_is_per_axis_over_the_samples_periods() -> None:
    u = aligned(lsb_deg=0.01)  # 1000 deg/s x 10 ms = 10 deg = 1000 counts a period
    u.command("NAVIGATE")
    assert u.sample((0, 0, 0), seq=1)
    assert u.sample((999, 999, 999), seq=2)  # 999 counts on every axis: plausible
    assert not u.sample((2000, 999, 999), seq=3)  # one axis past 1000
    assert u.counter("REJECTED_IMPLAUSIBLE") == 1
    assert u.sample((2997, 999, 999), seq=4)  # two periods (one lost): 1998 counts are plausible
    assert u.counter("SAMPLES_LOST") == 1


def test_reset_counters_zeroes_every_counter_before_the_mode_request() -> None:
    u = Unit()
    u.command("IDLE")
    u.send("INTEG_COUNTS", COUNT_X=0, COUNT_Y=0, COUNT_Z=0, SEQUENCE=0)
    u.core.handle_frame(u.t_us, 0x6AB, bytes(8))
    assert u.counter("UNKNOWN_ID") == 1 and u.counter("SAMPLES_ACCEPTED") == 1
    u.command("NAVIGATE", reset=1, report=1)  # refused in IDLE: the reset is done all the same, and first
    values = {COUNTER.name(i): u.counter(COUNTER.name(i)) for i, _ in COUNTER.items()}
    assert values.pop("COMMANDS_REFUSED") == 1 and set(values.values()) == {0}
    assert u.last["HC_COUNTERS"]["COUNTER_ID"] == 17  # the round after the command, in order


def test_count_correction_reads_half_an_lsb_ahead_in_the_direction_of_the_last_pulse() -> None:
    """Per axis, the reading is counts + dir / 2 (LSB), dir the sign of the last sample whose counts moved (0
    after a baseline, unchanged by a sample that did not move): +3, +2, 0, -1 read +3.5, +2, 0, -2."""
    u = aligned(lsb_deg=0.06, count_correction=1, latitude=90.0)  # at the pole: earth rate about Z only
    u.command("NAVIGATE")
    assert u.sample((0, 0, 0))
    earth_deg = EARTH_RATE_DEG_S * T_US * 1e-6  # the body senses -earth rate about Z (down): removed, it adds
    z = 0
    for step, reads in ((3, 3.5), (2, 2.0), (0, 0.0), (-1, -2.0), (-4, -4.0), (5, 6.0)):
        before = u.heading_deg()
        z += step
        assert u.sample((0, 0, z % 65536))
        moved = ((u.heading_deg() - before + 180.0) % 360.0) - 180.0
        assert moved == pytest.approx(reads * 0.06 + earth_deg, abs=1e-5), step
    u.command("ALIGN")
    u.command("NAVIGATE")
    assert u.sample((0, 0, 100))  # a baseline: the direction begins again at 0
    before = u.heading_deg()
    assert u.sample((0, 0, 103))
    assert ((u.heading_deg() - before + 180.0) % 360.0) - 180.0 == pytest.approx(3.5 * 0.06 + earth_deg, abs=1e-5)


def test_the_units_own_ids_handed_back_are_not_unknown() -> None:
    u = Unit()
    for fid in (0x200, 0x201, 0x300, 0x303, 0x310, 0x311, 0x3FF):
        assert u.core.handle_frame(0, fid, bytes(8)) == []
    assert u.counter("UNKNOWN_ID") == 0
    for fid in (0x1FF, 0x400, 0x6AB, 0x200 | 0x80000000):  # the last: 0x200 as a 29-bit id
        u.core.handle_frame(0, fid, bytes(8))
    assert u.counter("UNKNOWN_ID") == 4


# ---------------------------------------------------------------- periodic frames


def test_status_frames_follow_the_units_clock_not_the_samples() -> None:
    """In lockstep the bench may send 1000 samples in a second or in a minute: the unit's HC_HEALTH comes
    every 100 ms of its own time all the same (10 over 1 s of 1000 samples)."""
    u = aligned()
    u.command("NAVIGATE")
    u.take(u.core.poll(u.t_us))
    healths = 0
    for _ in range(1000):
        u.t_us += 1000  # a sample every ms
        u.seq = (u.seq + 1) % 256
        frames = u.core.poll(u.t_us) + u.core.handle_frame(
            u.t_us, MSG["INTEG_COUNTS"].frame_id, dbc.encode(MSG["INTEG_COUNTS"], _counts(u.seq))
        )
        healths += sum(1 for fid, _ in frames if fid == MSG["HC_HEALTH"].frame_id)
    assert healths == 10


def _counts(seq: int) -> dict[str, float]:
    return {"COUNT_X": 0, "COUNT_Y": 0, "COUNT_Z": 0, "SEQUENCE": seq}


def test_after_a_stall_the_schedule_resumes_and_missed_frames_are_not_sent() -> None:
    u = Unit()
    u.take(u.core.poll(0))
    frames = u.core.poll(3_000_000)  # held up 3 s: one of each that fell due, not six heartbeats
    names = [DB.get_message_by_frame_id(f).name for f, _ in frames]
    assert names.count("HC_HEARTBEAT") == 1 and names.count("HC_HEALTH") == 1
    assert [DB.get_message_by_frame_id(f).name for f, _ in u.core.poll(3_100_000)].count("HC_HEALTH") == 1


# ---------------------------------------------------------------- the page itself


def test_every_test_the_contract_names_exists() -> None:
    """Each rule of docs/CONTRACT.md names the test holding it (``tests/FILE.py::NAME``): every one exists."""
    text = (ROOT / "docs" / "CONTRACT.md").read_text()
    named = {(f or "test_contract_rules", n) for f, n in re.findall(r"`(?:tests/(test_\w+)\.py)?::(test_\w+)`", text)}
    here = set(re.findall(r"^def (test_\w+)\(", Path(__file__).read_text(), re.M))
    page = {"test_every_test_the_contract_names_exists", "test_the_contract_answers_each_of_its_versions_changes"}
    unnamed = here - page - {n for f, n in named if f == "test_contract_rules"}
    assert not unnamed, f"rules tested here but not named in docs/CONTRACT.md: {sorted(unnamed)}"
    defined = {f: (ROOT / "tests" / f"{f}.py").read_text() for f, _ in named}
    missing = [f"{f}::{n}" for f, n in sorted(named) if not re.search(rf"^def {n}\(", defined[f], re.M)]
    assert not missing, missing


def test_the_contract_answers_each_of_its_versions_changes() -> None:
    text = (ROOT / "docs" / "CONTRACT.md").read_text()
    section = text.split("## Changes, version by version", 1)[1].split("\n## ", 1)[0]
    for version in ("Version 1", "Version 2"):
        assert f"### {version}" in section
    for what in ("LOCKSTEP", "COUNT_CORRECTION", "ARITHMETIC", "BIAS_APPLIED", "ATTITUDE_COUNTER", "cadence"):
        assert what in section, what


# ---------------------------------------------------------------- faults


@pytest.mark.parametrize("kind", faults.KINDS)
def test_every_fault_kind_has_the_outcome_the_contract_states(kind: str) -> None:
    """Each kind of docs/CONTRACT.md's fault table on Section 4's motion: a correct unit passes all but
    restart, which FAILs saying the unit restarted (the run cannot go on)."""
    count = {"silence": 300, "restart": 1, "config": 1}.get(kind, 3)
    event = faults.FaultEvent(kind, 5.0, count, delay_s=0.2) if kind == "delay" else faults.FaultEvent(kind, 5.0, count)
    scn = load_scenario("section4", duration_s=12.0)
    pacing = "realtime" if kind == "delay" else "lockstep"
    s = execute(scn, DirectBus(), session.Options(stem=None, pacing=pacing), faults=faults.FaultPlan(events=(event,)))
    if kind == "restart":
        assert s.verdict == "fail" and "the unit restarted" in str(s.aborted), (s.aborted, s.failures)
    else:
        assert s.verdict == "pass", (kind, s.failures, s.inconclusive)
        assert any(kind in e["fault"] for e in s.faults["events"])
