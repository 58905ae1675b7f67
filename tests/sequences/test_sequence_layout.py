"""issue 26: a sequence file is read alike whatever its chunk layout and filters, in one pass
(sequences.frame_chunks), and a file whose truth leaves the moment field runs."""

from __future__ import annotations

import h5py
import numpy as np
import pytest
from dmdbench.controller.settings import RunSettings
from dmdbench.sequences import frame_chunks
from dmdbench.sequences.frame_chunks import ChunkDecodeError, FrameChunks
from dmdbench.sequences.renderer import render
from dmdbench.sequences.scene import parse_scene
from dmdbench.sequences.sequence_file import (
    SequenceFileError,
    read_sequence,
    repack_sequence,
)

SCENE = """
[sequence]
frames = 300
frame_period_us = 45
encoding = "{encoding}"

[[objects]]
shape = "disk"
radius_px = 7

[objects.trajectory]
kind = "circle"
center_px = [128.5, 128.5]
radius_px = 40
period_us = 9000
"""

LAYOUTS = {
    "one frame per chunk, gzip": dict(chunks=(1, 768, None), compression="gzip"),
    "several frames per chunk, gzip + shuffle + fletcher32": dict(
        chunks=(7, 768, None), compression="gzip", shuffle=True, fletcher32=True),
    "row bands of several frames": dict(chunks=(4, 100, None), compression="gzip"),
    "part-width chunks": dict(chunks=(2, 64, 40), compression="gzip"),
    "uncompressed chunks": dict(chunks=(1, 768, None)),
    "contiguous": dict(),
    "lzf (read through h5py)": dict(chunks=(3, 768, None), compression="lzf"),
}


@pytest.fixture(scope="module", params=["binary", "uint8"])
def rendered(request):
    return render(parse_scene(SCENE.format(encoding=request.param), "circle.toml"))


def _plain(path, seq, layout, *, truth=None):
    """``seq``'s frames as another tool writes them with h5py, /truth optional."""
    opts = dict(layout)
    if "chunks" in opts:
        c = opts["chunks"]
        opts["chunks"] = (c[0], c[1], c[2] or seq.frames.shape[2])
    with h5py.File(path, "w") as f:
        f.attrs["format"] = "dmdbench.sequence"
        f.attrs["format_version"] = 1
        f.attrs["frame_period_ns"] = seq.frame_period_ns
        ds = f.create_dataset("frames", data=np.asarray(seq.frames), **opts)
        ds.attrs["packing"] = seq.packing
        if truth is not None:
            f["truth/centroid_grid"] = truth
    return path


@pytest.mark.parametrize("layout", sorted(LAYOUTS))
def test_every_layout_reads_as_the_rendered_scene(rendered, tmp_path, layout):
    seq = read_sequence(_plain(tmp_path / "plain.h5", rendered, LAYOUTS[layout]))
    np.testing.assert_array_equal(np.asarray(seq.frames), np.asarray(rendered.frames))
    np.testing.assert_array_equal(seq.bbox, rendered.bbox)
    np.testing.assert_array_equal(seq.truth_centroid_grid, rendered.truth_centroid_grid)
    np.testing.assert_array_equal(seq.truth_second_moments, rendered.truth_second_moments)
    np.testing.assert_array_equal(seq.field_light, rendered.field_light)


def test_a_plain_file_runs_bit_for_bit_as_its_scene(rendered, tmp_path):
    from dmdbench.workflows.run import run_with_controller

    plain = read_sequence(_plain(tmp_path / "p.h5", rendered, LAYOUTS["one frame per chunk, "
                                                                       "gzip"]))
    a = run_with_controller(rendered, 45, settings=RunSettings(median=5))
    b = run_with_controller(plain, 45, settings=RunSettings(median=5))
    np.testing.assert_array_equal(a.intensities, b.intensities)
    np.testing.assert_array_equal(a.centroid, b.centroid)


def test_repack_writes_the_band_layout_with_the_same_content(rendered, tmp_path):
    source = _plain(tmp_path / "p.h5", rendered, LAYOUTS["several frames per chunk, gzip + "
                                                         "shuffle + fletcher32"])
    out = repack_sequence(source, tmp_path / "r.h5")
    with h5py.File(out) as f:
        assert f["frames"].chunks == (1, 32, rendered.frames.shape[2])
        assert f["frames"].id.get_num_chunks() < len(rendered) * 768 // 32  # dark bands unstored
    np.testing.assert_array_equal(np.asarray(read_sequence(out).frames),
                                  np.asarray(rendered.frames))
    with pytest.raises(ValueError, match="another path"):
        repack_sequence(out, out, force=True)


