"""Scene specs, rendering, presets and sequence files (sequences/)."""

from __future__ import annotations

import textwrap
from pathlib import Path

import h5py
import numpy as np
import pytest
from dmdbench.contracts import geometry
from dmdbench.sequences import (
    SceneError,
    Sequence,
    SequenceFileError,
    UnknownPresetError,
    list_presets,
    load_sequence,
    parse_scene,
    read_sequence,
    render,
    write_preview,
    write_sequence,
)
from dmdbench.sequences import renderer as render_module
from dmdbench.sequences import sequence_file as sequence_file_module

# not_under_mutants: out of mutmut's selection since it was first made (e6b591c, with the CLI tests)
pytestmark = pytest.mark.not_under_mutants

TRAJECTORIES = {
    "static": 'kind = "static"\nposition_px = [120.3, 130.7]',
    "linear": 'kind = "linear"\nstart_px = [100, 100]\nvelocity_px_per_ms = [20, -10]',
    "circle": 'kind = "circle"\ncenter_px = [128, 128]\nradius_px = 30\nperiod_us = 900\n'
              'direction = "cw"',
    "lissajous": 'kind = "lissajous"\ncenter_px = [128, 128]\namplitude_px = [30, 20]\n'
                 "period_us = [900, 600]\nphase_deg = [0, 90]",
    "polyline": 'kind = "polyline"\nwaypoints_px = [[100, 100], [150, 100], [150, 140]]\n'
                "times_us = [0, 400, 900]",
    "spline": 'kind = "spline"\nwaypoints_px = [[100, 100], [150, 110], [140, 150], [100, 100]]\n'
              'speed_px_per_ms = 100\nbc_type = "periodic"',
    "random_walk": 'kind = "random_walk"\nstart_px = [128, 128]\nstep_px_rms = 2\nseed = 7\n'
                   "bounds_px = [110, 146, 110, 146]",
}


def scene_text(objects: str, frames: int = 20, extra: str = "") -> str:
    """A scene TOML with one [sequence] table and the given object tables."""
    return f"[sequence]\nframes = {frames}\n{extra}\n{textwrap.dedent(objects)}"


def disk(radius=6, traj=TRAJECTORIES["static"], more="") -> str:
    return (f'[[objects]]\nshape = "disk"\nradius_px = {radius}\n{more}\n'
            f"[objects.trajectory]\n{traj}\n")


def render_text(text: str, source="<test>", base_dir=None) -> Sequence:
    return render(parse_scene(text, source, base_dir))


def frame_times_us(seq: Sequence) -> np.ndarray:
    return (np.arange(len(seq)) + 0.5) * seq.frame_period_ns / 1000.0


# --- trajectories and shapes -------------------------------------------------------------------

@pytest.mark.parametrize("kind", sorted(TRAJECTORIES))
def test_each_trajectory_kind_renders_where_its_path_says(kind):
    scene = parse_scene(scene_text(disk(6, TRAJECTORIES[kind])))
    seq = render(scene)
    x, y = scene.objects[0].position_px(scene.frame_times_us())
    assert len(seq) == 20 and seq.packing == "alp_binary_topdown"
    assert seq.frames.shape == (20, 768, 128)
    np.testing.assert_allclose(seq.truth_centroid_grid[:, 0], x, atol=0.35)
    np.testing.assert_allclose(seq.truth_centroid_grid[:, 1], y, atol=0.35)


def test_trajectory_formulas_at_known_times():
    def path(kind):
        return parse_scene(scene_text(disk(6, TRAJECTORIES[kind]))).objects[0].trajectory

    x, y = path("linear").at([0.0, 1000.0])
    np.testing.assert_allclose([x, y], [[100, 120], [100, 90]])
    x, y = path("circle").at([0.0, 225.0])  # clockwise: a quarter turn goes down
    np.testing.assert_allclose([x, y], [[158, 128], [128, 98]], atol=1e-9)
    x, y = path("polyline").at([-5.0, 200.0, 650.0, 2000.0])
    np.testing.assert_allclose([x, y], [[100, 125, 150, 150], [100, 100, 120, 140]])
    spline = path("spline")
    x, y = spline.at(np.asarray(spline.times_us))
    np.testing.assert_allclose(np.stack([x, y], 1), spline.waypoints_px, atol=1e-9)
    walk = path("random_walk")
    x, y = walk.at(np.arange(0, 50000, 45.0))
    assert x.min() >= 110 and x.max() <= 146 and y.min() >= 110 and y.max() <= 146
    np.testing.assert_array_equal(walk.at([90.0])[0], walk.at(np.arange(0, 90.1, 45.0))[0][-1:])


