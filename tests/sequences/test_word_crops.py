"""A file's frames cropped from the lit words its reading pass kept (sequences.measure
word_crops, lit_field_crops through ChunkedFrames.lit_words) give what cropping the drawn frames
gives, value for value: binary and grey, boxes reaching past the field's edges, frames dark in
the field or lit only outside it, and a file read back by read_sequence.

What it expects: a file's crops cut from its kept lit words, and a rendered scene's cut from its
row runs (measure.run_crops, distinct_lit_crops), = crops of the drawn frames (binary and grey,
boxes and runs past the field).
"""

from __future__ import annotations

import numpy as np
import pytest
from dmdbench.contracts import geometry as geo
from dmdbench.sequences import measure
from dmdbench.sequences.sequence_file import load_sequence, read_sequence

from tests.plain_files import write_plain


def frames_of(rng, n: int) -> np.ndarray:
    """(n, 768, 1024) uint8 scenes: blobs anywhere on the DMD (often across the field's edge),
    a frame dark everywhere and one lit only outside the field."""
    out = np.zeros((n, geo.DMD_ROWS, geo.DMD_COLS), np.uint8)
    for f in out[2:]:
        for _ in range(rng.integers(1, 4)):
            h, w = rng.integers(1, 90, 2)
            r = rng.integers(geo.ROW0 - 60, geo.ROW0 + geo.FIELD_ROWS + 20)
            c = rng.integers(geo.COL0 - 60, geo.COL0 + geo.FIELD_COLS + 20)
            r, c = max(r, 0), max(c, 0)
            f[r:r + h, c:c + w] = rng.integers(1, 256, (h, w))[:f[r:r + h, c:c + w].shape[0],
                                                              :f[r:r + h, c:c + w].shape[1]]
    out[1, :5, :20] = 200  # lit outside the field only
    return out


def crops_equal(a, b) -> bool:
    return len(a) == len(b) and all(
        x[0] == y[0] and x[2] == y[2] and x[3] == y[3] and x[1].dtype == y[1].dtype
        and np.array_equal(x[1], y[1]) for x, y in zip(a, b, strict=True))


@pytest.mark.parametrize("packing", ["alp_binary_topdown", "uint8"])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_crops_from_words_equal_crops_from_frames(packing, seed):
    grey = frames_of(np.random.default_rng(seed), 24)
    frames = geo.pack_binary(grey > 127) if packing == "alp_binary_topdown" else grey
    bbox = measure.lit_bbox(frames, packing)
    drawn = list(measure.lit_field_crops(frames, packing, bbox))
    words = list(measure.word_crops(measure.lit_words(frames), packing, bbox))
    assert crops_equal(words, drawn)
    assert 0 < len(drawn) < len(frames)  # some frames lit in the field, some not


@pytest.mark.parametrize("packing", ["alp_binary_topdown", "uint8"])
def test_a_file_read_back_is_cropped_from_its_words(tmp_path, packing):
    grey = frames_of(np.random.default_rng(7), 300)
    frames = geo.pack_binary(grey > 127) if packing == "alp_binary_topdown" else grey
    path = write_plain(tmp_path / "plain.h5", frames, packing, 45_000,  # one frame a chunk
                       chunks=(1, *frames.shape[1:]), compression="gzip")
    seq = read_sequence(path)
    assert seq.frames.lit_words is not None
    words = list(measure.lit_field_crops(seq.frames, packing, seq.bbox))
    drawn = list(measure.lit_field_crops(frames, packing, seq.bbox))
    assert crops_equal(words, drawn) and len(drawn) > 100
    # distinct_lit_crops cuts a file's crops from its words too: the same index and crops
    index, crops = measure.distinct_lit_crops(seq.frames, packing, seq.bbox)
    index_drawn, crops_drawn = measure.distinct_lit_crops(frames, packing, seq.bbox)
    assert np.array_equal(index, index_drawn) and (index >= 0).any() and (index < 0).any()
    assert len(crops) == len(crops_drawn) and all(
        a.dtype == np.uint8 and np.array_equal(a, b)
        for a, b in zip(crops, crops_drawn, strict=True))


