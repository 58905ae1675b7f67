"""Streaming: frames made chunk by chunk (sequences.frames), the renderer's row runs against
its per-mirror coverage, and runs over streamed sequences against materialised ones.

What it expects: chunked frames = the array they stand for (every index form, CRC, one make per
chunk); the renderer's row runs = its per-mirror coverage bit for bit (shapes, supersampling,
brightness), and their bbox, truth and second moments = dmdbench.sequences.measure's on those
bits; G from runs = the numpy engine's; v1 files of one frame per chunk load and run as the new
layout; a bbox short of the light found in either layout; spin_noise = its recursion written
out
"""

from __future__ import annotations

import zlib

import h5py
import numpy as np
import pytest
from dmdbench.controller.settings import RunSettings
from dmdbench.sequences import SequenceFileError, parse_scene, read_sequence, write_sequence
from dmdbench.sequences import renderer as render_module
from dmdbench.sequences.frames import ChunkedFrames
from dmdbench.sequences.measure import field_light, lit_bbox, truth_centroids, truth_second_moments

from dmdbench.workflows.run import run_with_controller
from tests.scenes import CONVEX_SHAPES, PATHS, convex_scene


def _array_frames(count=300, width=16, chunk=64, seed=0):
    data = np.random.default_rng(seed).integers(0, 256, (count, 768, width), dtype=np.uint8)
    calls = []

    def produce(k0, k1):
        calls.append((k0, k1))
        return data[k0:k1]

    return data, ChunkedFrames(count, width, produce, chunk), calls


@pytest.mark.parametrize("key", [0, 5, 63, 64, 299, -1, -300, slice(None), slice(10, 20),
                                 slice(60, 200), slice(250, 400), slice(5, 290, 7),
                                 slice(30, 10), (7, slice(3, 9)), (slice(62, 66), 100, 3)])
def test_chunked_frames_index_as_the_array_they_stand_for(key):
    data, frames, _ = _array_frames()
    np.testing.assert_array_equal(frames[key], data[key])
    assert frames.shape == data.shape and len(frames) == len(data) and frames.dtype == data.dtype


@pytest.mark.parametrize("key", [[], [5], [299, 0, 64, 64], [-1, 3], np.array([[1, 70], [140, 2]]),
                                 np.arange(300) % 7 == 0, np.zeros(300, bool)])