def test_vibration_and_spin():
    text = scene_text(
        '[[objects]]\nshape = "rectangle"\nwidth_px = 20\nheight_px = 4\nspin_deg_per_ms = 90\n'
        '[objects.trajectory]\nkind = "static"\nposition_px = [128, 128]\n'
        "[objects.vibration]\namplitude_px = 3\nperiod_us = 800\ndirection_deg = 0\n")
    obj = parse_scene(text).objects[0]
    x, y = obj.position_px([0.0, 200.0, 600.0])
    np.testing.assert_allclose([x, y], [[128, 131, 125], [128, 128, 128]], atol=1e-9)
    np.testing.assert_allclose(obj.angle_rad([1000.0]), [np.pi / 2])


def test_frame_time_is_mid_frame():
    seq = render_text(scene_text(disk(6, 'kind = "linear"\nstart_px = [100, 128.5]\n'
                                         "velocity_px_per_ms = [100, 0]"),
                                 frames=4, extra='encoding = "uint8"'))
    np.testing.assert_allclose(seq.truth_centroid_grid[:, 0], 100 + 0.1 * frame_times_us(seq),
                               atol=0.05)


@pytest.mark.parametrize("encoding", ["binary", "uint8"])
@pytest.mark.parametrize("shape, keys, area_px", [
    ("disk", "radius_px = 7", np.pi * 49),
    ("rectangle", "width_px = 30\nheight_px = 9\nrotation_deg = 30", 270.0),
    ("ellipse", "a_px = 12\nb_px = 5\nrotation_deg = -50", np.pi * 60),
])
def test_each_shape_renders_with_its_area(encoding, shape, keys, area_px):
    text = scene_text(f'[[objects]]\nshape = "{shape}"\n{keys}\n[objects.trajectory]\n'
                      f'{TRAJECTORIES["static"]}\n', frames=2, extra=f'encoding = "{encoding}"')
    seq = render_text(text)
    scale = 1 if encoding == "binary" else 255
    lit_mirrors = seq.frame(0).astype(np.float64).sum() / scale
    assert lit_mirrors == pytest.approx(area_px * geometry.SUPER**2, rel=0.01)
    np.testing.assert_allclose(seq.truth_centroid_grid[0], [120.3, 130.7], atol=0.05)


@pytest.mark.parametrize("suffix", [".npy", ".png"])
def test_sprite_renders_from_npy_and_png(tmp_path, suffix):
    image = np.zeros((10, 20), dtype=np.uint8)
    image[:, 10:] = 255  # right half lit
    if suffix == ".npy":
        np.save(tmp_path / "bar.npy", image)
    else:
        from matplotlib.image import imsave

        imsave(tmp_path / "bar.png", image, cmap="gray", vmin=0, vmax=255)
    text = scene_text(f'[[objects]]\nshape = "sprite"\nfile = "bar{suffix}"\n'
                      f'scale_px_per_pixel = 2\n[objects.trajectory]\nkind = "static"\n'
                      f"position_px = [128.5, 128.5]\n", frames=1, extra='encoding = "uint8"')
    seq = render_text(text, str(tmp_path / "s.toml"), tmp_path)
    assert seq.frame(0).sum() == 255 * (20 * 20 * geometry.SUPER**2)  # 20 × 20 px lit
    np.testing.assert_allclose(seq.truth_centroid_grid[0], [128.5 + 10, 128.5], atol=1e-9)


