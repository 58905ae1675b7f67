"""Tests for the core's mutation survivors (benchmarks/mutation.py, issue 17), module by module:
the axis-angle difference in double precision, a run file's storage faults (the cause named in
one line, a failed block rolled back, a failed start that never made its temporary) and an
aborted file cut to the passes every stream reached. Every expectation is worked out by hand
here (or from the definition), never taken from what the code returns now."""

from __future__ import annotations

import errno
import math
import os
import warnings

import dmdbench.bench.compute.opencl as ocl
import dmdbench.controller.run_file as run_file
import h5py
import numpy as np
import pyopencl as cl
import pytest
from dmdbench.bench.compute import InnerProducts, opencl_device_info
from dmdbench.contracts.patterns.moments import STUCKI, floyd_steinberg, stucki_serpentine
from dmdbench.contracts.timeline import slot_gaps_ns
from dmdbench.controller.dsp import (
    ANISOTROPY_MIN,
    DITHER_SIGMAS,
    MIN_VARIANCE_PX2,
    Centroids,
    angle_difference_deg,
    orientation_of,
    second_moments,
)
from dmdbench.controller.run_file import RunFileWriteError, RunWriter

pytestmark = pytest.mark.mutation

# -- contracts.timeline.slots -----------------------------------------------------------------


def test_the_gaps_of_a_schedule_are_integer_ns():
    # slots [0, 45), [50, 95), [95, 140): 5 ns dark after the first, none after the others
    gaps = slot_gaps_ns(np.array([[0, 45, 0], [50, 95, 1], [95, 140, 2]], dtype=np.int64))
    assert gaps.dtype == np.int64 and gaps.tolist() == [5, 0, 0]


@pytest.mark.parametrize("slots", [np.array([[0, 45, 0]]), np.array([45, 45, 45])])
def test_one_slot_or_bare_lengths_have_integer_zero_gaps(slots):
    # one slot has nothing after it; lengths alone say nothing of gaps: back to back
    gaps = slot_gaps_ns(slots)
    assert gaps.dtype == np.int64 and gaps.tolist() == [0] * len(slots)


# -- bench.compute.opencl ---------------------------------------------------------------------


@pytest.mark.parametrize("blocks, split", [(1, (2048, 64)), (2, (4096, 32)), (64, (131072, 1))])
def test_one_block_of_frames_is_cut_into_span_items_spans(blocks, split):
    # a frame of 64 spans' worth of the shortest span (64 · 2048 words): one block of frames
    # takes all SPAN_ITEMS = 64 work items, two blocks 32 spans each, 64 blocks one each
    assert (ocl.SPAN_ITEMS, ocl.MIN_SPAN_WORDS) == (64, 2048)
    assert ocl.span_split(64 * 2048, blocks) == split


class _CountingFrames:
    """A sliceable frame source that counts the frames read from it."""

    def __init__(self, frames):
        self._frames, self.shape, self.dtype = frames, frames.shape, frames.dtype
        self.reads = []

    def __getitem__(self, key):
        out = self._frames[key]
        self.reads.append(len(out))
        return out


def _binary_patterns_and_frames(n_frames, width=50):
    rng = np.random.default_rng(7)
    patterns = (rng.random((3, 6, width)) < 0.5).astype(np.uint8)
    frames = rng.integers(0, 256, (n_frames, 6, width), dtype=np.uint8)
    return patterns, frames


@pytest.mark.parametrize("dtype, packing, value_bytes", [
    (np.uint8, "uint8", 1), (np.float32, "float", 4), (np.float64, "float", None)])
def test_frames_stream_to_the_device_once_each_in_chunks(dtype, packing, value_bytes):
    # chunk_bytes = two device frames of 6 x 64 values (uint8, float32 or float64 on the
    # device, as the frames are; float64 frames are float32 on a device without fp64): 9
    # frames are read in 5 chunks, each frame once, and G is the plain sum of frame x pattern
    value_bytes = value_bytes or (8 if opencl_device_info()["fp64"] else 4)
    patterns, frames = _binary_patterns_and_frames(9, width=64)
    frames = frames.astype(dtype)
    source = _CountingFrames(frames)
    g = InnerProducts(patterns, chunk_bytes=2 * 6 * 64 * value_bytes)(source, packing)
    expect = np.einsum("khw,phw->kp", frames.astype(np.int64), patterns.astype(np.int64))
    np.testing.assert_array_equal(g, expect)
    assert sum(source.reads) == 9 and len(source.reads) == 5


