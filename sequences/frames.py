"""Frames made chunk by chunk: a sequence's (F, 768, W) uint8 frames that never exist whole.

``ChunkedFrames`` looks like the array it stands for (``shape``, ``dtype``, ``ndim``,
``len``, slicing, ``numpy.asarray``) but holds at most a few chunks of ``STREAM_CHUNK_FRAMES``
frames: a ``produce(k0, k1)`` callable renders (a scene) or decodes (a file) frames [k0, k1)
on demand. Reading chunk after chunk, as every consumer does (the inner products, the CRC, the
lit bounding boxes), the next chunk is produced on a worker thread while the caller computes
on this one: rendering and decoding are numpy and h5py work that releases the GIL, so they
overlap with the inner products. Peak memory is set by the chunk, not by the sequence.

A slice that spans chunks is assembled (a copy); ``numpy.asarray(frames)`` builds the whole
array, which is what a consumer that needs every frame at once (an ALP board upload) asks for.
"""

from __future__ import annotations

import threading
import zlib
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np
from dmdbench.contracts.limits import DMD_COLS, DMD_ROWS, STREAM_CHUNK_FRAMES


class ChunkedFrames:
    """(``count``, 768, ``width``) uint8 frames, made ``chunk`` frames at a time by
    ``produce(k0, k1) -> ndarray (k1 - k0, 768, width)``; the chunk being read and the one
    after it are held, nothing else."""

    dtype = np.dtype(np.uint8)
    ndim = 3

    def __init__(self, count: int, width: int, produce, chunk: int = STREAM_CHUNK_FRAMES,
                 *, prefetch: bool = True, row_runs=None, lit_sums=None, word_sums=None,
                 lit_words=None):
        if count < 1 or chunk < 1:
            raise ValueError(f"ChunkedFrames: need count >= 1 and chunk >= 1, got {count}, {chunk}")
        self.shape = (int(count), DMD_ROWS, int(width))
        self.chunk = int(chunk)
        self._produce = produce
        self.row_runs = row_runs  # (k0, k1) -> RowRuns, when the producer knows them
        # (P, 768, 1024) integer maps -> (F, P) int64 sums over every frame's lit mirrors,
        # when the producer computes them without drawing the frames (sequences.raster)
        self.lit_sums = lit_sums
        # (P, 768, 1024) 0/1 planes -> (F, P) int64 sums, or None, when the producer holds
        # the frames as their lit words (a file decoded once: sequences.sequence_file)
        self.word_sums = word_sums
        # i -> the lit words of chunk i (sequences.measure.LitWords), or None, when the
        # producer holds them: crops are then cut from the words (measure.lit_field_crops)
        self.lit_words = lit_words
        # the reading pass's measure.CropKeys of each chunk, and the lit boxes they are of
        self.crop_keys: list | None = None
        self.crop_keys_bbox: np.ndarray | None = None
        self._lock = threading.Lock()
        self._held: dict[int, np.ndarray] = {}
        self._ahead: dict[int, Future] = {}
        self._pool = ThreadPoolExecutor(1, thread_name_prefix="frames") if prefetch else None

    def __len__(self) -> int:
        return self.shape[0]

    @property
    def nbytes(self) -> int:
        return int(np.prod(self.shape))

    def _make(self, i: int) -> np.ndarray:
        k0 = i * self.chunk
        k1 = min(k0 + self.chunk, len(self))
        out = np.ascontiguousarray(self._produce(k0, k1), dtype=np.uint8)
        if out.shape != (k1 - k0, *self.shape[1:]):
            raise ValueError(f"ChunkedFrames: frames [{k0}, {k1}) came as {out.shape}, "
                             f"want {(k1 - k0, *self.shape[1:])}")
        out.flags.writeable = False
        return out

    def chunk_at(self, i: int) -> np.ndarray:
        """Chunk i (frames [i·chunk, (i+1)·chunk)), read-only; starts making chunk i + 1."""
        with self._lock:
            held = self._held.get(i)
            future = self._ahead.pop(i, None)
        if held is None:
            held = future.result() if future is not None else self._make(i)
        with self._lock:
            self._held = {i: held}
            nxt = i + 1
            if (self._pool is not None and nxt * self.chunk < len(self)
                    and nxt not in self._ahead):
                for stale in [j for j in self._ahead if j != nxt]:
                    self._ahead.pop(stale).cancel()
                self._ahead[nxt] = self._pool.submit(self._make, nxt)
        return held

    def __getitem__(self, key):
        if isinstance(key, tuple):
            head, rest = (key[0], key[1:]) if key else (slice(None), ())
            return self[head][(slice(None), *rest) if isinstance(head, slice) else rest]
        if isinstance(key, slice):
            k0, k1, step = key.indices(len(self))
            if step != 1:
                return self[k0:max(k0, k1)][::step]
            return self._frames(k0, max(k0, k1))
        if isinstance(key, int | np.integer):
            k = int(key) + (len(self) if key < 0 else 0)
            if not 0 <= k < len(self):
                raise IndexError(f"frame {key} out of range for {len(self)} frames")
            return self.chunk_at(k // self.chunk)[k % self.chunk]
        return self._gather(key)

    def _gather(self, key) -> np.ndarray:
        """Frames picked by an index array or a boolean mask, made chunk by chunk: only the
        chunks that hold them (never the whole sequence)."""
        idx = np.asarray(key)
        if idx.size == 0 and idx.dtype != np.bool_:
            idx = idx.astype(np.int64)  # [] picks nothing, as numpy has it
        if idx.dtype == np.bool_:
            if idx.shape != (len(self),):
                raise IndexError(f"a mask of {idx.shape} for {len(self)} frames")
            idx = np.flatnonzero(idx)
        if idx.dtype.kind not in "iu":
            raise IndexError(f"frames are indexed by ints, slices or masks, not {idx.dtype}")
        flat = idx.reshape(-1).astype(np.int64)
        flat = np.where(flat < 0, flat + len(self), flat)
        if flat.size and (flat.min() < 0 or flat.max() >= len(self)):
            raise IndexError(f"frame index out of range for {len(self)} frames")
        out = np.empty((flat.size, *self.shape[1:]), np.uint8)
        chunks = flat // self.chunk
        for c in np.unique(chunks):
            where = np.flatnonzero(chunks == c)
            out[where] = self.chunk_at(int(c))[flat[where] - int(c) * self.chunk]
        return out.reshape(*idx.shape, *self.shape[1:])

    def _frames(self, k0: int, k1: int) -> np.ndarray:
        if k1 <= k0:
            return np.zeros((0, *self.shape[1:]), np.uint8)
        first, last = k0 // self.chunk, (k1 - 1) // self.chunk
        if first == last:
            base = first * self.chunk
            return self.chunk_at(first)[k0 - base:k1 - base]
        out = np.empty((k1 - k0, *self.shape[1:]), np.uint8)
        for i in range(first, last + 1):
            base = i * self.chunk
            a, b = max(k0, base), min(k1, base + self.chunk)
            out[a - k0:b - k0] = self.chunk_at(i)[a - base:b - base]
        return out

    def chunks(self):
        """(k0, frames [k0, k0 + chunk)) for every chunk in order, each read-only."""
        for i in range(-(-len(self) // self.chunk)):
            yield i * self.chunk, self.chunk_at(i)

    def __array__(self, dtype=None, copy=None):
        out = self._frames(0, len(self))  # a read-only chunk when there is one chunk
        if copy and not out.flags.writeable:
            out = out.copy()
        return out if dtype is None else out.astype(dtype)

    def crc32(self) -> int:
        """CRC-32 of the frames' bytes in C order, chunk by chunk (= zlib.crc32 of the whole)."""
        crc = 0
        for _, frames in self.chunks():
            crc = zlib.crc32(frames, crc)
        return crc

    def __repr__(self) -> str:
        return f"ChunkedFrames(shape={self.shape}, chunk={self.chunk})"



@dataclass(frozen=True)
class RowRuns:
    """The lit mirrors of ``n`` binary frames, row by row, in mirror coordinates: row
    ``rows[i, r]`` of frame i is lit on [core_a, core_b) where ``core_lit[i, r]``, and at each
    listed edge mirror (``edge_frame``, ``edge_row``, ``edge_col``; disjoint from the cores,
    sorted by frame). Nothing else is lit. A renderer that knows its frames this way gives them
    as ``ChunkedFrames.row_runs(k0, k1)``, so the bench can sum patterns over runs without
    the frames ever being drawn."""

    n: int
    rows: np.ndarray
    core_a: np.ndarray
    core_b: np.ndarray
    core_lit: np.ndarray
    edge_frame: np.ndarray
    edge_row: np.ndarray
    edge_col: np.ndarray

    def frames(self, width: int = DMD_COLS) -> np.ndarray:
        """The frames as (n, 768, width) uint8 0/1 (for tests and checks)."""
        out = np.zeros((self.n, DMD_ROWS, width), np.uint8)
        cols = np.arange(width)[None, None, :]
        core = ((cols >= self.core_a[..., None]) & (cols < self.core_b[..., None])
                & self.core_lit[..., None])
        out[np.arange(self.n)[:, None], self.rows] = core
        out[self.edge_frame, self.edge_row, self.edge_col] = 1
        return out
