"""sequences.raster.WeightMaps takes integer (P, 768, 1024) maps only: a float map would be
truncated into the device's integer sums, and maps of another shape would be read out of
bounds by the kernel's row pitch. Each refusal names what it got.

What it expects: WeightMaps refuses maps that are not integer (P, 768, 1024) (float, complex,
wrong rows or columns, no P axis, 4-D), naming what it got; takes bool and every integer type
"""

from __future__ import annotations

import numpy as np
import pytest
from dmdbench.contracts import geometry
from dmdbench.sequences import raster

ROWS, COLS = geometry.DMD_ROWS, geometry.DMD_COLS


@pytest.fixture(autouse=True)
def _device():
    if not raster.available():
        pytest.skip("no OpenCL device with fp64")


@pytest.mark.parametrize("values", [
    np.full((1, ROWS, COLS), 0.5),  # float, the right shape
    np.ones((2, ROWS, COLS), np.float32),
    np.ones((1, ROWS, COLS), np.complex64),
    np.ones((1, 10, 10), np.int32),  # integer, 3-D, the wrong rows and columns
    np.ones((1, ROWS, COLS + 1), np.int64),
    np.ones((1, ROWS + 1, COLS), np.uint8),
    np.ones((ROWS, COLS), np.int32),  # one map without its P axis
    np.ones((1, 1, ROWS, COLS), np.int32),
])
def test_maps_that_are_not_integer_p_by_768_by_1024_are_refused(values):
    with pytest.raises(ValueError, match="weight maps must be integer") as err:
        raster.WeightMaps(values)
    assert str(values.dtype) in str(err.value) and str(values.shape) in str(err.value)


@pytest.mark.parametrize("dtype", [bool, np.uint8, np.int16, np.int32, np.int64, np.uint16])
def test_integer_and_boolean_maps_of_the_dmd_shape_are_taken(dtype):
    values = np.zeros((2, ROWS, COLS), dtype)
    values[1, 3, 5] = 1
    maps = raster.WeightMaps(values)
    assert (maps.count, maps.rows, maps.wide) == (2, ROWS, False)


def _read_back(maps: raster.WeightMaps):
    """(values (P, rows, 1024), prefix (P, rows, 1025)) as the device holds them."""
    cl, _, queue = raster._context()
    dtype = np.int64 if maps.wide else np.int32
    values = np.empty((maps.rows, COLS, maps.count), dtype)
    prefix = np.empty((maps.rows, COLS + 1, maps.count), dtype)
    cl.enqueue_copy(queue, values, maps.values)
    cl.enqueue_copy(queue, prefix, maps.prefix)
    queue.finish()
    return values.transpose(2, 0, 1), prefix.transpose(2, 0, 1)


def _row_prefix(values: np.ndarray) -> np.ndarray:
    """Python-int running sums along each row, a 0 in front."""
    out = np.zeros(values.shape[:2] + (values.shape[2] + 1,), object)
    for p in range(values.shape[0]):
        for r in range(values.shape[1]):
            total = 0
            for c in range(values.shape[2]):
                total += int(values[p, r, c])
                out[p, r, c + 1] = total
    return out


def test_the_device_holds_the_maps_and_their_row_prefix_sums_exactly():
    """Weights beyond 2^53 (where a float would round them) and negative ones: the device's
    values and prefix sums are the integers given, to the last unit."""
    rng = np.random.default_rng(5)
    values = np.zeros((2, ROWS, COLS), np.int64)
    values[0, 7, 100] = 2**53 + 1
    values[0, 7, 101] = -(2**53) - 3
    values[1] = rng.integers(-2**40, 2**40, (ROWS, COLS))
    maps = raster.WeightMaps(values)
    assert maps.wide and maps.rows == ROWS
    got_values, got_prefix = _read_back(maps)
    np.testing.assert_array_equal(got_values, values)
    want = _row_prefix(values[:, [0, 7, 500, ROWS - 1]])
    assert (got_prefix[:, [0, 7, 500, ROWS - 1]].astype(object) == want).all()


def test_maps_whose_rows_fit_int32_are_held_in_int32_whatever_their_total():
    """The choice is per row (the kernel sums a row's runs from its prefix sums, in long): a
    map of 2^20 everywhere has rows of 2^30 but a total of 768·2^30, and stays int32; one
    more row's worth in a single row makes it int64."""
    values = np.full((1, ROWS, COLS), 2**20, np.int32)
    values[0, 5, 0] -= 1  # rows that differ: all of them are kept
    maps = raster.WeightMaps(values)
    assert not maps.wide and maps.rows == ROWS and maps.values.size == 4 * ROWS * COLS
    got_values, got_prefix = _read_back(maps)
    np.testing.assert_array_equal(got_values, values)
    np.testing.assert_array_equal(got_prefix[0, :, -1], values[0].sum(axis=1))
    values[0, 3] = 2**21  # a row of 2^31: beyond int32
    assert raster.WeightMaps(values).wide
    values[0, 3] = 2**20
    values[0, 3, 0] += 2**30 - 2  # a row of 2^31 - 2: int32 holds it and every prefix
    assert not raster.WeightMaps(values).wide


def test_maps_that_are_the_same_on_every_row_are_held_as_one_row():
    values = np.broadcast_to(np.arange(COLS, dtype=np.int32), (3, ROWS, COLS)).copy()
    values[2] *= 3
    maps = raster.WeightMaps(values)
    assert maps.rows == 1 and maps.count == 3
    got_values, got_prefix = _read_back(maps)
    np.testing.assert_array_equal(got_values, values[:, :1])
    np.testing.assert_array_equal(got_prefix[:, 0, 1:], np.cumsum(values[:, 0], axis=1))
    values[1, 700, 5] += 1  # one mirror off the pattern: every row is kept
    assert raster.WeightMaps(values).rows == ROWS
