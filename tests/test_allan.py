"""The Allan deviation (bench.judge.allan) against allantools, the field's library, and the floor it is read against."""

from __future__ import annotations

import allantools
import numpy as np
import pytest

from bench.judge import allan


@pytest.mark.parametrize("n", [1000, 4097, 200_003])
def test_oadev_is_allantools_overlapping_deviation_at_octave_taus(n: int) -> None:
    rng = np.random.default_rng(n)
    phase = np.cumsum(rng.normal(size=n)) * 1e-3 + rng.normal(size=n) * 1e-2  # random walk and white phase
    taus, devs = allan.oadev(phase, 100.0)
    want_taus, want_devs, _, _ = allantools.oadev(phase, rate=100.0, data_type="phase", taus="octave")
    assert taus == pytest.approx(want_taus.tolist(), rel=1e-12)
    assert devs == pytest.approx(want_devs.tolist(), rel=1e-9)
    assert len(taus) >= 9  # octaves up to N/2, the last with more than one difference


def test_white_angle_noise_of_one_lsb_sits_on_the_quantization_floor() -> None:
    # an angle rounded to q: white angle noise q / sqrt(12), whose rate's deviation is q / (2 tau) (IEEE 952)
    rng = np.random.default_rng(3)
    q, period_s = 0.01, 0.01
    angle = np.cumsum(rng.uniform(0.0, 1.0, 100_000))  # moves by up to 100 LSB a sample: its roundings independent
    err = np.round(angle / q) * q - angle
    a = allan.allan(np.arange(100_000) * period_s, err, err, q, period_s)
    for tau, dev, floor in zip(a["tau_s"][:6], a["heading_deg_h"][:6], a["floor_deg_h"][:6], strict=True):
        assert dev == pytest.approx(floor, rel=0.1), tau
    assert allan.allan(np.arange(999) * period_s, err[:999], err[:999], q, period_s) == {}


def test_the_deviation_is_of_the_longest_stretch_of_replies_within_the_mask() -> None:
    rng = np.random.default_rng(5)
    n = 20_000
    t = np.arange(n) * 0.01
    he = rng.normal(size=n) * 0.01
    te = np.abs(rng.normal(size=n)) * 0.01
    he[3000] = np.nan  # a reply missing: stretches [0, 3000) and [3001, n)
    within = np.ones(n, dtype=bool)
    within[15_000:] = False  # ... and the mask ends the second at 15000
    a = allan.allan(t, he, te, 0.01, 0.01, within=within)
    assert (a["samples"], a["from_s"], a["to_s"]) == (11_999, t[3001], t[14_999])
    want = allan.oadev(te[3001:15_000], 100.0)
    assert a["tilt_deg_h"] == pytest.approx([x * 3600.0 for x in want[1]], rel=1e-12)
    assert allan.longest_run(np.array([True, False, True, True, False])) == (2, 4)
    assert allan.longest_run(np.zeros(4, dtype=bool)) == (0, 0)


@pytest.mark.parametrize("chunk", [1, 7, 1 << 16])
def test_the_heading_error_unwrapped_a_chunk_at_a_time_is_numpys_unwrap_bit_for_bit(chunk: int) -> None:
    rng = np.random.default_rng(chunk)
    walk = np.cumsum(rng.normal(scale=90.0, size=20_000))  # many wraps
    wrapped = (walk + 180.0) % 360.0 - 180.0
    wrapped[100:110] = [170.0, -10.0, 170.0, -190.0, 170.0, 350.0, -10.0, 170.0, -10.0, 0.0]  # jumps of exactly 180
    got = allan.unwrap_deg(wrapped, chunk=chunk)
    assert np.array_equal(got, np.unwrap(wrapped, period=360.0))
    again = wrapped.copy()  # the summary's: written over the series it was given
    assert allan.unwrap_deg(again, chunk=chunk, in_place=True) is again and np.array_equal(again, got)
    assert allan.unwrap_deg(np.empty(0)).shape == (0,) and allan.unwrap_deg(np.array([5.0])).tolist() == [5.0]
