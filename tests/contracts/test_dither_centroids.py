"""Centroids of the moment patterns against expectations that do not come from the code:
scipy.ndimage.center_of_mass for the grey patterns (exact), and the Floyd–Steinberg error bound
of tests/dither_bound.py for the dithered ones (derived from the algorithm). Large frames make
that bound smaller than one part in N of the centroid, so the scale of S2 and S3 is checked to
better than N vs N + 1.

What it expects: grey centroids = scipy center_of_mass (1e-9); dithered moments and centroids
within the bound; S2/S3 scale N to better than one part in N (full field); floyd_steinberg = a
per-pixel loop
"""

from __future__ import annotations

import numpy as np
import pytest
from dmdbench.bench.compute import InnerProducts
from dmdbench.contracts.patterns import moment_patterns
from dmdbench.contracts.patterns.moments import grid_patterns, upsample
from dmdbench.controller.dsp import triple_centroids
from scipy import ndimage

from tests.dither_bound import (
    SPLINE_ERROR,
    centroid_error_bound_px,
    field_values,
    moment_error_bound,
)

pytestmark = pytest.mark.oracle

N, ROWS, COLS, COL0 = 256, 768, 1024, 128  # the moment grid and the DMD, as documented


def moment_coordinates(row, col):
    """docs/DESIGN.md: x = (col − 128 + 0.5)/3 + 0.5, y = N + 0.5 − (row + 0.5)/3."""
    return (np.asarray(col) - COL0 + 0.5) / 3 + 0.5, N + 0.5 - (np.asarray(row) + 0.5) / 3


def _frame(mask) -> np.ndarray:
    frame = np.zeros((ROWS, COLS), np.uint8)
    frame[mask] = 255
    return frame


def _disk(cx, cy, r) -> np.ndarray:
    rows, cols = np.indices((ROWS, COLS))
    x, y = moment_coordinates(rows, cols)
    return _frame((x - cx) ** 2 + (y - cy) ** 2 <= r * r)


def _band(rows=slice(0, ROWS), cols=slice(COL0, COL0 + 768)) -> np.ndarray:
    mask = np.zeros((ROWS, COLS), bool)
    mask[rows, cols] = True
    return _frame(mask)


FRAMES = {
    "full field": _band(),
    "top quarter": _band(rows=slice(0, 192)),
    "top-right quadrant": _band(rows=slice(0, 384), cols=slice(COL0 + 384, COL0 + 768)),
    "disk r=100 high": _disk(150.2, 150.7, 100),
    "disk r=25": _disk(200.4, 60.1, 25),
    "disk r=10": _disk(30.3, 220.8, 10),
    "disk r=3": _disk(128.1, 128.9, 3),
}


def _moments(frame, packing="uint8"):
    ps = moment_patterns()
    frames = frame[None]
    binary = InnerProducts(ps.binary)(frames, packing)[0]
    grey = InnerProducts(ps.grey_weights)(frames, packing)[0]
    return binary / 255.0, grey / 255.0  # in mirrors: every lit mirror is 255


def test_the_dithered_grey_patterns_are_the_exact_ramps_to_the_spline_error():
    # the premise of the bound: floyd_steinberg dithers the bicubic ramps, which equal the
    # exact S = 3x/(3N), 3y/(3N) (the grey weights) to 1e-6
    ps = moment_patterns()
    for p, grid in enumerate(grid_patterns()):
        exact = ps.grey.astype(np.float64)[p][:, COL0 : COL0 + 768]
        assert np.abs(upsample(grid) - exact).max() <= SPLINE_ERROR


@pytest.mark.parametrize("name", sorted(FRAMES))
def test_dithered_moments_are_within_the_error_diffusion_bound(name):
    frame = FRAMES[name]
    binary, grey = _moments(frame)
    f = field_values(frame, "uint8")
    lit = f.sum()
    assert binary[0] == grey[0] == lit  # S1 is all ones on the field, dithered or not
    bound = moment_error_bound(f)
    s = grey[1:] / (3 * N)  # <f, S2>, <f, S3> in mirrors
    err = np.abs(binary[1:] - s)
    print(f"\n{name}: |<f, b - S>| = {err} mirrors, bound {bound:.1f}")
    assert np.all(err <= bound)


@pytest.mark.parametrize("name", sorted(FRAMES))
def test_dithered_centroid_is_within_the_derived_bound_of_the_true_one(name):
    frame = FRAMES[name]
    ps = moment_patterns()
    binary, grey = _moments(frame)
    xy_dithered = triple_centroids(binary[None], ps.binary_scale).xy[0]
    xy_grey = triple_centroids(grey[None], ps.grey_scale).xy[0]
    rows, cols = np.nonzero(frame)
    truth = np.array([moment_coordinates(rows, cols)[0].mean(),
                      moment_coordinates(rows, cols)[1].mean()])
    np.testing.assert_allclose(xy_grey, truth, rtol=0, atol=1e-9)
    bound = centroid_error_bound_px(frame, "uint8")
    assert np.all(np.abs(xy_dithered - truth) <= bound), (xy_dithered - truth, bound)


