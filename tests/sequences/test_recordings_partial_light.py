"""issue 26: a file whose truth is the whole object's (an external tool's) while part of the
object's light lies outside the moment field: those frames' truth is withheld, the passes over
them are flagged in the run's /truth_valid and left out of the error figures."""

from __future__ import annotations

import h5py
import numpy as np
import pytest
from dmdbench.contracts import geometry
from dmdbench.controller.settings import RunSettings
from dmdbench.sequences.renderer import render
from dmdbench.sequences.scene import parse_scene
from dmdbench.sequences.sequence_file import (
    SequenceFileError,
    read_sequence,
    repack_sequence,
    write_sequence,
)

FRAMES = 600
RADIUS = 6
SCENE = f"""
[sequence]
frames = {FRAMES}
frame_period_us = 45

[[objects]]
shape = "disk"
radius_px = {RADIUS}

[objects.trajectory]
kind = "linear"
start_px = [236, 128.5]
velocity_px_per_ms = [1.0, 0]
"""


@pytest.fixture(scope="module")
def crossing():
    """A disk crossing the field's right edge (x = 256.5 px) and its whole-object truth: its
    centre, inside the field until x = 256.5 while its right part is already outside."""
    seq = render(parse_scene(SCENE, "crossing.toml"))
    t_ms = (np.arange(FRAMES) + 0.5) * 0.045
    whole = np.stack([236 + 1.0 * t_ms, np.full(FRAMES, 128.5)], axis=1)
    return seq, whole


def _plain(path, seq, truth, truth_of):
    """The frames as another tool writes them, its truth with its truth_of (None: no attr)."""
    with h5py.File(path, "w") as f:
        f.attrs["format"] = "dmdbench.sequence"
        f.attrs["format_version"] = 1
        f.attrs["frame_period_ns"] = seq.frame_period_ns
        ds = f.create_dataset("frames", data=np.asarray(seq.frames), chunks=(1, 768, 128),
                              compression="gzip")
        ds.attrs["packing"] = seq.packing
        f["truth/centroid_grid"] = truth
        if truth_of is not None:
            f["truth"].attrs["truth_of"] = truth_of
    return path


def _reaches_the_edge(seq) -> np.ndarray:
    """Frames with a lit mirror on the moment field's edge rows or columns or outside it,
    from the unpacked frames (independent of the bbox)."""
    rows, cols = geometry.FIELD
    out = np.zeros(len(seq), bool)
    for k in range(len(seq)):
        lit = seq.frame(k).astype(bool)
        inner = lit[rows.start + 1:rows.stop - 1, cols.start + 1:cols.stop - 1]
        out[k] = lit.sum() > inner.sum()
    return out


def test_the_whole_objects_truth_is_withheld_where_the_light_is_partial(crossing, tmp_path):
    seq, whole = crossing
    read = read_sequence(_plain(tmp_path / "whole.h5", seq, whole, "whole object"))
    partial = _reaches_the_edge(seq)
    inside = geometry.in_moment_field(whole)
    assert (partial & inside).sum() > 50 and (~partial).sum() > 50  # the case is there
    assert read.truth_of == "whole object"
    np.testing.assert_array_equal(read.whole_truth, whole)
    np.testing.assert_array_equal(read.truth_partial, partial)
    np.testing.assert_array_equal(read.truth_centroid_grid[~partial], whole[~partial])
    assert np.isnan(read.truth_centroid_grid[partial]).all()


def test_a_file_without_the_attr_holds_the_field_lights_truth(crossing, tmp_path):
    seq, _ = crossing
    read = read_sequence(_plain(tmp_path / "field.h5", seq, seq.truth_centroid_grid, None))
    assert read.truth_of == "field light" and read.whole_truth is None
    assert not read.truth_partial.any()
    np.testing.assert_array_equal(read.truth_centroid_grid, seq.truth_centroid_grid)


def test_passes_over_partial_light_are_flagged_and_left_out(crossing, tmp_path):
    from dmdbench.workflows.run import run_with_controller

    seq, whole = crossing
    flagged = read_sequence(_plain(tmp_path / "whole.h5", seq, whole, "whole object"))
    unflagged = read_sequence(_plain(tmp_path / "as-field.h5", seq, whole, None))
    settings = RunSettings(median=1)
    out = tmp_path / "run.h5"
    run = run_with_controller(flagged, 45, out, settings=settings)
    blind = run_with_controller(unflagged, 45, settings=settings)
    with h5py.File(out) as f:
        truth_valid = f["truth_valid"][()]
        schedule = f["schedule"][()]
    # each pass's window [start of its first slot, end of its last) in frames
    windows = schedule.reshape(len(truth_valid), -1, 3)
    first = windows[:, 0, 0] // seq.frame_period_ns
    last = (windows[:, -1, 1] - 1) // seq.frame_period_ns
    partial_or_off = flagged.truth_partial | ~geometry.in_moment_field(whole)
    spans = [partial_or_off[a:b + 1] for a, b in zip(first, last, strict=True)]
    over_partial = np.array([span.all() for span in spans])
    over_whole = np.array([not span.any() for span in spans])
    assert over_partial.sum() > 20 and over_whole.sum() > 20
    assert not truth_valid[over_partial].any()  # flagged in the run file
    assert truth_valid[over_whole].all()
    # the figures are those of the passes with the whole light: the same file cut before
    # its first partial frame gives them (the passes at the cut differ a little: a centroid
    # over partial light still bounds the interpolation of the last whole ones)
    cut = int(np.argmax(flagged.truth_partial))
    with h5py.File(tmp_path / "cut.h5", "w") as f:
        f.attrs["format"] = "dmdbench.sequence"
        f.attrs["format_version"] = 1
        f.attrs["frame_period_ns"] = seq.frame_period_ns
        f.create_dataset("frames", data=np.asarray(seq.frames[:cut])).attrs["packing"] = \
            seq.packing
        f["truth/centroid_grid"] = whole[:cut]
        f["truth"].attrs["truth_of"] = "whole object"
    reference = run_with_controller(read_sequence(tmp_path / "cut.h5"), 45, settings=settings)
    r, r_whole = run.summary()["rmse_px"]["r"], reference.summary()["rmse_px"]["r"]
    assert np.isfinite(r) and abs(r - r_whole) < 0.05
    # read as the field light's truth, the cut disk's centroid is compared with the whole
    # object's centre: the error grows
    assert blind.summary()["rmse_px"]["r"] > r + 0.5


def test_an_unknown_truth_of_is_refused(crossing, tmp_path):
    seq, whole = crossing
    with pytest.raises(SequenceFileError, match="/truth attr truth_of.*'field light'"):
        read_sequence(_plain(tmp_path / "odd.h5", seq, whole, "the object's nose"))


def test_written_files_say_which_truth_they_hold(crossing, tmp_path):
    seq, whole = crossing
    rendered = write_sequence(tmp_path / "rendered.h5", seq)
    with h5py.File(rendered) as f:
        assert f["truth"].attrs["truth_of"] == "field light"
    source = _plain(tmp_path / "whole.h5", seq, whole, "whole object")
    repacked = repack_sequence(source, tmp_path / "repacked.h5")
    with h5py.File(repacked) as f:
        assert f["truth"].attrs["truth_of"] == "whole object"
        np.testing.assert_array_equal(f["truth/centroid_grid"][()], whole)
    again = read_sequence(repacked)
    np.testing.assert_array_equal(again.truth_partial, read_sequence(source).truth_partial)
