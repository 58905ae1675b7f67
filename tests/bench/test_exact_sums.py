"""Sums beyond float32's exact range (2^24): full-frame 8-bit light against the moment patterns.

The integer paths are exact int64: OpenCL == numpy == a computation in Python ints. The float
path on the same data (float32 frames) stays within its stated bound:

    fp64 device:  |G_hat - G| <= (W + H) · 2^-53 · Σ|x w|   (sequential sums of W columns, then
                  H rows, each product rounded once: Higham's γ_n bound, n = W + H)
    fp64=False:   |G_hat - G| <= (5 · 2^-24 + W · 2^-48) · Σ|x w|   (bench.compute.engine)

where G is the exact value of the sum of the float64 pattern values times the frame values.
"""

from __future__ import annotations

from fractions import Fraction

import numpy as np
import pytest
from dmdbench.bench.compute import InnerProducts
from dmdbench.contracts import geometry as geo

pytestmark = pytest.mark.hard

F32_EXACT = 2**24
H, W = geo.DMD_ROWS, geo.DMD_COLS


def both_backends(weights, frames, packing, **options):
    g_cl = InnerProducts(weights, **options)(frames, packing)
    g_np = InnerProducts(weights, backend="numpy")(frames, packing)
    assert g_cl.dtype == g_np.dtype
    assert np.array_equal(g_cl, g_np)
    return g_cl


def test_full_frame_255_against_the_moment_patterns_is_exact(patterns):
    full = np.full((2, H, W), 255, np.uint8)
    x3, _ = geo.moment_axes_thirds()
    ramp = int(x3[geo.FIELD[1]].sum())  # Σ 3x over one field row = Σ_{c=2}^{769} c
    assert ramp == sum(range(2, 3 * geo.GRID_N + 2))
    closed_form = {"grey": [255 * 768 * 768, 255 * 768 * ramp, 255 * 768 * ramp]}
    for name, weights in (("grey", patterns.grey_weights), ("binary", patterns.binary)):
        g = both_backends(weights, full, "uint8")
        assert g.dtype == np.int64
        exact = [255 * sum(weights[p].ravel().tolist()) for p in range(3)]  # Python ints
        assert g[0].tolist() == g[1].tolist() == exact
        assert g.max() > F32_EXACT
        if name in closed_form:
            assert exact == closed_form[name]
        print(f"\nG(255 frame, {name} patterns) = {exact}; 2^24 = {F32_EXACT}")


