"""bench.g_methods: the named ways G is computed, ``auto``'s choice, the refusals, the cache.

What it expects: G bit for bit the same by every method and backend.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from dmdbench.bench import emulator
from dmdbench.bench.compute import opencl_device_info
from dmdbench.bench.emulator import EmulatedBench
from dmdbench.bench.g_methods import (
    AUTO_ORDER,
    METHODS,
    check_method_name,
    g_cache,
    validate_method,
)
from dmdbench.sequences import parse_scene, read_sequence, render, write_sequence

SCENE = """
[sequence]
frames = 24
frame_period_us = 45
encoding = "binary"

[[objects]]
name = "disk"
shape = "disk"
radius_px = 6

[objects.trajectory]
kind = "linear"
start_px = [100.0, 110.0]
velocity_px_per_ms = [20.0, -10.0]
"""


def _opencl() -> bool:
    try:
        return bool(opencl_device_info())
    except Exception:  # no OpenCL platform here
        return False


@pytest.fixture(scope="module")
def rendered():
    return render(parse_scene(SCENE))


@pytest.fixture(scope="module")
def weights():
    rng = np.random.default_rng(5)
    return (rng.random((3, 768, 1024)) < 0.4).astype(np.uint8)


def _plain(seq):
    """The same frames as a plain array: no row runs, no lit words."""
    return dataclasses.replace(seq, frames=np.asarray(seq.frames))


def test_the_names_and_the_order_auto_tries():
    assert tuple(METHODS) == ("raster", "row_runs", "words", "engine", "float32")
    assert AUTO_ORDER == ("raster", "row_runs", "words", "engine")
    assert not METHODS["float32"].exact


@pytest.mark.parametrize("bad", ["fast", "", "Engine", "exact"])
def test_an_unknown_method_is_refused_with_the_choices(bad, rendered, weights):
    with pytest.raises(ValueError) as err:
        check_method_name(bad)
    for name in ("auto", *METHODS):
        assert name in str(err.value)
    with pytest.raises(ValueError, match="is not one of"):
        EmulatedBench(rendered, weights, backend="numpy", method=bad)


def test_auto_picks_the_fastest_exact_method_that_can(rendered, weights, tmp_path):
    assert validate_method("auto", rendered, weights, "numpy") == "row_runs"
    assert validate_method("auto", _plain(rendered), weights, "numpy") == "engine"
    assert validate_method("auto", rendered, weights.astype(np.float64), "numpy") == "engine"
    write_sequence(tmp_path / "s.h5", rendered)
    assert validate_method("auto", read_sequence(tmp_path / "s.h5"), weights, "numpy") == "words"
    if _opencl():
        assert validate_method("auto", rendered, weights, "opencl") == "raster"


def test_a_method_that_cannot_says_why(rendered, weights):
    with pytest.raises(ValueError, match="OpenCL device, not backend 'numpy'"):
        validate_method("raster", rendered, weights, "numpy")
    with pytest.raises(ValueError, match="no lit words"):
        validate_method("words", rendered, weights, "numpy")
    with pytest.raises(ValueError, match="row runs are not known"):
        validate_method("row_runs", _plain(rendered), weights, "numpy")
    with pytest.raises(ValueError, match="binary or integer weights"):
        validate_method("row_runs", rendered, weights * 0.5, "numpy")


def test_every_exact_method_gives_the_same_integers(rendered, weights, tmp_path):
    write_sequence(tmp_path / "s.h5", rendered)
    cases = [(rendered, "row_runs", "numpy"), (rendered, "engine", "numpy"),
             (_plain(rendered), "engine", "numpy"),
             (read_sequence(tmp_path / "s.h5"), "words", "numpy")]
    if _opencl():
        cases += [(rendered, "raster", "opencl"), (rendered, "engine", "opencl")]
    frames = np.asarray(rendered.frames)
    bits = np.unpackbits(frames, axis=-1).reshape(len(frames), -1).astype(np.int64)
    want = bits @ weights.reshape(len(weights), -1).astype(np.int64).T  # plain numpy G
    for seq, method, backend in cases:
        bench = EmulatedBench(seq, weights, backend=backend, method=method)
        got = bench.inner_products()
        assert bench.g_method == method
        assert got.dtype == np.int64 and np.array_equal(got, want), (method, backend)


def test_float32_is_close_not_exact(rendered, weights):
    g = EmulatedBench(_plain(rendered), weights, backend="numpy").inner_products()
    f32 = EmulatedBench(_plain(rendered), weights, backend="numpy", method="float32")
    assert f32.g_method == "float32"
    assert f32.inner_products().dtype == np.float64
    np.testing.assert_allclose(f32.inner_products(), g, rtol=1e-6)
    with pytest.raises(ValueError, match="ideal bench"):
        EmulatedBench(rendered, weights, backend="numpy", method="float32", config="paper")


def test_g_is_cached_on_the_sequence_not_in_a_module_global(rendered, weights):
    seq = _plain(rendered)
    assert "_INNER_CACHE" not in vars(emulator)
    first = EmulatedBench(seq, weights, backend="numpy").inner_products()
    assert len(g_cache(seq)) == 1 and g_cache(seq) is vars(seq)["_g_cache"]
    assert EmulatedBench(seq, weights, backend="numpy").inner_products() is first
    assert EmulatedBench(seq, weights, backend="numpy", method="engine").inner_products() is first
    EmulatedBench(seq, weights, backend="numpy", method="float32").inner_products()
    assert len(g_cache(seq)) == 2  # one entry per method
    copy = dataclasses.replace(seq)
    assert g_cache(copy) == {}
    again = EmulatedBench(copy, weights, backend="numpy").inner_products()
    assert again is not first and np.array_equal(again, first)
