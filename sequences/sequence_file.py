"""Sequences in memory (:class:`Sequence`) and on disk (HDF5, docs/DESIGN.md "Files").

File layout (a contract other tools read; add, never rename):

    root attrs   format = "dmdbench.sequence", format_version = 1, frame_period_ns (int),
                 scene (the scene TOML text, when authored)
    /frames      (F, 768, 128) uint8 packed ALP_DATA_BINARY_TOPDOWN, attr packing =
                 "alp_binary_topdown"; or (F, 768, 1024) uint8 grey, packing = "uint8";
                 gzip-compressed, chunked by bands of rows of one frame (BAND_ROWS; the
                 dark bands are never written: HDF5 reads them as 0); files chunked
                 otherwise (one frame per chunk, as earlier versions wrote) read the same
    /bbox        (F, 4) int32 [row0, row1, col0, col1) of each frame's lit mirrors (optional)
    /truth/centroid_grid   (F, 2) float64 (x, y) moment coordinates of each frame (optional)
    /truth attr truth_of   "field light" (the centroid of the light inside the moment field:
                 what the renderer and import write, and what a reader measures) or
                 "whole object" (an external tool's centroid of the whole object); absent:
                 "field light". A whole object's truth is withheld (NaN) for the run where
                 the frame's light in the field is partial (partial_light_frames)

A file holding only the required parts (format attrs, frame_period_ns, /frames with packing)
loads: the missing bbox and truth are measured from its frames.

``load_sequence`` takes a preset name (sequences/presets/<name>.toml, rendered once per
process and shared read-only), a scene .toml path, or a sequence file path.
"""

from __future__ import annotations

import functools
import os
import zlib
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import h5py
import numpy as np
from dmdbench.contracts import geometry
from dmdbench.contracts.files import atomic_path, refuse_existing
from dmdbench.contracts.hdf5_inputs import (
    get_checked,
    int_array,
    open_failure,
    read_text,
)
from dmdbench.contracts.limits import (
    MAX_PERIOD_NS,
    MAX_SCENE_FRAMES,
    PACKINGS,
    STREAM_CHUNK_FRAMES,
)
from dmdbench.sequences import measure, scan_workers
from dmdbench.sequences.frame_chunks import FrameChunks, aligned_ranges, in_order
from dmdbench.sequences.frames import ChunkedFrames
from dmdbench.sequences.protocol import SequenceLike, SequenceTruth
from dmdbench.sequences.renderer import render
from dmdbench.sequences.sequence import TRUTH_OF, Sequence, frames_shape_error

FORMAT = "dmdbench.sequence"
TRUTH_OF_FIELD, TRUTH_OF_WHOLE = TRUTH_OF
FORMAT_VERSION = 1
PRESETS_DIR = Path(__file__).parent / "presets"
_BAND_GZIP_LEVEL = 1  # the fastest deflate: bands are mostly runs of 0x00 and 0xFF
BAND_ROWS = 32
"""Rows of one /frames chunk as written (one frame × BAND_ROWS × W): a reader decodes only
the bands that hold a frame's lit rows."""


class SequenceFileError(ValueError):
    """A sequence file that cannot be used: ``path``, the ``field`` (dataset or attr) and the
    ``message`` with the fix."""

    def __init__(self, path, field: str, message: str):
        self.path = str(path)
        self.field = field
        self.message = message
        super().__init__(f"{self.path}: {field}: {message}")


class UnknownPresetError(ValueError):
    """A name that is neither a preset nor an existing file."""


def write_sequence(path, seq: SequenceLike, *, force: bool = False, progress=None) -> Path:
    """Write ``seq`` to ``path`` atomically (contracts.files.atomic_path), its frames read
    once, chunk by chunk (the bbox, when ``seq`` has none, measured from the same pass).

    The second moments and the whole object's truth are written when ``seq`` holds them
    (sequences.protocol.SequenceTruth: a Sequence); other sequences have them measured.
    Refuses to replace an existing file unless ``force``. Returns the path written."""
    detail = seq if isinstance(seq, SequenceTruth) else None
    whole = (detail is not None and detail.truth_of == TRUTH_OF_WHOLE
             and detail.whole_truth is not None)
    return _write(path, seq.frames, seq.packing, seq.frame_period_ns, scene=seq.scene,
                  force=force, progress=progress,
                  stored=(seq.bbox, detail.whole_truth if whole else seq.truth_centroid_grid,
                          None if detail is None else detail.truth_second_moments),
                  truth_of=TRUTH_OF_WHOLE if whole else TRUTH_OF_FIELD)