def test_device_buffers_are_reused_across_calls():
    patterns, frames = _binary_patterns_and_frames(4, width=64)
    engine = InnerProducts(patterns, chunk_bytes=2 * 6 * 64, zero_copy=False)
    first = engine(frames, "uint8")
    buffers = dict(engine._impl._buffers)
    assert "frames" in buffers  # copied to the device, not wrapped in place
    np.testing.assert_array_equal(engine(frames, "uint8"), first)
    assert all(engine._impl._buffers[name] is buf for name, buf in buffers.items())


def test_packed_frames_are_unpacked_for_float_patterns_without_fp64():
    # grey patterns in quarters (exact in float32), ALP-packed binary frames, the float32
    # compensated path: G is the sum of the lit bits' pattern values
    rng = np.random.default_rng(11)
    patterns = rng.integers(1, 8, (3, 6, 64)) / 4.0
    bits = (rng.random((5, 6, 64)) < 0.5).astype(np.uint8)
    g = InnerProducts(patterns, fp64=False)(np.packbits(bits, axis=-1), "alp_binary_topdown")
    np.testing.assert_array_equal(g, np.einsum("khw,phw->kp", bits.astype(float), patterns))


def test_kernels_build_without_compiler_warnings_and_every_build_is_counted():
    # a context of its own: the program is built here, not taken from the cache; PoCL's notes
    # on a build (e.g. the long8 AVX ABI) must not reach the user as CompilerWarnings
    context = cl.Context(devices=[ocl.default_context().devices[0]])
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        ocl.program(context, "integer")
    assert not [w for w in caught if issubclass(w.category, cl.CompilerWarning)]
    assert ocl.BUILD_COUNTS[(context, "integer")] == 1
    del ocl._PROGRAMS[(context, "integer")]  # dropped from the cache: built again, counted
    ocl.program(context, "integer")
    assert ocl.BUILD_COUNTS[(context, "integer")] == 2


def test_the_default_context_is_made_without_prompting(monkeypatch):
    asked = []

    def create_some_context(interactive=None, answers=None):
        asked.append(interactive)
        return "context"

    monkeypatch.setattr(ocl, "_CONTEXT", None)
    monkeypatch.setattr(ocl.cl, "create_some_context", create_some_context)
    assert ocl.default_context() == "context" and asked == [False]


class _Event:
    def __init__(self, start, end):
        self.profile = type("Profile", (), {"start": start, "end": end})()


def test_the_last_call_timings_add_up_every_command_of_their_kind():
    patterns, _ = _binary_patterns_and_frames(1, width=64)
    impl = InnerProducts(patterns)._impl
    impl.last_timings = {"upload_s": 0.0, "kernel_s": 0.0, "download_s": 0.0}
    impl._record([("kernel_s", _Event(0, 1000)), ("upload_s", _Event(10, 15)),
                  ("kernel_s", _Event(5000, 7000)), ("download_s", _Event(1, 4))])
    assert impl.last_timings == pytest.approx(
        {"upload_s": 5e-9, "kernel_s": 3e-6, "download_s": 3e-9}, rel=1e-12)


def test_staging_arrays_do_not_grow_with_the_number_of_chunks():
    # width 50 is padded on the device: every chunk goes through a staging copy, one frame a
    # launch (chunk_bytes = 1); a longer stream reuses the staging arrays of a shorter one
    patterns, frames = _binary_patterns_and_frames(9)
    engine = InnerProducts(patterns, chunk_bytes=1)
    expect = np.einsum("khw,phw->kp", frames.astype(np.int64), patterns.astype(np.int64))
    np.testing.assert_array_equal(engine(frames[:3], "uint8"), expect[:3])
    staged = len(engine._impl._staging)
    np.testing.assert_array_equal(engine(frames, "uint8"), expect)
    assert 1 <= staged == len(engine._impl._staging)


# -- contracts.patterns.moments: serpentine Stucki -------------------------------------------