def test_chunked_frames_pick_by_index_arrays_and_masks_making_only_their_chunks(key):
    data, frames, calls = _array_frames()
    np.testing.assert_array_equal(frames[key], data[key])
    wanted = np.unique(np.arange(300)[np.asarray(key).reshape(-1)] // 64) if np.size(key) else []
    made = {k0 // 64 for k0, _ in calls}
    want = {int(c) for c in wanted}
    assert want <= made <= want | {c + 1 for c in want}  # and each one's read-ahead, at most


@pytest.mark.parametrize("key", [[300], [-301], np.ones(5, bool), [0.5]])
def test_chunked_frames_refuse_indices_the_array_would(key):
    data, frames, _ = _array_frames()
    with pytest.raises(IndexError):
        data[key]
    with pytest.raises(IndexError):
        frames[key]


def test_chunked_frames_whole_array_crc_and_chunks():
    data, frames, calls = _array_frames()
    np.testing.assert_array_equal(np.asarray(frames), data)
    assert frames.crc32() == zlib.crc32(data)
    starts = [k0 for k0, _ in frames.chunks()]
    assert starts == list(range(0, 300, 64))
    assert all(not chunk.flags.writeable for _, chunk in frames.chunks())
    one = ChunkedFrames(10, 16, lambda k0, k1: data[k0:k1, :, :16])
    assert not np.asarray(one).flags.writeable and np.array(one).flags.writeable  # a copy
    with pytest.raises(IndexError):
        frames[300]


def test_a_sequential_pass_makes_each_chunk_once():
    _, frames, calls = _array_frames(count=640, chunk=64)
    for k0 in range(0, 640, 32):  # reads that straddle nothing and reads that straddle
        frames[k0:k0 + 48]
    assert sorted(set(calls)) == sorted(calls)  # no chunk made twice
    assert len(calls) == 10


def test_a_producer_of_the_wrong_shape_is_refused():
    frames = ChunkedFrames(10, 16, lambda k0, k1: np.zeros((k1 - k0, 768, 8), np.uint8))
    with pytest.raises(ValueError, match=r"frames \[0, 10\)"):
        frames[0]


SHAPES = CONVEX_SHAPES
_scene = convex_scene


def _both_paths(scene):
    runs = render_module._Rendering(scene)
    assert runs.runs
    mirrors = render_module._Rendering(scene)
    mirrors.runs = False
    return runs, mirrors


@pytest.mark.parametrize("shape", SHAPES)
@pytest.mark.parametrize("path", PATHS)
@pytest.mark.parametrize("supersample, brightness", [(4, 1.0), (1, 1.0), (3, 0.55), (5, 0.8)])
@pytest.mark.parametrize("device", [False, True], ids=["host", "device"])
def test_row_runs_render_the_mirrors_the_coverage_does(shape, path, supersample, brightness,
                                                       device):
    """The runs path (cost of the rows) against the per-mirror coverage (tested against a
    subsample-by-subsample brute force in test_sequences): the same bits, and the same
    bbox, centroid, second moments and light in the field as sequences.measure computes from
    those bits."""
    runs, mirrors = _both_paths(_scene(shape, path, 90, supersample, brightness))
    if device and not runs.raster:
        pytest.skip("no OpenCL device with fp64: the truth is summed on the host")
    runs.raster = device  # the truth's sums on the device (sequences.raster) or the host
    frames = mirrors.frames(0, 90)
    np.testing.assert_array_equal(runs.frames(0, 90), frames)
    bbox, truth, second, light = runs.measure()
    want_bbox = lit_bbox(frames, "alp_binary_topdown")
    np.testing.assert_array_equal(light, field_light(frames, "alp_binary_topdown", want_bbox))
    np.testing.assert_array_equal(bbox, want_bbox)
    np.testing.assert_array_equal(truth, truth_centroids(frames, "alp_binary_topdown", want_bbox))
    np.testing.assert_array_equal(second, truth_second_moments(frames, "alp_binary_topdown",
                                                               want_bbox))
    assert frames.any()


@pytest.mark.parametrize("k0, k1", [(0, 1), (3, 77), (128, 129), (100, 300), (299, 300)])
def test_frames_do_not_depend_on_the_chunk_they_are_rendered_in(k0, k1):
    scene = _scene(SHAPES[2], PATHS[0], 300)
    for runs in (True, False):
        rendering = render_module._Rendering(scene)
        rendering.runs = runs
        whole = rendering.frames(0, 300)
        np.testing.assert_array_equal(rendering.frames(k0, k1), whole[k0:k1])


def _bar_sequence(frames=200):
    return render_module.render(_scene(SHAPES[2], PATHS[0], frames))


def _write_v1_one_frame_per_chunk(path, seq, bbox=None):
    """A sequence file as dmdbench wrote them before row bands: one frame per chunk, gzip."""
    with h5py.File(path, "w") as f:
        f.attrs.update({"format": "dmdbench.sequence", "format_version": 1,
                        "frame_period_ns": seq.frame_period_ns, "scene": seq.scene})
        frames = np.asarray(seq.frames)
        ds = f.create_dataset("frames", data=frames, chunks=(1, *frames.shape[1:]),
                              compression="gzip", compression_opts=4)
        ds.attrs["packing"] = seq.packing
        f.create_dataset("bbox", data=seq.bbox if bbox is None else bbox)
        f.create_dataset("truth/centroid_grid", data=seq.truth_centroid_grid)
        f.create_dataset("truth/second_moments", data=seq.truth_second_moments)
    return path


def test_a_v1_file_of_one_frame_per_chunk_still_loads_and_runs_the_same(tmp_path):
    seq = _bar_sequence()
    old = read_sequence(_write_v1_one_frame_per_chunk(tmp_path / "old.h5", seq))
    new = read_sequence(write_sequence(tmp_path / "new.h5", seq))
    for back in (old, new):
        np.testing.assert_array_equal(np.asarray(back.frames), np.asarray(seq.frames))
        np.testing.assert_array_equal(back.bbox, seq.bbox)
        np.testing.assert_array_equal(back.truth_centroid_grid, seq.truth_centroid_grid)
    runs = [run_with_controller(s, 45, settings=RunSettings(median=5)) for s in (seq, old, new)]
    for run in runs[1:]:
        np.testing.assert_array_equal(run.intensities, runs[0].intensities)
        np.testing.assert_array_equal(run.centroid, runs[0].centroid)


def test_a_bbox_short_of_the_light_is_found_in_old_and_banded_files(tmp_path):
    seq = _bar_sequence(40)
    lying = np.array(seq.bbox)
    lying[7, 1] -= 1  # one lit row of frame 7 outside its bbox, inside its stored band
    with pytest.raises(SequenceFileError, match="/bbox: frame 7"):
        read_sequence(_write_v1_one_frame_per_chunk(tmp_path / "old.h5", seq, lying))
    path = write_sequence(tmp_path / "new.h5", seq)
    with h5py.File(path, "r+") as f:
        f["bbox"][...] = lying
    with pytest.raises(SequenceFileError, match="/bbox: frame 7"):  # found by the one pass
        read_sequence(path)
    lying[7, :2] = (0, 0)  # no band of frame 7 left inside its bbox: found from the index
    with h5py.File(path, "r+") as f:
        f["bbox"][...] = lying
    with pytest.raises(SequenceFileError, match="/bbox: frame 7"):
        read_sequence(path)


def test_spin_noise_is_the_recursion_its_docstring_states():
    from dmdbench.sequences.trajectory import SpinNoise

    noise = SpinNoise(rate_rms_deg_per_ms=15.0, correlation_us=2000.0, step_us=45.0, seed=2)
    t = np.arange(0, 4000) * 45.0
    draws = np.random.default_rng(2).standard_normal(len(t))
    a = np.exp(-45.0 / 2000.0)
    rate, angle = [0.0], [0.0]
    for k in range(1, len(t)):  # the definition, one step at a time
        angle.append(angle[-1] + rate[-1] * 0.045)
        rate.append(a * rate[-1] + np.sqrt(1 - a * a) * 15.0 * draws[k])
    np.testing.assert_allclose(noise.angle_deg(t), angle, rtol=1e-12, atol=1e-9)
    mid = noise.angle_deg(t[:-1] + 22.5)  # linear between steps
    np.testing.assert_allclose(mid, (np.array(angle[:-1]) + angle[1:]) / 2, atol=1e-9)


def test_exp2_is_the_papers_second_experiment():
    from dmdbench.sequences import load_scene
    from dmdbench.sequences.sequence_file import PRESETS_DIR

    scene = load_scene(PRESETS_DIR / "exp2.toml")
    (bar,) = scene.objects
    assert scene.frames == 3 * 22200 and scene.frame_period_ns == 45000  # 3 s: 22 200 triples
    assert (bar.shape.width_px, bar.shape.height_px) == (47, 17)
    spin = np.diff(np.rad2deg(bar.angle_rad(scene.frame_times_us()[::100]))) / 4.5  # deg/ms
    assert spin.mean() > 10 and spin.std() > 5  # fast and irregular


@pytest.mark.parametrize("kept_bytes", [0, 300_000, 1 << 30])
def test_runs_kept_from_measuring_draw_the_same_frames(monkeypatch, kept_bytes):
    monkeypatch.setattr(render_module, "_RUNS_KEPT_BYTES", kept_bytes)
    scene = _scene(SHAPES[4], PATHS[0], 400)
    fresh = render_module._Rendering(scene)
    kept = render_module._Rendering(scene)
    kept.raster = False  # the host's runs, kept between measuring and drawing
    kept.measure()
    assert kept._kept_bytes <= kept_bytes
    assert (len(kept._kept) > 0) == (kept_bytes > 0)
    for k0 in range(0, 400, 128):
        k1 = min(k0 + 128, 400)
        np.testing.assert_array_equal(kept.frames(k0, k1), fresh.frames(k0, k1))
    assert kept._kept == {} and kept._kept_bytes == 0


@pytest.mark.parametrize("shape", [SHAPES[0], SHAPES[2], SHAPES[4], SHAPES[5]])
def test_row_runs_are_the_frames_and_give_the_engines_inner_products(shape):
    from dmdbench.bench.compute import InnerProducts
    from dmdbench.bench.compute.inputs import prepare_patterns
    from dmdbench.bench.compute.runs import RunInnerProducts
    from dmdbench.contracts.geometry import unpack_binary
    from dmdbench.contracts.patterns import moment_patterns

    rendering = render_module._Rendering(_scene(shape, PATHS[1], 60))
    frames = rendering.frames(0, 60)
    runs = rendering.row_runs(0, 60)
    np.testing.assert_array_equal(runs.frames(), unpack_binary(frames))
    rng = np.random.default_rng(5)
    sets = moment_patterns()
    for weights in (sets.binary, sets.grey_weights,
                    rng.integers(-50_000, 50_000, (2, 768, 1024)).astype(np.int32)):
        want = InnerProducts(weights, backend="numpy")(frames, "alp_binary_topdown")
        np.testing.assert_array_equal(RunInnerProducts(prepare_patterns(weights))(runs), want)


def test_a_scene_drawn_by_mirrors_streams_as_it_renders_when_held(monkeypatch):
    two = parse_scene(f"[sequence]\nframes = 150\nencoding = \"uint8\"\n[[objects]]\n{SHAPES[0]}\n"
                      f"[objects.trajectory]\n{PATHS[0]}\n[[objects]]\n{SHAPES[4]}\n"
                      f"brightness = 0.7\n[objects.trajectory]\n{PATHS[1]}\n")
    held = render_module.render(two)
    assert isinstance(held.frames, np.ndarray)
    monkeypatch.setattr(render_module, "_RUNS_KEPT_BYTES", 0)
    streamed = render_module.render(two)
    assert isinstance(streamed.frames, ChunkedFrames) and streamed.frames.row_runs is None
    np.testing.assert_array_equal(np.asarray(streamed.frames), held.frames)
    for name in ("bbox", "truth_centroid_grid", "truth_second_moments", "field_light"):
        np.testing.assert_array_equal(getattr(streamed, name), getattr(held, name))
    np.testing.assert_array_equal(held.field_light, field_light(held.frames, "uint8"))
    assert held.field_light.max() > 255  # grey levels summed, not lit mirrors counted


def test_the_controller_takes_the_renderers_field_light_and_measures_it_when_absent():
    """The light-change check's per-frame light: the renderer's, from the pass that measures
    the truth, equal to measuring the frames; a sequence without it (sliced frames, a file) is
    measured from its frames."""
    from dataclasses import replace

    from dmdbench.controller.firmware.controller import scene_light

    seq = render_module.render(_scene(SHAPES[2], PATHS[1], 200))
    frames = np.asarray(seq.frames)
    want = field_light(frames, seq.packing)
    np.testing.assert_array_equal(seq.field_light, want)
    assert want[0] > 0 and want[-1] == 0  # the bar leaves the field: the light changes
    np.testing.assert_array_equal(scene_light(seq).per_frame, want)
    sliced = replace(seq, frames=frames[50:150], bbox=seq.bbox[50:150],
                     truth_centroid_grid=seq.truth_centroid_grid[50:150])
    assert sliced.field_light is None
    np.testing.assert_array_equal(scene_light(sliced).per_frame, want[50:150])
    with pytest.raises(ValueError, match="field_light"):
        replace(seq, field_light=np.zeros((200, 2)))