def write_frames(path, frames, packing: str, frame_period_ns: int, *, scene: str | None = None,
                 force: bool = False, progress=None) -> Path:
    """Write ``frames`` (an array or a ChunkedFrames, (F, 768, W) uint8) as a sequence file
    whose /bbox, /truth/centroid_grid and /truth/second_moments are measured from the frames
    as written, in the same pass (sequences.measure.facts_of); ``progress(frames)`` after each
    chunk. Atomic; refuses to replace an existing file unless ``force``."""
    return _write(path, frames, packing, frame_period_ns, scene=scene, force=force,
                  progress=progress, stored=(None, None, None))


def _write(path, frames, packing: str, frame_period_ns: int, *, scene, force, progress,
           stored, truth_of: str = "field light") -> Path:
    path = Path(path)
    problem = frames_shape_error(frames, packing)
    if problem:
        raise ValueError(f"{path}: {problem}")
    refuse_existing([path], force)
    bbox, truth, second = stored
    with atomic_path(path, force) as tmp, h5py.File(tmp, "x") as f:
        f.attrs["format"] = FORMAT
        f.attrs["format_version"] = np.int64(FORMAT_VERSION)
        f.attrs["frame_period_ns"] = np.int64(frame_period_ns)
        if scene is not None:
            f.attrs["scene"] = scene
        scan = _write_frames(f, frames, packing, progress)
        f.create_dataset("bbox", data=np.asarray(scan.bbox if bbox is None else bbox,
                                                 dtype=np.int32))
        if truth is None:
            truth = measure.centroids_of_sums(scan.light, scan.sums)
            second = measure.second_moments_of_sums(scan.light, scan.sums)
        f.create_dataset("truth/centroid_grid", data=np.asarray(truth, dtype=np.float64))
        f["truth"].attrs["truth_of"] = truth_of
        if second is not None:
            f.create_dataset("truth/second_moments", data=np.asarray(second, dtype=np.float64))
    return path


