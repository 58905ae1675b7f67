"""sequences.raster: one convex object's row spans and weighted sums on the OpenCL device, from
its pose, against the numpy reference (renderer._row_runs, sequences.measure, the engines'
inner products) bit for bit.

What it expects: the OpenCL raster (`dmdbench.sequences.raster`) against the host's runs, bit
for bit: the truth's sums and lit box for disks, rectangles (axis-aligned too: the slab's flat
branch), ellipses, at supersamples 1, 3, 4, 5, 16 (vector lanes full and part empty), objects
leaving the field and the DMD; the renderer's truth from it = `dmdbench.sequences.measure` on
the drawn frames (across launches; a disk whose N·Σx² passes 2^53, the exact Python-int path);
G of binary, grey and signed ±2^31 weights = the numpy engine's on the drawn frames and the
host runs'; the emulator's G with and without a device
"""

from __future__ import annotations

import numpy as np
import pytest
from dmdbench.bench.compute import InnerProducts
from dmdbench.bench.compute.inputs import prepare_patterns
from dmdbench.bench.compute.runs import RunInnerProducts
from dmdbench.contracts.patterns import moment_patterns
from dmdbench.sequences import raster
from dmdbench.sequences import renderer as R
from dmdbench.sequences.measure import field_light, lit_bbox, truth_centroids, truth_second_moments

from tests.scenes import CONVEX_SHAPES, PATHS, convex_scene


@pytest.fixture(autouse=True)
def _device():
    """Skip without an OpenCL device with fp64: asked when a test runs, never at collection
    (mutmut's fork server collects the tests, and a process that forks must not hold an OpenCL
    context: its children would wait forever on the device's threads)."""
    if not raster.available():
        pytest.skip("no OpenCL device with fp64")


SHAPES = [*CONVEX_SHAPES,
          # axis-aligned: cos or sin below 1e-12, the slab's flat branch
          'shape = "rectangle"\nwidth_px = 20\nheight_px = 7\nrotation_deg = 0',
          'shape = "rectangle"\nwidth_px = 20\nheight_px = 7\nrotation_deg = 90',
          'shape = "ellipse"\na_px = 9\nb_px = 9\nrotation_deg = 0']


def _scene(shape, path, frames=120, supersample=4, brightness=1.0):
    return convex_scene(shape, path, frames, supersample, brightness)


@pytest.mark.parametrize("shape", SHAPES)
@pytest.mark.parametrize("path", PATHS)
@pytest.mark.parametrize("supersample, brightness", [(4, 1.0), (1, 1.0), (3, 0.55), (5, 0.8),
                                                     (16, 1.0)])
def test_the_device_lights_the_mirrors_the_numpy_runs_do(shape, path, supersample, brightness):
    """Sums of 1, 3x, 9x², 3y, 9y², 9xy (the truth's, the y weights per row on the device)
    and the lit box, for supersamples that fill the
    vector lanes (4, 16) or leave lanes over (1 of 2, 3 of 4, 5 of 8)."""
    rendering = R._Rendering(_scene(shape, path, 120, supersample, brightness))
    assert rendering.raster
    plan = rendering.plans[0]
    maps = raster.WeightMaps(R._truth_maps())
    offsets = R._subsample_offsets(plan.size_rc[0], supersample)
    sums, box = raster.lit_sums(plan, 7, 120, supersample, maps, offsets, R._frame_terms,
                                truth=True)
    runs = R._row_runs(plan, 7, 120, supersample)
    want_sums, want_box = R._runs_frames(runs, plan, 7)
    np.testing.assert_array_equal(sums, want_sums)
    np.testing.assert_array_equal(box, want_box)
    assert (want_box[:, 1] >= 0).any()


BIG_DISK = 'shape = "disk"\nradius_px = 110'  # N·Σx² beyond 2^53: the second moments in ints


@pytest.mark.parametrize("shape, path", [(SHAPES[0], PATHS[1]), (SHAPES[2], PATHS[1]),
                                         (SHAPES[4], PATHS[1]), (SHAPES[7], PATHS[1]),
                                         (BIG_DISK, PATHS[1]), (BIG_DISK, PATHS[0])])
def test_the_truth_from_the_device_is_what_the_frames_measure(shape, path, monkeypatch):
    """The renderer's one pass on the device against sequences.measure on the drawn frames,
    across blocks and launches (blocks of 70 frames, launches of 50: 50, 20, 50)."""
    monkeypatch.setattr(raster, "LAUNCH_FRAMES", 50)
    monkeypatch.setattr(R, "_RASTER_BLOCK", 70)
    rendering = R._Rendering(_scene(shape, path, 120))
    assert rendering.raster
    bbox, truth, second, light = rendering.measure()
    frames = rendering.frames(0, 120)
    packing = "alp_binary_topdown"
    want_bbox = lit_bbox(frames, packing)
    np.testing.assert_array_equal(bbox, want_bbox)
    np.testing.assert_array_equal(truth, truth_centroids(frames, packing, want_bbox))
    np.testing.assert_array_equal(second, truth_second_moments(frames, packing, want_bbox))
    np.testing.assert_array_equal(light, field_light(frames, packing, want_bbox))
    assert not np.isnan(truth).all()
    if path == PATHS[1]:
        assert np.isnan(truth).any()  # it leaves the field


