"""Memory bounds and input forms that surviving mutants showed untested (benchmarks/mutation.py):
the overlap matrix and the numpy reference work in chunks as large as their documented bounds
allow and no larger, and the overlap matrix takes windows in any integer-valued form, refuses
malformed ones and has a shape for no windows at all.
"""

from __future__ import annotations

import numpy as np
import pytest
from dmdbench.bench.compute import InnerProducts
from dmdbench.bench.compute import reference as reference_module
from dmdbench.contracts.timeline import Clock, overlap_weights, row_sums
from dmdbench.contracts.timeline import overlap as overlap_module

pytestmark = pytest.mark.mutation


@pytest.mark.parametrize("limit", [1, 7, 64, 1 << 22])
@pytest.mark.parametrize("phase", [0, -13, 4_000])
def test_overlap_chunks_are_the_largest_under_the_bound(limit, phase):
    rng = np.random.default_rng(limit)
    s = np.sort(rng.integers(-5_000, 90_000, 300))
    e = s + rng.integers(1, 9_000, 300)
    e[150:] = phase + 1_000 * (np.arange(150) + 7)  # ending exactly on frame edges too
    s[150:] = e[150:] - 12_000  # the widest windows: 12 frames
    frames = Clock(1_000, phase)
    # frames a window spans: ⌊(e − 1 − φ)/T⌋ − ⌊(s − φ)/T⌋ + 1 (the module docstring)
    span = max((int(b) - 1 - phase) // 1_000 - (int(a) - phase) // 1_000 + 1
               for a, b in zip(s, e, strict=True))
    step = max(1, limit // span)
    expected = [(i, min(i + step, 300)) for i in range(0, 300, step)]
    old = overlap_module._CHUNK_ELEMENTS
    overlap_module._CHUNK_ELEMENTS = limit
    try:
        assert overlap_module._chunks(s, e, frames) == expected
        w = overlap_weights(s, e, frames, 100)
    finally:
        overlap_module._CHUNK_ELEMENTS = old
    assert (row_sums(w) == row_sums(overlap_weights(s, e, frames, 100))).all()


def test_reference_chunks_hold_the_documented_number_of_frames(monkeypatch):
    seen = []
    original = reference_module.frame_values

    def recording(chunk, packing, width):
        seen.append(len(chunk))
        return original(chunk, packing, width)

    monkeypatch.setattr(reference_module, "frame_values", recording)
    frames = np.ones((23, 6, 10), np.uint8)
    patterns = np.ones((2, 6, 10), np.uint8)
    for limit, rows in ((10 * 4 * 5, (1, 5)), (10 * 6 * 2 + 3, None), (1, (2, 3))):
        monkeypatch.setattr(reference_module, "CHUNK_ELEMENTS", limit)
        seen.clear()
        g = InnerProducts(patterns, backend="numpy")(frames, "uint8", rows=rows)
        r0, r1 = rows or (0, 6)
        step = max(1, limit // ((r1 - r0) * 10))
        assert seen == [min(step, 23 - k) for k in range(0, 23, step)]
        assert g.tolist() == [[(r1 - r0) * 10] * 2] * 23


def test_windows_in_any_integer_valued_form():
    frames = Clock(10)
    want = overlap_weights(np.array([0, 5]), np.array([12, 30]), frames, 4).toarray()
    for s, e in (([0.0, 5.0], [12.0, 30.0]), (np.array([0, 5], np.int32), [12, 30]),
                 ((0, 5), np.array([12, 30], np.uint16))):
        w = overlap_weights(s, e, frames, 4)
        assert w.dtype == np.int64 and (w.toarray() == want).all()


def test_malformed_windows_are_refused_and_no_windows_is_an_empty_matrix():
    frames = Clock(10)
    with pytest.raises(ValueError, match="1-D arrays of the same length"):
        overlap_weights(np.array([[0, 5]]), np.array([[10, 15]]), frames, 3)
    with pytest.raises(ValueError, match="1-D arrays of the same length"):
        overlap_weights(np.array([0, 5]), np.array([10]), frames, 3)
    with pytest.raises(ValueError, match="n_frames must be >= 0"):
        overlap_weights(np.array([0]), np.array([10]), frames, -1)
    for loop in (False, True):
        w = overlap_weights(np.zeros(0, np.int64), np.zeros(0, np.int64), frames, 3, loop=loop)
        assert w.shape == (0, 3) and w.nnz == 0 and w.dtype == np.int64
        assert row_sums(w).shape == (0,)
