"""issue 26: recordings imported as sequences (sequences.recordings, `dmdbench import`).

The tracking error of an imported recording is compared with the same motion rendered from a
scene at the same binarization: a Gaussian blob thresholded at T is a disk of radius
σ·sqrt(2·ln(255/T)); with --scale 3 (3 mirrors, one moment px, a source pixel) a 64-px
source sits centred on the field, so source (col, row) c, r (pixel centres at integers)
lands at x = c + 97, y = 160 − r."""

from __future__ import annotations

import math

import numpy as np
import pytest
import tifffile
from dmdbench.controller.settings import RunSettings
from dmdbench.sequences import measure
from dmdbench.sequences.recordings import (
    Placement,
    RecordingError,
    Timing,
    frame_range,
    import_sequence,
    otsu_threshold,
    parse_binarize,
)
from dmdbench.sequences.renderer import render
from dmdbench.sequences.scene import parse_scene
from dmdbench.sequences.sequence_file import read_sequence

from dmdbench.cli import main as cli

SIDE = 64  # source pixels, one moment px each at ONE_PX
ONE_PX = Placement(scale=3.0)
FRAMES = 2000
SIGMA = 8.0
THRESHOLD = 128


def _path(k):
    """A slow ellipse in source pixels (centres at integers)."""
    t = k / FRAMES
    return 32 + 12 * math.cos(2 * math.pi * t), 32 + 8 * math.sin(2 * math.pi * t)


def _blob_stack(n=FRAMES):
    yy, xx = np.mgrid[:SIDE, :SIDE]
    frames = np.empty((n, SIDE, SIDE), np.uint8)
    for k in range(n):
        cx, cy = _path(k)
        g = 255 * np.exp(-((xx - cx) ** 2 + (yy - cy) ** 2) / (2 * SIGMA ** 2))
        frames[k] = np.rint(g).astype(np.uint8)
    return frames


def _scene_of_motion(radius_src: float, n=FRAMES) -> str:
    """The same motion as a scene: a disk on the path, in moment px."""
    waypoints = [[cx + 97, 160 - cy] for cx, cy in map(_path, range(n))]
    times = [(k + 0.5) * 45 for k in range(n)]
    return f"""
[sequence]
frames = {n}
frame_period_us = 45

[[objects]]
shape = "disk"
radius_px = {radius_src}

[objects.trajectory]
kind = "polyline"
waypoints_px = {waypoints}
times_us = {times}
"""


def render_text(text: str):
    return render(parse_scene(text, "motion.toml"))


def _tracking_rmse(seq) -> float:
    from dmdbench.workflows.run import run_with_controller

    return run_with_controller(seq, 45, settings=RunSettings(median=5)).summary()["rmse_px"]["r"]


@pytest.fixture(scope="module")
def blob_tiff(tmp_path_factory):
    path = tmp_path_factory.mktemp("rec") / "blob.tif"
    tifffile.imwrite(path, _blob_stack())
    return path


def test_a_tiff_stack_tracks_as_its_scene_does(blob_tiff, tmp_path):
    out = import_sequence(blob_tiff, tmp_path / "blob.h5", frame_period_ns=45_000,
                          binarize=f"threshold:{THRESHOLD}", placement=ONE_PX)
    imported = read_sequence(out)
    assert len(imported) == FRAMES and imported.is_binary
    radius = SIGMA * math.sqrt(2 * math.log(255 / THRESHOLD))
    scene = render_text(_scene_of_motion(radius))
    # the truth is measured from the frames as written: the path, to within the source
    # pixel the thresholded blob moves by
    assert np.abs(imported.truth_centroid_grid - scene.truth_centroid_grid).max() < 1.0
    assert abs(_tracking_rmse(imported) - _tracking_rmse(scene)) <= 0.5


def test_a_video_of_a_disk_tracks_as_its_scene_does(tmp_path):
    import imageio.v3 as iio

    radius = 9.0
    yy, xx = np.mgrid[:SIDE, :SIDE]
    frames = np.zeros((FRAMES, SIDE, SIDE, 3), np.uint8)
    for k in range(FRAMES):
        cx, cy = _path(k)
        frames[k][(xx - cx) ** 2 + (yy - cy) ** 2 <= radius ** 2] = 255
    # the codec's blur moves the edge at level 128 little; the disk is the same
    video = tmp_path / "disk.mp4"
    iio.imwrite(video, frames, fps=1000, codec="libx264", plugin="FFMPEG",
                macro_block_size=1, output_params=["-crf", "12"])
    imported = read_sequence(import_sequence(video, tmp_path / "disk.h5",
                                             frame_period_ns=45_000, binarize="threshold:128",
                                             placement=ONE_PX))
    assert len(imported) == FRAMES
    scene = render_text(_scene_of_motion(radius))
    assert abs(_tracking_rmse(imported) - _tracking_rmse(scene)) <= 0.5