def test_a_damaged_chunk_is_named_not_misread(rendered, tmp_path):
    path = _plain(tmp_path / "d.h5", rendered, LAYOUTS["several frames per chunk, gzip + "
                                                       "shuffle + fletcher32"])
    with h5py.File(path) as f:
        info = f["frames"].id.get_chunk_info(3)
    with open(path, "r+b") as fh:  # flip one byte inside a stored chunk
        fh.seek(info.byte_offset + info.size // 2)
        byte = fh.read(1)
        fh.seek(info.byte_offset + info.size // 2)
        fh.write(bytes([byte[0] ^ 0x55]))
    with pytest.raises(SequenceFileError, match="/frames: cannot be decoded"):
        read_sequence(path)


def test_a_non_zero_fill_value_reads_as_light(tmp_path):
    with h5py.File(tmp_path / "f.h5", "w") as f:
        ds = f.create_dataset("frames", shape=(4, 768, 128), dtype=np.uint8,
                              chunks=(1, 768, 128), fillvalue=1, compression="gzip")
        ds[0] = 0
    np.testing.assert_array_equal(FrameChunks(tmp_path / "f.h5").read(0, 4)[:, 5, 3],
                                  [0, 1, 1, 1])


def test_an_object_leaving_the_field_runs_with_its_own_truth(tmp_path, capsys):
    """A disk moving off the field's right edge, the file's truth over the whole object."""
    from dmdbench.cli import main as cli

    frames = 600
    text = f"""
[sequence]
frames = {frames}
frame_period_us = 45

[[objects]]
shape = "disk"
radius_px = 6

[objects.trajectory]
kind = "linear"
start_px = [230, 128.5]
velocity_px_per_ms = [1.5, 0]
"""
    seq = render(parse_scene(text, "leaving.toml"))
    t_ms = (np.arange(frames) + 0.5) * 0.045
    whole = np.stack([230 + 1.5 * t_ms, np.full(frames, 128.5)], axis=1)  # the object's own
    path = _plain(tmp_path / "leaving.h5", seq, LAYOUTS["one frame per chunk, gzip"],
                  truth=whole)
    read = read_sequence(path)  # no refusal: its truth is its own
    np.testing.assert_array_equal(read.truth_centroid_grid, whole)
    out = tmp_path / "run.h5"
    assert cli(["run", "--sequence", str(path), "--pattern-time-us", "45", "-o", str(out)]) == 0
    line = capsys.readouterr().out
    with h5py.File(out) as f:
        outside = ~f["truth_valid"][()]
        truth = f["truth"][()]
    assert outside.any() and not outside.all()
    assert np.all(truth[outside, 0] > 256.5)  # kept as the file's truth, flagged
    assert f"{int(outside.sum())} with truth outside the field" in line
    assert "RMSE r = none" not in line


def test_a_lit_span_inside_a_larger_buffer_is_the_span_of_its_copy():
    """frame_chunks._lit_span(data, start, end), as an unfiltered chunk's place in the bytes
    read for a range, ignores the light around it: the same span as the copied chunk's, which
    holds every non-zero byte and only zeros outside it (dark, one byte, bands' edges)."""
    from dmdbench.sequences.frame_chunks import DARK_BANDS, _lit_span

    rng = np.random.default_rng(3)
    n = 768 * 128
    cases = [[], [0], [n - 1], [DARK_BANDS[0] - 1, DARK_BANDS[0]], [DARK_BANDS[1] * 7 + 3],
             list(rng.integers(0, n, 5))]
    for lit in cases:
        chunk = np.zeros(n, np.uint8)
        chunk[lit] = rng.integers(1, 256, len(lit))
        around = rng.integers(1, 256, 3 * n).astype(np.uint8)  # light outside the chunk
        around[n:2 * n] = chunk
        a, b = _lit_span(around.tobytes(), n, 2 * n)
        assert (a, b) == _lit_span(chunk.tobytes())
        assert a % 8 == 0 and b % 8 == 0 and not chunk[:a].any() and not chunk[b:].any()
        assert (a == b) == (len(lit) == 0)
        if lit:
            assert a <= min(lit) and max(lit) < b


@pytest.mark.parametrize("frames_per_chunk", [1, 3])
def test_a_chunk_stored_as_the_one_before_is_decoded_once(tmp_path, monkeypatch,
                                                          frames_per_chunk):
    """Still frames (an object at rest: chunks stored byte for byte alike) are inflated once
    a run of them; their words, facts and frames are those of a plain read."""
    frames = np.zeros((24, 768, 128), np.uint8)
    for k in range(24):  # still for runs of 1, 2, 3, 6 frames, then moved by one row
        row = 300 + int(np.searchsorted([1, 3, 6, 12, 24], k, side="right"))
        frames[k, row:row + 9, 40:44] = 0x3C
    path = _still(tmp_path, frames, frames_per_chunk)
    chunks = FrameChunks(path)
    calls = []
    inflate = frame_chunks._inflated_whole
    monkeypatch.setattr(frame_chunks, "_inflated_whole", lambda raw, want: calls.append(want)
                        or inflate(raw, want))
    np.testing.assert_array_equal(chunks.read(0, 24), frames)
    distinct = 1 + sum(not np.array_equal(frames[k:k + frames_per_chunk],
                                          frames[k - frames_per_chunk:k])
                       for k in range(frames_per_chunk, 24, frames_per_chunk))
    assert len(calls) == distinct < 24 // frames_per_chunk
    calls.clear()
    lit = chunks.lit_words(0, 24)  # (one frame a chunk: lit_words' own loop, _frame_pieces)
    assert chunks._one_call_frames == (frames_per_chunk == 1)
    assert len(calls) == distinct
    np.testing.assert_array_equal(lit.frames(128), frames)
    from dmdbench.sequences import measure

    want, got = measure.chunk_facts(frames, "alp_binary_topdown"), measure.facts_of(
        lit, "alp_binary_topdown")
    for name in ("bbox", "light", "sums"):
        np.testing.assert_array_equal(getattr(got, name), getattr(want, name))
    chunks.close()


def test_the_same_stored_bytes_under_another_filter_mask_are_decoded_again(tmp_path):
    """A chunk is taken for the one before only with the same filter mask too: the same
    bytes with the deflate filter skipped are not a frame (they are too short), and say so."""
    frames = np.zeros((4, 768, 128), np.uint8)
    frames[:, 300:310, 40:44] = 0x3C
    chunks = FrameChunks(_still(tmp_path, frames, 1))
    chunks._addresses[3], chunks._sizes[3] = chunks._addresses[2], chunks._sizes[2]
    np.testing.assert_array_equal(chunks.read(0, 4), frames)  # chunk 3 read as chunk 2
    chunks._masks[3] = 1  # the deflate filter skipped: the stored bytes taken as the frame
    with pytest.raises(ChunkDecodeError, match="decoded to 133 bytes|decoded to .* bytes"):
        chunks.read(0, 4)
    chunks.close()


def _still(tmp_path, frames, frames_per_chunk):
    path = tmp_path / "still.h5"
    with h5py.File(path, "w") as f:
        f.attrs["format"], f.attrs["format_version"] = "dmdbench.sequence", 1
        f.attrs["frame_period_ns"] = 45_000
        ds = f.create_dataset("frames", data=frames, chunks=(frames_per_chunk, 768, 128),
                              compression="gzip")
        ds.attrs["packing"] = "alp_binary_topdown"
    return path


@pytest.mark.parametrize("threads", [1, 2, 8])
def test_g_from_the_kept_words_is_the_frames_inner_products(rendered, tmp_path, monkeypatch,
                                                           threads):
    """G summed from the reading pass's kept lit words (sequences.measure.word_sums, its
    ranges shared among THREADS threads) = Σ frame · plane over the drawn frames, for 0/1
    planes; None for other weights."""
    from dmdbench.contracts import geometry as geo
    from dmdbench.sequences import measure

    monkeypatch.setattr(measure, "THREADS", threads)
    seq = read_sequence(_plain(tmp_path / "p.h5", rendered, LAYOUTS["one frame per chunk, "
                                                                    "gzip"]))
    rng = np.random.default_rng(3)
    planes = np.stack([np.ones((768, 1024), bool), rng.random((768, 1024)) < 0.5,
                       np.zeros((768, 1024), bool)])
    frames = np.asarray(rendered.frames)
    light = (geo.unpack_binary(frames) if rendered.packing == "alp_binary_topdown"
             else frames).astype(np.int64)
    want = np.einsum("kij,pij->kp", light, planes.astype(np.int64))
    got = seq.frames.word_sums(planes)
    assert got.dtype == np.int64 and np.all(want[:, 0] > 0)
    np.testing.assert_array_equal(got, want)
    assert seq.frames.word_sums(planes * 0.5) is None


@pytest.mark.parametrize("layout", ["one frame per chunk, gzip",
                                    "several frames per chunk, gzip + shuffle + fletcher32",
                                    "row bands of several frames"])
def test_lit_words_of_any_frames_are_those_of_the_frames_read(rendered, tmp_path, layout):
    """FrameChunks.lit_words(k0, k1) for ranges that start and end inside a chunk of several
    frames (its words placed by the linear rule for chunks of whole frames, by frame and row
    otherwise) = the lit words of the frames read [k0, k1), the file's last partial chunk
    included."""
    from dmdbench.sequences import measure

    chunks = FrameChunks(_plain(tmp_path / "p.h5", rendered, LAYOUTS[layout]))
    frames = np.asarray(rendered.frames)
    for k0, k1 in [(0, 300), (3, 10), (6, 8), (150, 151), (293, 300), (296, 299)]:
        got, want = chunks.lit_words(k0, k1), measure.lit_words(frames[k0:k1])
        assert got.n == want.n == k1 - k0 and len(want.word)
        np.testing.assert_array_equal(got.position, want.position)
        np.testing.assert_array_equal(got.word, want.word)


def _frames_of_edges() -> np.ndarray:
    """Binary frames (as packed bytes) for the one-loop path's cases: dark frames, light in a
    frame's first and last byte, runs of still frames, a frame lit all over."""
    frames = np.zeros((40, 768, 128), np.uint8)
    frames[1, 0, 0] = 0x80  # the first mirror
    frames[2, 767, 127] = 0x01  # the last
    frames[3] = frames[4] = frames[5] = 0  # dark between light
    for k in range(6, 30):  # a bar moving a row every third frame: still runs of three
        frames[k, 200 + k // 3:230 + k // 3, 50:53] = 0xF0
    frames[30, 0, 0] = frames[30, 767, 127] = 0xFF  # first and last byte at once
    frames[31] = 0xA5
    frames[32] = frames[31]  # all over, twice
    return frames


def _one_frame_chunks(path, frames, order=None):
    """``frames`` with h5py, one gzip chunk a frame, written in ``order`` (None: 0, 1, ...)."""
    with h5py.File(path, "w") as f:
        f.attrs["format"], f.attrs["format_version"] = "dmdbench.sequence", 1
        f.attrs["frame_period_ns"] = 45_000
        ds = f.create_dataset("frames", shape=frames.shape, dtype=np.uint8,
                              chunks=(1, 768, 128), compression="gzip")
        for k in (range(len(frames)) if order is None else order):
            ds[k] = frames[k]
        ds.attrs["packing"] = "alp_binary_topdown"
    return path


def test_lit_words_of_one_frame_chunks_in_one_loop_equal_the_general_loop(tmp_path):
    """One-frame deflate chunks stored in frame order take lit_words' one loop
    (_frame_pieces): its words equal the general loop's and the frames' own, for every range
    over dark frames, light at a frame's first and last byte, still runs and full frames."""
    from dmdbench.sequences import measure

    frames = _frames_of_edges()
    chunks = FrameChunks(_one_frame_chunks(tmp_path / "e.h5", frames))
    assert chunks._one_call_frames
    general = FrameChunks(tmp_path / "e.h5")
    general._one_call_frames = False
    for k0, k1 in [(0, 40), (0, 1), (1, 3), (2, 6), (3, 6), (5, 17), (29, 33), (31, 33),
                   (33, 40), (39, 40)]:
        got, loop = chunks.lit_words(k0, k1), general.lit_words(k0, k1)
        want = measure.lit_words(frames[k0:k1])
        for other in (loop, want):
            assert got.n == other.n == k1 - k0
            assert got.position.dtype == other.position.dtype
            np.testing.assert_array_equal(got.position, other.position)
            np.testing.assert_array_equal(got.word, other.word)
    chunks.close()
    general.close()


def test_other_layouts_take_the_general_loop(tmp_path):
    """The one loop is only for one-frame chunks, deflate alone, in frame order: chunks
    written in another order, of several frames, with shuffle or fletcher32, or unfiltered
    take the general loop, and read the same words."""
    from dmdbench.sequences import measure

    frames = _frames_of_edges()
    cases = {"backwards": None, "several frames": dict(chunks=(3, 768, 128),
                                                      compression="gzip"),
             "fletcher32": dict(chunks=(1, 768, 128), compression="gzip", fletcher32=True),
             "shuffle": dict(chunks=(1, 768, 128), compression="gzip", shuffle=True),
             "unfiltered": dict(chunks=(1, 768, 128))}
    for name, opts in cases.items():
        path = tmp_path / f"{name}.h5"
        if opts is None:
            _one_frame_chunks(path, frames, order=range(len(frames) - 1, -1, -1))
        else:
            with h5py.File(path, "w") as f:
                f.create_dataset("frames", data=frames, **opts)
        chunks = FrameChunks(path)
        assert not chunks._one_call_frames, name
        got, want = chunks.lit_words(0, 40), measure.lit_words(frames)
        np.testing.assert_array_equal(got.position, want.position)
        np.testing.assert_array_equal(got.word, want.word)
        chunks.close()


def test_a_damaged_one_frame_chunk_is_named_in_the_one_loop(tmp_path):
    """A one-frame chunk whose stream is damaged, or whose file is cut short, is reported by
    the one loop as by the general one (ChunkDecodeError; read_sequence: SequenceFileError)."""
    frames = _frames_of_edges()
    path = _one_frame_chunks(tmp_path / "d.h5", frames)
    with h5py.File(path) as f:
        info = f["frames"].id.get_chunk_info(31)
    with open(path, "r+b") as fh:  # a stored chunk's bytes replaced by others
        fh.seek(info.byte_offset)
        fh.write(bytes(range(7, 7 + min(info.size, 200))))
    chunks = FrameChunks(path)
    assert chunks._one_call_frames
    with pytest.raises(ChunkDecodeError, match="does not inflate|decoded to"):
        chunks.lit_words(28, 36)
    chunks.lit_words(0, 28)  # the chunks before it read
    chunks.close()
    short = tmp_path / "short.h5"
    short.write_bytes(path.read_bytes()[:info.byte_offset + 5])
    chunks = FrameChunks(path)
    chunks.path = short  # the index of the whole file, the file cut inside chunk 31
    with pytest.raises(ChunkDecodeError, match="cut short"):
        chunks.lit_words(30, 32)
    chunks.close()


def test_a_skipped_filter_or_a_long_stream_takes_the_general_loop(tmp_path):
    """A chunk stored with its deflate filter skipped (filter mask 1), or a stream too long
    to inflate in one call (here random light: ~98 KiB stored), sends the file to the general
    loop, which reads them as they are; a long stream that inflates past its chunk is named
    there, its output never let grow beyond the chunk."""
    import zlib

    from dmdbench.sequences import measure

    frames = _frames_of_edges()
    skipped = _one_frame_chunks(tmp_path / "skipped.h5", frames)
    with h5py.File(skipped, "r+") as f:  # chunk 7 stored raw, its deflate skipped
        f["frames"].id.write_direct_chunk((7, 0, 0), frames[7].tobytes(), filter_mask=1)
    noisy = frames.copy()
    noisy[20] = np.random.default_rng(5).integers(0, 256, (768, 128), dtype=np.uint8)
    for path in (skipped, _one_frame_chunks(tmp_path / "noisy.h5", noisy)):
        chunks = FrameChunks(path)
        assert not chunks._one_call_frames and chunks._deflate_only
        want = measure.lit_words(np.asarray(h5py.File(path)["frames"]))
        got = chunks.lit_words(0, 40)
        np.testing.assert_array_equal(got.position, want.position)
        np.testing.assert_array_equal(got.word, want.word)
        chunks.close()
    small = tmp_path / "small.h5"  # chunks short enough stored raw: the mask alone tells
    with h5py.File(small, "w") as f:  # (in frame order, the last stored raw)
        ds = f.create_dataset("frames", shape=(6, 4, 8), dtype=np.uint8, chunks=(1, 4, 8),
                              compression="gzip")
        for k in range(5):
            ds.id.write_direct_chunk((k, 0, 0), zlib.compress(bytes([k + 1]) * 32))
        ds.id.write_direct_chunk((5, 0, 0), bytes(range(32)), filter_mask=1)
    chunks = FrameChunks(small)
    assert list(chunks.index.mask) == [0] * 5 + [1]
    assert np.all(np.diff(chunks.index.address) >= chunks.index.size[:-1])
    assert chunks._deflate_only and not chunks._one_call_frames
    np.testing.assert_array_equal(chunks.read(4, 6).reshape(2, -1), [[5] * 32, range(32)])
    chunks.close()
    long = _one_frame_chunks(tmp_path / "long.h5", noisy)
    with h5py.File(long, "r+") as f:  # a stream of twice the chunk, past the one-call size
        more = np.random.default_rng(6).integers(0, 256, 2 * 768 * 128, dtype=np.uint8)
        f["frames"].id.write_direct_chunk((20, 0, 0), zlib.compress(more.tobytes()))
    chunks = FrameChunks(long)
    with pytest.raises(ChunkDecodeError, match="does not end within"):
        chunks.lit_words(16, 24)
    chunks.close()


@pytest.mark.parametrize("packing", ["alp_binary_topdown", "uint8"])
def test_the_facts_of_lit_words_are_those_of_the_frames_crops(packing):
    """measure.facts_of (every frame's box, light and integer sums from its lit words: a
    word's frame, row and place by shift and mask, the weighted popcounts in int32) = the
    crop-by-crop references lit_bbox, field_light, truth_centroids and truth_second_moments,
    to the bit: random light, a word lit in all its mirrors at the field's right and left
    edges and at the DMD's last column, a frame lit all over, a dark one."""
    from dmdbench.sequences import measure

    rng = np.random.default_rng(11)
    width = 128 if packing == "alp_binary_topdown" else 1024
    top = 256
    frames = np.zeros((9, 768, width), np.uint8)
    frames[0, 100:180, width // 4:width // 4 + 10] = rng.integers(0, top, (80, 10))
    frames[1, 5:700, :] = rng.integers(0, top, (695, width)) * (rng.random((695, width)) < 0.1)
    frames[2, 300:310, width - 8:] = 255  # the DMD's last words, all mirrors lit
    frames[3, :, :] = 255  # all over
    frames[4, 383, width // 8 + 1] = 255  # one full word / byte inside the field
    frames[5, 0, 0] = frames[5, 767, width - 1] = 255  # the DMD's corners only
    frames[7, 128:640, width // 8:width * 7 // 8] = 255 if width == 128 else 200
    facts = measure.facts_of(measure.lit_words(frames), packing)
    bbox = measure.lit_bbox(frames, packing)
    np.testing.assert_array_equal(facts.bbox, bbox)
    np.testing.assert_array_equal(facts.light, measure.field_light(frames, packing, bbox))
    np.testing.assert_array_equal(measure.centroids_of_sums(facts.light, facts.sums),
                                  measure.truth_centroids(frames, packing, bbox))
    np.testing.assert_array_equal(measure.second_moments_of_sums(facts.light, facts.sums),
                                  measure.truth_second_moments(frames, packing, bbox))
    assert facts.light[6] == 0 and np.all(facts.light[[0, 1, 3, 7]] > 0)


def test_one_frame_chunks_apart_in_the_file_are_not_read_with_the_gap(tmp_path, monkeypatch):
    """One-frame chunks in frame order but with 2 MiB of another dataset between frames 19
    and 20: the range over the gap is read chunk by chunk (the general loop), never with one
    read of the gap; every range reads the frames' own words."""
    from dmdbench.sequences import measure

    frames = _frames_of_edges()
    path = tmp_path / "gap.h5"
    with h5py.File(path, "w") as f:
        ds = f.create_dataset("frames", shape=frames.shape, dtype=np.uint8,
                              chunks=(1, 768, 128), compression="gzip")
        for k in range(20):
            ds[k] = frames[k]
        f.flush()  # (the chunk cache written out: their places taken before the other's)
        f["other"] = np.random.default_rng(2).integers(0, 256, 2 << 20, dtype=np.uint8)
        f.flush()
        for k in range(20, 40):
            ds[k] = frames[k]
    chunks = FrameChunks(path)
    assert chunks._one_call_frames and chunks.index.address[20] - chunks.index.address[19] > 2e6
    spans, stored = [], frame_chunks._stored
    monkeypatch.setattr(frame_chunks, "_stored",
                        lambda fd, lo, hi: spans.append(hi - lo) or stored(fd, lo, hi))
    for k0, k1 in [(0, 40), (0, 20), (20, 40), (18, 22)]:
        got, want = chunks.lit_words(k0, k1), measure.lit_words(frames[k0:k1])
        np.testing.assert_array_equal(got.position, want.position)
        np.testing.assert_array_equal(got.word, want.word)
    assert spans and max(spans) < 1 << 20  # (0, 20) and (20, 40) in one read each
    chunks.close()