@pytest.mark.parametrize("axis", [0, 1])
def test_the_dithered_scale_is_n_to_better_than_one_part_in_n(axis):
    # the full field (all 768 x 768 mirrors lit): the grey centroid is (N + 1)/2 on both axes,
    # and the derived bound of the dithered one is below (N + 1)/(4N) px, so a scale of N ± 1
    # (which moves it by (N + 1)/(2N) px) cannot pass
    frame = FRAMES["full field"]
    ps = moment_patterns()
    binary, grey = _moments(frame)
    truth = (N + 1) / 2
    assert triple_centroids(grey[None], ps.grey_scale).xy[0][axis] == truth
    bound = centroid_error_bound_px(frame, "uint8")
    assert bound < truth / (2 * N + 2)
    xy = triple_centroids(binary[None], ps.binary_scale).xy[0]
    assert abs(xy[axis] - truth) <= bound
    for wrong in (N - 1, N + 1):  # the same data with a scale one off fails the same check
        assert abs(xy[axis] * wrong / N - truth) > bound


@pytest.mark.parametrize("seed", range(6))
def test_grey_centroid_equals_center_of_mass_for_any_uint8_frame(seed):
    rng = np.random.default_rng(seed)
    frame = np.zeros((ROWS, COLS), np.uint8)
    r0, c0 = rng.integers(0, 700), rng.integers(COL0, COL0 + 700)
    h, w = rng.integers(1, 68, size=2)
    frame[r0 : r0 + h, c0 : c0 + w] = rng.integers(0, 256, (h, w))
    frame[rng.integers(0, ROWS), rng.integers(COL0, COL0 + 768)] = 255  # a far-off mirror too
    ps = moment_patterns()
    g = InnerProducts(ps.grey_weights)(frame[None], "uint8").astype(np.float64)
    xy = triple_centroids(g, ps.grey_scale).xy[0]
    r, c = ndimage.center_of_mass(frame.astype(np.float64))
    np.testing.assert_allclose(xy, moment_coordinates(r, c), rtol=0, atol=1e-9)