def _brute_force_coverage(shape, u, v):
    """Inside test straight from each shape's definition, in its own (u, v) frame."""
    if shape.__class__.__name__ == "Disk":
        return u * u + v * v <= shape.radius_px**2
    if shape.__class__.__name__ == "Rectangle":
        return (np.abs(u) <= shape.width_px / 2) & (np.abs(v) <= shape.height_px / 2)
    return (u / shape.a_px) ** 2 + (v / shape.b_px) ** 2 <= 1.0


@pytest.mark.parametrize("keys", ["radius_px = 4.3", "width_px = 11\nheight_px = 3.2",
                                  "a_px = 7\nb_px = 2.5"])
def test_row_spans_count_the_same_subsamples_as_testing_each(keys):
    shape = "disk" if "radius" in keys else "rectangle" if "width" in keys else "ellipse"
    obj = parse_scene(scene_text(f'[[objects]]\nshape = "{shape}"\n{keys}\n[objects.trajectory]\n'
                                 f'{TRAJECTORIES["static"]}\n')).objects[0]
    rng = np.random.default_rng(3)
    n, size_rc, ss = 16, (40, 48), 4
    rows0 = rng.integers(300, 310, n)
    cols0 = rng.integers(400, 410, n)
    x, y = geometry.mirror_to_moment(rows0 + 20 + rng.random(n), cols0 + 24 + rng.random(n))
    theta = np.concatenate([[0.0, np.pi / 2, np.pi, np.pi / 4], rng.uniform(-4, 4, n - 4)])
    got = render_module._coverage(obj, rows0, cols0, x, y, theta, size_rc, ss)
    sub_r = rows0[:, None] + render_module._subsample_offsets(size_rc[0], ss)
    sub_c = cols0[:, None] + render_module._subsample_offsets(size_rc[1], ss)
    xs, _ = geometry.mirror_to_moment(0, sub_c)
    _, ys = geometry.mirror_to_moment(sub_r, 0)
    dx, dy = (xs - x[:, None])[:, None, :], (ys - y[:, None])[:, :, None]
    c, s = np.cos(theta)[:, None, None], np.sin(theta)[:, None, None]
    inside = _brute_force_coverage(obj.shape, dx * c + dy * s, dy * c - dx * s)
    want = inside.reshape(n, size_rc[0], ss, size_rc[1], ss).mean(axis=(2, 4))
    np.testing.assert_array_equal(got, want)
    assert got.sum() > 0


@pytest.mark.parametrize("radius", [5, 7.3])
def test_uint8_disk_truth_centroid_within_005_px(radius):
    rng = np.random.default_rng(11)
    points = rng.uniform(40, 216, size=(6, 2))
    wp = ", ".join(f"[{x:.6f}, {y:.6f}]" for x, y in points)
    traj = f'kind = "polyline"\nwaypoints_px = [{wp}]\ntimes_us = [22.5, 67.5, 112.5, 157.5, ' \
           "202.5, 247.5]"
    seq = render_text(scene_text(disk(radius, traj), frames=6, extra='encoding = "uint8"'))
    assert np.abs(seq.truth_centroid_grid - points).max() < 0.05


def test_truth_and_bbox_equal_geometry_on_every_frame():
    text = scene_text(disk(5, TRAJECTORIES["circle"]) + disk(3, TRAJECTORIES["linear"])
                      + '[[objects]]\nshape = "rectangle"\nwidth_px = 40\nheight_px = 5\n'
                        'brightness = 0.6\nspin_deg_per_ms = 300\n[objects.trajectory]\n'
                        'kind = "static"\nposition_px = [0, 128]\n', frames=12)
    for encoding in ("binary", "uint8"):
        seq = render_text(text.replace("frames = 12", f'frames = 12\nencoding = "{encoding}"'))
        for k in range(len(seq)):
            frame = seq.frame(k)
            assert tuple(seq.truth_centroid_grid[k]) == geometry.centroid_of_frame(frame)
            rows, cols = np.nonzero(frame)
            assert list(seq.bbox[k]) == [rows.min(), rows.max() + 1, cols.min(), cols.max() + 1]