def test_full_frame_binary_against_the_moment_patterns_is_exact(patterns):
    packed = np.full((1, H, W // 8), 0xFF, np.uint8)
    for weights in (patterns.grey_weights, patterns.binary):
        g = both_backends(weights, packed, "alp_binary_topdown")
        assert g[0].tolist() == [sum(weights[p].ravel().tolist()) for p in range(3)]


def test_random_bright_frames_equal_a_python_int_computation(hc, patterns):
    rng = np.random.default_rng(2024)
    frames = rng.integers(200, 256, (2, H, W), dtype=np.uint8)
    for weights in (patterns.grey_weights, patterns.binary):
        g = both_backends(weights, frames, "uint8")
        for k in range(len(frames)):
            assert g[k].tolist() == [hc.python_int_dot(frames[k], weights[p]) for p in range(3)]


def test_int32_extreme_weights_stay_exact_in_int64(hc):
    rng = np.random.default_rng(7)
    big = np.iinfo(np.int32).max
    weights = rng.choice(np.array([big, -big, big - 1, 1], np.int64), (3, H, W)).astype(np.int32)
    frames = np.full((1, H, W), 255, np.uint8)
    frames[0, ::2] = rng.integers(0, 256, (H // 2, W), dtype=np.uint8)
    g = both_backends(weights, frames, "uint8")
    assert g[0].tolist() == [hc.python_int_dot(frames[0], weights[p]) for p in range(3)]
    assert np.abs(g).max() > 2**53  # beyond float64's exact integers too


def test_row_bands_add_up_to_the_full_sum_exactly(patterns):
    rng = np.random.default_rng(11)
    frames = rng.integers(0, 256, (3, H, W), dtype=np.uint8)
    engine = InnerProducts(patterns.grey_weights)
    full = engine(frames, "uint8")
    cuts = [0, 1, 250, 383, 384, 767, 768]
    bands = sum(engine(frames, "uint8", rows=band)
                for band in zip(cuts[:-1], cuts[1:], strict=True))
    assert np.array_equal(bands, full)


def float_bound(g_abs: np.ndarray, fp64: bool) -> np.ndarray:
    if fp64:
        return (W + H) * 2.0**-53 * g_abs
    return (5 * 2.0**-24 + W * 2.0**-48) * g_abs


@pytest.mark.parametrize("fp64", [True, False])
def test_the_float_path_on_the_same_data_is_within_its_bound(patterns, fp64):
    rng = np.random.default_rng(5)
    frames_u8 = np.full((2, H, W), 255, np.uint8)
    frames_u8[1] = rng.integers(0, 256, (H, W), dtype=np.uint8)
    grey = patterns.grey  # float64 S values: S2 = 3x / 768 is not a binary fraction
    exact_int = InnerProducts(patterns.grey_weights, backend="numpy")(frames_u8, "uint8")
    g = InnerProducts(grey, fp64=fp64)(frames_u8.astype(np.float32), "float")
    assert g.dtype == np.float64
    worst = 0.0
    for k in range(2):
        for p in range(3):
            # exact value of Σ x·w over the float64 pattern values: per-value Fractions, grouped
            # by the few distinct pattern values (so this takes milliseconds)
            values, inverse = np.unique(grey[p], return_inverse=True)
            sums = np.bincount(inverse.ravel(), weights=frames_u8[k].ravel().astype(np.float64),
                               minlength=len(values))  # integers < 2^53: exact
            exact = sum(Fraction(float(v)) * int(s) for v, s in zip(values, sums, strict=True))
            # ... and the rational moment the integer path measures: exact_int / (3N) for S2, S3
            ideal = Fraction(int(exact_int[k, p]), 1 if p == 0 else 3 * geo.GRID_N)
            err = abs(Fraction(float(g[k, p])) - exact)
            bound = float_bound(np.array(float(exact)), fp64)
            assert err <= Fraction(float(bound)), (k, p, float(err), float(bound))
            assert abs(exact - ideal) <= Fraction(H * W * 255, 2**53)  # pattern rounding only
            worst = max(worst, float(err / exact) if exact else 0.0)
    print(f"\nfloat path (fp64={fp64}): worst relative error {worst:.3g}; bound "
          f"{float_bound(np.array(1.0), fp64):.3g}")


def test_a_naive_float32_accumulation_would_not_be_exact():
    # the case really is beyond float32: adding 255 pixel by pixel in float32 (np.cumsum is
    # sequential) loses counts once the sum passes 2^24, where the spacing of floats exceeds 1
    frame = np.full((1, H, W), 255, np.uint8)
    naive = float(np.cumsum(frame.ravel().astype(np.float32), dtype=np.float32)[-1])
    exact = 255 * H * W
    g = InnerProducts(np.ones((1, H, W), np.uint8))(frame, "uint8")
    assert g[0, 0] == exact > F32_EXACT and naive != exact
    print(f"\nfloat32 running sum of a 255 frame: {naive:.0f}, exact {exact}")


def test_one_frame_per_launch_gives_the_same_sums(patterns):
    rng = np.random.default_rng(3)
    frames = np.full((5, H, W), 255, np.uint8)
    frames[1:] = rng.integers(0, 256, (4, H, W), dtype=np.uint8)
    whole = InnerProducts(patterns.grey_weights)(frames, "uint8")
    single = InnerProducts(patterns.grey_weights, chunk_bytes=1)(frames, "uint8")
    assert np.array_equal(whole, single)


@pytest.mark.parametrize("width", [4096, 4096 + 16, 4096 * 2 + 200])
def test_rows_past_the_16_bit_lane_flush_stay_exact(width):
    # span_u8_bits adds 255s in 16-bit lanes and flushes them every 128 words (1024 pixels)
    frames = np.full((2, 2, width), 255, np.uint8)
    frames[1, 1, ::3] = 254
    ones = np.ones((2, 2, width), np.uint8)
    ones[1, 0, :] = 0
    g = both_backends(ones, frames, "uint8")
    row1 = sum(frames[1, 1].tolist())
    assert g.tolist() == [[255 * 2 * width, 255 * width], [255 * width + row1, row1]]
