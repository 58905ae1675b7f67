"""contracts.timeline against its definitions written as plain Python-int loops (no numpy integer
arithmetic in the expectation): clock ticks and the ticks inside a window for any phase and
window, the overlap matrix W[n, k] = max(0, min(e_n, φ + (k+1)T) − max(s_n, φ + kT)) with dark
or looped frames outside the sequence, its row sums, and time averages over finite frames.

What it expects: clock ticks, overlaps, row sums and time averages against Python-int loops
"""

from __future__ import annotations

import numpy as np
import pytest
from dmdbench.contracts.timeline import Clock, overlap_weights, row_sums, slots_of, time_average
from dmdbench.contracts.timeline import overlap as overlap_module
from hypothesis import given, settings
from hypothesis import strategies as st

pytestmark = pytest.mark.oracle


def ticks_inside(period, phase, t0, t1):
    """Every tick n with [phase + n·T, phase + (n+1)·T) inside [t0, t1)."""
    n = (t0 - phase) // period - 2
    out = []
    while phase + n * period < t1:
        if phase + n * period >= t0 and phase + (n + 1) * period <= t1:
            out.append(n)
        n += 1
    return out


def dense_overlap(starts, ends, period, phase, n_frames, loop):
    w = [[0] * n_frames for _ in starts]
    for i, (s, e) in enumerate(zip(starts, ends, strict=True)):
        k = (s - phase) // period
        while phase + k * period < e:
            a, b = max(s, phase + k * period), min(e, phase + (k + 1) * period)
            target = k % n_frames if loop and n_frames else k
            if b > a and 0 <= target < n_frames:
                w[i][target] += b - a
            k += 1
    return w


@settings(max_examples=300, deadline=None)
@given(period=st.integers(1, 10**6), phase=st.integers(-10**7, 10**7),
       t0=st.integers(-10**7, 10**7), ticks=st.integers(0, 200), part=st.floats(0, 1))
def test_ticks_within_a_window_for_any_phase(period, phase, t0, ticks, part):
    clock = Clock(period, phase)
    t1 = t0 + int((ticks + part) * period)
    got = clock.ticks_within(t0, t1)
    assert got.dtype == np.int64
    assert got.tolist() == ticks_inside(period, phase, t0, t1)
    for t in (t0, t1, phase, phase - 1):
        n = int(clock.tick_at(t))
        assert int(clock.start_ns(n)) <= t < int(clock.start_ns(n + 1))


@settings(max_examples=150, deadline=None)
@given(p_frame=st.integers(1, 5000), phase=st.integers(-20_000, 20_000),
       n_frames=st.integers(0, 12), loop=st.booleans(),
       windows=st.lists(st.tuples(st.integers(-30_000, 60_000), st.integers(1, 20_000)),
                        min_size=1, max_size=12))
def test_overlap_weights_equal_the_definition(p_frame, phase, n_frames, loop, windows):
    starts = [s for s, _ in windows]
    ends = [s + d for s, d in windows]
    w = overlap_weights(np.array(starts), np.array(ends), Clock(p_frame, phase), n_frames,
                        loop=loop)
    assert w.shape == (len(starts), n_frames) and w.dtype == np.int64
    expected = dense_overlap(starts, ends, p_frame, phase, n_frames, loop)
    assert w.toarray().tolist() == expected
    assert row_sums(w).tolist() == [sum(row) for row in expected]
    if loop and n_frames:
        assert row_sums(w).tolist() == [e - s for s, e in zip(starts, ends, strict=True)]


def test_overlap_weights_in_many_chunks_equal_one_chunk(monkeypatch):
    s, e = slots_of(Clock(1_700, 300), 0, 500)  # inside the 2000 frames of 450 ns
    one = overlap_weights(s, e, Clock(450, -77), 2000)
    monkeypatch.setattr(overlap_module, "_CHUNK_ELEMENTS", 16)
    many = overlap_weights(s, e, Clock(450, -77), 2000)
    assert (one != many).nnz == 0 and np.array_equal(one.indptr, many.indptr)
    assert row_sums(many).tolist() == [1_700] * 500


def test_slots_of_are_consecutive_ticks():
    start, end = slots_of(Clock(45_000, -7), -3, 5)
    assert start.tolist() == [-7 + 45_000 * n for n in range(-3, 2)]
    assert (end - start).tolist() == [45_000] * 5 and start.dtype == end.dtype == np.int64


@pytest.mark.parametrize("d", [1, 2])
def test_time_average_is_the_weighted_mean_of_the_finite_frames(d):
    rng = np.random.default_rng(d)
    values = rng.normal(size=(9, d)) if d > 1 else rng.normal(size=9)
    values[[2, 5]] = np.nan
    starts, ends = [0, 5, 33, 70, 20], [50, 12, 47, 90, 31]
    w = overlap_weights(np.array(starts), np.array(ends), Clock(10, 0), 9)
    dense = np.array(dense_overlap(starts, ends, 10, 0, 9, False), dtype=float)
    got = time_average(values, w)
    flat = np.asarray(values, dtype=float).reshape(9, -1)
    for i, row in enumerate(dense):
        keep = row * np.isfinite(flat).all(axis=1)
        if keep.sum() == 0:
            assert np.isnan(got[i]).all()
        else:
            want = (keep[:, None] * np.nan_to_num(flat)).sum(axis=0) / keep.sum()
            np.testing.assert_allclose(np.reshape(got[i], -1), want, rtol=1e-12)
    assert got.shape == (5,) + values.shape[1:]


def test_time_average_keeps_the_value_shape():
    w = overlap_weights(np.array([0, 10]), np.array([20, 30]), Clock(10), 3)
    values = np.arange(12.0).reshape(3, 2, 2)
    out = time_average(values, w)
    assert out.shape == (2, 2, 2)
    np.testing.assert_allclose(out[0], (values[0] + values[1]) / 2)
    np.testing.assert_allclose(out[1], (values[1] + values[2]) / 2)


def test_clock_accepts_numpy_integers_and_refuses_bools():
    c = Clock(np.int32(45_000), np.int64(-5))
    assert type(c.period_ns) is int and type(c.phase_ns) is int
    for bad in (True, 45_000.0, "45000"):
        with pytest.raises(TypeError):
            Clock(bad)
        with pytest.raises(TypeError):
            Clock(45_000, bad)
    with pytest.raises(ValueError):
        Clock(-45_000)


def test_one_ns_of_a_frame_is_enough_for_an_average():
    w = overlap_weights(np.array([9, 0]), np.array([11, 10]), Clock(10), 2)
    values = np.array([[np.nan, np.nan], [4.0, 5.0]])
    out = time_average(values, w)
    assert out[0].tolist() == [4.0, 5.0]  # 1 ns of frame 1, and frame 0 has no value
    assert np.isnan(out[1]).all()
