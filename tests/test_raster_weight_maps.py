"""sequences.raster.WeightMaps takes integer (P, 768, 1024) maps only: a float map would be
truncated into the device's integer sums, and maps of another shape would be read out of
bounds by the kernel's row pitch. Each refusal names what it got."""

from __future__ import annotations

import numpy as np
import pytest

from contracts import geometry
from sequences import raster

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