def test_objects_off_the_dmd_are_clipped():
    traj = 'kind = "linear"\nstart_px = [-42, 128]\nvelocity_px_per_ms = [-100, 0]'
    seq = render_text(scene_text(disk(5, traj), frames=3))
    assert seq.frame(0).any() and seq.frame(0)[:, 0].any()  # cut by the DMD's left edge
    assert not seq.frame(2).any()
    assert list(seq.bbox[2]) == [0, 0, 0, 0]
    assert np.isnan(seq.truth_centroid_grid[:, 0]).all()  # the field starts at column 128


# --- scene errors ------------------------------------------------------------------------------

GOOD_OBJECT = disk(5, TRAJECTORIES["circle"])
BAD_SCENES = [
    ("frames = 10\n" + GOOD_OBJECT + "colour = 1", "objects[0].trajectory.colour"),
    ("frames = 10\nfoo = 1\n" + GOOD_OBJECT, "sequence.foo"),
    ("frames = 10\n" + GOOD_OBJECT.replace("radius_px = 5", "radius_px = 5\nfoo = 2"),
     "objects[0].foo"),
    ('frames = "10"\n' + GOOD_OBJECT, "sequence.frames"),
    ("frames = 1.5\n" + GOOD_OBJECT, "sequence.frames"),
    ("frames = 0\n" + GOOD_OBJECT, "sequence.frames"),
    (GOOD_OBJECT, "sequence.frames"),
    ("frames = 10\n", "objects"),
    ("frames = 10\nframe_period_us = 0\n" + GOOD_OBJECT, "sequence.frame_period_us"),
    ("frames = 10\nframe_period_us = 45.0001\n" + GOOD_OBJECT, "sequence.frame_period_us"),
    ("frames = 10\nframe_period_us = nan\n" + GOOD_OBJECT, "sequence.frame_period_us"),
    ("frames = 10\nframe_period_us = 45\nframe_period_ns = 45000\n" + GOOD_OBJECT,
     "sequence.frame_period_us"),
    ('frames = 10\nencoding = "rgb"\n' + GOOD_OBJECT, "sequence.encoding"),
    ("frames = 10\n" + GOOD_OBJECT.replace("period_us = 900", "period_us = -1"),
     "objects[0].trajectory.period_us"),
    ("frames = 10\n" + GOOD_OBJECT.replace("radius_px = 30", "radius_px = inf"),
     "objects[0].trajectory.radius_px"),
    ("frames = 10\n" + GOOD_OBJECT.replace("radius_px = 5", "radius_px = true"),
     "objects[0].radius_px"),
    ("frames = 10\n" + GOOD_OBJECT.replace("radius_px = 5\n", ""), "objects[0].radius_px"),
    ("frames = 10\n" + GOOD_OBJECT.replace('"disk"', '"star"'), "objects[0].shape"),
    ("frames = 10\n" + GOOD_OBJECT.replace('"circle"', '"zigzag"'),
     "objects[0].trajectory.kind"),
    ("frames = 10\n" + GOOD_OBJECT.replace("center_px = [128, 128]", "center_px = [128]"),
     "objects[0].trajectory.center_px"),
    ("frames = 10\n" + disk(5, "").replace("[objects.trajectory]\n", ""),
     "objects[0].trajectory"),
    ("frames = 10\n" + GOOD_OBJECT.replace("radius_px = 5", "radius_px = 5\nbrightness = 1.5"),
     "objects[0].brightness"),
    ("frames = 10\n" + GOOD_OBJECT.replace("radius_px = 5", "radius_px = 5\nbrightness = 0.3"),
     "objects[0].brightness"),
    ("frames = 10\n" + GOOD_OBJECT + "[objects.vibration]\namplitude_px = 2\nperiod_us = 0\n",
     "objects[0].vibration.period_us"),
    ("frames = 10\n" + GOOD_OBJECT + "[objects.vibration]\nperiod_us = 10\n",
     "objects[0].vibration.amplitude_px"),
    ("frames = 10\n" + disk(5, TRAJECTORIES["polyline"].replace("400, 900", "900, 400")),
     "objects[0].trajectory.times_us"),
    ("frames = 10\n" + disk(5, TRAJECTORIES["polyline"] + "\nspeed_px_per_ms = 3"),
     "objects[0].trajectory.times_us"),
    ("frames = 10\n" + disk(5, TRAJECTORIES["spline"].replace("[100, 100]]", "[90, 100]]")),
     "objects[0].trajectory.waypoints_px"),
    ("frames = 10\n" + disk(5, TRAJECTORIES["polyline"].replace("[150, 140]]", "[150]]")),
     "objects[0].trajectory.waypoints_px[2]"),
    ('frames = 10\n[[objects]]\nshape = "sprite"\nfile = "missing.npy"\n'
     f'[objects.trajectory]\n{TRAJECTORIES["static"]}\n', "objects[0].file"),
    ("frames = 10\n" + GOOD_OBJECT + "[[objects]]\nshape = 1\n", "objects[1].shape"),
    ("frames = = 10\n", "<toml>"),
]


