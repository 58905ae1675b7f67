import numpy as np
import pytest
from dmdbench.contracts import geometry as geo


def test_superpixel_centres_fall_on_integer_moment_coordinates():
    # super-pixel (i, j) has mirrors rows 3i..3i+2, cols 128+3j..; its centre mirror is the middle
    x, y = geo.mirror_to_moment(3 * 5 + 1, geo.COL0 + 3 * 7 + 1)
    assert (x, y) == (8.0, geo.GRID_N - 5)
    assert geo.mirror_to_moment(geo.ROW0 + 1, geo.COL0 + 1) == (1.0, 256.0)
    assert geo.mirror_to_moment(geo.ROW0 + 766, geo.COL0 + 766) == (256.0, 1.0)


@pytest.mark.parametrize("row,col", [(0.0, 0.0), (767.0, 1023.0), (123.4, 567.8)])
def test_moment_mirror_round_trip(row, col):
    x, y = geo.mirror_to_moment(row, col)
    r, c = geo.moment_to_mirror(x, y)
    assert r == pytest.approx(row, abs=1e-12) and c == pytest.approx(col, abs=1e-12)


def test_thirds_axes_are_three_times_the_float_axes():
    x, y = geo.moment_axes()
    x3, y3 = geo.moment_axes_thirds()
    np.testing.assert_allclose(x3 / 3, x, atol=1e-12)
    np.testing.assert_allclose(y3 / 3, y, atol=1e-12)


def test_packing_is_alp_topdown_msb_first():
    frame = np.zeros((2, 16), np.uint8)
    frame[0, 0] = 1  # leftmost pixel of the top row -> bit 7 of byte 0
    frame[1, 15] = 1
    packed = geo.pack_binary(frame)
    assert packed.tolist() == [[0x80, 0], [0, 0x01]]
    np.testing.assert_array_equal(geo.unpack_binary(packed, 16), frame)


def test_centroid_of_frame_is_exact_for_a_single_lit_mirror():
    frame = np.zeros((geo.DMD_ROWS, geo.DMD_COLS), np.uint8)
    frame[300, 400] = 7
    assert geo.centroid_of_frame(frame) == pytest.approx(geo.mirror_to_moment(300, 400), abs=1e-12)
    frame[:] = 0
    assert np.isnan(geo.centroid_of_frame(frame)).all()