@pytest.mark.parametrize("scene", ["fig5", "turning-bar", "static-disk"])
def test_a_rendered_scene_is_cropped_from_its_row_runs(scene, monkeypatch):
    """A rendered binary scene's crops cut from the renderer's row runs (core spans and edge
    mirrors, measure.run_crops) equal the crops of its drawn frames, value for value."""
    from dmdbench.sequences.sequence_file import load_sequence

    seq = load_sequence(scene)
    assert seq.frames.row_runs is not None and seq.packing == "alp_binary_topdown"
    runs = list(measure.lit_field_crops(seq.frames, seq.packing, seq.bbox))
    monkeypatch.setattr(seq.frames, "row_runs", None)
    drawn = list(measure.lit_field_crops(seq.frames, seq.packing, seq.bbox))
    assert crops_equal(runs, drawn) and len(drawn) > 100


def test_row_runs_with_edge_mirrors_and_boxes_past_the_field():
    """Runs whose edge mirrors and rows reach past the moment field: run_crops = cropping the
    frames the runs draw."""
    from dmdbench.sequences.frames import RowRuns

    rng = np.random.default_rng(12)
    n, rows_per = 6, 40
    rows = np.stack([np.sort(rng.choice(np.arange(geo.ROW0 + 700, geo.DMD_ROWS), rows_per,
                                        replace=False)) if k % 2 else
                     np.arange(300, 300 + rows_per) for k in range(n)])
    core_a = rng.integers(geo.COL0 - 30, geo.COL0 + geo.FIELD_COLS, (n, rows_per))
    core_b = core_a + rng.integers(0, 60, (n, rows_per))
    core_lit = rng.random((n, rows_per)) < 0.8
    edge_frame = np.repeat(np.arange(n), 5)
    edge_row = rows[edge_frame, rng.integers(0, rows_per, len(edge_frame))]
    edge_col = rng.integers(geo.COL0 - 10, geo.DMD_COLS, len(edge_frame))
    runs = RowRuns(n, rows, core_a, np.minimum(core_b, geo.DMD_COLS), core_lit, edge_frame,
                   edge_row, edge_col)
    frames = runs.frames()
    bbox = measure.lit_bbox(frames, "uint8")
    drawn = list(measure.lit_field_crops(frames, "uint8", bbox))
    assert crops_equal(list(measure.run_crops(runs, bbox)), drawn) and len(drawn) >= 4


@pytest.mark.parametrize("shape", range(4))
def test_convex_scenes_are_cropped_from_their_row_runs(shape, monkeypatch):
    from dmdbench.sequences.renderer import render

    from tests.scenes import CONVEX_SHAPES, PATHS, convex_scene

    for path in PATHS[:2]:
        seq = render(convex_scene(CONVEX_SHAPES[shape], path, frames=60, supersample=3))
        assert seq.frames.row_runs is not None
        runs = list(measure.lit_field_crops(seq.frames, seq.packing, seq.bbox))
        monkeypatch.setattr(seq.frames, "row_runs", None)
        assert crops_equal(runs, list(measure.lit_field_crops(seq.frames, seq.packing,
                                                              seq.bbox)))
        monkeypatch.undo()


@pytest.mark.parametrize("scene", ["fig5", "turning-bar"])
def test_distinct_crops_name_each_frames_crop(scene, monkeypatch):
    """distinct_lit_crops: for every frame lit in the field, the crop its index names is its
    drawn crop, value for value, whether the crops came from the row runs (told apart by the
    runs) or from the drawn frames; dark frames have −1; no two distinct crops are equal."""
    from dmdbench.sequences.sequence_file import load_sequence

    seq = load_sequence(scene)
    index, crops = measure.distinct_lit_crops(seq.frames, seq.packing, seq.bbox)
    monkeypatch.setattr(seq.frames, "row_runs", None)
    drawn = {k: c for k, c, _box, _t in measure.lit_field_crops(seq.frames, seq.packing,
                                                                 seq.bbox)}
    assert set(np.flatnonzero(index >= 0)) == set(drawn)
    for k, crop in drawn.items():
        assert crops[index[k]].dtype == np.uint8 and np.array_equal(crops[index[k]], crop)
    assert len({(c.shape, c.tobytes()) for c in crops}) == len(crops) < len(drawn)
    again, crops_drawn = measure.distinct_lit_crops(seq.frames, seq.packing, seq.bbox)
    assert np.array_equal(again, index) and all(
        np.array_equal(a, b) for a, b in zip(crops, crops_drawn, strict=True))


