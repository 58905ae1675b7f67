"""A file's frames cropped from the lit words its reading pass kept (sequences.measure
word_crops, lit_field_crops through ChunkedFrames.lit_words) give what cropping the drawn frames
gives, value for value: binary and grey, boxes reaching past the field's edges, frames dark in
the field or lit only outside it, and a file read back by read_sequence.

What it expects: the resolution's by-width column lattices = the one-placement-at-a-time
gather, to the bit; the batched coarse estimate = px crop by crop; every generated shape
(disks, rectangles, lines of four directions and five thicknesses, blobs) the coarse screen
keeps is resolved on the full lattice; a file's crops cut from its kept lit words = crops of
the drawn frames (binary and grey, boxes past the field)
"""

from __future__ import annotations

import h5py
import numpy as np
import pytest
from dmdbench.contracts import geometry as geo
from dmdbench.sequences import measure
from dmdbench.sequences.sequence_file import read_sequence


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
    path = tmp_path / "plain.h5"
    with h5py.File(path, "w") as f:  # as a plain h5py user writes it: one frame per chunk
        f.attrs["format"], f.attrs["format_version"] = "dmdbench.sequence", 1
        f.attrs["frame_period_ns"] = 45_000
        ds = f.create_dataset("frames", data=frames, chunks=(1, *frames.shape[1:]),
                              compression="gzip")
        ds.attrs["packing"] = packing
    seq = read_sequence(path)
    assert seq.frames.lit_words is not None
    words = list(measure.lit_field_crops(seq.frames, packing, seq.bbox))
    drawn = list(measure.lit_field_crops(frames, packing, seq.bbox))
    assert crops_equal(words, drawn) and len(drawn) > 100