@pytest.mark.parametrize("row", range(5))
def test_stucki_serpentine_runs_odd_rows_right_to_left(row):
    # one lit row of 0.45, 0.45 below dark rows (which have no error to spread): the first
    # pixel met (0.45 < 0.5) stays dark and hands 8/42 of its error on, 0.45 + 0.45 * 8/42
    # = 0.536 >= 0.5, so the second one met is lit: the right one left to right (even rows),
    # the left one right to left (odd rows)
    assert STUCKI[0][0] == 8 and STUCKI[2] == 42
    image = np.zeros((5, 2))
    image[row] = [0.45, 0.45]
    out = stucki_serpentine(image)
    assert out[row].tolist() == ([1, 0] if row % 2 else [0, 1])
    assert not out[:row].any()


def test_stucki_serpentine_is_uint8_and_a_binary_image_is_its_own_dithering():
    image = np.array([[1, 0, 0, 1], [0, 1, 1, 0], [1, 1, 0, 0]])  # integers: no error to diffuse
    out = stucki_serpentine(image)
    assert out.dtype == np.uint8 and out.tolist() == image.tolist()


def test_stucki_like_floyd_steinberg_lights_a_pixel_at_exactly_one_half():
    assert floyd_steinberg(np.array([[0.5]])).tolist() == [[1]]
    assert stucki_serpentine(np.array([[0.5]])).tolist() == [[1]]


# -- controller.dsp ---------------------------------------------------------------------------


def _small_ellipse(passes=1):
    """Passes of a small object at the centre (128, 128): m00 = 2, a20 = 0.04, a02 = 0.02 px²
    (x m00), so var_x = 0.02, var_y = 0.01, cov = 0: λ1 = 0.02, λ2 = 0.01 px²."""
    moments = np.tile([2.0, 256.0, 256.0, 0.04, 0.02, 0.0], (passes, 1))
    cents = Centroids(xy=np.full((passes, 2), 128.0), valid=np.ones(passes, bool),
                      m00=np.full(passes, 2.0))
    return moments, cents


def test_without_a_dithering_resolution_only_the_variance_floor_bounds_the_axes():
    # grey patterns (no dither_px2): λ2 = 0.01 > MIN_VARIANCE_PX2, so the axes stand,
    # 2·sqrt(λ): 2·sqrt(0.02) and 0.2 px, and the long axis is x (0°, anisotropy 1/3)
    moments, cents = _small_ellipse()
    sm = second_moments(moments, cents, 128.0)
    assert sm.axes_valid.tolist() == [True] and sm.orientation_valid.tolist() == [True]
    np.testing.assert_allclose(sm.axes_px, [[2 * math.sqrt(0.02), 0.2]], rtol=1e-12)
    assert sm.orientation_deg.tolist() == [0.0]


def _ellipse(lam1, lam2, passes=1, cov=0.0):
    """Passes of an object at the centre: var_x = λ1, var_y = λ2, cov (0: axis-aligned),
    m00 = 1."""
    moments = np.tile([1.0, 128.0, 128.0, lam1, lam2, cov], (passes, 1))
    cents = Centroids(xy=np.full((passes, 2), 128.0), valid=np.ones(passes, bool),
                      m00=np.ones(passes))
    return moments, cents


@pytest.mark.parametrize("lam1, lam2", [(4.0, 1.0), (0.02, 0.01), (0.01, 0.005)])  # 226, 1.6, 0.8
@pytest.mark.parametrize("factor", [0.95, 1.05])
def test_the_axes_need_the_minor_variance_above_the_dithering_resolution(lam1, lam2, factor):
    # the equivalent ellipse has semi-axes 2·sqrt(λ): π·4·sqrt(λ1·λ2) px², 9 mirrors a px;
    # σ = dither_px2 / mirrors, and the axes stand only where λ2 > σ
    mirrors = 9 * math.pi * 4 * math.sqrt(lam1 * lam2)
    dither = factor * lam2 * mirrors  # σ = factor · λ2
    sm = second_moments(*_ellipse(lam1, lam2), 128.0, dither_px2=dither)
    assert sm.axes_valid.tolist() == [factor < 1]


