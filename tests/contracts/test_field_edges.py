"""Objects at the edges of the moment field: partly outside it, at the grid corners (x = 1,
x = N), one super-pixel in size, one mirror in size, and as large as the field.

The grey patterns are exact integer weights 3·x and 3·y on the field (and 0 outside it), so the
grey-pattern centroid equals the truth computed over the field (truth_centroid_grid) to 1e-9,
and a known analytic value where there is one. The truth is checked against an independent
float computation (scipy.ndimage.center_of_mass of the field).
"""

from __future__ import annotations

import numpy as np
import pytest
from dmdbench.contracts import geometry as geo
from scipy import ndimage

pytestmark = pytest.mark.hard

N = geo.GRID_N
RECT = 'shape = "rectangle"\nwidth_px = {w!r}\nheight_px = {h!r}'


def center_of_mass_over_field(frame: np.ndarray) -> np.ndarray:
    """(x, y) of the light inside the field, by scipy and geometry.mirror_to_moment."""
    r, c = ndimage.center_of_mass(frame[geo.FIELD].astype(np.float64))
    return np.array(geo.mirror_to_moment(r + geo.ROW0, c + geo.COL0))


def check_grey_equals_truth(hc, seq, expected=None, atol=1e-9):
    """Grey centroid (OpenCL and numpy, bit-identical) == truth to atol, == scipy to 1e-9."""
    xy_cl, valid = hc.centroids(seq.frames, seq.packing, "grey", "opencl")
    xy_np, _ = hc.centroids(seq.frames, seq.packing, "grey", "numpy")
    assert valid.all()
    assert np.array_equal(xy_cl, xy_np)
    np.testing.assert_allclose(xy_cl, seq.truth_centroid_grid, rtol=0, atol=atol)
    for k in range(len(seq)):
        np.testing.assert_allclose(seq.truth_centroid_grid[k],
                                   center_of_mass_over_field(seq.frame(k)), rtol=0, atol=1e-9)
        assert seq.truth_centroid_grid[k] == pytest.approx(geo.centroid_of_frame(seq.frame(k)),
                                                           abs=1e-12)
    if expected is not None:
        np.testing.assert_allclose(xy_cl, np.broadcast_to(expected, xy_cl.shape), rtol=0,
                                   atol=atol)
    return xy_cl


def test_grey_weights_are_exact_ramps_up_to_the_field_edges(patterns):
    x3, y3 = geo.moment_axes_thirds()
    rows, cols = geo.FIELD
    s1, s2, s3 = patterns.grey_weights
    assert (s1[geo.FIELD] == 1).all()
    assert np.array_equal(s2[geo.FIELD], np.broadcast_to(x3[cols], (768, 768)))
    assert np.array_equal(s3[geo.FIELD], np.broadcast_to(y3[rows, None], (768, 768)))
    # first and last mirror of the field: x = 1 - 1/3 .. N + 1/3, i.e. 3x = 2 .. 3N + 1
    assert (s2[0, cols.start], s2[0, cols.stop - 1]) == (2, 3 * N + 1)
    assert (s3[rows.start, 500], s3[rows.stop - 1, 500]) == (3 * N + 1, 2)
    outside = np.ones((768, 1024), bool)
    outside[geo.FIELD] = False
    assert not patterns.grey_weights[:, outside].any() and not patterns.binary[:, outside].any()


@pytest.mark.parametrize("encoding", ["binary", "uint8"])
@pytest.mark.parametrize("x, y", [(1, 1), (1, N), (N, 1), (N, N)])
def test_disks_at_the_grid_corners(hc, encoding, x, y):
    seq = hc.render_text(hc.disk_scene([(x, y)], 4.5, encoding))
    xy = check_grey_equals_truth(hc, seq)
    # the part outside the field is cut off: the centroid moves inwards, towards the centre
    assert ((xy[0] - (x, y)) * np.sign(np.subtract((x, y), 128.5)) < -0.5).all()


@pytest.mark.parametrize("encoding", ["binary", "uint8"])
@pytest.mark.parametrize("x, y, margin", [(0.0, 128.0, True), (-4.0, 60.5, True),
                                          (259.0, 40.0, True), (128.0, 259.0, False),
                                          (77.3, -3.9, False)])
def test_disks_partly_outside_the_field(hc, encoding, x, y, margin):
    # left/right: the outside part lies on the DMD's dark margins (cols 0..127, 896..1023),
    # lit but with no pattern there; top/bottom: it is clipped off the DMD itself.
    seq = hc.render_text(hc.disk_scene([(x, y)], 6.0, encoding))
    frame = seq.frame(0)
    inside, lit = (frame[geo.FIELD] > 0).sum(), (frame > 0).sum()
    assert 0 < inside < 0.75 * np.pi * 18**2
    assert (lit > inside) == margin
    check_grey_equals_truth(hc, seq)


@pytest.mark.parametrize("encoding", ["binary", "uint8"])
@pytest.mark.parametrize("x, y", [(1, 1), (N, N), (1, N), (128, 77)])
def test_one_super_pixel(hc, encoding, x, y):
    # a 1 x 1 px square on a super-pixel centre covers exactly its 3 x 3 mirrors
    seq = hc.render_text(hc.disk_scene([(x, y)], 0, encoding, shape=RECT.format(w=1.0, h=1.0)))
    frame = seq.frame(0)
    assert (frame > 0).sum() == 9 and (frame[geo.FIELD] > 0).sum() == 9
    check_grey_equals_truth(hc, seq, expected=(x, y), atol=1e-12)


@pytest.mark.parametrize("row, col", [(0, 128), (767, 895), (0, 895), (400, 129)])
def test_one_mirror(hc, row, col):
    frame = np.zeros((1, 768, 1024), np.uint8)
    frame[0, row, col] = 255
    expected = np.array(geo.mirror_to_moment(row, col))
    check_grey_equals_truth(hc, hc.sequence_of(frame), expected=expected, atol=1e-12)


@pytest.mark.parametrize("encoding", ["binary", "uint8"])
@pytest.mark.parametrize("size_px", [256.0, 300.0, 2000.0])
def test_an_object_as_large_as_the_field(hc, encoding, size_px):
    shape = RECT.format(w=size_px, h=size_px)
    seq = hc.render_text(hc.disk_scene([(128.5, 128.5)], 0, encoding, shape=shape))
    assert (seq.frame(0)[geo.FIELD] > 0).all()
    check_grey_equals_truth(hc, seq, expected=(128.5, 128.5), atol=1e-12)


def test_the_whole_field_shifted_half_out(hc):
    shape = RECT.format(w=256.0, h=256.0)
    seq = hc.render_text(hc.disk_scene([(128.5 + 100, 128.5 - 50)], 0, "uint8", shape=shape))
    # lit field: x in [101 - 1/3, 256 + 1/3], y in [1 - 1/3, 206 + 1/3] (whole super-pixels)
    check_grey_equals_truth(hc, seq, expected=((101 + N) / 2, (1 + 206) / 2), atol=1e-12)


def test_a_fully_lit_dmd(hc):
    for packing, value in (("alp_binary_topdown", 255), ("uint8", 255), ("uint8", 1)):
        cols = 128 if packing == "alp_binary_topdown" else 1024
        frames = np.full((2, 768, cols), value, np.uint8)
        check_grey_equals_truth(hc, hc.sequence_of(frames, packing), expected=(128.5, 128.5),
                                atol=1e-12)