def test_the_truth_is_measured_from_the_frames_as_written(blob_tiff, tmp_path):
    seq = read_sequence(import_sequence(blob_tiff, tmp_path / "b.h5", frame_period_ns=45_000,
                                        frames="0:300", binarize="otsu"))
    frames = np.asarray(seq.frames)
    bbox = measure.lit_bbox(frames, seq.packing)
    np.testing.assert_array_equal(seq.bbox, bbox)
    np.testing.assert_array_equal(seq.truth_centroid_grid,
                                  measure.truth_centroids(frames, seq.packing, bbox))


def test_grey_import_keeps_the_levels_and_invert_turns_them(tmp_path):
    stack = np.zeros((3, 4, 4), np.uint8)
    stack[:, 1, 2] = [10, 100, 250]
    path = tmp_path / "g.tif"
    tifffile.imwrite(path, stack, photometric="minisblack")
    seq = read_sequence(import_sequence(path, tmp_path / "g.h5", frame_period_ns=1000,
                                        grey=True, placement=Placement(scale=3.0)))
    frames = np.asarray(seq.frames)
    # 4 px × 3 mirrors centred on the field: source pixel (1, 2) is mirrors rows 381..383,
    # cols 512..514
    np.testing.assert_array_equal(frames[:, 381:384, 512:515].max(axis=(1, 2)), [10, 100, 250])
    assert frames.sum(axis=(1, 2)).tolist() == [9 * 10, 9 * 100, 9 * 250]
    inverted = read_sequence(import_sequence(path, tmp_path / "i.h5", frame_period_ns=1000,
                                             grey=True, placement=Placement(scale=3.0,
                                                                            invert=True)))
    assert np.asarray(inverted.frames)[0, 381, 512] == 245


def test_offset_moves_the_image_by_moment_px(tmp_path):
    stack = np.zeros((1, 8, 8), np.uint8)
    stack[0, 3:5, 3:5] = 255
    path = tmp_path / "o.tif"
    tifffile.imwrite(path, stack, photometric="minisblack")
    at = [read_sequence(import_sequence(path, tmp_path / f"o{i}.h5", frame_period_ns=1000,
                                        binarize="threshold:1",
                                        placement=Placement(scale=3.0, offset_px=offset)))
          for i, offset in enumerate([(0, 0), (5, -2)])]
    shift = at[1].truth_centroid_grid - at[0].truth_centroid_grid
    np.testing.assert_allclose(shift, [[5.0, -2.0]])


def test_a_folder_is_read_in_name_order(tmp_path):
    import imageio.v3 as iio

    folder = tmp_path / "frames"
    folder.mkdir()
    for k in (2, 0, 1):  # written out of order
        frame = np.zeros((16, 16), np.uint8)
        frame[4:8, 2 + 4 * k:6 + 4 * k] = 255
        iio.imwrite(folder / f"f{k:03d}.png", frame)
    seq = read_sequence(import_sequence(folder, tmp_path / "f.h5", frame_period_ns=45_000,
                                        binarize="threshold:128"))
    x = seq.truth_centroid_grid[:, 0]
    assert np.all(np.diff(x) > 0)


def test_source_fps_holds_drops_or_blends():
    slow = Timing(45_000, source_fps=1 / 90e-6)  # a source frame every two DMD frames
    assert slow.dmd_frames(10) == 20
    assert slow.sources(0, 6)[0].tolist() == [0, 0, 1, 1, 2, 2]  # held
    fast = Timing(45_000, source_fps=1 / 15e-6, time_map="drop")  # three a DMD frame
    assert fast.sources(0, 4)[0].tolist() == [1, 4, 7, 10]  # the one showing at mid time
    blend = Timing(45_000, source_fps=1 / 90e-6, time_map="blend")
    i0, i1, w = blend.sources(0, 4)
    assert i0.tolist() == [0, 0, 0, 1] and i1.tolist() == [1, 1, 1, 2]
    np.testing.assert_allclose(w, [0.0, 0.25, 0.75, 0.25])


def test_otsu_splits_two_levels_between_them():
    levels = np.array([20] * 50 + [200] * 50, np.uint8)
    t = otsu_threshold(levels)
    assert 20 < t <= 200
    assert otsu_threshold(np.full(10, 7, np.uint8)) == 256  # one level: nothing is lit
    rng = np.random.default_rng(3)
    mixed = np.concatenate([rng.normal(60, 10, 500), rng.normal(180, 10, 500)])
    assert 90 < otsu_threshold(np.clip(mixed, 0, 255).astype(np.uint8)) < 150


@pytest.mark.parametrize("text", ["threshold:256", "threshold:-1", "threshold:x", "halftone",
                                  ""])
def test_bad_binarize_is_refused(text):
    with pytest.raises(ValueError, match="--binarize"):
        parse_binarize(text)


@pytest.mark.parametrize(("text", "want"), [(None, (0, 10)), ("2:5", (2, 5)), (":3", (0, 3)),
                                            ("-2:", (8, 10))])
def test_frame_ranges(text, want):
    assert frame_range(text, 10) == want