@pytest.mark.parametrize("packing", ["alp_binary_topdown", "uint8"])
def test_aligned_crops_are_the_crops_at_every_word_alignment(packing):
    """measure.AlignedCrops: one random pattern of each width across a word's edges (1, 7, 8,
    9, 63, 64, 65, 128, 129 mirrors) placed at column offsets 0, 1, 7, 31, 63 past a word's
    start: each frame's crop from its aligned words is word_crops' crop, and the words of one
    pattern are the same at every offset (what distinct_lit_crops keys on)."""
    rng = np.random.default_rng(5)
    widths, offsets = [1, 7, 8, 9, 63, 64, 65, 128, 129], [0, 1, 7, 31, 63]
    grey = np.zeros((len(widths) * len(offsets), geo.DMD_ROWS, geo.DMD_COLS), np.uint8)
    patterns = {w: rng.integers(1, 256, (5, w)) * (rng.random((5, w)) < 0.6) for w in widths}
    for w in widths:
        patterns[w][:, 0] = patterns[w][:, -1] = 255  # the box spans the whole width
    for i, w in enumerate(widths):
        for j, o in enumerate(offsets):
            c = geo.COL0 + 64 * (1 + j) + o
            grey[i * len(offsets) + j, geo.ROW0 + 40:geo.ROW0 + 45, c:c + w] = patterns[w]
    frames = geo.pack_binary(grey > 127) if packing == "alp_binary_topdown" else grey
    bbox = measure.lit_bbox(frames, packing)
    aligned = measure.AlignedCrops.of(measure.lit_words(frames), packing, bbox)
    keys = measure.CropKeys.of(measure.lit_words(frames), packing, bbox)
    cut = {k: crop for k, crop, _box, _total in measure.word_crops(measure.lit_words(frames),
                                                                   packing, bbox)}
    lit_k, _, _ = aligned.lit_frames()
    assert lit_k == sorted(cut) == list(range(len(frames)))
    for k in lit_k:  # the crop a key stands for (what distinct_lit_crops cuts)
        (crop,) = measure._crops_of_keys([keys.keys[keys.index[k]]], packing)
        assert np.array_equal(crop, cut[k]) and crop.dtype == np.uint8
    backwards = lit_k[::-1]  # every shape at once, in another order: cut by shape together
    for k, crop in zip(backwards, measure._crops_of_keys(
            [keys.keys[keys.index[k]] for k in backwards], packing), strict=True):
        assert np.array_equal(crop, cut[k]) and crop.dtype == np.uint8
    for i in range(len(widths)):
        same = {aligned.words[aligned.starts[k]:aligned.starts[k + 1]].tobytes()
                for k in range(i * len(offsets), (i + 1) * len(offsets))}
        assert len(same) == 1


def _crop_values(crops):
    """An exact value of each crop (its light, its shape, a weighted sum of its levels)."""
    return np.array([[int(c.sum(dtype=np.int64)), c.shape[0] * 10_000 + c.shape[1],
                      int((c.astype(np.int64) * np.arange(c.size).reshape(c.shape)).sum())]
                     for c in crops])


def _sequence_from(scene: str, source: str, monkeypatch, tmp_path):
    """(the preset, its frames, their bbox) as distinct_lit_crops meets them: the renderer's
    row runs, its drawn frames, or a plain h5py file's lit words."""
    seq = load_sequence(scene)
    if source == "drawn frames":
        monkeypatch.setattr(seq.frames, "row_runs", None)
    elif source == "lit words":
        read = read_sequence(write_plain(tmp_path / "s.h5", seq.frames, seq.packing,
                                         seq.frame_period_ns,
                                         chunks=(1, *seq.frames.shape[1:]), compression="gzip"))
        assert read.frames.lit_words is not None and read.frames.crop_keys is not None
        return seq, read.frames, read.bbox
    return seq, seq.frames, seq.bbox