def reference_floyd_steinberg(image: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Floyd–Steinberg written from its definition, one pixel at a time: (bits, errors).

    Raster order, threshold 1/2 (v >= 1/2 gives 1); the error goes 7/16 right, 3/16 down-left,
    5/16 down, 1/16 down-right; what would leave the image is lost."""
    v = [list(map(float, row)) for row in image]
    rows, cols = len(v), len(v[0])
    bits = np.zeros((rows, cols), np.uint8)
    errors = np.zeros((rows, cols))
    for r in range(rows):
        for c in range(cols):
            b = 1 if v[r][c] >= 0.5 else 0
            e = v[r][c] - b
            bits[r, c], errors[r, c] = b, e
            for dr, dc, w in ((0, 1, 7 / 16), (1, -1, 3 / 16), (1, 0, 5 / 16), (1, 1, 1 / 16)):
                if 0 <= r + dr < rows and 0 <= c + dc < cols:
                    v[r + dr][c + dc] += e * w
    return bits, errors


def row_by_row_floyd_steinberg(image: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Floyd–Steinberg one row at a time (the form floyd_steinberg had until 2026-12-24):
    each row's carry left to right, then its errors added to the next row, 5/16 below, 3/16
    down-left, 1/16 down-right, in that order: (bits, errors), the sums floyd_steinberg must
    give to the bit."""
    work = np.array(image, dtype=np.float64, copy=True)
    rows, cols = work.shape
    out, errors = np.zeros((rows, cols), np.uint8), np.zeros((rows, cols))
    for r in range(rows):
        carry = 0.0
        for c, v in enumerate(work[r].tolist()):
            v += carry
            out[r, c] = b = 1 if v >= 0.5 else 0
            errors[r, c] = v - b
            carry = (v - b) * (7 / 16)
        if r + 1 < rows:
            e, below = errors[r], work[r + 1]
            below += e * (5 / 16)
            below[:-1] += e[1:] * (3 / 16)
            below[1:] += e[:-1] * (1 / 16)
    return out, errors


def test_floyd_steinberg_by_anti_diagonals_is_the_row_by_row_loop_to_the_bit():
    """The wavefront (every pixel of 2r + c = t at once) sums each value as the row loop
    does: the same bits on images of one pixel, one row, one column, wide, tall, values
    beyond [0, 1] and exact ties, and on the three moment ramps as upsampled (768 × 768)."""
    from dmdbench.contracts.patterns.moments import diffused, floyd_steinberg

    rng = np.random.default_rng(9)
    images = [rng.random(shape) for shape in [(1, 1), (1, 9), (9, 1), (2, 2), (31, 5), (5, 31)]]
    images += [rng.random((40, 40)) * 3 - 1, np.full((16, 16), 0.5), np.zeros((3, 4)),
               np.ones((4, 3))]
    images += [upsample(grid) for grid in grid_patterns()]
    for image in images:
        bits, errors = row_by_row_floyd_steinberg(image)
        got = diffused(image)
        np.testing.assert_array_equal(got[0], bits)
        np.testing.assert_array_equal(got[1], errors)  # every sum, not only its bit
        np.testing.assert_array_equal(floyd_steinberg(image), bits)


@pytest.mark.parametrize("seed", range(4))
def test_floyd_steinberg_equals_the_reference_loop(seed):
    from dmdbench.contracts.patterns.moments import floyd_steinberg

    rng = np.random.default_rng(seed)
    image = rng.random((17, 23))
    image[0, 0::2], image[0, 1::2] = 0.5, 7 / 32  # exact ties: v = 1/2, then v = 0 (e = 0)
    image[5, :7] = 1.0
    bits, errors = reference_floyd_steinberg(image)
    np.testing.assert_array_equal(floyd_steinberg(image), bits)
    assert np.abs(errors).max() <= 0.5  # the ε of tests/dither_bound.py, for inputs in [0, 1]


def test_the_moment_patterns_are_the_reference_dither_of_the_ramps():
    # rows only pass errors down, so the field's first rows are the dither of the ramps' first
    # rows alone
    ps = moment_patterns()
    for p, grid in enumerate(grid_patterns()):
        top = upsample(grid)[:48]
        bits, errors = reference_floyd_steinberg(top)
        np.testing.assert_array_equal(ps.binary[p][:48, COL0 : COL0 + 768], bits)
        assert np.abs(errors).max() <= 0.5 + 1e-3
        assert not ps.binary[p][:, :COL0].any() and not ps.binary[p][:, COL0 + 768 :].any()


def test_grid_patterns_are_the_paper_definitions():
    from dmdbench.contracts.patterns.moments import grid_patterns as grids

    for n in (4, 256):
        g = grids(n)
        assert g.shape == (3, n, n) and g.dtype == np.float64
        assert (g[0] == 1).all()
        assert g[1][0].tolist() == [(j + 1) / n for j in range(n)]  # x = j + 1, left to right
        assert g[2][:, 0].tolist() == [(n - i) / n for i in range(n)]  # y = N − i, top down
        assert (g[1] == g[1][0]).all() and (g[2] == g[2][:, :1]).all()


@pytest.mark.parametrize("pad", [20, 24])  # the spline's edge error decays 0.27× a sample
def test_upsampling_any_plane_is_the_plane_on_the_mirror_grid(pad):
    from dmdbench.contracts.patterns.moments import upsample as up

    n = 20
    i, j = np.indices((n, n), dtype=np.float64)
    plane = 0.3 + 0.02 * i - 0.05 * j
    fine = up(plane, 3, pad)
    assert fine.shape == (3 * n, 3 * n)
    fi, fj = np.indices(fine.shape, dtype=np.float64)
    # mirror m of super-pixel s sits at s + (m − 1)/3: fine index k is at (k − 1)/3
    np.testing.assert_allclose(fine, 0.3 + 0.02 * (fi - 1) / 3 - 0.05 * (fj - 1) / 3,
                               rtol=0, atol=1e-9)


def test_pattern_set_views():
    ps = moment_patterns()
    assert ps.count == 3 and ps.names == ("S1", "S2", "S3") and ps.n == N
    grey = ps.grey
    assert grey.dtype == np.float64
    np.testing.assert_array_equal(grey[0], ps.grey_weights[0])
    np.testing.assert_allclose(grey[1:], ps.grey_weights[1:] / (3 * N), rtol=0, atol=0)
    assert grey[1].max() == 769 / 768 and grey[1][:, :COL0].max() == 0
    from dmdbench.contracts import geometry as geo

    np.testing.assert_array_equal(ps.packed(), geo.pack_binary(ps.binary))
    assert ps.packed().shape == (3, 768, 128)
    assert ps.weights("dithered")[0] is ps.binary and ps.weights("grey")[0] is ps.grey_weights
    np.testing.assert_array_equal(ps.binary_scale, [1.0, N, N])
    np.testing.assert_array_equal(ps.grey_scale, [1.0, 1 / 3, 1 / 3])
    with pytest.raises(ValueError, match="'dithered' or 'grey'"):
        ps.weights("bitplanes:8")
    with pytest.raises(ValueError, match="N = 256"):
        moment_patterns(128)
    assert not ps.binary.flags.writeable and not ps.grey_weights.flags.writeable


def test_place_on_dmd_centres_the_field_in_the_dark():
    from dmdbench.contracts.patterns.moments import place_on_dmd

    field = np.arange(768 * 768, dtype=np.int32).reshape(768, 768)
    frame = place_on_dmd(field)
    assert frame.shape == (768, 1024) and frame.dtype == np.int32
    np.testing.assert_array_equal(frame[:, COL0 : COL0 + 768], field)
    assert not frame[:, :COL0].any() and not frame[:, COL0 + 768 :].any()
    assert place_on_dmd(field > 5, np.uint8).dtype == np.uint8