def test_a_minor_variance_exactly_at_the_resolution_has_no_axes():
    # λ = 4, 1 and dither_px2 = the mirror count: σ = 1.0 = λ2 exactly, and λ2 must exceed σ
    mirrors = 9 * math.pi * 4 * math.sqrt(4.0 * 1.0)
    sm = second_moments(*_ellipse(4.0, 1.0), 128.0, dither_px2=mirrors)
    assert sm.axes_valid.tolist() == [False]


def test_an_elongation_exactly_four_resolutions_is_round():
    # λ = 6, 2: λ1 − λ2 = 4; dither_px2 = the mirror count, σ = 1: 4 <= DITHER_SIGMAS · σ,
    # so the axes stand (λ2 = 2 > σ) but there is no orientation
    assert DITHER_SIGMAS == 4.0
    mirrors = 9 * math.pi * 4 * math.sqrt(6.0 * 2.0)
    sm = second_moments(*_ellipse(6.0, 2.0), 128.0, dither_px2=mirrors)
    assert sm.axes_valid.tolist() == [True] and sm.orientation_valid.tolist() == [False]


@pytest.mark.parametrize("lam1, lam2, round_", [
    (51.0, 49.0, True),  # (λ1 − λ2)/(λ1 + λ2) = 2/100: exactly ANISOTROPY_MIN, round
    (1.015, 0.985, True),  # 0.015
    (1.025, 0.975, False),  # 0.025: an axis, 0°
])
def test_a_pass_within_the_anisotropy_bound_keeps_its_axes_but_has_no_orientation(
        lam1, lam2, round_):
    sm = second_moments(*_ellipse(lam1, lam2), 128.0)
    assert sm.axes_valid.tolist() == [True]
    assert sm.orientation_valid.tolist() == [not round_]
    assert math.isnan(sm.orientation_deg[0]) if round_ else sm.orientation_deg[0] == 0.0


def test_the_covariance_is_about_the_centroid_and_nan_where_the_pass_has_no_axes():
    # centroid (130, 127), moments about (128, 128) per unit m00: E[(x−c)²] = 8, E[(y−c)²] = 2,
    # E[(x−c)(y−c)] = −1.5; about the centroid (dx = 2, dy = −1): 8 − 4, 2 − 1, −1.5 + 2
    moments = np.array([[2.0, 0.0, 0.0, 16.0, 4.0, -3.0]] * 2)  # a's are x m00 = 2
    cents = Centroids(xy=np.array([[130.0, 127.0]] * 2), valid=np.array([True, False]),
                      m00=np.array([2.0, 2.0]))
    sm = second_moments(moments, cents, 128.0)
    assert sm.covariance[0].tolist() == [4.0, 1.0, 0.5]
    assert np.isnan(sm.covariance[1]).all() and sm.axes_valid.tolist() == [True, False]


@pytest.mark.parametrize("cov", [0.0, -0.0])
def test_a_pass_taller_than_wide_has_its_long_axis_at_plus_90(cov):
    sm = second_moments(*_ellipse(1.0, 4.0, cov=cov), 128.0)
    assert sm.orientation_deg.tolist() == [90.0]


@pytest.mark.parametrize("lam1, lam2", [(1.0, 5e-7), (MIN_VARIANCE_PX2, MIN_VARIANCE_PX2)])
def test_the_minor_variance_must_exceed_its_floor(lam1, lam2):
    # no dithering resolution (grey): λ2 at or below MIN_VARIANCE_PX2 is not positive definite
    sm = second_moments(*_ellipse(lam1, lam2), 128.0)
    assert sm.axes_valid.tolist() == [False] and np.isnan(sm.axes_px).all()


def test_a_pass_that_is_not_positive_definite_has_no_axes_and_no_warning():
    # var_x = 1, var_y = -0.5 (a rounding artefact of E[y²] − E[y]²): λ2 < 0, λ1·λ2 < 0
    moments, cents = _ellipse(1.0, -0.5)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        sm = second_moments(moments, cents, 128.0, dither_px2=5.0)
    assert sm.axes_valid.tolist() == [False] and math.isnan(sm.orientation_deg[0])