def _write_frames(f: h5py.File, frames, packing: str, progress=None) -> FileScan:
    """/frames in chunks of one frame × BAND_ROWS rows, gzip, each frame's dark bands never
    written (HDF5 reads them as the fill value 0 without decoding anything): compressed here
    with zlib (the deflate filter's own format) and stored with write_direct_chunk, chunk by
    chunk of ``frames`` so a streamed sequence is never held whole. This is the layout that
    reads fastest (only the lit bands are stored, and decoded). Returns what the same pass
    measured (bbox, light, sums; nothing kept)."""
    n, rows, width = frames.shape
    ds = f.create_dataset("frames", shape=(n, rows, width), dtype=np.uint8,
                          chunks=(1, BAND_ROWS, width), compression="gzip",
                          compression_opts=_BAND_GZIP_LEVEL, fillvalue=0)
    ds.attrs["packing"] = packing
    scan = FileScan(np.zeros((n, 4), np.int32), np.zeros(n, np.int64),
                    np.zeros((n, 5), np.int64), STREAM_CHUNK_FRAMES, None)
    per_row = width // 8
    with ThreadPoolExecutor(2) as pool:  # zlib releases the GIL
        for k0 in range(0, n, STREAM_CHUNK_FRAMES):
            chunk = np.ascontiguousarray(frames[k0:k0 + STREAM_CHUNK_FRAMES], dtype=np.uint8)
            facts = measure.facts_of(measure.lit_words(chunk), packing)
            k1 = k0 + len(chunk)
            scan.bbox[k0:k1], scan.light[k0:k1], scan.sums[k0:k1] = (facts.bbox, facts.light,
                                                                     facts.sums)
            flat_row = facts.lit.position.astype(np.int64) // per_row
            lit = np.unique(flat_row // rows * (rows // BAND_ROWS) + flat_row % rows // BAND_ROWS)
            where = [(int(b) // (rows // BAND_ROWS), int(b) % (rows // BAND_ROWS)) for b in lit]
            bands_of = [chunk[i, j * BAND_ROWS:(j + 1) * BAND_ROWS] for i, j in where]
            half = (len(bands_of) + 1) // 2  # two batches: one task per thread, not per band
            packed = [data for batch in pool.map(_compressed, (bands_of[:half],
                                                               bands_of[half:]))
                      for data in batch]
            for (i, j), data in zip(where, packed, strict=True):
                ds.id.write_direct_chunk((k0 + i, j * BAND_ROWS, 0), data)
            if progress is not None:
                progress(len(chunk))
    return scan


def _compressed(bands: list) -> list[bytes]:
    """Each band deflated as HDF5's gzip filter stores it (zlib's format, _BAND_GZIP_LEVEL)."""
    return [zlib.compress(band, _BAND_GZIP_LEVEL) for band in bands]


def _open_h5(path: Path) -> h5py.File:
    """Open for reading, turning 'not HDF5' and 'truncated' into SequenceFileError."""
    if not path.exists():
        raise FileNotFoundError(f"{path}: no such sequence file")
    if not path.is_file():  # a FIFO would hang the read, a device never end
        raise SequenceFileError(path, "file", "not an HDF5 file: not a regular file (a folder, "
                                "a FIFO or a device); give a sequence file (or a scene .toml / "
                                "preset name)")
    if not h5py.is_hdf5(path):
        raise SequenceFileError(path, "file", "not an HDF5 file; give a sequence written by "
                                              "dmdbench (or a scene .toml / preset name)")
    try:
        return h5py.File(path, "r")
    except OSError as exc:
        in_use = open_failure(path, exc)  # another writer holds it: not a damaged file
        if in_use:
            raise SequenceFileError(path, "file", in_use) from None
        raise SequenceFileError(path, "file", f"cannot be read as HDF5 (truncated or damaged?): "
                                              f"{exc}; write it again") from None


def _text_attr(path: Path, node, name: str, field: str | None = None) -> str | None:
    """A text attribute, bounded and strictly UTF-8 (contracts.hdf5_inputs.read_text)."""
    return read_text(node, name, lambda where, msg: SequenceFileError(path, where, msg),
                     field=field)


def _int_attr(attrs, name):
    """An integer attribute as int, or None when absent or not an integer scalar."""
    value = attrs.get(name)
    if isinstance(value, np.ndarray) and value.shape == ():
        value = value[()]
    if isinstance(value, bool | np.bool_) or not isinstance(value, int | np.integer):
        return None
    return int(value)


def _check_header(path: Path, f: h5py.File) -> int:
    """Validate the root attrs; returns frame_period_ns."""
    fmt = _text_attr(path, f, "format")
    if fmt != FORMAT:
        raise SequenceFileError(path, "attr format", f'must be "{FORMAT}", got {fmt!r}; this is '
                                                      "not a dmdbench sequence file")
    version = _int_attr(f.attrs, "format_version")
    if version is None or version < 1:
        raise SequenceFileError(path, "attr format_version", "must be an integer >= 1, got "
                                f"{f.attrs.get('format_version')!r}")
    if version > FORMAT_VERSION:
        raise SequenceFileError(path, "attr format_version", f"file has version {version}, this "
                                f"dmdbench reads up to {FORMAT_VERSION}: upgrade dmdbench")
    period_ns = _int_attr(f.attrs, "frame_period_ns")
    if period_ns is None or not 0 < period_ns <= MAX_PERIOD_NS:
        raise SequenceFileError(path, "attr frame_period_ns", "required: the frame period as an "
                                f"integer number of ns in (0, {MAX_PERIOD_NS:,}], got "
                                f"{f.attrs.get('frame_period_ns')!r}")
    return period_ns


def _read_frames(path: Path, f: h5py.File) -> tuple[h5py.Dataset, str]:
    """Validate /frames and its packing attr (nothing is decoded: the frames are read chunk
    by chunk when used, _FileFrames)."""
    ds = get_checked(f, "frames", lambda field, msg: SequenceFileError(path, field, msg))
    if not isinstance(ds, h5py.Dataset):
        raise SequenceFileError(path, "/frames", "required dataset is missing: (F, 768, 128) "
                                "packed binary or (F, 768, 1024) uint8")
    packing = _text_attr(path, ds, "packing", "/frames attr packing")
    if packing not in PACKINGS:
        raise SequenceFileError(path, "/frames attr packing", "must be one of "
                                f"{', '.join(PACKINGS)}, got {packing!r}")
    problem = frames_shape_error(ds, packing)
    if problem:
        raise SequenceFileError(path, "/frames", f"{problem}; convert the frames to uint8 "
                                "(packed with numpy.packbits(axis=-1) for binary)")
    if ds.shape[0] > MAX_SCENE_FRAMES:  # checked before a byte is read
        raise SequenceFileError(path, "/frames", f"declares {ds.shape[0]:,} frames, more than "
                                f"the limit of {MAX_SCENE_FRAMES:,} (a run keeps a truth and a "
                                "bbox per frame); split the sequence")
    stored = _stored_frames(ds)
    if stored is not None and stored < ds.shape[0]:
        raise SequenceFileError(path, "/frames", f"declares {ds.shape[0]:,} frames but stores "
                                f"{stored:,}: the others were never written (a truncated or "
                                "unfinished file); write it again")
    return ds, packing


def _stored_frames(ds: h5py.Dataset) -> int | None:
    """How many frames a /frames laid out whole frame by frame holds (from the chunk index or
    the storage size, nothing decoded); None for the row-band layout, where a band that is
    dark is not stored by design (sequence_file writes it so)."""
    if _band_rows(ds) is not None or ds.is_virtual or ds.external:
        return None  # virtual and external data: contracts.hdf5_inputs checks their sources
    if ds.chunks is None:
        frame = ds.shape[1] * ds.shape[2] * ds.dtype.itemsize
        return ds.id.get_storage_size() // frame if frame else None
    if ds.chunks[1:] != ds.shape[1:]:
        return None  # another chunking: frames may share chunks; left to the reads
    return ds.id.get_num_chunks() * ds.chunks[0] if ds.shape[0] else 0


def _read_optional(path: Path, f: h5py.File, name: str, shape: tuple, dtype) -> np.ndarray | None:
    """An optional dataset of a known shape, converted to ``dtype``; None when absent."""
    ds = get_checked(f, name, lambda field, msg: SequenceFileError(path, field, msg))
    if ds is None:
        return None
    if not isinstance(ds, h5py.Dataset) or ds.shape != shape or ds.dtype.kind not in "iuf":
        got = f"shape {ds.shape}, dtype {ds.dtype}" if isinstance(ds, h5py.Dataset) else "a group"
        raise SequenceFileError(path, f"/{name}", f"must be a numeric {shape} dataset, got {got}; "
                                "remove it to have it recomputed from the frames")
    values = ds[()]
    if np.dtype(dtype).kind in "iu":  # range-checked before the cast: nothing wraps
        return int_array(values, f"/{name}", lambda field, msg: SequenceFileError(
            path, field, f"{msg}; remove it to have it recomputed from the frames"), dtype)
    return np.asarray(values, dtype=dtype)


def _check_bbox(path: Path, bbox: np.ndarray, lit: np.ndarray, frames=None) -> None:
    """A stored /bbox must hold every lit mirror (the bench computes only inside it);
    ``frames``: the frame numbers of the rows given (None: 0, 1, ...)."""
    limits = np.array([geometry.DMD_ROWS, geometry.DMD_ROWS, geometry.DMD_COLS, geometry.DMD_COLS])
    lit_any = lit[:, 1] > lit[:, 0]
    ok = ((bbox >= 0) & (bbox <= limits)).all(axis=1)
    ok &= (bbox[:, 0] <= bbox[:, 1]) & (bbox[:, 2] <= bbox[:, 3])
    ok &= ~lit_any | ((bbox[:, [0, 2]] <= lit[:, [0, 2]]).all(axis=1)
                      & (bbox[:, [1, 3]] >= lit[:, [1, 3]]).all(axis=1))
    if not ok.all():
        k = int(np.argmin(ok))
        number = k if frames is None else int(frames[k])
        raise SequenceFileError(path, "/bbox", f"frame {number}: {bbox[k].tolist()} does not "
                                f"hold its lit mirrors {lit[k].tolist()} ([row0, row1, col0, "
                                "col1) within 768 x 1024); remove it to have it recomputed "
                                "from the frames")


def _band_rows(ds: h5py.Dataset) -> int | None:
    """Rows of one chunk when /frames is chunked by row bands of single frames (as written
    here), else None (one frame per chunk, several frames per chunk, contiguous)."""
    chunks = ds.chunks
    if chunks is None or chunks[0] != 1 or chunks[1] >= ds.shape[1] or chunks[2] != ds.shape[2]:
        return None
    return int(chunks[1])


TRUTH_LIMITS = (0.5, geometry.GRID_N + 0.5)
"""The moment field's edges (px): the centroid of any light inside the field lies within; a
file's truth outside them is its own (an object leaving the field), read as it is."""
TRUTH_REACH_PX = 1e6
"""A file's truth must lie within ±TRUTH_REACH_PX (finite, and its squares far from overflow)."""
KEEP_LIT_BYTES = 384 << 20
"""The lit words of a file's frames kept in memory after the reading pass, at most: within it
the run draws the frames from them (the file is decoded once); beyond it they are decoded
again from the file when the bench asks for them."""


def _check_truth(path: Path, truth: np.ndarray, light: np.ndarray) -> None:
    """A stored truth must be usable: each (x, y) finite and within ±TRUTH_REACH_PX (outside
    the moment field is allowed: it is the file's truth), or NaN (both) exactly for a frame
    with no light in the field (``light``); else SequenceFileError naming the frame."""
    nan = np.isnan(truth)
    with np.errstate(invalid="ignore"):
        bad = ~nan & ~(np.abs(truth) <= TRUTH_REACH_PX)
    bad = bad.any(axis=1) | (nan.any(axis=1) & ~nan.all(axis=1))
    why = (f"must be within the moment field or near it, [{-TRUTH_REACH_PX:g}, "
           f"{TRUTH_REACH_PX:g}] px (a truth off the field [0.5, {geometry.GRID_N + 0.5}] is "
           "the file's own), or NaN (both) for a frame dark in the field")
    if not bad.any():
        lit_nan = nan.all(axis=1) & (light > 0)
        if not lit_nan.any():
            return
        bad, why = lit_nan, "is NaN, but the frame has light in the moment field"
    k = int(np.flatnonzero(bad)[0])
    raise SequenceFileError(path, "/truth/centroid_grid", f"frame {k}: {truth[k].tolist()} "
                            f"{why}; remove /truth to have it recomputed from the frames")


@dataclass
class FileScan:
    """What one pass over a file's frames measured: ``bbox`` (F, 4), ``light`` (F,) int64
    (in the moment field), ``sums`` (F, 5) int64 (sequences.measure.chunk_facts), and the lit
    words of each range of ``step`` frames (None when they outgrew KEEP_LIT_BYTES) with their
    crop keys (measure.CropKeys: the resolution check's distinct crops)."""

    bbox: np.ndarray
    light: np.ndarray
    sums: np.ndarray
    step: int
    kept: list | None
    crops: list | None = None  # each range's measure.CropKeys, when ``kept``


def scan_frames(path: Path, packing: str, count: int, progress=None) -> FileScan:
    """Decode every frame of ``path`` once (sequences.frame_chunks: on threads, and for a
    long file in worker processes too, sequences.scan_workers) and measure everything from
    it; ``progress(frames)`` after each range."""
    workers = (scan_workers.start_workers(path=path) if count >= scan_workers.PROCESS_FRAMES
               else [])  # started first: they start while the chunk index is read here
    try:
        return _scan(path, packing, count, progress, workers)
    finally:
        scan_workers.stop_workers(workers)  # (stopped already, unless the scan failed early)


def _scan(path: Path, packing: str, count: int, progress, workers: list) -> FileScan:
    chunks = scan_workers.index_from(workers) or FrameChunks(path)  # read by a prefetch
    ranges = aligned_ranges(count, STREAM_CHUNK_FRAMES, chunks.frames_per_chunk)
    step = ranges[0][1] - ranges[0][0]
    scan = FileScan(np.zeros((count, 4), np.int32), np.zeros(count, np.int64),
                    np.zeros((count, 5), np.int64), step, None)
    kept: dict[int, tuple] = {}  # range: (LitWords, CropKeys)
    held = 0

    def take(i: int, facts: measure.ChunkFacts) -> None:  # range i's facts, in any order
        nonlocal held, kept
        k0, k1 = ranges[i]
        scan.bbox[k0:k1], scan.light[k0:k1], scan.sums[k0:k1] = (facts.bbox, facts.light,
                                                                 facts.sums)
        if kept is not None:
            held += facts.lit.nbytes
            kept = kept if held <= KEEP_LIT_BYTES else None
            if kept is not None:
                kept[i] = facts.lit, facts.crops
        if progress is not None:
            progress(k1 - k0)

    try:
        if workers:
            scan_workers.scan_in_processes(chunks, packing, ranges, take, workers)
        else:
            for i, facts in enumerate(in_order(ranges, lambda a, b: measure.facts_of(
                    chunks.lit_words(a, b), packing, crops=True))):
                take(i, facts)
        if kept is not None:
            scan.kept = [kept[i][0] for i in range(len(ranges))]
            scan.crops = [kept[i][1] for i in range(len(ranges))]
    except (OSError, ValueError) as exc:
        raise SequenceFileError(path, "/frames", f"cannot be decoded (truncated or damaged?): "
                                f"{exc}; write it again") from None
    finally:
        chunks.close()
    return scan


class _FileFrames:
    """Frames [k0, k1) of a sequence file (ChunkedFrames' producer): drawn from the lit words
    the reading pass kept, or decoded from the file again when it kept none."""

    def __init__(self, path: Path, packing: str, scan: FileScan):
        self.path, self.packing, self.scan = path, packing, scan
        self.width = measure.frame_width(packing)
        self._chunks: FrameChunks | None = None

    def word_sums(self, weights) -> np.ndarray | None:
        """G of every frame against 0/1 planes from the kept lit words (None when nothing
        was kept or the weights are not 0/1: the bench then reads the frames)."""
        if self.scan.kept is None:
            return None
        return measure.word_sums(self.scan.kept, self.packing, weights)

    def __call__(self, k0: int, k1: int) -> np.ndarray:
        if self.scan.kept is not None:
            return self.scan.kept[k0 // self.scan.step].frames(self.width)
        try:
            if self._chunks is None:
                self._chunks = FrameChunks(self.path)
            return self._chunks.read(k0, k1)
        except (OSError, ValueError) as exc:
            raise SequenceFileError(self.path, "/frames", f"frames [{k0}, {k1}) cannot be read "
                                    f"(truncated or damaged?): {exc}; write it again") from None


def read_sequence(path, progress=None) -> Sequence:
    """Open and validate a sequence file, decoding its frames once (every chunk, on several
    threads: sequences.frame_chunks) to measure what it does not store (/bbox, /truth, the
    second moments) and what no file stores (each frame's light in the moment field), and to
    check what it does store against the frames. The frames are then drawn chunk by chunk
    from what that pass kept (or decoded again, for a file too large to keep)."""
    path = Path(path)
    with _open_h5(path) as f:
        try:
            period_ns = _check_header(path, f)
            ds, packing = _read_frames(path, f)
            n, width = ds.shape[0], ds.shape[2]
            bbox = _read_optional(path, f, "bbox", (n, 4), np.int32)
            truth = _read_optional(path, f, "truth/centroid_grid", (n, 2), np.float64)
            second = _read_optional(path, f, "truth/second_moments", (n, 3), np.float64)
            scene = _text_attr(path, f, "scene")
            truth_of = _truth_of(path, f) if truth is not None else TRUTH_OF_FIELD
        except OSError as exc:
            raise SequenceFileError(path, "file", f"cannot be read (truncated or damaged?): "
                                                  f"{exc}; write it again") from None
    scan = scan_frames(path, packing, n, progress)
    if bbox is None:
        bbox = scan.bbox
    else:
        _check_bbox(path, bbox, scan.bbox)
    if truth is None:
        truth = measure.centroids_of_sums(scan.light, scan.sums)
    else:
        _check_truth(path, truth, scan.light)
    if second is None:
        second = measure.second_moments_of_sums(scan.light, scan.sums)
    whole = None
    if truth_of == TRUTH_OF_WHOLE:
        whole, truth = truth, np.where(partial_light_frames(scan.bbox)[:, None], np.nan, truth)
    producer = _FileFrames(path, packing, scan)
    frames = ChunkedFrames(n, width, producer, chunk=scan.step,
                           word_sums=producer.word_sums if scan.kept is not None else None,
                           lit_words=scan.kept.__getitem__ if scan.kept is not None else None)
    if scan.crops is not None:  # the resolution check's distinct crops: keyed already
        frames.crop_keys, frames.crop_keys_bbox = scan.crops, scan.bbox
    return Sequence(frames, packing, period_ns, truth, bbox, scene, str(path), second,
                    field_light=scan.light.astype(np.float64), truth_of=truth_of,
                    whole_truth=whole)


def partial_light_frames(bbox: np.ndarray) -> np.ndarray:
    """(F,) bool: frames whose lit box (``bbox``, every lit mirror: sequences.measure) reaches
    the moment field's edge or beyond it: an object there may have light outside the field
    (or beyond the DMD's edge, which the field's rows reach), so the light inside it is not
    known to be the whole object's. An object touching the edge from inside counts too."""
    b = np.asarray(bbox, dtype=np.int64).reshape(-1, 4)
    rows, cols = geometry.FIELD
    lit = (b[:, 1] > b[:, 0]) & (b[:, 3] > b[:, 2])
    return lit & ((b[:, 0] <= rows.start) | (b[:, 1] >= rows.stop)
                  | (b[:, 2] <= cols.start) | (b[:, 3] >= cols.stop))


def _truth_of(path: Path, f: h5py.File) -> str:
    """/truth attr truth_of (TRUTH_OF; absent: the light in the field), else
    SequenceFileError naming the values it may take."""
    value = _text_attr(path, f["truth"], "truth_of", "/truth attr truth_of")
    if value is None:
        return TRUTH_OF_FIELD
    if value not in TRUTH_OF:
        raise SequenceFileError(path, "/truth attr truth_of", f"must be one of "
                                f"{', '.join(map(repr, TRUTH_OF))}, got {value!r}: "
                                f"{TRUTH_OF_FIELD!r} when /truth/centroid_grid is the centroid "
                                f"of the light inside the moment field, {TRUTH_OF_WHOLE!r} "
                                "when it is the whole object's")
    return value


def repack_sequence(source, out, *, force: bool = False, progress=None) -> Path:
    """Rewrite the sequence file ``source`` (any chunk layout, any filter HDF5 reads) as
    ``out`` in the layout that reads fastest (_write_frames: bands of BAND_ROWS rows, dark
    bands never stored), its frames, bbox, truth, second moments and scene carried over (what
    it lacks, measured). ``progress(frames)`` for the reading pass, then the writing one."""
    if Path(out).resolve() == Path(source).resolve():
        raise ValueError(f"{out}: repack writes a new file; give -o another path than the "
                         "source")
    seq = read_sequence(source, progress)
    return write_sequence(out, seq, force=force, progress=progress)


def list_presets() -> list[str]:
    """Names of the presets in sequences/presets/ (each a <name>.toml scene)."""
    return sorted(p.stem for p in PRESETS_DIR.glob("*.toml"))


@functools.cache
def _render_preset(name: str) -> Sequence:
    """A preset rendered once per process; its arrays are read-only since callers share it
    (its frames are made chunk by chunk, read-only, as they are read)."""
    seq = render(PRESETS_DIR / f"{name}.toml")
    for array in (seq.truth_centroid_grid, seq.bbox, seq.truth_second_moments, seq.field_light):
        if array is not None:
            array.flags.writeable = False
    seq.source = name
    return seq


def load_sequence(name_or_path) -> Sequence:
    """A preset name, a scene .toml path (rendered) or a sequence file path (read)."""
    text = str(name_or_path)
    if not isinstance(name_or_path, os.PathLike) and text in list_presets():
        return _render_preset(text)
    path = Path(name_or_path)
    if path.suffix.lower() == ".toml":
        return render(path)
    if path.exists():
        return read_sequence(path)
    if path.suffix or len(path.parts) > 1:
        raise FileNotFoundError(f"{path}: no such sequence file")
    raise UnknownPresetError(f"unknown preset {text!r}; presets: {', '.join(list_presets())}; "
                             "or give a scene .toml or a sequence .h5 file")