@pytest.mark.parametrize("body, field", BAD_SCENES, ids=[f for _, f in BAD_SCENES])
def test_scene_errors_name_file_and_field(tmp_path, body, field):
    with pytest.raises(SceneError) as err:
        parse_scene("[sequence]\n" + body, "bad.toml", tmp_path)
    assert err.value.field == field
    assert str(err.value).startswith(f"bad.toml: {field}: ")
    assert isinstance(err.value, ValueError)


def test_scene_error_says_what_is_allowed():
    with pytest.raises(SceneError, match="allowed here: .*radius_px"):
        parse_scene("[sequence]\nframes = 1\n" + GOOD_OBJECT + "colour = 1", "x.toml")
    with pytest.raises(SceneError, match='one of "binary", "uint8"'):
        parse_scene('[sequence]\nframes = 1\nencoding = "rgb"\n' + GOOD_OBJECT, "x.toml")
    with pytest.raises(SceneError, match="integer number of ns"):
        parse_scene("[sequence]\nframes = 1\nframe_period_us = 45.0001\n" + GOOD_OBJECT)


def test_frame_period_accepts_exact_ns():
    assert parse_scene(scene_text(GOOD_OBJECT, extra="frame_period_us = 166.667")
                       ).frame_period_ns == 166667
    assert parse_scene(scene_text(GOOD_OBJECT, extra="frame_period_ns = 44999")
                       ).frame_period_ns == 44999
    assert parse_scene(scene_text(GOOD_OBJECT)).frame_period_ns == 45000


# --- sequence files ----------------------------------------------------------------------------

@pytest.fixture(scope="module")
def small_seq() -> Sequence:
    return render_text(scene_text(disk(5, TRAJECTORIES["circle"]), frames=8), "small.toml")


@pytest.fixture(scope="module")
def small_grey() -> Sequence:
    return render_text(scene_text(disk(5, TRAJECTORIES["lissajous"]), frames=5,
                                  extra='encoding = "uint8"\nframe_period_us = 166'))


@pytest.mark.parametrize("which", ["small_seq", "small_grey"])
def test_write_read_round_trip_bit_for_bit(tmp_path, request, which):
    seq = request.getfixturevalue(which)
    path = write_sequence(tmp_path / "s.h5", seq)
    back = read_sequence(path)
    np.testing.assert_array_equal(back.frames, seq.frames)
    assert back.frames.dtype == np.uint8
    assert back.packing == seq.packing and back.frame_period_ns == seq.frame_period_ns
    assert back.scene == seq.scene and isinstance(back.scene, str)
    np.testing.assert_array_equal(back.truth_centroid_grid, seq.truth_centroid_grid)
    np.testing.assert_array_equal(back.bbox, seq.bbox)
    assert back.bbox.dtype == np.int32 and back.source == str(path)
    with h5py.File(path) as f:
        assert f.attrs["format"] == "dmdbench.sequence" and f.attrs["format_version"] == 1
        assert f.attrs["frame_period_ns"] == seq.frame_period_ns
        assert f["frames"].attrs["packing"] == seq.packing
        assert f["frames"].chunks == (1, sequence_file_module.BAND_ROWS, seq.frames.shape[2])
        assert f["frames"].compression == "gzip"
        np.testing.assert_array_equal(f["frames"][()], seq.frames)  # as any HDF5 reader
        stored = []
        f["frames"].id.chunk_iter(lambda info: stored.append(info.chunk_offset))
        assert f["truth/centroid_grid"].dtype == np.float64 and f["bbox"].dtype == np.int32
    lit_bands = {(k, b * 32, 0) for k in range(len(seq))
                 for b in range(24) if np.asarray(seq.frames[k, b * 32:(b + 1) * 32]).any()}
    assert set(stored) == lit_bands and 0 < len(stored) < 24 * len(seq) / 4


