"""Ground truth measured from frames as rendered: lit bounding box and centroid of each frame.

Frames are a sequence's stored form: (F, 768, 128) uint8 packed ALP_DATA_BINARY_TOPDOWN
(``packing = "alp_binary_topdown"``) or (F, 768, 1024) uint8 grey (``packing = "uint8"``).

The centroid is contracts.geometry.centroid_of_frame's, computed on each frame's lit box only (the
rest of the frame is dark, so it adds nothing): the same exact integer sums with
geometry.moment_axes_thirds, then the same division, so the result is identical to the bit.
"""

from __future__ import annotations

import hashlib
import os
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np
from dmdbench.contracts import geometry
from dmdbench.sequences.frames import ChunkedFrames, RowRuns

_CHUNK_BYTES = 16 << 20


def frame_width(packing: str) -> int:
    """Bytes per stored row for a packing."""
    return geometry.ROW_BYTES if packing == "alp_binary_topdown" else geometry.DMD_COLS


def _span(mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """[first, last + 1) of the True entries along the last axis; (0, 0) where none."""
    any_lit = mask.any(axis=-1)
    first = np.argmax(mask, axis=-1)
    stop = mask.shape[-1] - np.argmax(mask[..., ::-1], axis=-1)
    return np.where(any_lit, first, 0), np.where(any_lit, stop, 0)


def lit_bbox(frames: np.ndarray, packing: str) -> np.ndarray:
    """(F, 4) int32 [row0, row1, col0, col1) of each frame's lit mirrors; [0, 0, 0, 0] if dark."""
    n_frames = frames.shape[0]
    out = np.zeros((n_frames, 4), dtype=np.int32)
    step = max(1, _CHUNK_BYTES // max(1, frames[0].nbytes if n_frames else 1))
    for k0 in range(0, n_frames, step):
        chunk = np.asarray(frames[k0:k0 + step])
        rows = (chunk != 0).any(axis=2)
        if packing == "alp_binary_topdown":
            cols = geometry.unpack_binary(np.bitwise_or.reduce(chunk, axis=1)).astype(bool)
        else:
            cols = (chunk != 0).any(axis=1)
        out[k0:k0 + step, 0], out[k0:k0 + step, 1] = _span(rows)
        out[k0:k0 + step, 2], out[k0:k0 + step, 3] = _span(cols)
    return out


def _crop(frame: np.ndarray, packing: str, r0: int, r1: int, c0: int, c1: int) -> np.ndarray:
    """Mirrors [r0, r1) × [c0, c1) of one stored frame as int64 values."""
    if packing == "alp_binary_topdown":
        b0 = c0 // 8
        bits = np.unpackbits(frame[r0:r1, b0:(c1 + 7) // 8], axis=-1)
        return bits[:, c0 - 8 * b0:c1 - 8 * b0].astype(np.int64)
    return frame[r0:r1, c0:c1].astype(np.int64)


def truth_centroids(frames: np.ndarray, packing: str, bbox: np.ndarray) -> np.ndarray:
    """(F, 2) float64 (x, y) centroid of each frame over the moment field (NaN if dark there),
    equal to geometry.centroid_of_frame; ``bbox`` is lit_bbox(frames, packing)."""
    x3, y3 = geometry.moment_axes_thirds()
    out = np.full((frames.shape[0], 2), np.nan)
    for k, crop, (r0, r1, c0, c1), total in lit_field_crops(frames, packing, bbox):
        out[k, 0] = (crop.sum(axis=0) * x3[c0:c1]).sum() / (geometry.SUPER * total)
        out[k, 1] = (crop.sum(axis=1) * y3[r0:r1]).sum() / (geometry.SUPER * total)
    return out


def field_light(frames: np.ndarray, packing: str, bbox: np.ndarray | None = None) -> np.ndarray:
    """(F,) float64 the light of each frame inside the moment field: its lit mirrors there
    (binary), or the sum of its grey levels there (uint8), i.e. what S1 sees of it."""
    bbox = lit_bbox(frames, packing) if bbox is None else bbox
    out = np.zeros(frames.shape[0])
    for k, _crop, _box, total in lit_field_crops(frames, packing, bbox):
        out[k] = total
    return out


def lit_field_crops(frames: np.ndarray, packing: str, bbox: np.ndarray):
    """(k, crop, (r0, r1, c0, c1), total) of every frame lit inside the moment field: its lit
    box clipped to the field, unpacked, and the sum of its levels (> 0). Frames held as their
    lit words (a file's ChunkedFrames: ``lit_words``) are cropped from the words, never drawn
    whole."""
    if isinstance(frames, ChunkedFrames) and (
            frames.lit_words is not None
            or (frames.row_runs is not None and packing == "alp_binary_topdown")):
        bbox = np.asarray(bbox, dtype=np.int64)
        for i in range(-(-len(frames) // frames.chunk)):
            k0, k1 = i * frames.chunk, min((i + 1) * frames.chunk, len(frames))
            crops = (word_crops(frames.lit_words(i), packing, bbox[k0:k1])
                     if frames.lit_words is not None
                     else run_crops(frames.row_runs(k0, k1), bbox[k0:k1]))
            for k, crop, box, total in crops:
                yield k0 + k, crop, box, total
        return
    for k, box in _field_boxes(bbox):
        crop = _crop(frames[k], packing, *box)
        total = crop.sum()
        if total > 0:
            yield k, crop, box, total


def _field_boxes(bbox: np.ndarray):
    """(k, (r0, r1, c0, c1)) of every frame whose lit box meets the moment field, clipped."""
    rows, cols = geometry.FIELD
    box = np.asarray(bbox, dtype=np.int64).reshape(-1, 4)
    clipped = np.stack([np.maximum(box[:, 0], rows.start), np.minimum(box[:, 1], rows.stop),
                        np.maximum(box[:, 2], cols.start), np.minimum(box[:, 3], cols.stop)],
                       axis=1)
    meets = (clipped[:, 0] < clipped[:, 1]) & (clipped[:, 2] < clipped[:, 3])
    for k in np.flatnonzero(meets).tolist():
        yield k, tuple(clipped[k].tolist())


THREADS = max(1, min(8, os.cpu_count() or 1))
"""Threads that decode chunks, sum G and measure crops (the machine's cores, at most 8)."""


CROP_BYTES_IN_HAND = 64 << 20
"""The most bytes of distinct crops (64 MiB) distinct_lit_crops holds before it hands them
to its ``measure`` (one hand-over measured while the next is cut: twice that at most): exp2's
turning bar has 64 931 distinct crops in its 66 600 frames (1.5 GB of crops held at once
before)."""


KEY_BYTES_IN_HAND = 64 << 20
"""The most bytes of crop keys (64 MiB) distinct_lit_crops keeps as they are, with a
``measure``; beyond it every key is a digest (a key a distinct set of runs and one a distinct
crop: exp2's turning bar has 65 966 and 64 931, of 1–2 KB and ~14 KB)."""


class _Distinct:
    """distinct_lit_crops' crops, numbered as first seen: all kept, or (``measure``) handed
    over CROP_BYTES_IN_HAND at a time and their values kept, their keys kept as they are up
    to KEY_BYTES_IN_HAND, then all of them digests."""

    def __init__(self, measure=None):
        self.measure, self.count, self.held = measure, 0, 0
        self.crops: list[np.ndarray] = []
        self.values: list[np.ndarray] = []
        self._tables: list[dict] = [{}]  # [0]: the crops' numbers; others: table()'s
        self._key_bytes, self._digests = 0, False
        self._pool: ThreadPoolExecutor | None = None
        self._pending = None  # the hand-over being measured

    def table(self) -> dict:
        """A dict of this one's keys (the caller's), re-keyed with them when they become
        digests."""
        self._tables.append({})
        return self._tables[-1]

    def key(self, *parts) -> tuple:
        """The key of ``parts`` (numbers, then bytes) in this one's tables: itself, or once
        keys are digests the numbers and one 128-bit digest of the bytes, each with its
        length (a collision among a run's crops has odds of about count²/2¹²⁹). Callers give
        the parts (lookup, remember, number), never a key: the kind may change between."""
        if not self._digests:
            return parts
        numbers = tuple(p for p in parts if not isinstance(p, bytes))
        digest = hashlib.blake2b(digest_size=16)
        for p in parts:
            if isinstance(p, bytes):
                digest.update(len(p).to_bytes(8, "little") + p)
        return (*numbers, digest.digest())

    def lookup(self, table: dict, parts: tuple) -> int | None:
        return table.get(self.key(*parts))

    def remember(self, table: dict, parts: tuple, value: int) -> None:
        """table[key of parts] = value, counting the key's bytes held."""
        table[self.key(*parts)] = value
        if self._digests or self.measure is None:
            return
        self._key_bytes += sum(len(p) for p in parts if isinstance(p, bytes))
        if self._key_bytes > KEY_BYTES_IN_HAND:
            self._digests = True
            for t in self._tables:
                kept = list(t.items())
                t.clear()
                t.update((self.key(*k), v) for k, v in kept)

    def number(self, parts: tuple, crop_of) -> int:
        """The number of the crop ``parts`` name, ``crop_of()`` (uint8; None: dark, −1) cut
        only when it is new."""
        u = self.lookup(self._tables[0], parts)
        if u is None:
            crop = crop_of()
            u = -1 if crop is None else self._add(crop)
            self.remember(self._tables[0], parts, u)
        return u

    def numbers(self, keys: list, crops_of) -> np.ndarray:
        """``number`` of each of ``keys`` (parts), in order, the new ones' crops cut at once:
        ``crops_of(parts list)`` -> their crops (uint8; None: dark, −1), in that order."""
        table, out, new = self._tables[0], np.empty(len(keys), np.int64), {}
        for i, parts in enumerate(keys):
            u = table.get(self.key(*parts) if self._digests else parts)
            if u is None:
                new.setdefault(parts, []).append(i)
            else:
                out[i] = u
        if new:
            for (parts, at), crop in zip(new.items(), crops_of(list(new)), strict=True):
                u = -1 if crop is None else self._add(crop)
                self.remember(table, parts, u)
                out[at] = u
        return out

    def _add(self, crop: np.ndarray) -> int:
        self.crops.append(crop)
        self.count += 1
        self.held += crop.nbytes
        if self.measure is not None and self.held >= CROP_BYTES_IN_HAND:
            self._hand_over()
        return self.count - 1

    def _hand_over(self) -> None:
        """The crops held to ``measure``, on a thread of its own while the next are cut (its
        numpy work runs without the interpreter's lock): one hand-over measured at a time."""
        if self.crops:
            self._collect()
            if self._pool is None:
                self._pool = ThreadPoolExecutor(1, thread_name_prefix="measure")
            self._pending = self._pool.submit(self.measure, self.crops)
        self.crops, self.held = [], 0

    def _collect(self) -> None:
        if self._pending is not None:
            pending, self._pending = self._pending, None
            self.values.append(np.asarray(pending.result()))

    def close(self) -> None:
        """The measuring thread ended (its hand-over finished, or left when one failed)."""
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None

    def result(self, index: np.ndarray):
        if self.measure is None:
            return index, self.crops
        self._hand_over()
        self._collect()
        return index, (np.concatenate(self.values) if self.values else np.zeros((0, 2)))


def distinct_lit_crops(frames, packing: str, bbox: np.ndarray, measure=None):
    """(index (F,) int64, crops): every distinct crop of lit_field_crops, as uint8 (0/1 or
    grey levels), and for each frame the place of its crop in that list (−1: dark in the
    field). Binary frames a renderer knows as row runs are told apart by their runs relative
    to their lit box before any crop is cut, so a crop is cut once per distinct set of runs.
    With ``measure`` (a list of crops -> (len, ...) values, in order): (index, values), the
    crops handed to it CROP_BYTES_IN_HAND at a time and none kept (memory bounded whatever
    the count of distinct crops)."""
    index = np.full(len(bbox), -1, np.int64)
    distinct = _Distinct(measure)
    try:
        _number_crops(frames, packing, bbox, distinct, index)
        return distinct.result(index)
    finally:
        distinct.close()


def _number_crops(frames, packing: str, bbox: np.ndarray, distinct: _Distinct,
                  index: np.ndarray) -> None:
    """distinct_lit_crops' work: each frame's crop numbered by ``distinct`` into ``index``."""

    def place(crop: np.ndarray) -> int:
        small = crop.astype(np.uint8, copy=False)  # 0/1 or grey levels: exact, a small key
        return distinct.number((small.shape, small.tobytes()), lambda: small)

    if (isinstance(frames, ChunkedFrames) and frames.lit_words is None
            and frames.row_runs is not None and packing == "alp_binary_topdown"):
        box = np.asarray(bbox, dtype=np.int64)
        by_runs = distinct.table()
        for k0 in range(0, len(frames), frames.chunk):
            k1 = min(k0 + frames.chunk, len(frames))
            runs = frames.row_runs(k0, k1)
            keyed = list(_run_keys(runs, box[k0:k1]))
            number: dict = {}  # the chunk's sets of runs (raw): their crops' numbers
            new: dict = {}  # those not seen before: their first frame and box
            for k, parts, crop_box in keyed:
                if parts not in number and parts not in new:
                    u = distinct.lookup(by_runs, parts)
                    if u is None:
                        new[parts] = (k, crop_box)
                    else:
                        number[parts] = u
            cut = _run_crops_of(runs, list(new.values()))  # the new ones' crops at once
            for parts, crop in zip(new, cut, strict=True):
                number[parts] = -1 if crop is None else place(crop)
                distinct.remember(by_runs, parts, number[parts])
            for k, parts, _ in keyed:
                index[k0 + k] = number[parts]
        return
    if isinstance(frames, ChunkedFrames) and frames.lit_words is not None:
        box = np.asarray(bbox, dtype=np.int64)
        keys = frames.crop_keys if frames.crop_keys is not None and np.array_equal(
            box, frames.crop_keys_bbox) else None  # the reading pass's, for this bbox
        for i, k0 in enumerate(range(0, len(frames), frames.chunk)):
            part = keys[i] if keys is not None else CropKeys.of(
                frames.lit_words(i), packing, box[k0:k0 + frames.chunk])
            merged = distinct.numbers(part.keys, lambda keys: _crops_of_keys(keys, packing))
            lit = part.index >= 0
            index[k0:k0 + len(part.index)][lit] = merged[part.index[lit]]
        return
    for k, crop, _box, _total in lit_field_crops(frames, packing, bbox):
        index[k] = place(crop)


def _run_keys(runs: RowRuns, bbox: np.ndarray):
    """(k, key, box) of every frame whose lit box meets the field: its runs relative to its
    field-clipped box (rows, core spans clipped to it, lit flags, edge mirrors; reckoned for
    the whole chunk at once), and that box."""
    rows, cols = geometry.FIELD
    box = np.asarray(bbox, dtype=np.int64).reshape(-1, 4)
    r0 = np.maximum(box[:, 0], rows.start)[:, None]
    r1 = np.minimum(box[:, 1], rows.stop)[:, None]
    c0 = np.maximum(box[:, 2], cols.start)[:, None]
    w = np.minimum(box[:, 3], cols.stop)[:, None] - c0
    inside = (runs.rows >= r0) & (runs.rows < r1)
    a = np.minimum(np.maximum(runs.core_a - c0, 0), w)
    b = np.minimum(np.maximum(runs.core_b - c0, 0), w)
    on = inside & runs.core_lit & (a < b)
    spans = np.stack([np.where(inside, runs.rows - r0, -1), np.where(on, a, 0),
                      np.where(on, b, 0)], axis=1).astype(np.int32)  # (n, 3, R)
    f = runs.edge_frame
    er, ec = runs.edge_row - r0[f, 0], runs.edge_col - c0[f, 0]
    keep = (er >= 0) & (er < (r1 - r0)[f, 0]) & (ec >= 0) & (ec < w[f, 0])
    edges = np.stack([er[keep], ec[keep]], axis=1).astype(np.int32)
    kept = np.searchsorted(f[keep], np.arange(runs.n + 1))
    for k, crop_box in _field_boxes(box):
        key = (crop_box[1] - crop_box[0], crop_box[3] - crop_box[2],
               spans[k][:, inside[k]].tobytes(), edges[kept[k]:kept[k + 1]].tobytes())
        yield k, key, crop_box


def _run_crops_of(runs: RowRuns, frames: list) -> list:
    """_run_crop of each (k, box) of ``frames`` (uint8, or None when dark), cut at once: each
    row's core run as +1 at its start and −1 at its stop in one buffer of all the crops, one
    running sum, then the edge mirrors set (a frame whose rows are not each listed once is
    cut alone, as RowRuns.frames draws it: its last listing of a row holds)."""
    if not frames:
        return []
    bounds = np.searchsorted(runs.edge_frame, np.arange(runs.n + 1))
    k = np.array([f for f, _ in frames], np.int64)
    r0, r1, c0, c1 = np.array([b for _, b in frames], np.int64).T
    h, w = r1 - r0, c1 - c0
    base = np.concatenate([[0], np.cumsum(h * w)])
    rows = runs.rows[k]  # (m, R)
    inside = (rows >= r0[:, None]) & (rows < r1[:, None])
    ordered = np.all(np.where(inside[:, 1:] & inside[:, :-1], rows[:, 1:] > rows[:, :-1], True),
                     axis=1)
    a = np.clip(runs.core_a[k] - c0[:, None], 0, w[:, None])
    b = np.clip(runs.core_b[k] - c0[:, None], 0, w[:, None])
    on = inside & runs.core_lit[k] & (a < b) & ordered[:, None]
    row_at = base[:-1, None] + (rows - r0[:, None]) * w[:, None]
    steps = np.zeros(base[-1] + 1, np.int8)
    steps[(row_at + a)[on]] = 1  # each row's start once, each stop once
    stops = (row_at + b)[on]
    steps[stops] -= 1  # a row's stop may be the next row's start
    flat = np.cumsum(steps[:-1], dtype=np.int8).view(np.uint8)
    # the edge mirrors (disjoint from the cores), of every frame at once
    count = bounds[k + 1] - bounds[k]
    j = np.repeat(np.arange(len(k)), count)
    at = np.arange(int(count.sum())) + np.repeat(bounds[k] - (np.cumsum(count) - count), count)
    er, ec = runs.edge_row[at] - r0[j], runs.edge_col[at] - c0[j]
    keep = (er >= 0) & (er < h[j]) & (ec >= 0) & (ec < w[j])
    flat[(base[j] + er * w[j] + ec)[keep]] = 1
    lit = np.maximum.reduceat(flat, base[:-1]) if len(flat) else np.zeros(len(k), np.uint8)
    out = []
    for j, (kj, box) in enumerate(frames):
        if not ordered[j]:
            out.append(_run_crop(runs, kj, box, bounds))
        elif lit[j] and h[j] * w[j]:
            out.append(flat[base[j]:base[j + 1]].reshape(h[j], w[j]))
        else:
            out.append(None)
    return out


def _run_crop(runs: RowRuns, k: int, box: tuple, bounds: np.ndarray) -> np.ndarray | None:
    """Frame k's crop of ``box`` from its runs (run_crops' values, as uint8), None when it
    is dark."""
    r0, r1, c0, c1 = box
    crop = np.zeros((r1 - r0, c1 - c0), np.uint8)
    rows = runs.rows[k]
    inside = (rows >= r0) & (rows < r1)
    cols = np.arange(c0, c1)[None, :]
    lit = ((cols >= runs.core_a[k][inside, None]) & (cols < runs.core_b[k][inside, None])
           & runs.core_lit[k][inside, None])
    crop[rows[inside] - r0] = lit  # as RowRuns.frames assigns its rows, in order
    a, b = bounds[k], bounds[k + 1]
    er, ec = runs.edge_row[a:b], runs.edge_col[a:b]
    keep = (er >= r0) & (er < r1) & (ec >= c0) & (ec < c1)
    crop[er[keep] - r0, ec[keep] - c0] = 1
    return crop if crop.any() else None


def run_crops(runs: RowRuns, bbox: np.ndarray):
    """lit_field_crops of the binary frames ``runs`` holds (``bbox`` theirs), from their row
    runs alone: each crop the same int64 values as cropping RowRuns.frames()."""
    bounds = np.searchsorted(runs.edge_frame, np.arange(runs.n + 1))
    for k, box in _field_boxes(bbox):
        crop = _run_crop(runs, k, box, bounds)
        if crop is not None:
            crop = crop.astype(np.int64)
            yield k, crop, box, crop.sum()


def word_crops(lit: LitWords, packing: str, bbox: np.ndarray):
    """lit_field_crops of the frames ``lit`` holds (``bbox`` theirs), from the words alone:
    each crop the same int64 values as cropping the drawn frame."""
    for k, values, box in _word_crop_values(lit, packing, bbox):
        crop = values.astype(np.int64)
        yield k, crop, box, crop.sum()


def _word_crop_values(lit: LitWords, packing: str, bbox: np.ndarray):
    """(k, crop, box) of word_crops, the crop as the frame's own uint8 levels (a view of
    the words unpacked; not copied), for every frame lit inside the field."""
    mirrors = _WORD_MIRRORS[packing]
    frame, row, column = frame_row_column(lit.position, packing)
    box = np.asarray(bbox, dtype=np.int64)
    rows, cols = geometry.FIELD
    r0 = np.maximum(box[:, 0], rows.start)
    c0 = np.maximum(box[:, 2], cols.start)
    w0 = c0 // mirrors
    # each word's place in its frame's crop grid; words outside the field's part of the box
    # are dropped (a grid spans the box's words, rows r0..r1 and words w0..w1)
    w1 = (np.minimum(box[:, 3], cols.stop) - 1) // mirrors + 1
    r1 = np.minimum(box[:, 1], rows.stop)
    inside = ((row >= r0[frame]) & (row < r1[frame]) & (column >= w0[frame])
              & (column < w1[frame]))
    frame, word = frame[inside], lit.word[inside]
    local_row, local_col = row[inside] - r0[frame], column[inside] - w0[frame]
    bounds = np.searchsorted(frame, np.arange(len(box) + 1))
    binary = packing == "alp_binary_topdown"
    for k, (fr0, fr1, fc0, fc1) in _field_boxes(box):
        a, b = bounds[k], bounds[k + 1]
        grid = np.zeros((fr1 - fr0, w1[k] - w0[k]), np.uint64)
        grid[local_row[a:b], local_col[a:b]] = word[a:b]
        raw = grid.view(np.uint8)  # each word's bytes in the frame's order
        values = np.unpackbits(raw, axis=1) if binary else raw
        offset = fc0 - w0[k] * mirrors
        crop = values[:, offset:offset + fc1 - fc0]
        if crop.any():
            yield k, crop, (fr0, fr1, fc0, fc1)


@dataclass
class CropKeys:
    """The distinct field crops of n frames, as keys: ``index`` (n,) int64, each frame's
    place in ``keys`` (−1: dark in the field), ``keys`` in the order first seen, each
    (rows, mirrors, the crop's aligned words as bytes: AlignedCrops): two frames have the
    same key exactly when their crops are equal. Small (a key a distinct crop), so a worker
    process of the reading pass sends them with its sums (sequences.scan_workers)."""

    index: np.ndarray
    keys: list

    @classmethod
    def of(cls, lit: LitWords, packing: str, bbox: np.ndarray, where=None) -> CropKeys:
        """``where``: frame_row_column of ``lit`` when the caller has it (else found here)."""
        aligned = AlignedCrops.of(lit, packing, bbox, where)
        raw, starts = aligned.words.tobytes(), (8 * aligned.starts).tolist()
        index = np.full(len(aligned.shape), -1, np.int64)
        seen: dict = {}
        for k, h, w in zip(*aligned.lit_frames(), strict=True):
            index[k] = seen.setdefault((h, w, raw[starts[k]:starts[k + 1]]), len(seen))
        return cls(index, list(seen))


def _crops_of_keys(keys: list, packing: str) -> list[np.ndarray]:
    """The (rows, mirrors) uint8 crop each CropKeys key of ``keys`` stands for, those of one
    shape cut at once (each crop a contiguous part of its shape's array)."""
    out: list = [None] * len(keys)
    by_shape: dict = {}
    for i, (h, w, _raw) in enumerate(keys):
        by_shape.setdefault((h, w), []).append(i)
    for (h, w), ids in by_shape.items():
        raw = b"".join([keys[i][2] for i in ids])
        rows = np.frombuffer(raw, np.uint64).byteswap().view(np.uint8).reshape(len(ids), h, -1)
        if packing == "alp_binary_topdown":
            rows = np.unpackbits(rows, axis=2)
        crops = np.ascontiguousarray(rows[:, :, :w])
        for j, i in enumerate(ids):
            out[i] = crops[j]
    return out


@dataclass
class AlignedCrops:
    """The field crops of the n frames a LitWords holds (word_crops' crops), each as rows of
    words aligned on its own first column: frame k's crop, ``shape[k]`` (rows, mirrors) and
    (0, 0) where its box misses the field, is the words ``words[starts[k]:starts[k + 1]]``,
    ceil(mirrors / a word's mirrors) of them a row, the crop's first mirror in the top bits
    of a row's first word (mirror j of a word in bits [64 - B(j + 1), 64 - Bj), B the
    mirror's bits: 1 for binary, 8 for grey), mirrors past the crop's last column zero. Two
    crops of the same shape are equal exactly when their words are, whatever their alignment
    on the DMD's words; the words of all n frames are computed at once."""

    shape: np.ndarray
    starts: np.ndarray
    words: np.ndarray

    @classmethod
    def of(cls, lit: LitWords, packing: str, bbox: np.ndarray, where=None) -> AlignedCrops:
        """``where``: frame_row_column of ``lit`` when the caller has it (else found here)."""
        mirrors = _WORD_MIRRORS[packing]
        bits = 64 // mirrors
        frame, row, column = frame_row_column(lit.position, packing) if where is None else where
        rows, cols = geometry.FIELD
        box = np.asarray(bbox, dtype=np.int64).reshape(-1, 4)
        r0, r1 = np.maximum(box[:, 0], rows.start), np.minimum(box[:, 1], rows.stop)
        c0, c1 = np.maximum(box[:, 2], cols.start), np.minimum(box[:, 3], cols.stop)
        meets = (r0 < r1) & (c0 < c1)
        h, w = np.where(meets, r1 - r0, 0), np.where(meets, c1 - c0, 0)
        per_row = -(-w // mirrors)  # the crop's words a row
        w0 = c0 // mirrors
        grid_w = per_row + 1  # the words a row's crop is shifted out of
        grid_at = np.r_[0, np.cumsum(h * grid_w)]
        f = frame
        inside = (meets[f] & (row >= r0[f]) & (row < r1[f]) & (column >= w0[f])
                  & (column < w0[f] + grid_w[f]))
        f = f[inside]
        grid = np.zeros(int(grid_at[-1]) + 1, np.uint64)  # + 1: a zero past the last row
        grid[grid_at[f] + (row[inside] - r0[f]) * grid_w[f] + column[inside] - w0[f]] = \
            lit.word[inside].byteswap()  # mirror j of the word in bits 64 - B(j + 1)..
        starts = np.r_[0, np.cumsum(h * per_row)]
        of = np.repeat(np.arange(len(box)), h * per_row)  # each aligned word's frame
        local = np.arange(int(starts[-1])) - starts[of]
        r, q = np.divmod(local, np.maximum(per_row[of], 1))
        at = grid_at[of] + r * grid_w[of] + q
        shift = ((c0 - w0 * mirrors) * bits)[of].astype(np.uint64)
        words = (grid[at] << shift) | (grid[at + 1] >> (np.uint64(64) - shift))
        kept = (w - (per_row - 1) * mirrors) * bits  # the bits of a row's last word
        last = q == per_row[of] - 1
        words[last] &= ~np.uint64(0) << (np.uint64(64) - kept[of[last]].astype(np.uint64))
        return cls(np.stack([h, w], axis=1), starts, words)

    def lit_frames(self) -> tuple[list, list, list]:
        """(k, rows, mirrors) of each frame with light in its crop, as lists."""
        lit = np.zeros(len(self.shape), bool)
        some = self.starts[1:] > self.starts[:-1]
        nonzero = self.words != 0
        if nonzero.any():
            lit[some] = np.logical_or.reduceat(nonzero, self.starts[:-1][some])
        k = np.flatnonzero(lit)
        return k.tolist(), self.shape[k, 0].tolist(), self.shape[k, 1].tolist()



def truth_second_moments(frames: np.ndarray, packing: str, bbox: np.ndarray) -> np.ndarray:
    """(F, 3) float64 central second moments (var_x, var_y, cov_xy) of each frame over the
    moment field, in moment-grid px², from the mirror centres' moment coordinates (as the
    centroid: the lit box only, exact integer sums of 3x, 3y); NaN where dark in the field."""
    x3, y3 = geometry.moment_axes_thirds()
    out = np.full((frames.shape[0], 3), np.nan)
    for k, crop, (r0, r1, c0, c1), total in lit_field_crops(frames, packing, bbox):
        x, y = x3[c0:c1], y3[r0:r1]
        by_col, by_row = crop.sum(axis=0), crop.sum(axis=1)
        n = int(total)  # Python ints below: N·Σx² overflows int64 for large grey frames
        sx, sy = int((by_col * x).sum()), int((by_row * y).sum())
        sxx, syy = int((by_col * x * x).sum()), int((by_row * y * y).sum())
        sxy = int(((crop @ x) * y).sum())
        # central moments from exact integer sums: N·Σx² − (Σx)² over (3N)²
        norm = geometry.SUPER**2 * n * n
        out[k] = ((n * sxx - sx * sx) / norm, (n * syy - sy * sy) / norm,
                  (n * sxy - sx * sy) / norm)
    return out


# -- every fact of a chunk of frames in one pass over its bytes ---------------------------------
#
# A frame is read as uint64 words (8 bytes: 64 binary mirrors, or 8 grey ones). Only the
# non-zero words are kept (``LitWords``: where they are and what they hold); everything a reader
# needs is summed from them with integer arithmetic, so the results equal lit_bbox,
# field_light, truth_centroids and truth_second_moments above to the bit:
#
#   binary: a word's mirror j (0 = leftmost) is bit 8·(j // 8) + 7 − j % 8 (bit 7 of each
#           byte leftmost); Σ j·bit = Σ_m 2^m·popcount(word & M_m), M_m the bits whose j has
#           bit m set, and Σ j²·bit likewise with the bits of j²;
#   grey:   a word's mirror j is byte j: Σ v_j, Σ j·v_j, Σ j²·v_j over its eight bytes.
#
# With col = base + j (base = 64 or 8 mirrors a word), 3x = col − 126 and 3y = 769 − row
# (contracts.geometry.moment_axes_thirds) over the moment field's words.

_WORD_MIRRORS = {"alp_binary_topdown": 64, "uint8": 8}


def _bit_of_mirror(j: np.ndarray) -> np.ndarray:
    """The bit (of a little-endian uint64 word) that holds mirror j of a packed word."""
    return 8 * (j // 8) + 7 - j % 8


def _masks_of(values: np.ndarray) -> np.ndarray:
    """(B,) uint64 masks: mask m has the bit of mirror j where bit m of values[j] is set."""
    j = np.arange(64)
    bits = np.uint64(1) << _bit_of_mirror(j).astype(np.uint64)
    count = int(values.max()).bit_length()
    return np.array([np.bitwise_or.reduce(bits[(values >> m) & 1 == 1]) for m in range(count)],
                    dtype=np.uint64)


_J_MASKS = _masks_of(np.arange(64))
_JJ_MASKS = _masks_of(np.arange(64) ** 2)


def _weighted_popcount(words: np.ndarray, masks: np.ndarray) -> np.ndarray:
    """Σ_m 2^m·popcount(words & masks[m]) as int64, summed from the highest mask down
    (doubled, then the next count added) in int32, in place: every partial sum is at most the
    whole, 64·2^len(masks) (2^18 for the masks of j²), a fifth faster than int64 shifts."""
    if len(masks) > 24:  # pragma: no cover - a word's 64 mirrors need at most 12 bits of j²
        raise ValueError(f"{len(masks)} masks: int32 would not hold the sums")
    n = len(words)
    both, count, out = np.empty(n, np.uint64), np.empty(n, np.uint8), np.zeros(n, np.int32)
    for mask in masks[::-1]:
        out <<= 1
        out += np.bitwise_count(np.bitwise_and(words, mask, out=both), out=count)
    return out.astype(np.int64)


def _highest_bit(x: np.ndarray) -> np.ndarray:
    """Index of the highest set bit of each non-zero uint64."""
    x = x.copy()
    for shift in (1, 2, 4, 8, 16, 32):
        x |= x >> np.uint64(shift)
    return np.bitwise_count(x).astype(np.int64) - 1


def _lowest_bit(x: np.ndarray) -> np.ndarray:
    """Index of the lowest set bit of each non-zero uint64."""
    return np.bitwise_count((x & (~x + np.uint64(1))) - np.uint64(1)).astype(np.int64)


@dataclass
class LitWords:
    """The non-zero uint64 words of n frames: ``position`` (flat word index in the (n, 768,
    W/8) words of the chunk, sorted) and ``word``. ``frames(width)`` draws them again."""

    n: int
    position: np.ndarray
    word: np.ndarray

    @property
    def nbytes(self) -> int:
        return int(self.position.nbytes + self.word.nbytes)

    def frames(self, width: int) -> np.ndarray:
        out = np.zeros((self.n, geometry.DMD_ROWS, width), np.uint8)
        out.reshape(-1).view(np.uint64)[self.position] = self.word
        return out


@dataclass
class ChunkFacts:
    """What one pass over n frames gives: ``bbox`` (n, 4) int32 (as lit_bbox), ``light`` (n,)
    int64 (field_light), the moment field's integer sums ``sums`` (n, 5) int64 of 3x, 3y,
    (3x)², (3y)², 3x·3y over the light, and the lit words themselves."""

    bbox: np.ndarray
    light: np.ndarray
    sums: np.ndarray
    lit: LitWords
    crops: CropKeys | None = None  # when asked for (facts_of(..., crops=True))


def lit_words_of_rows(words: np.ndarray, locate, n: int) -> LitWords:
    """The non-zero words of rows ``words`` (N, W/8) uint64 of n frames; ``locate(i)`` gives
    the (frame, row) of row indices i, with frame -1 for a row outside the n frames."""
    per_row = words.shape[1]
    nonzero = (words != 0).view(np.uint64)  # 8 flags a word: a row is lit if any is set
    row_lit = (np.bitwise_or.reduce(nonzero, axis=1) if nonzero.shape[1] > 2
               else nonzero[:, 0] | nonzero[:, -1])
    lit_rows = np.flatnonzero(row_lit)
    frame, row = locate(lit_rows)
    keep = frame >= 0
    lit_rows, frame, row = lit_rows[keep], frame[keep], row[keep]
    row_words = words[lit_rows]
    where = np.flatnonzero(row_words)
    at = where // per_row
    position = (frame[at] * geometry.DMD_ROWS + row[at]) * per_row + where % per_row
    dtype = np.uint32 if n * geometry.DMD_ROWS * per_row < 2**32 else np.int64
    position = position.astype(dtype)
    word = row_words.reshape(-1)[where]
    if len(position) > 1 and np.any(position[1:] < position[:-1]):  # chunks across frames
        order = np.argsort(position, kind="stable")
        position, word = position[order], word[order]
    return LitWords(n, position, word)


def lit_words(frames: np.ndarray) -> LitWords:
    """The non-zero words of ``frames`` (n, 768, W) uint8."""
    frames = np.ascontiguousarray(frames, dtype=np.uint8)
    n, rows, width = frames.shape
    return lit_words_of_rows(frames.reshape(n * rows, width).view(np.uint64),
                             lambda i: (i // rows, i % rows), n)


def chunk_facts(frames: np.ndarray, packing: str) -> ChunkFacts:
    """Every fact of ``frames`` (n, 768, W) uint8 from its non-zero words (see above)."""
    return facts_of(lit_words(frames), packing)


def facts_of(lit: LitWords, packing: str, crops: bool = False) -> ChunkFacts:
    """Every fact of the frames ``lit`` holds (see above); with ``crops``, their CropKeys
    for their own lit boxes too."""
    n = lit.n
    facts = ChunkFacts(np.zeros((n, 4), np.int32), np.zeros(n, np.int64),
                       np.zeros((n, 5), np.int64), lit)
    where = frame_row_column(lit.position, packing)
    if len(lit.word):
        _fill_facts(facts, packing, *where, lit.word)
    if crops:
        facts.crops = CropKeys.of(lit, packing, facts.bbox, where)
    return facts


def frame_row_column(position: np.ndarray, packing: str) -> tuple:
    """(frame, row, word in the row) int64 of each flat word position of LitWords: a row's
    words are a power of two (16 binary, 128 grey), so a shift and a mask, and one division
    by the rows (a quarter of the time of divmod's two divisions)."""
    per_row = geometry.DMD_COLS // _WORD_MIRRORS[packing]
    shift = per_row.bit_length() - 1
    if per_row != 1 << shift:  # pragma: no cover - the DMD's rows are 1024 mirrors
        raise ValueError(f"{per_row} words a row: not a power of two")
    p = np.asarray(position).astype(np.int64)
    flat_row = p >> shift
    frame = flat_row // geometry.DMD_ROWS
    return frame, flat_row - frame * geometry.DMD_ROWS, p & (per_row - 1)


def _fill_facts(facts: ChunkFacts, packing: str, frame: np.ndarray, row: np.ndarray,
                column: np.ndarray, word: np.ndarray) -> None:
    """The bbox and the field's sums of the frames that have lit words (sorted by frame)."""
    starts = np.flatnonzero(np.r_[True, frame[1:] != frame[:-1]])
    ends = np.r_[starts[1:], len(frame)]
    lit = frame[starts]
    mirrors = _WORD_MIRRORS[packing]
    first_col, last_col = _column_span(packing, column, word, starts)
    facts.bbox[lit] = np.stack([row[starts], row[ends - 1] + 1, first_col, last_col + 1],
                               axis=1).astype(np.int32)
    field = ((column * mirrors >= geometry.COL0)
             & (column * mirrors < geometry.COL0 + geometry.FIELD_COLS)
             & (row >= geometry.ROW0) & (row < geometry.ROW0 + geometry.FIELD_ROWS))
    pop, s_col, s_col2 = _word_sums(packing, word, column * mirrors)
    x3 = s_col - 126 * pop  # Σ (col − 126)·v, 3x = col − (COL0 − 2)
    xx3 = s_col2 - 252 * s_col + 126 * 126 * pop
    y3 = (geometry.SUPER * geometry.GRID_N + 1 + geometry.ROW0 - row).astype(np.int64)
    terms = np.stack([pop, x3, y3 * pop, xx3, y3 * y3 * pop, y3 * x3], axis=1)
    terms[~field] = 0
    sums = np.add.reduceat(terms, starts, axis=0)
    facts.light[lit] = sums[:, 0]
    facts.sums[lit] = sums[:, [1, 2, 3, 4, 5]]


def _word_sums(packing: str, word: np.ndarray, base: np.ndarray):
    """(Σ v, Σ col·v, Σ col²·v) of each word, col = base + j (int64)."""
    if packing == "alp_binary_topdown":
        pop = np.bitwise_count(word).astype(np.int64)
        sj = _weighted_popcount(word, _J_MASKS)
        sjj = _weighted_popcount(word, _JJ_MASKS)
    else:
        levels = word.view(np.uint8).reshape(-1, 8).astype(np.int64)
        j = np.arange(8, dtype=np.int64)
        pop, sj, sjj = levels.sum(axis=1), levels @ j, levels @ (j * j)
    return pop, base * pop + sj, base * base * pop + 2 * base * sj + sjj


def _column_span(packing: str, column: np.ndarray, word: np.ndarray, starts: np.ndarray):
    """First and last lit mirror column of each frame (segments at ``starts``)."""
    mirrors = _WORD_MIRRORS[packing]
    seg = np.repeat(np.arange(len(starts)), np.diff(np.r_[starts, len(word)]))
    first_word = np.minimum.reduceat(column, starts)
    last_word = np.maximum.reduceat(column, starts)
    zero = np.uint64(0)
    left = np.bitwise_or.reduceat(np.where(column == first_word[seg], word, zero), starts)
    right = np.bitwise_or.reduceat(np.where(column == last_word[seg], word, zero), starts)
    if packing == "alp_binary_topdown":  # byte-swapped, mirror j is bit 63 − j
        first = 63 - _highest_bit(left.byteswap())
        last = 63 - _lowest_bit(right.byteswap())
    else:  # mirror j is byte j
        first, last = _lowest_bit(left) // 8, _highest_bit(right) // 8
    return first_word * mirrors + first, last_word * mirrors + last


def centroids_of_sums(light: np.ndarray, sums: np.ndarray) -> np.ndarray:
    """(F, 2) (x, y) from chunk_facts' light and sums, NaN where dark in the field: the same
    integer sums and division as truth_centroids."""
    out = np.full((len(light), 2), np.nan)
    lit = light > 0
    total = (geometry.SUPER * light[lit]).astype(np.float64)
    out[lit, 0] = sums[lit, 0] / total
    out[lit, 1] = sums[lit, 1] / total
    return out


def second_moments_of_sums(light: np.ndarray, sums: np.ndarray) -> np.ndarray:
    """(F, 3) as truth_second_moments, from chunk_facts' light and sums: N·Σx² − (Σx)² over
    (3N)², in int64 and one float division where every term is below 2^53 (so exact, and
    the division the same correctly rounded one), in Python ints for the other frames."""
    out = np.full((len(light), 3), np.nan)
    lit = np.flatnonzero(light > 0)
    n = light[lit].astype(np.float64)
    sx, sy, sxx, syy, sxy = (sums[lit, i].astype(np.float64) for i in range(5))
    big = np.maximum.reduce([n * sxx, n * syy, n * np.abs(sxy), sx * sx, sy * sy,
                             np.abs(sx * sy), geometry.SUPER ** 2 * n * n])
    small = big < 2.0 ** 52
    k = lit[small]
    n64, s = light[k], sums[k]
    norm = (geometry.SUPER ** 2 * n64 * n64).astype(np.float64)
    out[k, 0] = (n64 * s[:, 2] - s[:, 0] * s[:, 0]) / norm
    out[k, 1] = (n64 * s[:, 3] - s[:, 1] * s[:, 1]) / norm
    out[k, 2] = (n64 * s[:, 4] - s[:, 0] * s[:, 1]) / norm
    for k in lit[~small]:  # products beyond int64 or float64's integers: Python ints
        n1 = int(light[k])
        x, y, xx, yy, xy = (int(v) for v in sums[k])
        norm1 = geometry.SUPER ** 2 * n1 * n1
        out[k] = ((n1 * xx - x * x) / norm1, (n1 * yy - y * y) / norm1, (n1 * xy - x * y) / norm1)
    return out


def zero_one_planes(weights) -> bool:
    """Whether ``weights`` are (P, 768, 1024) 0/1 planes (bool, or integers 0 and 1): what
    word_sums sums from lit words."""
    w = np.asarray(weights)
    return w.ndim == 3 and w.shape[1:] == (geometry.DMD_ROWS, geometry.DMD_COLS) and (
        w.dtype == bool or (np.issubdtype(w.dtype, np.integer) and w.size > 0
                            and w.min() >= 0 and w.max() <= 1))


def word_sums(kept: list[LitWords], packing: str, weights: np.ndarray) -> np.ndarray | None:
    """G (F, P) int64 = Σ over each frame's lit mirrors of ``weights`` (P, 768, 1024) from
    kept lit words (frames of ``kept[i].n`` each, in order): popcount(word & plane) for binary
    frames, Σ level·plane for grey ones. Only for 0/1 planes (None for other weights)."""
    w = np.asarray(weights)
    if not zero_one_planes(w):
        return None
    planes = _plane_words(w.astype(bool), packing)
    starts = np.cumsum([0] + [lit.n for lit in kept])
    out = np.zeros((int(starts[-1]), len(planes)), np.int64)
    per_frame = planes.shape[1]

    def sums_of(part: range) -> None:  # kept[i] for i in part, into their rows of out
        for i in part:
            lit, k0 = kept[i], int(starts[i])
            frame, row, column = frame_row_column(lit.position, packing)
            at = row * (per_frame // geometry.DMD_ROWS) + column
            for p, plane in enumerate(planes):
                hit = _hits(lit.word, plane[at], packing)
                out[k0:k0 + lit.n, p] = np.bincount(frame, weights=hit, minlength=lit.n)

    # on THREADS threads, a run of ranges each (numpy's work on a range's words runs without
    # the interpreter's lock: 0.22 s -> 0.14 s on 2 cores for 66 600 frames)
    cuts = np.linspace(0, len(kept), min(THREADS, max(1, len(kept))) + 1).round().astype(int)
    parts = [range(a, b) for a, b in zip(cuts[:-1], cuts[1:], strict=True) if a < b]
    if len(parts) > 1:
        with ThreadPoolExecutor(len(parts), thread_name_prefix="word-sums") as pool:
            list(pool.map(sums_of, parts))
    else:
        for part in parts:
            sums_of(part)
    return out


def _plane_words(planes: np.ndarray, packing: str) -> np.ndarray:
    """(P, words of a frame) uint64 of 0/1 planes laid as the frames' words: packed bits for
    binary frames, 0xFF bytes for grey ones."""
    if packing == "alp_binary_topdown":
        packed = np.packbits(planes, axis=-1)
    else:
        packed = planes.astype(np.uint8) * np.uint8(0xFF)
    return np.ascontiguousarray(packed).reshape(len(planes), -1).view(np.uint64)


def _hits(word: np.ndarray, plane: np.ndarray, packing: str) -> np.ndarray:
    """Each word's light under the plane's word (as float64 for bincount: exact below 2^53)."""
    both = word & plane
    if packing == "alp_binary_topdown":
        return np.bitwise_count(both).astype(np.float64)
    return both.view(np.uint8).reshape(-1, 8).sum(axis=1, dtype=np.int64).astype(np.float64)
