"""OpenCL host edges that surviving mutants showed untested (benchmarks/mutation.py): the
patterns go to the device once, at construction, in the form the chosen precision uses.
"""

from __future__ import annotations

from collections import Counter

import numpy as np
import pytest
from dmdbench.bench.compute import InnerProducts
from dmdbench.bench.compute import opencl as ocl

pytestmark = pytest.mark.mutation


@pytest.mark.parametrize("fp64, form", [(True, "float64"), (False, "float32")])
def test_float_patterns_are_uploaded_once_in_the_precision_used(monkeypatch, fp64, form):
    # see which program construction builds, in caches of this test's own (the counts of
    # the process-wide ones are what tests/bench/test_compute.py checks)
    monkeypatch.setattr(ocl, "_PROGRAMS", {})
    monkeypatch.setattr(ocl, "BUILD_COUNTS", Counter())
    engine = InnerProducts(np.ones((2, 3, 9)), fp64=fp64)
    impl = engine._impl
    assert set(impl._pattern_buffers) == {form}  # before any call
    program = "float64" if fp64 else "float32c"
    assert set(ocl._PROGRAMS) == {(impl.context, program)}
    g = engine(np.ones((1, 3, 9)), "float")
    assert g.tolist() == [[27.0, 27.0]] and set(impl._pattern_buffers) == {form}


@pytest.mark.parametrize("patterns, form", [(np.ones((2, 3, 9), bool), "bits"),
                                            (np.full((2, 3, 9), 5), "int32")])
def test_integer_patterns_are_uploaded_once_in_their_device_form(patterns, form):
    impl = InnerProducts(patterns)._impl
    assert set(impl._pattern_buffers) == {form}


@pytest.mark.parametrize("packing, width", [("uint8", 4), ("alp_binary_topdown", 32),
                                            ("float", 4)])
def test_a_band_as_tall_as_the_frame_is_wide(packing, width):
    # rows (2, 6): 4 rows, as many as the frame's last axis holds values
    rng = np.random.default_rng(width)
    patterns = rng.integers(0, 2, (3, 10, width)).astype(bool)
    frames = {"uint8": rng.integers(0, 256, (5, 10, width), dtype=np.uint8),
              "alp_binary_topdown": rng.integers(0, 256, (5, 10, 4), dtype=np.uint8),
              "float": rng.normal(size=(5, 10, width))}[packing]
    got = InnerProducts(patterns)(frames, packing, rows=(2, 6))
    np.testing.assert_array_equal(got, InnerProducts(patterns, backend="numpy")(
        frames, packing, rows=(2, 6)))


@pytest.mark.parametrize("zero_copy", [False, True])
def test_a_staging_array_is_refilled_only_after_its_last_reader(monkeypatch, zero_copy):
    # Two staging arrays alternate, so chunk i refills the one chunk i - 2 used; before it does,
    # it waits for the last device command that reads it: the upload of chunk i - 2, or with
    # zero copy (the kernel reads the host memory itself) that chunk's kernel. A wrong event
    # (or a reference dropped too early) is a race that passes on a fast device, so the waits
    # and the references are checked, not only the results.
    rng = np.random.default_rng(11)
    patterns = rng.integers(0, 2, (3, 6, 64)).astype(bool)
    frames = rng.integers(0, 256, (6, 6, 8), dtype=np.uint8)  # packed bits: always staged
    engine = InnerProducts(patterns, chunk_bytes=1, zero_copy=zero_copy)
    impl = engine._impl
    waited, uploads, kernels = [], [], []
    stage, frames_buffer, launch = impl._stage, impl._frames_buffer, impl._launch

    def spy_stage(chunk, plan, step, nrows, slot, reader):
        waited.append(reader)
        return stage(chunk, plan, step, nrows, slot, reader)

    def spy_frames_buffer(host, step, events, keep):
        buf, upload = frames_buffer(host, step, events, keep)
        uploads.append(upload)
        # what the device reads stays alive until the queue has finished: the buffer that
        # wraps the host memory (zero copy), or the host array a non-blocking upload reads
        assert keep[-1] is (buf if zero_copy else host)
        return buf, upload

    def spy_launch(*args):
        launch(*args)
        kernels.append(args[6][-1][1])  # the kernel's event is the last one _launch adds

    monkeypatch.setattr(impl, "_stage", spy_stage)
    monkeypatch.setattr(impl, "_frames_buffer", spy_frames_buffer)
    monkeypatch.setattr(impl, "_launch", spy_launch)
    got = engine(frames, "alp_binary_topdown")
    np.testing.assert_array_equal(got, InnerProducts(patterns, backend="numpy")(
        frames, "alp_binary_topdown"))
    assert len(waited) == 6
    last_reader = kernels if zero_copy else uploads
    assert all(e is not None for e in last_reader)
    assert waited[:2] == [None, None]
    for i in range(2, 6):
        assert waited[i] is last_reader[i - 2], i
