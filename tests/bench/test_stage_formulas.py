"""The detector stages (bench.pmt.stages) at the edges of what their docstrings allow, each
against the stated formula: slot lengths from either form of schedule, defaults that leave a
value alone, what a random stage refuses, the detector response and its inverse in blocks and
across gaps, and the digitizer's code range for other word lengths and sample counts.

What it expects: the detector stages at their edges.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from dmdbench.bench.pmt.stages import (
    ELEMENTARY_CHARGE_C,
    Background,
    Digitizer,
    FirstOrderLowPass,
    GainNoise,
    PhotonScaling,
    ShotNoise,
)
from dmdbench.contracts.timeline import slot_lengths_ns
from dmdbench.controller.dsp import first_order_inverse

pytestmark = pytest.mark.oracle


def test_slot_lengths_from_a_schedule_a_window_list_or_lengths():
    schedule = np.array([[0, 45_000, 0], [50_000, 60_000, 1]])
    for form in (schedule, schedule[:, :2], schedule[:, 1] - schedule[:, 0],
                 schedule.astype(np.int32), [45_000, 10_000]):
        got = slot_lengths_ns(form)
        assert got.dtype == np.int64 and got.tolist() == [45_000, 10_000]
    for bad in (np.zeros((2, 1)), np.zeros((2, 3, 3)), np.float64(5.0)):
        with pytest.raises(ValueError, match="slot_ns"):
            slot_lengths_ns(bad)


def test_scaling_and_background_defaults_change_nothing_else():
    s = np.array([0.0, 1000.0, 2.5e6])
    lengths = np.array([45_000, 45_000, 166_000])
    np.testing.assert_array_equal(PhotonScaling(0.004).apply(s, lengths), s * 0.004)
    assert PhotonScaling(0.004).apply(s.astype(np.int64), lengths).dtype == np.float64
    np.testing.assert_array_equal(Background().apply(s, lengths), s)
    np.testing.assert_allclose(Background(ambient_pe_per_ns=1e-3).apply(s, lengths),
                               s + 1e-3 * lengths, rtol=1e-15)
    np.testing.assert_allclose(Background(dark_pe_per_ns=5e-7).apply(s, lengths),
                               s + 5e-7 * lengths, rtol=1e-15)


def test_shot_noise_of_nothing_is_nothing_and_bad_means_are_refused():
    rng = np.random.default_rng(0)
    out = ShotNoise().apply(np.zeros(5), None, rng)
    assert out.tolist() == [0.0] * 5 and out.dtype == np.float64
    for bad in ([-1e-9], [np.nan], [np.inf], [1.0, -np.inf]):
        with pytest.raises(ValueError, match="finite and >= 0"):
            ShotNoise().apply(np.array(bad), None, rng)
    for not_a_generator in (None, 7, np.random.RandomState(0)):
        with pytest.raises(ValueError, match="Generator"):
            ShotNoise().apply(np.ones(3), None, not_a_generator)


def test_gain_noise_edges():
    rng = np.random.default_rng(1)
    x = np.array([0.0, 3.0, 40.0])
    for f in (1.0, 0.9):  # no excess noise: the counts as they are, no generator needed
        out = GainNoise(f).apply(x, None, None)
        assert out.tolist() == x.tolist() and out is not x
    noisy = GainNoise(1.5).apply(x, None, rng)
    assert noisy[0] == 0.0 and (noisy[1:] > 0).all() and noisy.dtype == np.float64
    for bad in ([-1.0], [np.nan], [np.inf]):
        with pytest.raises(ValueError, match="finite and >= 0"):
            GainNoise(1.5).apply(np.array(bad), None, rng)
    with pytest.raises(ValueError, match="Generator"):
        GainNoise(1.5).apply(x, None, None)


def test_detector_time_constant_and_an_empty_run():
    lp = FirstOrderLowPass(20_000.0)
    assert lp.tau_ns == pytest.approx(1e9 / (2 * math.pi * 20_000.0), rel=1e-15)
    assert FirstOrderLowPass(1e6).tau_ns == pytest.approx(159.15494309189535)
    empty = lp.apply(np.zeros(0), np.zeros((0, 3), np.int64))
    assert empty.shape == (0,)
    x, y_end = first_order_inverse(np.zeros(0), np.zeros(0, np.int64), lp.tau_ns, y0=0.25)
    assert x.shape == (0,) and y_end == 0.25


def _schedule(lengths, gaps):
    start = np.concatenate([[0], np.cumsum(np.asarray(lengths[:-1]) + gaps[:-1])])
    return np.stack([start, start + lengths, np.arange(len(lengths)) % 3], axis=1)


def test_the_inverse_undoes_the_response_across_gaps_and_in_blocks():
    rng = np.random.default_rng(4)
    lengths = rng.integers(20_000, 60_000, 30)
    gaps = rng.integers(0, 3, 30) * rng.integers(0, 20_000, 30)
    sched = _schedule(lengths, gaps)
    x = rng.uniform(0, 1000, 30)
    lp = FirstOrderLowPass(15_000.0)
    y = lp.apply(x, sched)
    np.testing.assert_allclose(first_order_inverse(y, sched, lp.tau_ns)[0], x, rtol=1e-9,
                               atol=1e-9)
    whole, y_end = first_order_inverse(y, sched, lp.tau_ns)
    # blocks of a back-to-back run, the state carried: equal to one call, bit for bit
    back = _schedule(lengths, np.zeros(30, np.int64))
    yb = lp.apply(x, back)
    one, end_one = first_order_inverse(yb, back, lp.tau_ns)
    a, state = first_order_inverse(yb[:11], back[:11], lp.tau_ns)
    b, end_two = first_order_inverse(yb[11:], back[11:], lp.tau_ns, y0=state)
    assert np.array_equal(np.concatenate([a, b]), one) and end_two == end_one
    # y_end is the output rate after the last slot: settled at its input rate for a long slot
    long = np.array([5_000_000])
    assert first_order_inverse(np.array([3e6]), long, lp.tau_ns)[1] == pytest.approx(0.6)


def test_the_response_is_settled_at_the_first_slot_and_leaks_forward_only():
    lp = FirstOrderLowPass(20_000.0)
    x = np.array([500.0, 500.0, 500.0, 0.0, 0.0, 2000.0])
    y = lp.apply(x, np.full(6, 45_000))
    assert y[:3].tolist() == pytest.approx([500.0] * 3, rel=1e-12)
    assert 0 < y[4] < y[3] < 500.0 and y[5] < 2000.0
    a = math.exp(-45_000 / lp.tau_ns)
    assert y[3] == pytest.approx(500.0 / 45_000 * lp.tau_ns * (1 - a), rel=1e-12)


@pytest.mark.parametrize("bits, k, range_v", [(8, 1, 0.5), (12, 5, 2.0), (1, 3, 1.0)])
def test_digitizer_code_range_and_volts(bits, k, range_v):
    d = Digitizer(bits=bits, input_range_v=range_v, samples_per_slot=k, gain_e_per_pe=2e6,
                  transimpedance_v_per_a=5e4)
    half = 2 ** (bits - 1)
    lsb = range_v / half
    assert d.lsb_v == pytest.approx(lsb)
    t = 45_000
    per_volt = t / 1e9 / (2e6 * ELEMENTARY_CHARGE_C * 5e4)  # pe per slot for 1 V
    volts = np.array([0.0, 0.3 * lsb, -0.7 * lsb, range_v - lsb, range_v, 50.0, -range_v,
                      -range_v - lsb, np.inf, -np.inf])
    pe = volts * per_volt
    assert d.volts(pe, np.full(len(pe), t)) == pytest.approx(volts, rel=1e-12)
    codes = d.apply(pe, np.full(len(pe), t))
    expected = np.clip(np.rint(k * volts / lsb), -k * half, k * (half - 1))
    np.testing.assert_array_equal(codes, expected)
    sat = d.saturated(pe, np.full(len(pe), t))
    raw = np.rint(k * volts / lsb)
    np.testing.assert_array_equal(sat, (raw > k * (half - 1)) | (raw < -k * half))
    if bits > 1:  # a full-scale input and anything beyond it, either way, is flagged
        assert sat.tolist() == [False, False, False, False, True, True, False, True, True, True]
    assert codes.max() == k * (half - 1) and codes.min() == -k * half