@pytest.mark.parametrize("source", ["row runs", "drawn frames", "lit words"])
def test_crops_handed_to_a_measure_are_those_kept_in_hand_bounded(source, monkeypatch,
                                                                  tmp_path):
    """distinct_lit_crops(..., measure=): with the bytes in hand cut to a few crops' worth, the
    index is the one of the crops kept whole, each crop's value is its own, each crop is
    handed over once, in order, and no hand-over holds more than the bound plus one crop;
    from a rendered scene's row runs, its drawn frames and a file's lit words (turning-bar)."""
    seq, frames, bbox = _sequence_from("turning-bar", source, monkeypatch, tmp_path)
    index, crops = measure.distinct_lit_crops(frames, seq.packing, bbox)
    assert len(crops) > 20
    monkeypatch.setattr(measure, "CROP_BYTES_IN_HAND", 4 * max(c.nbytes for c in crops))
    monkeypatch.setattr(measure, "KEY_BYTES_IN_HAND", 3 * max(c.nbytes for c in crops))
    handed = []  # (the keys become digests after a few crops, within a chunk)

    def counted(batch):
        handed.append(list(batch))
        return _crop_values(batch)

    again, values = measure.distinct_lit_crops(frames, seq.packing, bbox, measure=counted)
    np.testing.assert_array_equal(again, index)
    np.testing.assert_array_equal(values, _crop_values(crops))
    assert len(handed) > 3 and sum(len(b) for b in handed) == len(crops)
    largest = max(c.nbytes for c in crops)
    assert all(sum(c.nbytes for c in b) <= measure.CROP_BYTES_IN_HAND + largest
               for b in handed)


def test_a_measure_that_fails_stops_the_crops_and_leaves_no_thread(monkeypatch):
    """A hand-over is measured on a thread while the next is cut: a measure that fails on
    its third hand-over raises that error from distinct_lit_crops, nothing is measured
    after it, and its thread is gone."""
    import threading

    seq = load_sequence("turning-bar")
    _, crops = measure.distinct_lit_crops(seq.frames, seq.packing, seq.bbox)
    monkeypatch.setattr(measure, "CROP_BYTES_IN_HAND", 4 * max(c.nbytes for c in crops))
    handed = []

    def failing(batch):
        handed.append(len(batch))
        if len(handed) == 3:
            raise RuntimeError("measure failed")
        return _crop_values(batch)

    with pytest.raises(RuntimeError, match="measure failed"):
        measure.distinct_lit_crops(seq.frames, seq.packing, seq.bbox, measure=failing)
    assert len(handed) == 3
    assert not [t for t in threading.enumerate() if t.name.startswith("measure")]


@pytest.mark.parametrize("source", ["row runs", "drawn frames", "lit words"])
@pytest.mark.parametrize("scene", ["static-disk", "turning-bar"])
def test_keys_that_become_digests_mid_run_find_the_crops_numbered_before(
        source, scene, monkeypatch, tmp_path):
    """With KEY_BYTES_IN_HAND at one byte the keys become digests after the first crop: every
    crop seen before is still found (a still scene is one crop, measured once), and the
    index and values are those of keys kept as they are."""
    seq, frames, bbox = _sequence_from(scene, source, monkeypatch, tmp_path)
    index, crops = measure.distinct_lit_crops(frames, seq.packing, bbox)
    handed = []

    def counted(batch):
        handed.extend(batch)
        return _crop_values(batch)

    monkeypatch.setattr(measure, "KEY_BYTES_IN_HAND", 1)
    again, values = measure.distinct_lit_crops(frames, seq.packing, bbox, measure=counted)
    np.testing.assert_array_equal(again, index)
    np.testing.assert_array_equal(values, _crop_values(crops))
    assert len(handed) == len(crops) and (scene != "static-disk" or len(crops) == 1)


def _row_runs(rows, a, b, lit, edges):
    """A RowRuns of len(rows) frames from per-frame lists (edges: (frame, row, col))."""
    from dmdbench.sequences.frames import RowRuns

    e = np.array(edges, np.int64).reshape(-1, 3)
    return RowRuns(len(rows), np.array(rows, np.int64), np.array(a, np.int64),
                   np.array(b, np.int64), np.array(lit, bool), e[:, 0].astype(np.int32),
                   e[:, 1], e[:, 2])


