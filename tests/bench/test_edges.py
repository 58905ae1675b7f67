"""Edges that surviving mutants showed no test looked at (benchmarks/mutation.py), each checked
against the documented behaviour: fractional frames are not truncated, a dark frame has no
centroid and says nothing, one mirror of level 1 has one; the one-shot inner_products passes
its backend, options and row band on; the detector inverse takes integer readings.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from dmdbench.bench.compute import InnerProducts, inner_products
from dmdbench.bench.compute import opencl as ocl
from dmdbench.bench.pmt.stages import FirstOrderLowPass
from dmdbench.contracts import geometry as geo
from dmdbench.controller.dsp import first_order_inverse

pytestmark = pytest.mark.mutation


def test_a_fractional_frame_is_weighted_by_its_values():
    frame = np.zeros((768, 1024))
    frame[10, 200], frame[10, 203] = 0.25, 0.75  # one super-pixel apart along x
    x, y = geo.centroid_of_frame(frame)
    x0, y0 = geo.mirror_to_moment(10, 200)
    assert (x, y) == (pytest.approx(x0 + 0.75, abs=1e-12), pytest.approx(y0, abs=1e-12))


@pytest.mark.parametrize("dtype", [bool, np.uint8, np.float64])
def test_one_mirror_of_level_one_has_its_own_centroid(dtype):
    frame = np.zeros((768, 1024), dtype=dtype)
    frame[400, 700] = 1
    assert geo.centroid_of_frame(frame) == pytest.approx(geo.mirror_to_moment(400, 700))


@pytest.mark.parametrize("dtype", [np.uint8, np.int64, np.float64, bool])
def test_a_dark_field_is_nan_without_a_warning(dtype):
    frame = np.zeros((768, 1024), dtype=dtype)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        x, y = geo.centroid_of_frame(frame)
    assert np.isnan(x) and np.isnan(y)


def test_the_one_shot_call_passes_backend_options_and_rows_on(monkeypatch):
    rng = np.random.default_rng(2)
    patterns = rng.integers(0, 2, (3, 6, 40)).astype(bool)
    frames = rng.integers(0, 256, (2, 6, 40), dtype=np.uint8)
    band = InnerProducts(patterns, backend="numpy")(frames, "uint8", rows=(1, 4))
    for backend in ("numpy", "opencl"):
        got = inner_products(frames, "uint8", patterns, backend=backend, rows=(1, 4))
        np.testing.assert_array_equal(got, band)
    assert not np.array_equal(band, inner_products(frames, "uint8", patterns, backend="numpy"))
    with pytest.raises(TypeError, match="takes no options"):
        inner_products(frames, "uint8", patterns, backend="numpy", chunk_bytes=64)
    with pytest.raises(TypeError):
        inner_products(frames, "uint8", patterns, no_such_option=1)
    monkeypatch.setattr(ocl, "has_fp64", lambda device: False)
    with pytest.raises(ValueError, match="fp64"):
        inner_products(frames, "float", patterns, fp64=True)


def test_the_detector_inverse_takes_integer_readings():
    lp = FirstOrderLowPass(20_000.0)
    readings = np.array([900, 950, 310, 40, 1000, 1000], dtype=np.int64)
    lengths = np.full(6, 45_000)
    as_float, end_f = first_order_inverse(readings.astype(float), lengths, lp.tau_ns)
    as_int, end_i = first_order_inverse(readings, lengths, lp.tau_ns)
    assert as_int.dtype == np.float64 and end_i == end_f
    np.testing.assert_array_equal(as_int, as_float)
