"""bench.compute's reference and input checks against plain Python: G[k, p] = Σ x·w with Python
ints (binary and uint8 frames) and a left-to-right, top-to-bottom float sum (the documented
order), for every pattern kind and frame packing, whole frames and row bands, in any chunking;
the classification of patterns and the limits the engines promise (int32 weights, int64 sums).

What it expects: the reference against Python sums for every kind and packing.
"""

from __future__ import annotations

import numpy as np
import pytest
from dmdbench.bench.compute import InnerProducts, inner_products
from dmdbench.bench.compute import inputs as inputs_module
from dmdbench.bench.compute import reference as reference_module
from dmdbench.bench.compute.inputs import (
    INT32_MAX,
    as_frames,
    check_rows,
    packed_width,
    prepare_patterns,
    result_dtype,
)

pytestmark = pytest.mark.oracle


def python_g(frames, packing, patterns, rows):
    """G by loops: bits unpacked by hand (bit 7 of byte 0 is column 0), exact ints or floats
    added in the documented order."""
    n_pat, h, w = patterns.shape
    r0, r1 = rows
    out = []
    for frame in frames:
        if packing == "alp_binary_topdown":
            values = [[(int(frame[r][c // 8]) >> (7 - c % 8)) & 1 for c in range(w)]
                      for r in range(h)]
        else:
            values = frame.tolist()
        g_row = []
        for p in range(n_pat):
            total = 0 if patterns.dtype.kind in "biu" and packing != "float" else 0.0
            for r in range(r0, r1):
                row_sum = 0 if isinstance(total, int) else 0.0
                for c in range(w):
                    row_sum = row_sum + values[r][c] * patterns[p, r, c].item()
                total = total + row_sum
            g_row.append(total)
        out.append(g_row)
    return out


CASES = [("binary", "alp_binary_topdown"), ("binary", "uint8"), ("binary", "float"),
         ("integer", "alp_binary_topdown"), ("integer", "uint8"), ("integer", "float"),
         ("float", "alp_binary_topdown"), ("float", "uint8"), ("float", "float")]


def _inputs(kind, packing, rng, n=3, h=5, w=13):
    patterns = {"binary": rng.integers(0, 2, (2, h, w)).astype(bool),
                "integer": rng.integers(-INT32_MAX, INT32_MAX, (2, h, w)).astype(np.int64),
                "float": rng.normal(size=(2, h, w))}[kind]
    frames = {"alp_binary_topdown": rng.integers(0, 256, (n, h, packed_width(w)),
                                                 dtype=np.uint8),
              "uint8": rng.integers(0, 256, (n, h, w), dtype=np.uint8),
              "float": rng.normal(size=(n, h, w)) * 100}[packing]
    return patterns, frames


@pytest.mark.parametrize("kind, packing", CASES)
@pytest.mark.parametrize("rows", [None, (1, 4), (2, 2)])
def test_the_reference_is_the_plain_sum(kind, packing, rows):
    rng = np.random.default_rng(len(kind) + len(packing))
    patterns, frames = _inputs(kind, packing, rng)
    g = InnerProducts(patterns, backend="numpy")(frames, packing, rows=rows)
    exact = kind != "float" and packing != "float"
    assert g.dtype == (np.int64 if exact else np.float64)
    assert result_dtype(prepare_patterns(patterns).kind, packing) == g.dtype
    expected = python_g(frames, packing, prepare_patterns(patterns).values,
                        rows or (0, patterns.shape[1]))
    if exact:
        assert g.tolist() == expected
    else:
        np.testing.assert_array_equal(g, np.array(expected, dtype=np.float64))


@pytest.mark.parametrize("backend", ["numpy", "opencl"])
def test_integer_sums_beyond_float64_are_exact(backend):
    frames = np.full((1, 4, 5000), 255, np.uint8)
    frames[0, 1, ::3] = 254
    weights = np.full((2, 4, 5000), INT32_MAX, np.int64)
    weights[1, 2] = -INT32_MAX
    g = InnerProducts(weights, backend=backend)(frames, "uint8")
    expected = [sum(int(v) * INT32_MAX for v in frames[0].ravel()),
                sum(int(v) * INT32_MAX * (-1 if r == 2 else 1)
                    for r in range(4) for v in frames[0, r])]
    assert g.dtype == np.int64 and g.tolist() == [expected] and expected[0] > 2**53


@pytest.mark.parametrize("packing", ["alp_binary_topdown", "uint8", "float"])
def test_chunks_of_any_size_give_the_same_sums(monkeypatch, packing):
    rng = np.random.default_rng(9)
    patterns, frames = _inputs("integer", packing, rng, n=7)
    whole = inner_products(frames, packing, patterns, backend="numpy", rows=(1, 5))
    for elements in (1, 13 * 4, 13 * 4 * 3 + 1):
        monkeypatch.setattr(reference_module, "CHUNK_ELEMENTS", elements)
        np.testing.assert_array_equal(
            inner_products(frames, packing, patterns, backend="numpy", rows=(1, 5)), whole)


def test_pattern_kinds_and_their_device_values():
    b = prepare_patterns(np.array([[[0, 1], [1, 0]]], dtype=np.int16))
    assert b.kind == "binary" and b.values.dtype == np.uint8 and b.values.flags.c_contiguous
    assert (b.count, b.height, b.width) == (1, 2, 2)
    assert prepare_patterns(np.ones((1, 1, 1), bool)).values.dtype == np.uint8
    assert prepare_patterns(np.zeros((1, 1, 1), np.uint64)).kind == "binary"
    i = prepare_patterns(np.array([[[-1, 1]]]))
    assert i.kind == "integer" and i.values.dtype == np.int32
    assert prepare_patterns(np.array([[[2, 0]]], np.uint8)).kind == "integer"
    f = prepare_patterns(np.ones((1, 1, 2), np.float32)[:, :, ::-1])
    assert f.kind == "float" and f.values.dtype == np.float64 and f.values.flags.c_contiguous
    for bad in (np.array([[["a"]]]), np.ones((1, 1, 1), complex)):
        with pytest.raises(TypeError, match="not allowed"):
            prepare_patterns(bad)


@pytest.mark.parametrize("lo, hi, ok", [(-INT32_MAX, INT32_MAX, True),
                                        (-INT32_MAX - 1, 0, False), (0, INT32_MAX + 1, False)])
def test_integer_weights_must_fit_int32(lo, hi, ok):
    w = np.array([[[lo, hi]]], dtype=np.int64)
    if ok:
        assert prepare_patterns(w).values.tolist() == [[[lo, hi]]]
    else:
        with pytest.raises(ValueError, match="int32"):
            prepare_patterns(w)


def test_weights_whose_sum_could_overflow_int64_are_refused(monkeypatch):
    # 255 · max|w| · H · W must fit int64: shrink the limit to test both sides of it
    monkeypatch.setattr(inputs_module, "INT64_MAX", 255 * 7 * 2 * 3)
    assert prepare_patterns(np.full((1, 2, 3), 7)).kind == "integer"
    assert prepare_patterns(np.full((1, 2, 3), -7)).kind == "integer"
    for w in (8, -8):
        with pytest.raises(ValueError, match="overflows int64"):
            prepare_patterns(np.full((1, 2, 3), w))


def test_packed_width_and_row_ranges():
    assert [packed_width(w) for w in range(1, 18)] == [1] * 8 + [2] * 8 + [3]
    assert check_rows(None, 7) == (0, 7)
    assert check_rows((np.int64(2), 2), 7) == (2, 2) and check_rows([0, 7], 7) == (0, 7)
    for bad in ((-1, 3), (4, 3), (0, 8)):
        with pytest.raises(ValueError, match="0 <= r0 <= r1 <= 7"):
            check_rows(bad, 7)
    for bad in ((1,), (1, 2, 3), 5, ("a", 2)):
        with pytest.raises(TypeError, match="pair of ints"):
            check_rows(bad, 7)


def test_frames_are_kept_as_sliceable_arrays_or_converted():
    a = np.zeros((1, 2, 3), np.uint8)
    assert as_frames(a) is a

    class Dataset:  # what h5py.Dataset offers
        shape, dtype = (1, 2, 3), np.dtype(np.uint8)

        def __getitem__(self, item):
            return a[item]

    d = Dataset()
    assert as_frames(d) is d
    listed = as_frames(a.tolist())
    assert isinstance(listed, np.ndarray) and listed.shape == (1, 2, 3)


def test_engine_options_and_descriptions():
    ones = np.ones((2, 3, 8), bool)
    with pytest.raises(TypeError, match="takes no options"):
        InnerProducts(ones, backend="numpy", fp64=True)
    numpy_engine = InnerProducts(ones, backend="numpy")
    assert numpy_engine.info == {"backend": "numpy", "device": "numpy", "kind": "binary"}
    assert numpy_engine.last_timings == {}
    assert repr(numpy_engine) == "InnerProducts(2 binary patterns 3x8, device='numpy')"
    cl_engine = InnerProducts(ones)
    frames = np.full((4, 3, 1), 0xFF, np.uint8)
    assert cl_engine(frames, "alp_binary_topdown").tolist() == [[24, 24]] * 4
    timings = cl_engine.last_timings
    assert set(timings) == {"upload_s", "kernel_s", "download_s"}
    assert timings["kernel_s"] > 0 and all(v >= 0 for v in timings.values())
    assert set(cl_engine.info) == {"backend", "device", "kind", "fp64", "zero_copy"}