def test_crops_cut_at_once_are_those_cut_one_by_one():
    """measure._run_crops_of (every new frame's crop from one running sum) = _run_crop frame
    by frame, on the presets' runs and on hand-made runs: a run ending at the box's right
    edge before one starting at its left, runs clipped by the box, a dark frame, edge mirrors
    only, and a frame listing one row twice (cut alone: the row's last listing holds)."""
    for scene in ("exp2", "turning-bar", "fig5", "static-disk"):
        seq = load_sequence(scene)
        runs = seq.frames.row_runs(0, min(len(seq), 2 * seq.frames.chunk))
        boxes = list(measure._field_boxes(np.asarray(seq.bbox[:runs.n], np.int64)))
        _same_crops(runs, boxes)
    runs = _row_runs(rows=[[300, 301, 302], [300, 301, 302], [300, 301, 302], [300, 300, 301],
                           [300, 301, 302]],
                     a=[[400, 390, 405], [0, 0, 0], [400, 400, 400], [400, 410, 402],
                        [400, 401, 402]],
                     b=[[410, 420, 409], [0, 0, 0], [401, 401, 401], [405, 415, 404],
                        [403, 403, 403]],
                     lit=[[1, 1, 1], [0, 0, 0], [0, 0, 0], [1, 1, 1], [1, 0, 1]],
                     edges=[(2, 301, 405), (2, 302, 398), (4, 300, 399)])
    boxes = [(0, (300, 303, 395, 410)), (1, (300, 303, 395, 410)), (2, (300, 303, 398, 406)),
             (3, (300, 302, 400, 416)), (4, (300, 303, 399, 403))]
    got = _same_crops(runs, boxes)
    assert got[1] is None and got[0][1].tolist() == [1] * 15 and got[0][0, -1] == 1
    assert got[3][0].tolist() == [0] * 10 + [1] * 5 + [0]  # row 300's second listing holds


def _same_crops(runs, boxes):
    bounds = np.searchsorted(runs.edge_frame, np.arange(runs.n + 1))
    got = measure._run_crops_of(runs, boxes)
    for (k, box), crop in zip(boxes, got, strict=True):
        want = measure._run_crop(runs, k, box, bounds)
        assert (crop is None) == (want is None), (k, box)
        if want is not None:
            assert crop.dtype == want.dtype and np.array_equal(crop, want), (k, box)
    return got


@pytest.mark.parametrize("digest_after", [None, 1])
def test_keys_numbered_at_once_are_numbered_as_one_by_one(monkeypatch, digest_after):
    """_Distinct.numbers (a range's keys looked up at once, the new ones' crops cut together)
    = number key by key: the same numbers and crops in the same order, a key listed twice
    numbered once, a dark crop (None) -1, keys seen in an earlier call found, the new crops
    asked for once each and in order; also with keys turning to digests after the first."""
    if digest_after is not None:
        monkeypatch.setattr(measure, "KEY_BYTES_IN_HAND", digest_after)
    crop_of = {f"k{i}".encode(): (None if i == 4 else np.full((1, i + 1), i, np.uint8))
               for i in range(9)}
    calls = [[b"k0", b"k1", b"k0", b"k2"], [b"k3", b"k1", b"k4", b"k5", b"k5"],
             [b"k6", b"k4", b"k0", b"k7", b"k8", b"k7"]]
    one = measure._Distinct(measure=lambda crops: _crop_values(crops))
    want = [np.array([one.number((7, key), lambda key=key: crop_of[key]) for key in keys])
            for keys in calls]
    many, asked = measure._Distinct(measure=lambda crops: _crop_values(crops)), []

    def cut(parts):
        asked.append([key for _, key in parts])
        return [crop_of[key] for _, key in parts]

    got = [many.numbers([(7, key) for key in keys], cut) for keys in calls]
    for g, w in zip(got, want, strict=True):
        np.testing.assert_array_equal(g, w)
    assert asked == [[b"k0", b"k1", b"k2"], [b"k3", b"k4", b"k5"], [b"k6", b"k7", b"k8"]]
    assert got[1][2] == -1 and got[2][1] == -1
    np.testing.assert_array_equal(many.result(np.zeros(0))[1], one.result(np.zeros(0))[1])
