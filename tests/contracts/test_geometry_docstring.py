"""contracts.geometry against its module docstring, written out here: the moment coordinates of
a mirror, x = (col − 128 + 0.5)/3 + 0.5 and y = 256.5 − (row + 0.5)/3, their inverse, the
ALP_DATA_BINARY_TOPDOWN packing bit by bit, and the centroid of a frame against
scipy.ndimage.center_of_mass (exact in integers for integer frames).

What it expects: coordinates, packing bit by bit, the frame centroid against scipy
center_of_mass
"""

from __future__ import annotations

from fractions import Fraction

import numpy as np
import pytest
from dmdbench.contracts import geometry as geo
from scipy import ndimage

pytestmark = pytest.mark.oracle


def x_of(col):
    return (col - 128 + 0.5) / 3 + 0.5


def y_of(row):
    return 256 + 0.5 - (row + 0.5) / 3


def test_the_layout_constants():
    assert (geo.DMD_ROWS, geo.DMD_COLS, geo.ROW_BYTES, geo.GRID_N, geo.SUPER) == \
        (768, 1024, 128, 256, 3)
    assert (geo.ROW0, geo.COL0, geo.FIELD_ROWS, geo.FIELD_COLS) == (0, 128, 768, 768)
    assert geo.FIELD == (slice(0, 768), slice(128, 896))


def test_mirror_to_moment_and_back_for_scalars_and_arrays():
    rng = np.random.default_rng(1)
    rows, cols = rng.uniform(-5, 770, 50), rng.uniform(-5, 1030, 50)
    x, y = geo.mirror_to_moment(rows, cols)
    np.testing.assert_allclose(x, x_of(cols), rtol=0, atol=1e-12)
    np.testing.assert_allclose(y, y_of(rows), rtol=0, atol=1e-12)
    r, c = geo.moment_to_mirror(x, y)
    np.testing.assert_allclose(r, rows, rtol=0, atol=1e-9)
    np.testing.assert_allclose(c, cols, rtol=0, atol=1e-9)
    xs, ys = geo.mirror_to_moment(7, 200)  # integer scalars too
    assert (float(xs), float(ys)) == (pytest.approx(x_of(200)), pytest.approx(y_of(7)))
    rs, cs = geo.moment_to_mirror(1, 256)
    assert (float(rs), float(cs)) == (pytest.approx(1.0), pytest.approx(129.0))


def test_moment_axes_cover_every_row_and_column():
    x, y = geo.moment_axes()
    assert x.shape == (1024,) and y.shape == (768,) and x.dtype == y.dtype == np.float64
    np.testing.assert_allclose(x, x_of(np.arange(1024)), rtol=0, atol=1e-12)
    np.testing.assert_allclose(y, y_of(np.arange(768)), rtol=0, atol=1e-12)
    x3, y3 = geo.moment_axes_thirds()
    assert x3.dtype == y3.dtype == np.int64
    assert x3.tolist() == [int(Fraction(2 * c - 256 + 1, 2) + Fraction(3, 2)) for c in
                           range(1024)]
    assert y3.tolist() == [769 - r for r in range(768)]


@pytest.mark.parametrize("cols", [8, 16, 1024, 13])
def test_packing_bit_by_bit(cols):
    rng = np.random.default_rng(cols)
    frames = rng.integers(0, 2, size=(2, 3, cols)).astype(np.uint8)
    frames[0, 0, :] = 7  # any nonzero value is a lit mirror
    packed = geo.pack_binary(frames)
    nbytes = -(-cols // 8)
    assert packed.shape == (2, 3, nbytes) and packed.dtype == np.uint8
    for k in range(2):
        for r in range(3):
            for b in range(nbytes):
                byte = sum(1 << (7 - i) for i in range(8)
                           if 8 * b + i < cols and frames[k, r, 8 * b + i])
                assert packed[k, r, b] == byte
    unpacked = geo.unpack_binary(packed, cols)
    assert unpacked.shape == frames.shape and unpacked.dtype == np.uint8
    np.testing.assert_array_equal(unpacked, (frames != 0).astype(np.uint8))
    full = geo.unpack_binary(geo.pack_binary(np.ones((768, 1024), bool)))
    assert full.shape == (768, 1024) and full.all()


@pytest.mark.parametrize("dtype", [np.uint8, np.int32, bool, np.float64])
def test_centroid_of_frame_is_the_center_of_mass_of_the_field(dtype):
    rng = np.random.default_rng(3)
    frame = np.zeros((768, 1024), dtype=np.float64)
    frame[100:160, 300:420] = rng.integers(0, 256, (60, 120))
    frame[5, 130] = 255
    frame[:, :128] = 200  # outside the field: not part of the centroid
    frame[700:, 900:] = 99
    frame = (frame > 128) if dtype is bool else frame.astype(dtype)
    field = np.zeros_like(frame, dtype=np.float64)
    field[:, 128:896] = frame[:, 128:896]
    r, c = ndimage.center_of_mass(field)
    x, y = geo.centroid_of_frame(frame)
    assert (x, y) == (pytest.approx(x_of(c), abs=1e-9), pytest.approx(y_of(r), abs=1e-9))
    assert isinstance(x, float) and isinstance(y, float)


def test_centroid_of_frame_is_exact_for_large_integer_frames():
    frame = np.zeros((768, 1024), dtype=np.int64)
    frame[0, 128] = 3 * 10**15  # x3 = 2, y3 = 769
    frame[767, 895] = 10**15  # x3 = 769, y3 = 2
    x, y = geo.centroid_of_frame(frame)
    assert x == float(Fraction(3 * 2 + 769, 4 * 3)) and y == float(Fraction(3 * 769 + 2, 12))


@pytest.mark.parametrize("dark", [np.zeros((768, 1024), np.uint8),
                                  np.full((768, 1024), -1.0)])
def test_a_dark_field_has_no_centroid(dark):
    dark = dark.copy()
    dark[:, :128] = 50  # light outside the field does not count
    x, y = geo.centroid_of_frame(dark)
    assert np.isnan(x) and np.isnan(y)