def test_overwrite_refused_without_force(tmp_path, small_seq):
    path = tmp_path / "s.h5"
    write_sequence(path, small_seq)
    with pytest.raises(FileExistsError, match="--force"):
        write_sequence(path, small_seq)
    write_sequence(path, small_seq, force=True)
    assert read_sequence(path).frame_period_ns == 45000


def test_write_is_atomic_when_it_fails_midway(tmp_path, small_seq, monkeypatch):
    original = h5py.Group.create_dataset

    def failing(self, name, *args, **kwargs):
        if name == "bbox":  # after /frames is written
            raise OSError("disk full")
        return original(self, name, *args, **kwargs)

    monkeypatch.setattr(h5py.Group, "create_dataset", failing)
    with pytest.raises(OSError, match="disk full"):
        write_sequence(tmp_path / "s.h5", small_seq)
    assert list(tmp_path.iterdir()) == []
    old = tmp_path / "old.h5"
    old.write_bytes(b"previous")
    with pytest.raises(OSError):
        write_sequence(old, small_seq, force=True)
    assert old.read_bytes() == b"previous"


def _write_minimal(path, frames, packing="alp_binary_topdown", **attrs):
    """A file written 'by another tool': only the required parts, unless attrs say otherwise."""
    with h5py.File(path, "w") as f:
        f.attrs.update({"format": "dmdbench.sequence", "format_version": 1,
                        "frame_period_ns": 45000, **attrs})
        ds = f.create_dataset("frames", data=frames)
        if packing is not None:
            ds.attrs["packing"] = packing
    return path


def test_minimal_foreign_file_loads_and_truth_is_measured(tmp_path, small_seq, small_grey):
    back = read_sequence(_write_minimal(tmp_path / "m.h5", small_seq.frames))
    np.testing.assert_array_equal(back.truth_centroid_grid, small_seq.truth_centroid_grid)
    np.testing.assert_array_equal(back.bbox, small_seq.bbox)
    assert back.scene is None
    grey = read_sequence(_write_minimal(tmp_path / "g.h5", small_grey.frames, "uint8"))
    np.testing.assert_array_equal(grey.truth_centroid_grid, small_grey.truth_centroid_grid)


def _write_text(path, text):
    path.write_text(text)
    return path


def _truncated(path, seq):
    write_sequence(path, seq)
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 3])
    return path


FILE_ERRORS = [
    ("not HDF5", lambda p, s: _write_text(p, "[sequence]\nframes = 3\n"), "file"),
    ("truncated", _truncated, "file"),
    ("wrong format", lambda p, s: _write_minimal(p, s.frames, format="other"), "attr format"),
    ("newer version", lambda p, s: _write_minimal(p, s.frames, format_version=2),
     "attr format_version"),
    ("no period", lambda p, s: _write_minimal(p, s.frames, frame_period_ns=0),
     "attr frame_period_ns"),
    ("float period", lambda p, s: _write_minimal(p, s.frames, frame_period_ns=4.5e4),
     "attr frame_period_ns"),
    ("no packing", lambda p, s: _write_minimal(p, s.frames, None), "/frames attr packing"),
    ("wrong dtype", lambda p, s: _write_minimal(p, np.asarray(s.frames, np.uint16)),
     "/frames"),
    ("wrong shape", lambda p, s: _write_minimal(p, s.frames[:, :, :64]), "/frames"),
    ("bad packing", lambda p, s: _write_minimal(p, s.frames, "bits"), "/frames attr packing"),
]


@pytest.mark.parametrize("make, field", [f[1:] for f in FILE_ERRORS],
                         ids=[f[0] for f in FILE_ERRORS])