def test_a_pass_with_moments_beyond_float64_leaves_the_others_valid():
    moments, cents = _ellipse(4.0, 1.0, passes=2)
    moments[1, 3] = np.inf
    sm = second_moments(moments, cents, 128.0)
    assert sm.axes_valid.tolist() == [True, False]
    np.testing.assert_allclose(sm.axes_px[0], [4.0, 2.0], rtol=1e-12)  # 2·sqrt(4), 2·sqrt(1)


def test_a_zero_one_mask_of_valid_passes_gives_boolean_flags():
    moments, cents = _small_ellipse(passes=2)
    sm = second_moments(moments, cents, 128.0, valid=[1, 0])
    assert sm.axes_valid.dtype == bool and sm.orientation_valid.dtype == bool
    assert sm.axes_valid.tolist() == [True, False]
    assert sm.orientation_valid.tolist() == [True, False]


@pytest.mark.parametrize("cov, angle", [
    ([1.0, 4.0, 0.0], 90.0), ([1.0, 4.0, -0.0], 90.0),  # taller than wide: vertical, never -90
    ([4.0, 1.0, 0.0], 0.0), ([2.0, 2.0, 1.0], 45.0), ([2.0, 2.0, -1.0], -45.0),
])
def test_the_long_axis_is_in_minus_90_to_90_degrees_whatever_the_sign_of_a_zero(cov, angle):
    assert orientation_of(np.array([cov])).tolist() == [angle]


def test_a_pass_whose_variances_overflowed_has_no_orientation_and_no_warning():
    # var_x = var_y = inf (moments beyond float64): inf − inf is NaN, quietly, and the others stay
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        got = orientation_of(np.array([[np.inf, np.inf, 0.0], [4.0, 1.0, 0.0]]))
    assert np.isnan(got[0]) and got[1] == 0.0


@pytest.mark.parametrize("cov, round_", [
    # anisotropy (λ1 − λ2)/(λ1 + λ2) = hypot(var_x − var_y, 2 cov) / (var_x + var_y)
    ([51.0, 49.0, 0.0], True),  # 2 / 100: exactly ANISOTROPY_MIN, round
    ([50.0, 50.0, 0.9], True),  # 1.8 / 100: round though the covariance alone is not zero
    ([52.0, 48.0, 0.0], False),  # 4 / 100: an axis (0°)
    ([50.0, 50.0, 1.1], False),  # 2.2 / 100: an axis (45°)
])
def test_an_ellipse_within_the_anisotropy_bound_is_round_and_has_no_axis(cov, round_):
    assert ANISOTROPY_MIN == 0.02
    (angle,) = orientation_of(np.array([cov]))
    assert math.isnan(angle) if round_ else angle == (0.0 if cov[2] == 0 else 45.0)


def test_a_single_precision_covariance_has_its_long_axis_in_double_precision():
    c = np.array([[2.0, 1.0, 0.3]], dtype=np.float32)  # anisotropy 0.39: not round
    expect = math.degrees(0.5 * math.atan2(2 * float(c[0, 2]), float(c[0, 0] - c[0, 1])))
    got = orientation_of(c)
    assert got.dtype == np.float64 and abs(got[0] - expect) < 1e-9


def test_the_axis_angle_difference_wraps_with_the_period_of_180_degrees():
    # 100° − 0°: the same axis as −80°; 0° − 100°: as +80°; 135° − (−45°) = 180°: the same axis
    d = angle_difference_deg(np.array([100.0, 0.0, 135.0, 10.0]),
                             np.array([0.0, 100.0, -45.0, 30.0]))
    np.testing.assert_allclose(d, [-80.0, 80.0, 0.0, -20.0], atol=1e-12)


def test_single_precision_angles_are_differenced_in_double_precision():
    # 10.1f is 10.100000381469727 exactly; its difference from 0 needs no float32 rounding
    a = np.array([np.float32(10.1), np.float32(-33.3)], dtype=np.float32)
    d = angle_difference_deg(a, 0.0)
    assert d.dtype == np.float64
    np.testing.assert_allclose(d, a.astype(np.float64), rtol=0, atol=1e-12)


# -- controller.run_file: storage faults ------------------------------------------------------


def _writer(path, **kw):
    kw.setdefault("patterns_scale", np.array([1.0, 256.0, 256.0]))
    return RunWriter(path, config_toml="[run]\n", patterns_binary=np.zeros((3, 2, 8)), **kw)