@pytest.mark.parametrize("shape", [SHAPES[2], SHAPES[5], SHAPES[8]])
def test_the_device_gives_the_engines_inner_products(shape):
    """G of the moment patterns (binary, grey) and of signed random weights: the device's sums
    over the pose against the numpy engine over the drawn frames and against the host's runs."""
    rendering = R._Rendering(_scene(shape, PATHS[0], 90))
    frames = rendering.frames(0, 90)
    runs = rendering.row_runs(0, 90)
    sets = moment_patterns()
    rng = np.random.default_rng(11)
    for weights in (sets.binary, sets.grey_weights,
                    rng.integers(-2**31, 2**31 - 1, (2, 768, 1024)).astype(np.int64)):
        want = InnerProducts(weights, backend="numpy")(frames, "alp_binary_topdown")
        got = rendering.lit_sums(weights)
        np.testing.assert_array_equal(got, want)
        np.testing.assert_array_equal(got, RunInnerProducts(prepare_patterns(weights))(runs))


def test_a_render_hands_its_sums_to_the_bench_and_numpy_gives_the_same_run(monkeypatch):
    """A rendered sequence whose object the device can sum offers lit_sums; the emulator's G
    through it equals G through the host's row runs (the path without a device)."""
    from dmdbench.bench.emulator import EmulatedBench

    scene = _scene(SHAPES[2], PATHS[0], 300)
    seq = R.render(scene)
    assert seq.frames.lit_sums is not None and seq.frames.row_runs is not None
    weights = moment_patterns().binary
    g_device = EmulatedBench(seq, weights).inner_products()
    monkeypatch.setattr(raster, "available", lambda *a, **k: False)
    host = R.render(scene)
    assert host.frames.lit_sums is None
    np.testing.assert_array_equal(EmulatedBench(host, weights).inner_products(), g_device)
    for name in ("bbox", "truth_centroid_grid", "truth_second_moments", "field_light"):
        np.testing.assert_array_equal(getattr(host, name), getattr(seq, name))


def test_only_convex_shapes_within_the_lanes_are_summed_on_the_device():
    disk = _scene(SHAPES[0], PATHS[0]).objects[0]
    assert raster.available(disk, 4) and raster.available(disk, raster.MAX_SS)
    assert not raster.available(disk, raster.MAX_SS + 1)
    assert [raster.lanes(s) for s in (1, 2, 3, 4, 5, 8, 9, 16)] == [2, 2, 4, 4, 8, 8, 16, 16]
    with pytest.raises(ValueError, match="weight maps"):
        raster.WeightMaps(np.zeros((768, 1024)))
    plan = R._Rendering(_scene(SHAPES[0], PATHS[0], 3)).plans[0]
    with pytest.raises(ValueError, match="three column maps"):
        raster.lit_sums(plan, 0, 3, 4, raster.WeightMaps(moment_patterns().binary),
                        R._subsample_offsets(plan.size_rc[0], 4), R._frame_terms, truth=True)


def test_the_numpy_backend_touches_no_device(monkeypatch, tmp_path):
    """``--backend numpy``: the renderer's truth and the bench's G both on the host (the same
    numbers), the device turned off for the process."""
    from dmdbench.bench.emulator import EmulatedBench

    from dmdbench.cli import main

    monkeypatch.setitem(raster._STATE, "off", False)
    seq = R.render(_scene(SHAPES[2], PATHS[0], 200))
    weights = moment_patterns().binary
    device_g = EmulatedBench(seq, weights).inner_products()

    def no_device(*args, **kwargs):
        raise AssertionError("the device was used")

    with monkeypatch.context() as m:
        m.setattr(raster, "lit_sums", no_device)
        host_g = EmulatedBench(seq, weights, backend="numpy").inner_products()
    np.testing.assert_array_equal(host_g, device_g)
    scene = tmp_path / "bar.toml"
    scene.write_text(_scene(SHAPES[2], PATHS[0], 300).text)
    run = ["run", "--sequence", str(scene), "--pattern-time-us", "45", "--force"]
    with monkeypatch.context() as m:
        m.setattr(raster, "lit_sums", no_device)
        assert main([*run, "--backend", "numpy", "-o", str(tmp_path / "host.h5")]) == 0
    assert raster.available()  # put back when main returns (called in-process here)
    assert main([*run, "-o", str(tmp_path / "device.h5")]) == 0
    from dmdbench.controller.run_file import read_run

    host, device = read_run(tmp_path / "host.h5"), read_run(tmp_path / "device.h5")
    assert set(host.streams) == set(device.streams) and "intensities" in host.streams
    for name in host.streams:
        np.testing.assert_array_equal(host.streams[name], device.streams[name])