@pytest.mark.parametrize("text", ["5:5", "a:b", "1:2:3", "20:30"])
def test_empty_or_malformed_frame_ranges_are_refused(text):
    with pytest.raises(ValueError, match="--frames"):
        frame_range(text, 10)


def test_import_reads_chunk_by_chunk(tmp_path, monkeypatch):
    """Memory is bounded by the chunk: no read spans more than STREAM_CHUNK_FRAMES frames."""
    from dmdbench.contracts.limits import STREAM_CHUNK_FRAMES
    from dmdbench.sequences import recordings

    path = tmp_path / "long.tif"
    tifffile.imwrite(path, np.zeros((700, 8, 8), np.uint8))
    spans = []
    read = recordings.TiffRecording.read
    monkeypatch.setattr(recordings.TiffRecording, "read",
                        lambda self, a, b: spans.append(b - a) or read(self, a, b))
    import_sequence(path, tmp_path / "long.h5", frame_period_ns=1000, binarize="threshold:1")
    assert sum(spans) == 700 and max(spans) <= STREAM_CHUNK_FRAMES


# -- bad input: one line, exit 2, nothing left behind -------------------------------------------

def _bad_inputs(tmp_path):
    import imageio.v3 as iio

    tifffile.imwrite(tmp_path / "deep.tif", np.zeros((3, 8, 8), np.uint16),
                     photometric="minisblack")
    tifffile.imwrite(tmp_path / "rgb.tif", np.zeros((3, 8, 8, 3), np.uint8), photometric="rgb")
    (tmp_path / "junk.tif").write_bytes(b"not a tiff at all")
    (tmp_path / "junk.mp4").write_bytes(b"\x00" * 64)
    (tmp_path / "empty.mp4").write_bytes(b"")
    mixed = tmp_path / "mixed"
    mixed.mkdir()
    iio.imwrite(mixed / "a.png", np.zeros((8, 8), np.uint8))
    iio.imwrite(mixed / "b.png", np.zeros((8, 9), np.uint8))
    (tmp_path / "none").mkdir()
    good = tmp_path / "good.tif"
    tifffile.imwrite(good, np.zeros((3, 8, 8), np.uint8), photometric="minisblack")
    return {
        "16-bit": ([str(tmp_path / "deep.tif")], "uint16 (16-bit); give 8-bit"),
        "RGB": ([str(tmp_path / "rgb.tif")], "RGB"),
        "unreadable tiff": ([str(tmp_path / "junk.tif")], "cannot be read as TIFF"),
        "unreadable video": ([str(tmp_path / "junk.mp4")], "cannot be read as a video"),
        "zero-frame video": ([str(tmp_path / "empty.mp4")], "video"),
        "mixed sizes": ([str(mixed)], "give frames of one size"),
        "empty folder": ([str(tmp_path / "none")], "holds no .png or .tif frames"),
        "missing": ([str(tmp_path / "gone.tif")], "no such file or folder"),
        "period not whole ns": ([str(good), "--frame-period-us", "45.0001"],
                                "--frame-period-us = 45.0001 µs: must be a whole number of ns"),
        "fps not whole ns": ([str(good), "--source-fps", "3"],
                             "1/--source-fps (3 frames/s) as --frame-period-us"),
        "bad threshold": ([str(good), "--binarize", "threshold:300"], "--binarize"),
        "empty range": ([str(good), "--frames", "2:2"], "--frames"),
    }


def test_every_bad_input_is_one_line_exit_2_and_no_file(tmp_path, capsys):
    for name, (argv, words) in _bad_inputs(tmp_path).items():
        out = tmp_path / f"out-{name.replace(' ', '_')}.h5"
        before = set(tmp_path.iterdir())
        assert cli(["import", *argv, "-o", str(out)]) == 2, name
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and words in err[0] and "Traceback" not in err[0], (name, err)
        assert argv[0] in err[0] or "--" in words, (name, err)
        assert set(tmp_path.iterdir()) == before, name  # no output, no temporary, no lock


def test_recording_errors_name_the_file(tmp_path):
    with pytest.raises(RecordingError) as info:
        import_sequence(tmp_path / "nothing.tif", tmp_path / "o.h5", frame_period_ns=1000)
    assert info.value.path == str(tmp_path / "nothing.tif")


def test_cli_import_with_preview_and_repack(blob_tiff, tmp_path, capsys):
    out, png = tmp_path / "b.h5", tmp_path / "b.png"
    assert cli(["import", str(blob_tiff), "-o", str(out), "--frames", ":200",
                "--preview", str(png)]) == 0
    assert png.stat().st_size > 0 and "200 alp_binary_topdown frames" in capsys.readouterr().out
    assert cli(["import", str(blob_tiff), "-o", str(out)]) == 2  # exists: --force
    packed = tmp_path / "r.h5"
    assert cli(["sequence", "repack", str(out), "-o", str(packed)]) == 0
    a, b = read_sequence(out), read_sequence(packed)
    np.testing.assert_array_equal(np.asarray(a.frames), np.asarray(b.frames))
    np.testing.assert_array_equal(a.truth_centroid_grid, b.truth_centroid_grid)
