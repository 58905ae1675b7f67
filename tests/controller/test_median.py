"""The median filters against a brute-force loop written from their definition, for several
window sizes (a window two rows short passes a ramp or a lone spike; it fails here).

Definition (controller.dsp, the paper's filter along time): an invalid row first takes the value
of the next valid row (the last valid one after the end); output row i is then the median of
rows i − s//2 … i + s − 1 − s//2, indices clamped to the ends ("nearest"); for even s it is the
element of rank s//2 of the sorted window (scipy.ndimage's convention). For odd s this is the
ordinary median, so those sizes are also checked against np.median.

What it expects: both median filters = a brute-force window, sizes 1–11, odd and even, invalid
rows, flush
"""

from __future__ import annotations

import numpy as np
import pytest
from dmdbench.controller.dsp import StreamingMedian, median_filter

pytestmark = pytest.mark.oracle

SIZES = [1, 2, 3, 4, 5, 6, 7, 9, 11]


def brute_force_median(xy: np.ndarray, valid: np.ndarray, size: int) -> np.ndarray:
    n = len(xy)
    if size <= 1 or not valid.any():
        return xy.astype(np.float64).copy()
    valid_rows = [i for i in range(n) if valid[i]]
    filled = np.empty_like(xy, dtype=np.float64)
    for i in range(n):
        later = [j for j in valid_rows if j >= i]
        filled[i] = xy[later[0] if later else valid_rows[-1]]
    out = np.empty_like(filled)
    left = size // 2
    for i in range(n):
        rows = [min(max(i + k, 0), n - 1) for k in range(-left, size - left)]
        for axis in range(xy.shape[1]):
            window = sorted(filled[r, axis] for r in rows)
            out[i, axis] = window[size // 2]
    return out


def _data(seed: int, n: int = 60, p_invalid: float = 0.2):
    rng = np.random.default_rng(seed)
    xy = rng.normal(100.0, 5.0, size=(n, 2)).round(1)  # ties too
    valid = rng.random(n) >= p_invalid
    return xy, valid


@pytest.mark.parametrize("size", SIZES)
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_median_filter_equals_the_brute_force_window(size, seed):
    xy, valid = _data(seed)
    np.testing.assert_array_equal(median_filter(xy, valid, size),
                                  brute_force_median(xy, valid, size))


@pytest.mark.parametrize("size", SIZES)
@pytest.mark.parametrize("n, seed", [(60, 0), (70_000, 1), (140_001, 2)])
def test_median_filter_equals_scipys_on_the_filled_rows(size, n, seed):
    """scipy.ndimage.median_filter (size (s, 1), "nearest") on the rows filled as the
    definition says: a second, independent implementation, over runs longer than the blocks
    median_filter works in (2^16 rows)."""
    from scipy import ndimage

    xy, valid = _data(seed, n)
    got = median_filter(xy, valid, size)
    if size <= 1:
        np.testing.assert_array_equal(got, xy)
        return
    idx = np.flatnonzero(valid)
    filled = xy[idx[np.clip(np.searchsorted(idx, np.arange(n)), 0, len(idx) - 1)]]
    np.testing.assert_array_equal(got, ndimage.median_filter(filled, size=(size, 1),
                                                             mode="nearest"))


@pytest.mark.parametrize("size", [3, 5, 7, 9])
def test_odd_windows_are_the_ordinary_median(size):
    rng = np.random.default_rng(size)
    xy = rng.normal(size=(40, 2))
    out = median_filter(xy, np.ones(40, bool), size)
    h = size // 2
    for i in range(h, 40 - h):
        np.testing.assert_array_equal(out[i], np.median(xy[i - h : i + h + 1], axis=0))


@pytest.mark.parametrize("size", SIZES)
@pytest.mark.parametrize("seed", [3, 4])
def test_streaming_median_equals_the_brute_force_window(size, seed):
    xy, valid = _data(seed)
    stream = StreamingMedian(size)
    rng = np.random.default_rng(seed + 100)
    cuts = np.sort(rng.integers(0, len(xy) + 1, size=4))
    parts = [stream.push(xy[a:b], valid[a:b]) for a, b in zip(np.r_[0, cuts],
                                                               np.r_[cuts, len(xy)], strict=True)]
    got = np.concatenate(parts + [stream.flush()])
    assert len(got) == len(xy)
    np.testing.assert_array_equal(got, brute_force_median(xy, valid, size))


@pytest.mark.parametrize("size", [3, 4, 5, 7])
def test_a_spike_of_half_a_window_less_one_is_removed_and_one_more_is_kept(size):
    # a median of s values removes a run of up to (s - 1)//2 outliers and keeps a run of
    # s - s//2 (the window's majority): the window's size, not only its existence, is tested
    n = 30
    for run, removed in (((size - 1) // 2, True), (size - size // 2, False)):
        xy = np.zeros((n, 2))
        xy[10 : 10 + run] = 50.0
        out = median_filter(xy, np.ones(n, bool), size)
        assert (out[10 : 10 + run] == 0).all() == removed, (size, run)


def test_streaming_median_delay_is_the_windows_right_half():
    # row i is final once row i + size - 1 - size//2 has arrived: no earlier, no later
    for size in (2, 3, 5, 6):
        stream = StreamingMedian(size)
        right = size - 1 - size // 2
        out = [len(stream.push(np.array([[float(i), 0.0]]), np.array([True])))
               for i in range(12)]
        assert out == [0] * right + [1] * (12 - right), size
        assert len(stream.flush()) == right


@pytest.mark.parametrize("size", SIZES)
def test_trailing_and_all_invalid_rows_come_out_at_the_flush(size):
    xy = np.arange(20.0).reshape(10, 2)
    for valid in (np.array([True] * 6 + [False] * 4), np.zeros(10, bool)):
        stream = StreamingMedian(size)
        got = np.concatenate([stream.push(xy[:7], valid[:7]), stream.push(xy[7:], valid[7:]),
                              stream.flush()])
        np.testing.assert_array_equal(got, brute_force_median(xy, valid, size))
        again = stream.flush()  # the stream has ended: nothing more comes out
        assert again.shape == (0, 2)


@pytest.mark.parametrize("size", [1, 2, 5])
def test_integer_and_list_input_give_float64_rows(size):
    xy = np.array([[3, 4], [5, 6], [7, 8], [1, 2]], dtype=np.int32)
    valid = [1, 1, 0, 1]
    whole = median_filter(xy, np.array(valid, bool), size)
    assert whole.dtype == np.float64
    stream = StreamingMedian(size)
    parts = [stream.push(xy[:2].tolist(), np.array(valid[:2]).reshape(2, 1)),
             stream.push(xy[2:], valid[2:]), stream.flush()]
    assert all(p.dtype == np.float64 for p in parts)
    np.testing.assert_array_equal(np.concatenate(parts), whole)