def test_sequence_file_errors_name_file_and_field(tmp_path, small_seq, make, field):
    path = make(tmp_path / "bad.h5", small_seq)
    with pytest.raises(SequenceFileError) as err:
        read_sequence(path)
    assert err.value.field == field
    assert str(err.value).startswith(f"{path}: {field}: ")


def test_missing_frames_dataset_and_newer_version_messages(tmp_path, small_seq):
    path = tmp_path / "nf.h5"
    with h5py.File(path, "w") as f:
        f.attrs.update({"format": "dmdbench.sequence", "format_version": 1,
                        "frame_period_ns": 45000})
    with pytest.raises(SequenceFileError, match="/frames: required dataset is missing"):
        read_sequence(path)
    newer = _write_minimal(tmp_path / "v2.h5", small_seq.frames, format_version=2)
    with pytest.raises(SequenceFileError, match="upgrade dmdbench"):
        read_sequence(newer)
    with pytest.raises(FileNotFoundError):
        read_sequence(tmp_path / "absent.h5")


def test_sequence_frame_unpacks(small_seq):
    frame = small_seq.frame(3)
    assert frame.shape == (768, 1024) and frame.dtype == np.uint8
    assert set(np.unique(frame)) == {0, 1}
    np.testing.assert_array_equal(geometry.pack_binary(frame), small_seq.frames[3])
    assert len(small_seq) == 8 and small_seq.duration_ns == 8 * 45000


# --- presets and loading -----------------------------------------------------------------------

def test_presets_all_load():
    names = list_presets()
    assert {"fig5", "static-disk", "linear-slow", "spinning-bar"} <= set(names)
    for name in names:
        seq = load_sequence(name)
        assert seq.source == name and len(seq) > 0
        assert np.isfinite(seq.truth_centroid_grid).all()
        assert load_sequence(name) is seq  # rendered once per process
        assert not seq.frames[0:1].flags.writeable  # chunks are read-only, shared
        text = (sequence_file_module.PRESETS_DIR / f"{name}.toml").read_text()
        assert text.startswith("# ") and seq.scene == text


def test_fig5_is_the_papers_sequence_and_stays_in_the_field():
    seq = load_sequence("fig5")
    assert len(seq) == 1609 and seq.frame_period_ns == 45000 and seq.is_binary
    rows, cols = geometry.FIELD
    assert (seq.bbox[:, 0] >= rows.start).all() and (seq.bbox[:, 1] <= rows.stop).all()
    assert (seq.bbox[:, 2] >= cols.start + 3).all() and (seq.bbox[:, 3] <= cols.stop - 3).all()
    area = np.array([seq.frames[k].sum() for k in (0, 800, 1608)])
    assert area.min() > 0
    x, y = seq.truth_centroid_grid.T
    # Detail between the trackers' periods: moves several px within one 2 kHz centroid.
    step_498us = np.hypot(np.diff(x[::11]), np.diff(y[::11]))
    assert np.percentile(step_498us, 75) > 3.0
    assert np.ptp(x) > 50 and np.ptp(y) > 50


def test_static_disk_is_at_rest():
    seq = load_sequence("static-disk")
    np.testing.assert_array_equal(seq.truth_centroid_grid, np.full((len(seq), 2), 128.5))


def test_load_sequence_toml_file_and_unknown_name(tmp_path, small_seq):
    toml = tmp_path / "s.toml"
    toml.write_text(small_seq.scene)
    from_toml = load_sequence(toml)
    np.testing.assert_array_equal(from_toml.frames, small_seq.frames)
    assert from_toml.source == str(toml)
    h5 = write_sequence(tmp_path / "s.h5", small_seq)
    np.testing.assert_array_equal(load_sequence(str(h5)).frames, small_seq.frames)
    with pytest.raises(UnknownPresetError, match="fig5") as err:
        load_sequence("fig6")
    assert "static-disk" in str(err.value)
    with pytest.raises(FileNotFoundError):
        load_sequence(tmp_path / "nothing.h5")


def test_write_preview_png(tmp_path, small_seq):
    path = write_preview(small_seq, tmp_path / "p.png", n_frames=4)
    assert Path(path).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