def test_a_fault_without_an_errno_is_named_by_the_first_line_of_its_message():
    cause = run_file._storage_cause(OSError("Can't write data\n  in H5Dwrite(): line 2"))
    assert cause == "Can't write data"


def test_a_fault_without_an_errno_or_a_message_is_an_io_error():
    assert run_file._storage_cause(OSError()) == "I/O error"


def test_a_fault_with_an_errno_is_named_by_the_system_and_the_errno():
    cause = run_file._storage_cause(OSError(errno.ENOSPC, "HDF5's own words\nline 2"))
    assert cause == f"{os.strerror(errno.ENOSPC)} (ENOSPC)"


def test_an_unknown_stream_is_refused_by_name_and_nothing_is_written(tmp_path):
    path = tmp_path / "run.h5"
    with _writer(path) as w:
        w.append(intensities=[1.0])
        with pytest.raises(KeyError, match=r"unknown run-file streams \['centriod'\]"):
            w.append(intensities=[2.0], centriod=[[1.0, 2.0]])
    with h5py.File(path, "r") as f:
        assert f["intensities"][()].tolist() == [1.0]


def test_blocks_are_stored_in_their_streams_dtypes(tmp_path):
    # flags computed as 0.0 / 1.0 are flags: stored as bool, as numpy converts them
    path = tmp_path / "run.h5"
    with _writer(path) as w:
        w.append(valid=np.array([1.0, 0.0]), saturated=np.array([0.0, 1.0, 1.0]),
                 intensities=[1, 2, 3])
    with h5py.File(path, "r") as f:
        assert f["valid"][()].tolist() == [True, False]
        assert f["saturated"][()].tolist() == [False, True, True]
        assert f["intensities"].dtype == np.float64 and f["intensities"][()].tolist() == [1, 2, 3]


def test_a_block_reserves_what_it_adds_to_the_file_and_the_close_reserve(tmp_path, monkeypatch):
    # posix_fallocate replaced by a recorder: the file then grows only by what HDF5 writes
    asked = []
    monkeypatch.setattr(run_file, "reserve_space", lambda fd, start, end: asked.append(end - start))
    path = tmp_path / "run.h5"
    w = _writer(path)
    before = os.path.getsize(w._tmp)
    w.append(**_block(4))
    grown = os.path.getsize(path) - before  # the first block: a fresh chunk of every stream
    assert grown > 0 and asked[-1] >= grown + run_file.CLOSE_RESERVE
    w.close()


def test_a_complete_close_cuts_nothing(tmp_path):
    # only an aborted file is cut to the passes every stream reached; complete keeps each row
    path = tmp_path / "run.h5"
    w = _writer(path)
    w.append(**_block(3, filtered=2))
    w.close("complete")
    with h5py.File(path, "r") as f:
        assert (len(f["centroid"]), len(f["centroid_filtered"]), len(f["schedule"])) == (3, 2, 9)


def test_a_run_without_blocks_whose_status_cannot_be_written_leaves_nothing(tmp_path,
                                                                           monkeypatch):
    w = _writer(tmp_path / "run.h5")  # no block: the file is still the temporary

    def failing(*args, **kwargs):
        raise OSError(errno.EIO, "Can't open the file to set its status")

    monkeypatch.setattr(run_file.h5py, "File", failing)
    with pytest.raises(OSError, match="set its status"):
        w.close("complete")
    assert os.listdir(tmp_path) == []


@pytest.mark.parametrize("planes, config_bytes", [
    ((3, 2, 8), 10), ((8, 768, 1024), 10), ((3, 2, 8), 100_000)])
