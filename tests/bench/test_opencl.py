"""The OpenCL host side (bench.compute.opencl) against what its docstrings promise: device
layouts of the patterns written out by hand, the options (fp64, zero copy, chunk size) doing
what they say and agreeing with each other and with the numpy reference, the caches being
caches, and the device timings being seconds of this call.

What it expects: the OpenCL host side's layouts, options, caches.
"""

from __future__ import annotations

import numpy as np
import pytest
from dmdbench.bench.compute import InnerProducts
from dmdbench.bench.compute import opencl as ocl

pytestmark = pytest.mark.oracle


def test_round_up_and_pattern_padding():
    assert [ocl.round_up(n, 4) for n in range(0, 10)] == [0, 4, 4, 4, 4, 8, 8, 8, 8, 12]
    assert [ocl.padded_count(p) for p in range(1, 8)] == [3, 3, 3, 6, 6, 6, 9]


@pytest.mark.parametrize("width", [1, 8, 13, 64, 65])
def test_pattern_layouts_are_the_documented_padded_forms(width):
    rng = np.random.default_rng(width)
    values = rng.integers(0, 2, (4, 3, width)).astype(np.uint8)
    bits = ocl.pattern_layout(values, "bits")
    nb = -(-width // 8)
    assert bits.shape == (6, 3, -(-nb // 8) * 8) and bits.dtype == np.uint8
    for p in range(6):
        for r in range(3):
            for b in range(bits.shape[2]):
                want = sum(1 << (7 - i) for i in range(8)
                           if p < 4 and 8 * b + i < width and values[p, r, 8 * b + i])
                assert bits[p, r, b] == want
    weights = rng.integers(-9, 10, (2, 3, width)).astype(np.int32)
    ints = ocl.pattern_layout(weights, "int32")
    assert ints.shape == (3, 3, nb * 8) and ints.dtype == np.int32
    np.testing.assert_array_equal(ints[:2, :, :width], weights)
    assert not ints[2].any() and not ints[:, :, width:].any()
    floats = ocl.pattern_layout(weights.astype(np.float64), "float32")
    assert floats.dtype == np.float32 and floats.shape == weights.shape
    assert floats.flags.c_contiguous


def test_compensated_partials_merge_in_float64_rows_in_order():
    partial = np.zeros((2, 3, 1, 2), np.float32)
    partial[0, :, 0, 0] = [1.0, 2.0**-30, 2.0**-30]
    partial[0, :, 0, 1] = [2.0**-40, 0.0, 0.0]
    partial[1, :, 0, 0] = [3.0, -3.0, 0.5]
    out = ocl.merge_compensated(partial)
    assert out.dtype == np.float64 and out.shape == (2, 1)
    assert out[0, 0] == ((1.0 + 2.0**-40) + 2.0**-30) + 2.0**-30
    assert out[1, 0] == 0.5


@pytest.mark.parametrize("fp64", [None, True, False])
def test_fp64_option(fp64):
    rng = np.random.default_rng(1)
    patterns = rng.normal(size=(2, 4, 30))
    frames = rng.normal(size=(3, 4, 30))
    engine = InnerProducts(patterns, fp64=fp64)
    has = ocl.opencl_device_info()["fp64"]
    assert engine.info["fp64"] is (has if fp64 is None else fp64)
    g = engine(frames, "float")
    ref = InnerProducts(patterns, backend="numpy")(frames, "float")
    if engine.info["fp64"]:
        np.testing.assert_array_equal(g, ref)
    else:
        np.testing.assert_allclose(g, ref, rtol=0, atol=1e-4)


def test_fp64_requested_on_a_device_without_it(monkeypatch):
    monkeypatch.setattr(ocl, "has_fp64", lambda device: False)
    with pytest.raises(ValueError, match="lacks cl_khr_fp64"):
        InnerProducts(np.ones((1, 2, 3)), fp64=True)
    assert InnerProducts(np.ones((1, 2, 3))).info["fp64"] is False
    g = InnerProducts(np.ones((1, 2, 3)))(np.full((1, 2, 3), 0.5), "float")
    assert g.tolist() == [[3.0]]


@pytest.mark.parametrize("zero_copy", [None, True, False])
@pytest.mark.parametrize("packing", ["alp_binary_topdown", "uint8", "float"])
def test_frame_transports_and_chunk_sizes_agree(zero_copy, packing):
    rng = np.random.default_rng(7)
    patterns = rng.integers(0, 2, (5, 6, 70)).astype(bool)
    frames = {"alp_binary_topdown": rng.integers(0, 256, (9, 6, 9), dtype=np.uint8),
              "uint8": rng.integers(0, 256, (9, 6, 70), dtype=np.uint8),
              "float": rng.normal(size=(9, 6, 70)).astype(np.float32)}[packing]
    ref = InnerProducts(patterns, backend="numpy")(frames, packing)
    device = ocl.default_context().devices[0]
    for chunk_bytes in (1, 6 * 80 * 2, 1 << 26):
        engine = InnerProducts(patterns, zero_copy=zero_copy, chunk_bytes=chunk_bytes)
        want = bool(device.host_unified_memory) if zero_copy is None else zero_copy
        assert engine.info["zero_copy"] is want
        for _ in range(2):  # the reused buffers and staging arrays hold nothing over
            np.testing.assert_array_equal(engine(frames, packing), ref)
        np.testing.assert_array_equal(engine(frames[:4], packing, rows=(2, 5)),
                                      InnerProducts(patterns, "numpy")(frames[:4], packing,
                                                                       rows=(2, 5)))
        np.testing.assert_array_equal(engine(frames[:0], packing), ref[:0])


def test_chunk_frames_is_bounded_by_bytes_and_frames():
    engine = InnerProducts(np.ones((1, 4, 64), bool), chunk_bytes=1000)
    plan = engine._impl.plan("uint8", np.dtype(np.uint8))
    assert plan.cols == 64 and plan.dtype == np.uint8
    assert engine._impl.chunk_frames(plan, 4, 100) == 1000 // (4 * 64)
    assert engine._impl.chunk_frames(plan, 4, 2) == 2
    assert InnerProducts(np.ones((1, 4, 64), bool), chunk_bytes=1).\
        _impl.chunk_frames(plan, 4, 100) == 1
    big = InnerProducts(np.ones((1, 4, 64), bool), chunk_bytes=1 << 40)
    assert big._impl.chunk_frames(plan, 4, 10_000) == ocl.MAX_CHUNK_FRAMES


def test_plans_name_the_documented_kernels():
    plans = {}
    for kind, patterns in (("binary", np.ones((1, 2, 20), bool)),
                           ("integer", np.full((1, 2, 20), 3)),
                           ("float", np.ones((1, 2, 20)))):
        impl = InnerProducts(patterns, fp64=True)._impl
        for packing, dtype in (("alp_binary_topdown", np.uint8), ("uint8", np.uint8),
                               ("float", np.float32), ("float", np.float64)):
            plans[kind, packing, np.dtype(dtype).name] = impl.plan(packing, np.dtype(dtype))
    assert plans["binary", "alp_binary_topdown", "uint8"].kernel == "span_bits_bits"
    assert [k for k, p in plans.items() if p.spans] == [("binary", "alp_binary_topdown", "uint8"),
                                                        ("binary", "uint8", "uint8")]
    assert plans["integer", "alp_binary_topdown", "uint8"].kernel == "rows_bits_int"
    assert plans["binary", "uint8", "uint8"].kernel == "span_u8_bits"
    assert plans["integer", "uint8", "uint8"].kernel == "rows_u8_int"
    assert plans["binary", "float", "float64"].kernel == "rows_f64"
    assert plans["binary", "float", "float32"].kernel == "rows_f32"
    assert plans["float", "alp_binary_topdown", "uint8"].unpack is True
    assert plans["float", "uint8", "uint8"].unpack is False
    integer = {k: p for k, p in plans.items() if k[0] != "float" and k[1] != "float"}
    assert {k: p.merge for k, p in integer.items() if not p.spans} == {
        ("integer", "alp_binary_topdown", "uint8"): "long", ("integer", "uint8", "uint8"): "long"}
    assert {p.merge for p in integer.values() if p.spans} == {"spans"}
    f32 = InnerProducts(np.ones((1, 2, 20)), fp64=False)._impl.plan("uint8", np.dtype(np.uint8))
    assert (f32.kernel, f32.merge, f32.dtype) == ("rows_f32c", "host", np.dtype(np.float32))


def test_programs_contexts_and_queues_are_made_once():
    ctx = ocl.default_context()
    assert ocl.default_context() is ctx and ocl.queue_for(ctx) is ocl.queue_for(ctx)
    assert ocl.queue_for(ctx).properties & ocl.cl.command_queue_properties.PROFILING_ENABLE
    engine = InnerProducts(np.ones((2, 2, 8), bool))
    impl = engine._impl
    assert impl._kernel("integer", "span_bits_bits") is impl._kernel("integer", "span_bits_bits")
    assert impl._pattern_buffer("bits") is impl._pattern_buffer("bits")
    buf = impl._buffer("scratch", 100, ocl.cl.mem_flags.READ_WRITE)
    assert impl._buffer("scratch", 50, ocl.cl.mem_flags.READ_WRITE) is buf
    bigger = impl._buffer("scratch", 101, ocl.cl.mem_flags.READ_WRITE)
    assert bigger is not buf and bigger.size >= 101
    assert impl._buffer("empty", 0, ocl.cl.mem_flags.READ_WRITE).size >= 1
    label = ocl.device_label(ctx.devices[0])
    assert label == label.strip() and " / " in label


@pytest.mark.parametrize("zero_copy", [False, True])
def test_device_timings_are_seconds_of_this_call(zero_copy):
    # no speed is asserted: only that the profiled times are seconds (not ns), that a
    # copy-free call uploads nothing and a copying one does, and that each call starts afresh
    rng = np.random.default_rng(3)
    patterns = rng.integers(0, 2, (3, 64, 1024)).astype(bool)
    frames = rng.integers(0, 256, (40, 64, 1024), dtype=np.uint8)
    engine = InnerProducts(patterns, zero_copy=zero_copy)
    engine(frames, "uint8")
    t = engine.last_timings
    assert set(t) == {"upload_s", "kernel_s", "download_s"}
    assert all(0 <= v < 60 for v in t.values()) and t["kernel_s"] > 0
    assert (t["upload_s"] > 0) is (not zero_copy)
    engine(frames[:0], "uint8")
    assert engine.last_timings == {"upload_s": 0.0, "kernel_s": 0.0, "download_s": 0.0}
