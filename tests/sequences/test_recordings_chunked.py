"""issue 26: `dmdbench import` converts a chunk of frames at once (sequences.recordings); the
frames it writes are those of placing each frame at full DMD size and binarizing it there,
frame by frame (the reference here), bit for bit."""

from __future__ import annotations

import h5py
import numpy as np
import pytest
import tifffile
from dmdbench.contracts import geometry
from dmdbench.contracts.patterns.moments import floyd_steinberg
from dmdbench.sequences.recordings import (
    Placement,
    _floyd_steinberg_frames,
    import_sequence,
    otsu_threshold,
)

PLACEMENTS = {
    "fit field": Placement(),
    "fit dmd": Placement("dmd"),
    "scale 2.5, offset, cut by the edge": Placement(scale=2.5, offset_px=(-150.3, 20.7)),
    "scale 0.7 (pixels skipped), inverted": Placement(scale=0.7, invert=True),
}


def _stack(n=5, shape=(40, 50), seed=3):
    rng = np.random.default_rng(seed)
    frames = rng.integers(0, 256, (n, *shape), dtype=np.uint8)
    frames[1] = 9  # one level: Otsu lights nothing
    frames[2] = 0
    frames[3] = np.where(rng.random(shape) < 0.3, 200, 40)  # two levels
    return frames


def _placed(frame: np.ndarray, placement: Placement) -> np.ndarray:
    """One source frame on DMD 1 at full size (768, 1024): each mirror the source pixel under
    its centre, 0 where none."""
    rows, cols = placement.index_maps(frame.shape)
    levels = 255 - frame if placement.invert else frame
    inside = (rows[:, None] >= 0) & (cols[None, :] >= 0)
    return np.where(inside, levels[np.maximum(rows, 0)][:, np.maximum(cols, 0)], 0).astype(
        np.uint8)


def _reference(frames: np.ndarray, placement: Placement, binarize: str) -> np.ndarray:
    """The frames as the per-frame path makes them (placed at full size, then binarized)."""
    out = []
    for frame in frames:
        placed = _placed(frame, placement)
        if binarize == "grey":
            out.append(placed)
            continue
        if binarize == "dither":
            bits = floyd_steinberg(placed / 255.0)
        else:
            if binarize == "otsu":
                rows, cols = placement.index_maps(frame.shape)
                shown = placed[np.ix_(rows >= 0, cols >= 0)]  # the image's mirrors
                level = otsu_threshold(shown)
            else:
                level = int(binarize.partition(":")[2])
            bits = placed >= max(level, 1)
        out.append(np.packbits(bits.astype(bool), axis=-1))
    return np.stack(out)


def _imported(tmp_path, frames, placement, binarize) -> np.ndarray:
    source = tmp_path / "stack.tif"
    tifffile.imwrite(source, frames, photometric="minisblack")
    out = import_sequence(source, tmp_path / "seq.h5", frame_period_ns=45_000,
                          binarize=None if binarize == "grey" else binarize,
                          grey=binarize == "grey", placement=placement, force=True)
    with h5py.File(out) as f:
        return f["frames"][()]


@pytest.mark.parametrize("name", sorted(PLACEMENTS))
@pytest.mark.parametrize("binarize", ["threshold:100", "threshold:0", "otsu", "grey"])
def test_a_chunk_converts_as_each_frame_at_full_size(tmp_path, name, binarize):
    frames = _stack()
    got = _imported(tmp_path, frames, PLACEMENTS[name], binarize)
    np.testing.assert_array_equal(got, _reference(frames, PLACEMENTS[name], binarize))


@pytest.mark.parametrize("name", ["fit field", "scale 2.5, offset, cut by the edge"])
def test_dithered_frames_are_floyd_steinbergs_of_the_placed_frames(tmp_path, name):
    frames = _stack(n=4)  # the reference takes ~0.4 s a frame
    got = _imported(tmp_path, frames, PLACEMENTS[name], "dither")
    np.testing.assert_array_equal(got, _reference(frames, PLACEMENTS[name], "dither"))


@pytest.mark.parametrize("shape", [(1, 1), (1, 6), (6, 1), (2, 2), (3, 9), (9, 3), (31, 47)])
def test_the_wavefront_dither_equals_the_row_loop(shape):
    rng = np.random.default_rng(sum(shape))
    frames = rng.integers(0, 256, (4, *shape), dtype=np.uint8)
    frames[1] = 128  # 0.50196...: every pixel on the threshold's edge at first
    frames[2, ..., 0] = 255
    want = np.stack([floyd_steinberg(f / 255.0) for f in frames])
    np.testing.assert_array_equal(_floyd_steinberg_frames(frames), want)
    np.testing.assert_array_equal(_floyd_steinberg_frames(frames[:0]), want[:0])


def test_a_long_import_holds_one_chunk_not_the_recording(tmp_path):
    """The frames in flight are bounded by the chunk: the conversion sees at most
    STREAM_CHUNK_FRAMES frames a call, whatever the recording's length."""
    from dmdbench.contracts.limits import STREAM_CHUNK_FRAMES
    from dmdbench.sequences import recordings

    seen = []
    frames_of = recordings._Converted._frames
    source = tmp_path / "long.tif"
    tifffile.imwrite(source, np.full((3 * STREAM_CHUNK_FRAMES + 5, 16, 16), 200, np.uint8))
    try:
        recordings._Converted._frames = lambda self, levels: (seen.append(len(levels)),
                                                              frames_of(self, levels))[1]
        out = import_sequence(source, tmp_path / "long.h5", frame_period_ns=45_000,
                              binarize="threshold:128")
    finally:
        recordings._Converted._frames = frames_of
    assert sum(seen) == 3 * STREAM_CHUNK_FRAMES + 5 and max(seen) == STREAM_CHUNK_FRAMES
    with h5py.File(out) as f:
        assert f["frames"].shape == (3 * STREAM_CHUNK_FRAMES + 5, geometry.DMD_ROWS,
                                     geometry.ROW_BYTES)


def test_the_cli_line_counts_the_lit_frames_without_decoding_them_again(tmp_path, capsys,
                                                                        monkeypatch):
    from dmdbench.sequences import sequence_file

    from dmdbench.cli import main as cli

    frames = np.zeros((7, 16, 16), np.uint8)
    frames[[0, 3, 4], 5:9, 5:9] = 200  # three frames lit, four dark
    source = tmp_path / "few.tif"
    tifffile.imwrite(source, frames, photometric="minisblack")
    monkeypatch.setattr(sequence_file, "scan_frames", lambda *a, **k: pytest.fail("decoded"))
    assert cli(["import", str(source), "-o", str(tmp_path / "few.h5"),
                "--binarize", "threshold:100"]) == 0
    line = capsys.readouterr().out
    assert "7 alp_binary_topdown frames at 45000 ns" in line
    assert "; 3 lit in the moment field" in line
