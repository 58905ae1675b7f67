"""bench.compute: OpenCL inner products equal the numpy reference bit for bit.

What it expects (``test_uint8_lanes_are_flushed_before_16_bits_overflow``): rows of bright
pixels long enough to overflow a 16-bit lane that is flushed late

What it expects (``test_*spans*``, ``test_uint8_spans_flush_at_every_128_words``): the span
kernels at full DMD size (all-ones frames and patterns, frame blocks full or not, uneven spans
and bands) and on either side of the 128-word flush, against int64 sums of the unpacked values
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from dmdbench.bench.compute import (
    COMPUTE_PACKINGS,
    InnerProducts,
    inner_products,
    opencl_device_info,
)
from dmdbench.bench.compute import opencl as ocl
from dmdbench.contracts.geometry import DMD_COLS, DMD_ROWS, FIELD, moment_axes_thirds
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

KINDS = ("binary", "integer", "float")
U = 2.0**-24


def make_patterns(rng, kind: str, shape) -> np.ndarray:
    if kind == "binary":
        return rng.integers(0, 2, shape, dtype=np.uint8)
    if kind == "integer":
        return rng.integers(-800, 801, shape).astype(np.int32)
    return rng.standard_normal(shape)


def make_frames(rng, packing: str, n: int, h: int, w: int, dtype=np.float64) -> np.ndarray:
    """Random frames; packed binary frames are random bytes, so the pad bits are garbage too."""
    if packing == "alp_binary_topdown":
        return rng.integers(0, 256, (n, h, (w + 7) // 8), dtype=np.uint8)
    if packing == "uint8":
        return rng.integers(0, 256, (n, h, w), dtype=np.uint8)
    return (rng.standard_normal((n, h, w)) * 10.0).astype(dtype)


def assert_same_bits(a: np.ndarray, b: np.ndarray) -> None:
    """Equal dtype, shape and every bit (so -0.0 differs from 0.0 and NaN equals itself)."""
    assert a.dtype == b.dtype and a.shape == b.shape
    assert np.array_equal(a.view(np.uint64), b.view(np.uint64)), (a, b)


def both(patterns, frames, packing, rows=None, **options):
    g_cl = InnerProducts(patterns, **options)(frames, packing, rows=rows)
    g_np = InnerProducts(patterns, backend="numpy")(frames, packing, rows=rows)
    return g_cl, g_np


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    kind=st.sampled_from(KINDS),
    packing=st.sampled_from(COMPUTE_PACKINGS),
    n=st.integers(0, 3),
    h=st.integers(1, 6),
    w=st.integers(1, 80),
    p=st.integers(1, 5),
    seed=st.integers(0, 2**32 - 1),
)
def test_opencl_equals_numpy_random(kind, packing, n, h, w, p, seed):
    rng = np.random.default_rng(seed)
    patterns = make_patterns(rng, kind, (p, h, w))
    frames = make_frames(rng, packing, n, h, w)
    g_cl, g_np = both(patterns, frames, packing)
    assert g_cl.shape == (n, p)
    assert_same_bits(g_cl, g_np)


@pytest.mark.parametrize("w", [37, 1000])
@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize(
    "packing, dtype",
    [("alp_binary_topdown", None), ("uint8", None), ("float", np.float32), ("float", np.float64)],
)
def test_awkward_widths(w, kind, packing, dtype):
    rng = np.random.default_rng(w)
    patterns = make_patterns(rng, kind, (3, 7, w))
    frames = make_frames(rng, packing, 4, 7, w, dtype=dtype)
    g_cl, g_np = both(patterns, frames, packing)
    expected = np.int64 if kind != "float" and packing != "float" else np.float64
    assert g_cl.dtype == expected
    assert_same_bits(g_cl, g_np)


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("packing", COMPUTE_PACKINGS)
def test_zero_and_one_frame(kind, packing):
    rng = np.random.default_rng(1)
    patterns = make_patterns(rng, kind, (2, 5, 21))
    engine = InnerProducts(patterns)
    empty = engine(make_frames(rng, packing, 0, 5, 21), packing)
    assert empty.shape == (0, 2)
    one = make_frames(rng, packing, 1, 5, 21)
    assert_same_bits(engine(one, packing), InnerProducts(patterns, "numpy")(one, packing))


@pytest.mark.parametrize("p", [1, 3, 5])
@pytest.mark.parametrize("kind", ["binary", "integer"])
@pytest.mark.parametrize("packing", ["alp_binary_topdown", "uint8"])
def test_pattern_counts(p, kind, packing):
    rng = np.random.default_rng(p)
    patterns = make_patterns(rng, kind, (p, 9, 130))
    frames = make_frames(rng, packing, 5, 9, 130)
    g_cl, g_np = both(patterns, frames, packing)
    assert g_cl.shape == (5, p)
    assert_same_bits(g_cl, g_np)


def full_frame_weights() -> np.ndarray:
    """3x and 3y over the moment field (1..769, zero outside) and a flat 769: (3, 768, 1024)."""
    x3, y3 = moment_axes_thirds()
    w = np.zeros((3, DMD_ROWS, DMD_COLS), dtype=np.int32)
    w[0][FIELD] = np.broadcast_to(x3[None, :], w[0].shape)[FIELD]
    w[1][FIELD] = np.broadcast_to(y3[:, None], w[1].shape)[FIELD]
    w[2] = 769
    assert w.max() == 769 and w[:2][:, FIELD[0], FIELD[1]].min() >= 1
    return w


def test_all_lit_full_frames_exact_beyond_float32():
    weights = full_frame_weights()
    exact = [int(wp.astype(np.int64).sum()) for wp in weights]
    grey = np.full((2, DMD_ROWS, DMD_COLS), 255, dtype=np.uint8)
    g = InnerProducts(weights)(grey, "uint8")
    assert g.dtype == np.int64
    assert g.tolist() == [[255 * e for e in exact]] * 2
    assert min(g.ravel()) > 2**32
    packed = np.full((1, DMD_ROWS, DMD_COLS // 8), 0xFF, dtype=np.uint8)
    assert InnerProducts(weights)(packed, "alp_binary_topdown").tolist() == [exact]
    ones = np.ones((3, DMD_ROWS, DMD_COLS), dtype=np.uint8)
    assert InnerProducts(ones)(grey, "uint8").tolist() == [[255 * DMD_ROWS * DMD_COLS] * 3] * 2


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("packing", COMPUTE_PACKINGS)
def test_rows_restriction(kind, packing):
    rng = np.random.default_rng(7)
    h, w = 11, 45
    patterns = make_patterns(rng, kind, (3, h, w))
    frames = make_frames(rng, packing, 4, h, w)
    dark = np.zeros_like(frames)
    dark[:, 3:8] = frames[:, 3:8]
    engine = InnerProducts(patterns)
    band = engine(frames, packing, rows=(3, 8))
    assert_same_bits(band, InnerProducts(patterns, "numpy")(frames, packing, rows=(3, 8)))
    assert np.array_equal(band, engine(dark, packing))
    assert not engine(frames, packing, rows=(5, 5)).any()
    assert_same_bits(engine(frames, packing, rows=(0, h)), engine(frames, packing))


@pytest.mark.parametrize("zero_copy", [False, True])
@pytest.mark.parametrize("packing", COMPUTE_PACKINGS)
def test_chunking_and_staging(zero_copy, packing):
    """One frame per launch, both frame transports: same bits as one launch."""
    rng = np.random.default_rng(3)
    patterns = make_patterns(rng, "binary", (4, 6, 50))
    frames = make_frames(rng, packing, 7, 6, 50)
    small = InnerProducts(patterns, chunk_bytes=1, zero_copy=zero_copy)
    assert small._impl.chunk_frames(small._impl.plan(packing, frames.dtype), 6, 7) == 1
    ref = InnerProducts(patterns, "numpy")(frames, packing)
    assert_same_bits(small(frames, packing), ref)
    band = InnerProducts(patterns, "numpy")(frames, packing, rows=(1, 4))
    assert_same_bits(small(frames, packing, rows=(1, 4)), band)
    frames.setflags(write=False)
    assert_same_bits(small(frames, packing), ref)
    assert small.info["zero_copy"] is zero_copy


def test_h5py_dataset_read_in_chunks(tmp_path):
    import h5py
    rng = np.random.default_rng(5)
    patterns = make_patterns(rng, "binary", (3, 8, 64))
    frames = make_frames(rng, "uint8", 9, 8, 64)
    with h5py.File(tmp_path / "seq.h5", "w") as f:
        f.create_dataset("frames", data=frames, chunks=(1, 8, 64))
    with h5py.File(tmp_path / "seq.h5", "r") as f:
        g = InnerProducts(patterns, chunk_bytes=2 * 8 * 64)(f["frames"], "uint8", rows=(2, 7))
    assert_same_bits(g, InnerProducts(patterns, "numpy")(frames, "uint8", rows=(2, 7)))


def test_float_order_is_sequential_and_signed_zero_kept():
    """-0.0 products stay -0.0; a sum where pairwise and sequential orders differ agrees."""
    patterns = -np.ones((1, 2, 3))
    frames = np.zeros((1, 2, 3))
    g_cl, g_np = both(patterns, frames, "float")
    assert np.signbit(g_cl[0, 0]) and np.signbit(g_np[0, 0])
    row = np.array([1.0, 2.0**-53, 2.0**-53, 2.0**-53, 2.0**-53, 2.0**-53, 2.0**-53, 2.0**-53])
    frames = np.tile(row, (1, 1, 20))
    g_cl, g_np = both(np.ones((1, 1, 160)), frames, "float")
    assert_same_bits(g_cl, g_np)
    assert g_cl[0, 0] == np.cumsum(frames.ravel())[-1]


def test_compensated_float32_fallback_within_bound():
    rng = np.random.default_rng(11)
    patterns = rng.standard_normal((3, 16, 300))
    frames = rng.standard_normal((4, 16, 300))
    g32 = InnerProducts(patterns, fp64=False)(frames, "float")
    g64 = InnerProducts(patterns, "numpy")(frames, "float")
    scale = np.einsum("khw,phw->kp", np.abs(frames), np.abs(patterns))
    assert g32.dtype == np.float64
    assert np.all(np.abs(g32 - g64) <= 6 * U * scale)
    grey = rng.integers(0, 256, (4, 16, 300)).astype(np.float32)
    binary = patterns > 0
    g32 = InnerProducts(binary, fp64=False)(grey, "float")
    assert_same_bits(g32, InnerProducts(binary, "numpy")(grey, "float"))
    grey8 = grey.astype(np.uint8)
    assert_same_bits(
        InnerProducts(binary, fp64=False)(grey8, "uint8"),
        InnerProducts(binary, "numpy")(grey8, "uint8"),
    )


def test_program_built_once_per_context():
    rng = np.random.default_rng(2)
    ctx = ocl.default_context()
    for kind in KINDS:
        for _ in range(3):
            engine = InnerProducts(make_patterns(rng, kind, (2, 3, 9)))
            engine(make_frames(rng, "float", 2, 3, 9), "float")
            engine(make_frames(rng, "uint8", 2, 3, 9), "uint8")
    float_program = "float64" if opencl_device_info()["fp64"] else "float32c"
    assert ocl.BUILD_COUNTS[(ctx, "integer")] == 1
    assert ocl.BUILD_COUNTS[(ctx, float_program)] == 1
    assert ocl.program(ctx, "integer") is ocl.program(ctx, "integer")
    assert ocl.BUILD_COUNTS[(ctx, "integer")] == 1


def test_device_info_and_labels():
    info = opencl_device_info()
    assert set(info) >= {"platform", "device", "fp64"} and isinstance(info["fp64"], bool)
    engine = InnerProducts(np.ones((1, 2, 8), dtype=bool))
    assert engine.device == f"{info['platform']} / {info['device']}"
    assert InnerProducts(np.ones((1, 2, 8), dtype=bool), backend="numpy").device == "numpy"
    assert engine.kind == "binary" and engine.shape == (1, 2, 8)
    assert engine.info["fp64"] is info["fp64"] and engine.info["backend"] == "opencl"
    assert set(engine.last_timings) == set()


def test_inner_products_one_shot():
    rng = np.random.default_rng(4)
    patterns = make_patterns(rng, "integer", (3, 4, 20))
    frames = make_frames(rng, "alp_binary_topdown", 2, 4, 20)
    g = inner_products(frames, "alp_binary_topdown", patterns)
    assert_same_bits(g, inner_products(frames, "alp_binary_topdown", patterns, backend="numpy"))


def test_pattern_classification():
    assert InnerProducts(np.ones((1, 2, 3), dtype=np.int64), "numpy").kind == "binary"
    assert InnerProducts(np.full((1, 2, 3), 3, dtype=np.uint8), "numpy").kind == "integer"
    assert InnerProducts(np.ones((1, 2, 3), dtype=np.float32), "numpy").kind == "float"


@pytest.mark.parametrize(
    "patterns, match",
    [
        (np.ones((2, 3)), "pattern\\[None\\]"),
        (np.ones((0, 2, 3)), ">= 1"),
        (np.ones((1, 2, 3), dtype=complex), "dtype complex128 not allowed"),
        (np.full((1, 2, 3), 2**40), "int32"),
    ],
)
def test_bad_patterns(patterns, match):
    with pytest.raises((ValueError, TypeError), match=match):
        InnerProducts(patterns, backend="numpy")


@pytest.mark.parametrize("backend", ["numpy", "opencl"])
def test_bad_frames_and_arguments(backend):
    engine = InnerProducts(np.ones((2, 4, 20), dtype=np.uint8), backend=backend)
    ok = np.zeros((1, 4, 20), dtype=np.uint8)
    with pytest.raises(ValueError, match="packing: 'bits' not allowed"):
        engine(ok, "bits")
    with pytest.raises(TypeError, match="needs uint8"):
        engine(ok.astype(np.int16), "uint8")
    with pytest.raises(TypeError, match="float32 or float64"):
        engine(ok, "float")
    with pytest.raises(ValueError, match=r"needs \(F, 4, ceil\(20/8\) = 3 packed bytes\)"):
        engine(ok, "alp_binary_topdown")
    with pytest.raises(ValueError, match="H x W = 4 x 20"):
        engine(np.zeros((1, 5, 20), dtype=np.uint8), "uint8")
    with pytest.raises(ValueError, match="frame\\[None\\]"):
        engine(ok[0], "uint8")
    with pytest.raises(ValueError, match="0 <= r0 <= r1 <= 4"):
        engine(ok, "uint8", rows=(3, 5))
    with pytest.raises(TypeError, match="pair of ints"):
        engine(ok, "uint8", rows=(0.5, 2))
    with pytest.raises(ValueError, match="backend: 'cuda' not allowed"):
        InnerProducts(np.ones((1, 1, 1)), backend="cuda")


@pytest.mark.parametrize("vectors", [255, 256, 257, 258, 300, 511, 512, 513, 1027])
def test_uint8_lanes_are_flushed_before_16_bits_overflow(vectors):
    """span_u8_bits adds byte pairs of 8-pixel words into 16-bit lanes: one lane holds at most
    65535 // 510 = 128 pairs of 255s, so rows of bright pixels under set pattern bits longer than
    that overflow unless the lanes are flushed in time. Expected sums: int64 numpy of the
    unpacked values (no lanes at all)."""
    w = 16 * vectors
    frames = np.full((2, 3, w), 255, dtype=np.uint8)
    frames[1, 1, ::7] = 254
    patterns = np.ones((4, 3, w), dtype=np.uint8)
    patterns[1, :, 5::3] = 0
    patterns[2, :2] = 0
    patterns[3, :, : w // 2] = 0
    expected = np.einsum("krc,prc->kp", frames.astype(np.int64), patterns.astype(np.int64))
    assert expected.max() == 255 * 3 * w > 3 * 65535
    for engine in (InnerProducts(patterns), InnerProducts(patterns, backend="numpy")):
        g = engine(frames, "uint8")
        assert g.dtype == np.int64
        np.testing.assert_array_equal(g, expected)


def test_span_split_covers_every_word_once():
    """span_split: nseg spans of seg words cover [0, words) exactly, the last one shorter; a
    launch of few frames gets several spans (both cores busy), none under MIN_SPAN_WORDS."""
    for words in (1, 7, ocl.MIN_SPAN_WORDS - 1, ocl.MIN_SPAN_WORDS, 12288, 12289, 10**6 + 3):
        for blocks in (1, 2, 5, ocl.SPAN_ITEMS, 256):
            seg, nseg = ocl.span_split(words, blocks)
            assert (nseg - 1) * seg < words <= nseg * seg
            assert nseg == 1 or seg >= ocl.MIN_SPAN_WORDS
            assert nseg <= max(1, -(-ocl.SPAN_ITEMS // blocks))
    assert ocl.span_split(12288, 1)[1] > 1 and ocl.span_split(12288, 256) == (12288, 1)
    kernel = (Path(ocl.__file__).parent / "integer.cl").read_text()
    for name, block in (("BITS_BLOCK", "span_bits_bits"), ("U8_BLOCK", "span_u8_bits")):
        assert f"#define {name} {ocl.FRAME_BLOCKS[block]}\n" in kernel


@pytest.mark.parametrize("n", [1, 2, 3, 7, 8, 9, 63, 65])
@pytest.mark.parametrize("rows", [None, (1, DMD_ROWS), (5, 400), (0, 17)])
def test_binary_spans_full_frames_exact(n, rows):
    """span_bits_bits at full DMD size, frame blocks full or not (n mod BITS_BLOCK), split into
    spans (few frames) or not (many), over bands whose word count is no multiple of the span:
    all-ones frames against all-ones, random and sparse patterns (the most set bits a span can
    hold) and random frames, against int64 sums of the unpacked bits written out here."""
    rng = np.random.default_rng(n)
    patterns = np.ones((4, DMD_ROWS, DMD_COLS), dtype=np.uint8)
    patterns[1] = rng.integers(0, 2, (DMD_ROWS, DMD_COLS))
    patterns[2, :, ::97] = 0
    patterns[3, 300:] = 0
    frames = rng.integers(0, 256, (n, DMD_ROWS, DMD_COLS // 8), dtype=np.uint8)
    frames[0] = 0xFF
    r0, r1 = rows or (0, DMD_ROWS)
    bits = np.unpackbits(frames[:, r0:r1], axis=-1).astype(np.int64)
    expected = np.einsum("krc,prc->kp", bits, patterns[:, r0:r1].astype(np.int64))
    assert expected[0, 0] == (r1 - r0) * DMD_COLS
    g = InnerProducts(patterns)(frames, "alp_binary_topdown", rows=rows)
    assert g.dtype == np.int64
    np.testing.assert_array_equal(g, expected)


@pytest.mark.parametrize("words", [1, 127, 128, 129, 255, 256, 257, 1000])
@pytest.mark.parametrize("n", [1, 4, 6, 9])
def test_uint8_spans_flush_at_every_128_words(words, n):
    """span_u8_bits flushes its 16-bit lanes every 128 words of 8 pixels (128 * 2 * 255 =
    65280 < 2^16): bands of all-255 pixels under all-ones patterns of word counts on either side
    of the flush, frame blocks full or not, against 255 * pixels; widths that are no multiple of
    8 pad their last word with zeros."""
    w = 8 * words
    for width in (w, w - 3) if w > 3 else (w,):
        frames = np.full((n, 5, width), 255, dtype=np.uint8)
        patterns = np.ones((3, 5, width), dtype=np.uint8)
        patterns[1, 2:] = 0
        patterns[2, :, ::2] = 0
        expected = np.einsum("krc,prc->kp", frames.astype(np.int64), patterns.astype(np.int64))
        assert expected[0, 0] == 255 * 5 * width
        for rows in (None, (1, 4)):
            r0, r1 = rows or (0, 5)
            band = np.einsum("krc,prc->kp", frames[:, r0:r1].astype(np.int64),
                             patterns[:, r0:r1].astype(np.int64))
            g = InnerProducts(patterns)(frames, "uint8", rows=rows)
            np.testing.assert_array_equal(g, band if rows else expected)


def test_uint8_full_frames_in_spans_exact():
    """One and five full 768 x 1024 all-255 (and random) frames: several spans per frame, each
    flushed in blocks from its own start."""
    rng = np.random.default_rng(11)
    patterns = rng.integers(0, 2, (3, DMD_ROWS, DMD_COLS), dtype=np.uint8)
    patterns[0] = 1
    for n in (1, 5):
        frames = rng.integers(0, 256, (n, DMD_ROWS, DMD_COLS), dtype=np.uint8)
        frames[0] = 255
        expected = frames.reshape(n, -1).astype(np.int64) @ patterns.reshape(3, -1).T
        assert expected[0, 0] == 255 * DMD_ROWS * DMD_COLS
        np.testing.assert_array_equal(InnerProducts(patterns)(frames, "uint8"), expected)