def test_a_new_file_probes_for_its_header_and_the_close_reserve(tmp_path, monkeypatch, planes,
                                                                 config_bytes):
    # random planes (gzip cannot squeeze them to nothing) or a long config: the space probed
    # before HDF5 writes must hold the header it then writes, and the close reserve
    probed, probe = [], run_file._probe_space
    monkeypatch.setattr(run_file, "_probe_space",
                        lambda path, size: (probed.append(size), probe(path, size)))
    monkeypatch.setattr(run_file, "reserve_space", lambda fd, start, end: None)
    binary = (np.random.default_rng(1).random(planes) < 0.5).astype(np.uint8)
    config = "[run]\n" + "# a comment line of the config\n" * (config_bytes // 31)
    w = RunWriter(tmp_path / "run.h5", config_toml=config, patterns_binary=binary,
                  patterns_scale=np.ones(planes[0]))
    header = os.path.getsize(w._tmp)
    w.close("aborted")
    assert probed == [probed[0]] and probed[0] >= header + run_file.CLOSE_RESERVE


def test_reserving_space_grows_the_file_to_the_end_asked_for(tmp_path):
    path = tmp_path / "f"
    path.write_bytes(b"x" * 100)
    fd = os.open(path, os.O_RDWR)
    try:
        run_file.reserve_space(fd, 100, 4096)  # bytes [100, 4096)
    finally:
        os.close(fd)
    assert os.path.getsize(path) == 4096


def test_a_run_file_is_created_readable_and_writable_not_executable(tmp_path):
    umask = os.umask(0o022)
    os.umask(umask)
    with _writer(tmp_path / "run.h5") as w:
        w.append(intensities=[1.0])
    assert os.stat(tmp_path / "run.h5").st_mode & 0o777 == 0o666 & ~umask


@pytest.mark.parametrize("code", [errno.ENOSPC, errno.EFBIG])
def test_a_disk_that_cannot_hold_the_header_refuses_the_run_before_hdf5_writes(
        tmp_path, monkeypatch, code):
    def full(fd, start, end):
        raise OSError(code, os.strerror(code))

    monkeypatch.setattr(run_file, "reserve_space", full)
    name = errno.errorcode[code]
    with pytest.raises(RunFileWriteError, match=rf"\({name}\); nothing was written"):
        _writer(tmp_path / "run.h5")
    assert os.listdir(tmp_path) == []


def test_a_file_system_that_cannot_preallocate_is_written_without_it(tmp_path, monkeypatch):
    def unsupported(fd, start, end):
        raise OSError(errno.EOPNOTSUPP, os.strerror(errno.EOPNOTSUPP))

    monkeypatch.setattr(run_file, "reserve_space", unsupported)
    with _writer(tmp_path / "run.h5") as w:
        w.append(intensities=[1.0, 2.0])
    with h5py.File(tmp_path / "run.h5", "r") as f:
        assert f.attrs["status"] == "complete" and f["intensities"][()].tolist() == [1.0, 2.0]


def test_a_write_error_says_whether_the_blocks_before_it_are_kept(tmp_path):
    path = tmp_path / "run.h5"
    kept = RunFileWriteError(path, "No space left on device (ENOSPC)")
    assert str(kept) == f"run file {path}: No space left on device (ENOSPC)"
    assert kept.path == str(path) and kept.cause == "No space left on device (ENOSPC)"
    lost = RunFileWriteError(path, "File too large (EFBIG)", kept=False)
    assert str(lost) == f"run file {path}: File too large (EFBIG); nothing was written"


def test_a_start_that_could_not_make_its_temporary_is_the_storage_fault(tmp_path, monkeypatch):
    def read_only(path, size):  # the temporary cannot even be created: there is none to remove
        raise OSError(errno.EROFS, os.strerror(errno.EROFS))

    monkeypatch.setattr(run_file, "_probe_space", read_only)
    with pytest.raises(RunFileWriteError) as info:
        _writer(tmp_path / "run.h5")
    assert str(info.value).endswith(f"{os.strerror(errno.EROFS)} (EROFS); nothing was written")
    assert os.listdir(tmp_path) == []


def test_a_block_failing_midway_is_rolled_back_in_every_stream_it_grew(tmp_path, monkeypatch):
    path = tmp_path / "run.h5"
    w = _writer(path)
    w.append(intensities=[1.0, 2.0, 3.0], centroid=[[1.0, 2.0]], valid=[True])
    calls, real = [], h5py.Dataset.resize

    def failing(self, size, axis=None):
        calls.append(self.name)
        if len(calls) == 3:  # block 2: intensities and centroid grown, then valid fails
            raise OSError(errno.EIO, "Can't write data")
        return real(self, size, axis)

    monkeypatch.setattr(h5py.Dataset, "resize", failing)
    with pytest.raises(RunFileWriteError, match=r"Input/output error \(EIO\)"):
        w.append(intensities=[4.0, 5.0, 6.0], centroid=[[3.0, 4.0]], valid=[False])
    monkeypatch.undo()
    assert calls[:3] == ["/intensities", "/centroid", "/valid"]
    w.close("aborted", "EIO")
    with h5py.File(path, "r") as f:  # the streams hold block 1 only: none of block 2's rows
        assert f["intensities"][()].tolist() == [1.0, 2.0, 3.0]
        assert f["centroid"][()].tolist() == [[1.0, 2.0]]
        assert f["valid"][()].tolist() == [True]


# -- controller.run_file: an aborted file cut to the passes every stream reached --------------


def _block(passes, filtered=None, skip=()):
    """A block of ``passes`` passes of three slots each (centroid_filtered: ``filtered`` rows)."""
    s = 3 * passes
    block = {"schedule": np.arange(3 * s).reshape(s, 3), "intensities": np.arange(float(s)),
             "saturated": np.zeros(s, bool), "centroid": np.ones((passes, 2)),
             "valid": np.ones(passes, bool), "truth": np.ones((passes, 2)),
             "centroid_filtered": np.ones((passes if filtered is None else filtered, 2))}
    return {k: v for k, v in block.items() if k not in skip}


SLOT_STREAMS = ("schedule", "intensities", "saturated")
PASS_STREAMS = ("centroid", "valid", "truth", "truth_valid", "centroid_filtered")


@pytest.mark.parametrize("first, second, kept_passes", [
    # the median filter lags the centroids by a pass in each block: 3 of 4 passes filtered
    (_block(2, filtered=1), _block(2, filtered=2), 3),
    # block 2's valid flags never came (its centroids did): the passes all reached are block 1's
    (_block(2), _block(2, skip=("valid",)), 2),
])
def test_an_aborted_file_keeps_the_passes_every_stream_reached_and_three_slots_each(
        tmp_path, first, second, kept_passes):
    path = tmp_path / "run.h5"
    w = _writer(path)
    w.append(**first)
    w.append(**second)
    w.close("aborted", "interrupted")
    expect = {**dict.fromkeys(PASS_STREAMS, kept_passes),
              **dict.fromkeys(SLOT_STREAMS, 3 * kept_passes)}
    with h5py.File(path, "r") as f:
        assert {name: len(f[name]) for name in expect} == expect
    assert {name: w.counts[name] for name in expect} == expect  # the counts are what it holds


def test_an_aborted_file_whose_schedule_fell_behind_cuts_every_slot_stream_alike(tmp_path):
    # block 2's intensities came but not its schedule (the writer takes streams one by one):
    # the slot streams are cut to one length, and block 1 is kept whole
    path = tmp_path / "run.h5"
    w = _writer(path)
    w.append(**_block(2))
    w.append(**_block(2, skip=("schedule",)))
    w.close("aborted", "interrupted")
    with h5py.File(path, "r") as f:
        slots = {len(f[name]) for name in SLOT_STREAMS}
        passes = {len(f[name]) for name in PASS_STREAMS}
        assert f["schedule"][()].tolist() == _block(2)["schedule"].tolist()
    assert len(slots) == 1 and len(passes) == 1, (slots, passes)
    assert slots.pop() >= 6 and passes.pop() >= 2


def test_the_probe_never_truncates_a_file_that_is_there(tmp_path):
    # the probe creates the run file's name exclusively: a file already there (another writer's,
    # or one made between the check and the probe) is refused and left as it was
    path = tmp_path / "run.h5"
    path.write_bytes(b"acquired data")
    with pytest.raises(FileExistsError):
        run_file._probe_space(path, 1 << 20)
    assert path.read_bytes() == b"acquired data"


def test_use_device_returns_the_setting_it_replaces(monkeypatch):
    # the CLI's --backend numpy turns the raster off for one command and puts back what it got
    from dmdbench.sequences import raster

    monkeypatch.delitem(raster._STATE, "off", raising=False)  # a fresh process: on
    assert raster.use_device(False) is True
    assert not raster.available()
    assert raster.use_device(False) is False
    assert raster.use_device(True) is False
    assert raster.use_device(True) is True
