"""A sequence file's /frames decoded by this code, whatever its chunk layout.

HDF5 decodes one chunk at a time under h5py's global lock, so a file read through h5py uses one
core and pays the library's overhead per chunk (a 3 s file of 66 600 one-frame gzip chunks:
~20 s a pass). ``FrameChunks`` reads the chunk index once (``chunk_iter``: each stored chunk's
offset, filter mask, file address and size), then reads a range's stored chunks with one
``os.pread`` (where they lie together) and undoes the filter pipeline itself: deflate (zlib-ng
when it is installed, else zlib; inflated into an output of the chunk's size at once), shuffle
(the identity for uint8), fletcher32 (its checksum checked and dropped); an unfiltered chunk is
not copied. Chunks never written read as the dataset's fill value. For the lit words
(``lit_words``) each decoded frame's dark head and tail are found by comparing its bytes with
zeros, and only the bytes between are looked at word by word. Ranges run on a thread pool
(``in_order``) or, for a long file, in worker processes too (sequences.scan_workers: the
per-chunk work is Python and numpy calls, which threads cannot run at once).
Any chunk shape runs: one frame per chunk, row bands, several frames per chunk, partial edge
chunks.

What it cannot decode itself (lzf, szip, scale-offset, n-bit, third-party filters; compact or
external storage; a virtual dataset; a file with a driver other than sec2) it reads through
h5py, one range at a time: slower, the same bytes.
"""

from __future__ import annotations

import os
import threading
import zlib
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import h5py
import numpy as np
from dmdbench.sequences import measure
from dmdbench.sequences.measure import THREADS, LitWords

try:  # zlib-ng inflates runs of zeros ~10x faster than zlib 1.2 (README, "Dependencies")
    from zlib_ng import zlib_ng as _inflate_lib
except ImportError:  # pragma: no cover - zlib-ng is a dependency; zlib is the same format
    _inflate_lib = zlib

_DEFLATE, _SHUFFLE, _FLETCHER32 = h5py.h5z.FILTER_DEFLATE, h5py.h5z.FILTER_SHUFFLE, \
    h5py.h5z.FILTER_FLETCHER32
_DIRECT_FILTERS = {_DEFLATE, _SHUFFLE, _FLETCHER32}


class ChunkDecodeError(OSError):
    """A stored chunk that does not decode to its size (a damaged file)."""


@dataclass(frozen=True)
class _Index:
    """The stored chunks, sorted by (frame, row, col) offset: ``offset`` (n, 3) int64,
    ``address``/``size`` (n,) int64 in the file, ``mask`` (n,) the filters skipped."""

    offset: np.ndarray
    address: np.ndarray
    size: np.ndarray
    mask: np.ndarray


def fletcher32_matches(data: bytes, stored: int) -> bool:
    """Whether ``stored`` is HDF5's Fletcher-32 of ``data`` (H5_checksum_fletcher32: 16-bit
    words big-endian, an odd last byte the high byte of a last word; its two sums are folded
    mod 65535, where 0 and 65535 are the same value, so they are compared mod 65535)."""
    raw = np.frombuffer(data, np.uint8)
    if len(raw) % 2:
        raw = np.concatenate([raw, np.zeros(1, np.uint8)])
    words = (raw[0::2].astype(np.int64) << 8) | raw[1::2]
    n = len(words)
    sum1 = int(words.sum()) % 65535
    # the running sum of sums: word i is added n - i times
    sum2 = int((words * (np.arange(n, 0, -1, dtype=np.int64) % 65535)).sum()) % 65535
    return (sum1, sum2) == ((stored & 0xFFFF) % 65535, (stored >> 16) % 65535)


class FrameChunks:
    """Frames [k0, k1) of ``path``'s dataset ``name`` (F, R, W) uint8, decoded on threads.

    ``read(k0, k1)`` is thread-safe and returns a new (k1 - k0, R, W) array."""

    def __init__(self, path, name: str = "frames"):
        self.path = Path(path)
        with h5py.File(self.path, "r") as f:
            ds = f[name]
            self.shape = tuple(int(v) for v in ds.shape)
            self.chunks = None if ds.chunks is None else tuple(int(v) for v in ds.chunks)
            self.fill = int(np.asarray(ds.fillvalue).reshape(-1)[0]) if ds.fillvalue is not \
                None else 0
            self.filters = self._filters(ds)
            self.base = int(f.userblock_size)
            self.mode = self._mode(f, ds)
            self.index = self._index(ds) if self.mode == "chunks" else None
            self.address = (int(ds.id.get_offset()) + self.base
                            if self.mode == "contiguous" else None)
        self.name = name
        self.chunk_bytes = 0 if self.chunks is None else int(np.prod(self.chunks))
        if self.index is not None:  # as Python ints: read per chunk, in a loop
            self._addresses = self.index.address.tolist()
            self._sizes = self.index.size.tolist()
            self._masks = self.index.mask.tolist()
        self._deflate_only = self.filters == [_DEFLATE]
        # a stored chunk inflated in one call when even deflate's largest ratio (1032:1)
        # keeps its output bounded; a longer one is inflated up to the chunk's size only
        self._short_stream = max(4 * self.chunk_bytes, 1 << 24) // 1032
        # chunks of one whole frame each, all inflated in one call, stored in frame order
        # (as h5py writes them): lit_words' one loop (_frame_pieces)
        self._one_call_frames = bool(
            self.index is not None and self._deflate_only and len(self.index.size)
            and self.chunks[0] == 1 and self.chunks[1:] == self.shape[1:]
            and not self.index.mask.any() and self.index.size.max() <= self._short_stream
            and np.all(np.diff(self.index.address) >= self.index.size[:-1]))
        self._fd: int | None = None
        self._lock = threading.Lock()
        self._h5: h5py.File | None = None

    # -- the layout ------------------------------------------------------------------------

    @staticmethod
    def _filters(ds: h5py.Dataset) -> list[int]:
        plist = ds.id.get_create_plist()
        return [int(plist.get_filter(i)[0]) for i in range(plist.get_nfilters())]

    def _mode(self, f: h5py.File, ds: h5py.Dataset) -> str:
        """chunks (decoded here), contiguous (read here) or h5py (everything else)."""
        if f.driver != "sec2" or ds.is_virtual or ds.external or ds.dtype != np.uint8:
            return "h5py"
        layout = ds.id.get_create_plist().get_layout()
        if layout == h5py.h5d.CHUNKED and set(self.filters) <= _DIRECT_FILTERS:
            return "chunks"
        if layout == h5py.h5d.CONTIGUOUS and not self.filters:
            return "contiguous" if ds.id.get_offset() is not None else "fill"
        return "h5py"

    def _index(self, ds: h5py.Dataset) -> _Index:
        infos: list = []
        ds.id.chunk_iter(infos.append)
        table = np.asarray([(*i.chunk_offset, i.byte_offset, i.size, i.filter_mask)
                            for i in infos], dtype=np.int64).reshape(-1, 6)
        order = np.lexsort((table[:, 2], table[:, 1], table[:, 0]))
        table = table[order]
        return _Index(table[:, :3], table[:, 3] + self.base, table[:, 4], table[:, 5])

    @property
    def frames_per_chunk(self) -> int:
        """Frames one read should cover whole (a chunk of several frames is decoded once)."""
        return self.chunks[0] if self.mode == "chunks" else 1

    # -- reading ---------------------------------------------------------------------------

    def _file(self) -> int:
        with self._lock:
            if self._fd is None:
                self._fd = os.open(self.path, os.O_RDONLY)
            return self._fd

    def close(self) -> None:
        with self._lock:
            if self._fd is not None:
                os.close(self._fd)
                self._fd = None
            if self._h5 is not None:
                self._h5.close()
                self._h5 = None

    def __getstate__(self) -> dict:
        """The layout and index (a worker process reads the file itself: no open file)."""
        return {**self.__dict__, "_fd": None, "_lock": None, "_h5": None}

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        self._lock = threading.Lock()

    def __del__(self):
        try:
            self.close()
        except Exception:  # interpreter shutdown: nothing left to close
            pass

    def read(self, k0: int, k1: int) -> np.ndarray:
        """Frames [k0, k1) as a new (k1 - k0, R, W) uint8 array."""
        n, rows, width = k1 - k0, self.shape[1], self.shape[2]
        out = (np.zeros if self.fill == 0 else np.empty)((n, rows, width), np.uint8)
        if self.fill:
            out.fill(self.fill)
        if n <= 0:
            return out
        if self.mode == "chunks":
            self._read_chunks(out, k0, k1)
        elif self.mode == "contiguous":
            self._read_contiguous(out, k0, k1)
        elif self.mode == "h5py":
            self._read_h5py(out, k0, k1)
        return out

    def _read_chunks(self, out: np.ndarray, k0: int, k1: int) -> None:
        first, last = self._chunk_span(k0, k1)
        for i, (buf, start, end) in zip(range(first, last), self._decoded(first, last),
                                        strict=True):
            self._place(out, k0, k1, self.index.offset[i],
                        np.frombuffer(buf, np.uint8, end - start, start))

    def _decode(self, raw, mask: int) -> bytes:
        """Undo the filter pipeline on one chunk's stored bytes (last filter first)."""
        if mask == 0 and self._deflate_only and len(raw) <= self._short_stream:
            return _inflated_whole(raw, self.chunk_bytes)
        data = raw
        for position in range(len(self.filters) - 1, -1, -1):
            if mask & (1 << position):
                continue  # this filter was skipped for this chunk
            code = self.filters[position]
            if code == _DEFLATE:
                data = self._inflated(data)
            elif code == _FLETCHER32:
                data = self._checked_fletcher32(data)
            # shuffle on 1-byte elements is the identity
        data = bytes(data)  # a view of the stored bytes when every filter was skipped
        want = self.chunk_bytes
        if len(data) != want:
            raise ChunkDecodeError(f"a /frames chunk decoded to {len(data)} bytes, not {want}")
        return data

    def _inflated(self, data: bytes) -> bytes:
        """One deflate stream inflated into an output of the chunk's size, allocated once
        (``decompress`` would grow its output from 16 KiB, copying it each time: half the
        cost of a mostly dark chunk); a stream that does not end there (longer than the
        chunk, or cut short) is a damaged chunk."""
        limit = self.chunk_bytes + 4 * self.filters.count(_FLETCHER32)  # checksums inside
        inflate = _inflate_lib.decompressobj()
        try:
            data = inflate.decompress(data, limit)
        except _inflate_lib.error as exc:
            raise ChunkDecodeError(f"a /frames chunk does not inflate: {exc}") from None
        if not inflate.eof:
            raise ChunkDecodeError(f"a /frames chunk's deflate stream does not end within "
                                   f"{limit} bytes (longer than the chunk, or cut short)")
        return data

    @staticmethod
    def _checked_fletcher32(data: bytes) -> bytes:
        body, stored = data[:-4], int.from_bytes(data[-4:], "little")
        if not fletcher32_matches(body, stored):
            raise ChunkDecodeError("a /frames chunk fails its Fletcher-32 checksum")
        return body

    def _place(self, out: np.ndarray, k0: int, k1: int, offset: np.ndarray,
               data: np.ndarray) -> None:
        """Copy the part of one decoded chunk at ``offset`` that falls in frames [k0, k1)."""
        block = data.reshape(self.chunks)
        f0, r0, c0 = (int(v) for v in offset)
        a, b = max(k0, f0), min(k1, f0 + self.chunks[0], self.shape[0])
        r1 = min(r0 + self.chunks[1], self.shape[1])
        c1 = min(c0 + self.chunks[2], self.shape[2])
        if a < b:
            out[a - k0:b - k0, r0:r1, c0:c1] = block[a - f0:b - f0, :r1 - r0, :c1 - c0]

    def lit_words(self, k0: int, k1: int) -> LitWords:
        """The non-zero words of frames [k0, k1) (sequences.measure.LitWords), taken from
        the decoded chunks where they lie (no frame is assembled, dark bands never stored
        cost nothing) when the chunks span whole rows and unstored chunks read as 0; from
        the assembled frames otherwise. Of each decoded chunk only the bytes from its first
        to its last band (DARK_BANDS) that is not all zeros are looked at word by word
        (the dark bands around them are found by comparing bytes, in C, while the chunk is
        still in the cache), the pieces of all the range's chunks at once."""
        if (self.mode != "chunks" or self.chunks[2] != self.shape[2] or self.fill != 0
                or self.shape[2] % 8):
            return measure.lit_words(self.read(k0, k1))
        first, last = self._chunk_span(k0, k1)
        if self._one_call_frames and (got := self._frame_pieces(first, last)) is not None:
            return self._words_of_pieces(*got, k0, k1)
        pieces, where = [], []  # (chunk, first word) of each piece
        a = b = 0
        head = tail = _zeros(0)
        # a chunk of whole frames is looked at frame by frame (the dark between one frame's
        # light and the next's is never looked at word by word), another as one piece
        part = self.chunk_bytes // self.chunks[0] if self.chunks[1] == self.shape[1] else \
            self.chunk_bytes
        before, spans = None, []  # the chunk before (decoded), the spans of its parts
        for i, decoded in zip(range(first, last), self._decoded(first, last), strict=True):
            data, start, end = decoded
            if decoded is before:  # stored as the chunk before: the same spans
                for s0, (a, b) in zip(range(start, end, part), spans, strict=True):
                    if a < b:
                        pieces.append(data[s0 + a:s0 + b])
                        where.append((i, (s0 - start + a) // 8))
                continue
            before, spans = decoded, []
            for s0 in range(start, end, part):
                e0 = s0 + part
                if (a < b and data.startswith(head, s0) and data.endswith(tail, s0, e0)):
                    pass  # the frame before's span holds this one's light too (slow motion)
                else:
                    a, b = _lit_span(data, s0, e0)
                    head, tail = _zeros(a), _zeros(part - b)
                spans.append((a, b))
                if a < b:
                    pieces.append(data[s0 + a:s0 + b])
                    where.append((i, (s0 - start + a) // 8))
        return self._words_of_pieces(pieces, where, k0, k1)

    def _frame_pieces(self, first: int, last: int) -> tuple[list, list] | None:
        """lit_words' pieces and their places for chunks [first, last) of one whole frame
        each, every one inflated in one call (``_one_call_frames``), in one loop: the same as
        the general loop gives (the span of the frame before tried first; a chunk stored as
        the one before not inflated again), without its generator and tuples: 1.5–4 µs a
        frame less of a 3 s file's ~40 µs (two measurements). None where the chunks do not
        lie together in the file (``_together``: the general loop reads them one by one)."""
        address, size = self._addresses[first:last], self._sizes[first:last]
        pieces, where = [], []  # (chunk, first word) of each piece
        if not address:
            return pieces, where
        lo, hi = address[0], address[-1] + size[-1]
        if not _together(lo, hi, size):
            return None
        stored, want = _stored(self._file(), lo, hi), self.chunk_bytes
        a = b = w0 = 0
        head = tail = _zeros(0)
        raw_before = piece = None
        for i, at, n in zip(range(first, last), address, size, strict=True):
            raw = stored[at - lo:at - lo + n]
            if raw != raw_before:  # (else stored as the chunk before: the same piece)
                raw_before, data = raw, _inflated_whole(raw, want)
                if not (a < b and data.startswith(head) and data.endswith(tail)):
                    a, b = _lit_span(data)
                    head, tail = _zeros(a), _zeros(want - b)
                piece, w0 = (data[a:b] if a < b else None), a // 8
            if piece is not None:
                pieces.append(piece)
                where.append((i, w0))
        return pieces, where

    def _decoded(self, first: int, last: int):
        """The decoded bytes of stored chunks [first, last), in order, each as (bytes, start,
        end): their stored bytes read with one ``pread`` when they lie together in the file
        (as HDF5 writes them), one ``pread`` each otherwise; a chunk stored without filters
        is its place in the bytes read (not copied)."""
        address = self._addresses[first:last]
        size = self._sizes[first:last]
        mask = self._masks[first:last]
        if not address:
            return
        lo, hi = address[0], address[-1] + size[-1]
        together = _together(lo, hi, size) and all(
            address[j] < address[j + 1] for j in range(len(address) - 1))
        fd = self._file()
        last = None  # (stored bytes, mask, decoded) of the chunk before
        if together:
            stored = _stored(fd, lo, hi)
            for at, n, m in zip(address, size, mask, strict=True):
                if not self.filters:
                    yield self._unfiltered(stored, at - lo, n)
                    continue
                raw = stored[at - lo:at - lo + n]
                if last is None or last[1] != m or last[0] != raw:
                    last = raw, m, self._whole(self._decode(raw, m))
                yield last[2]  # a chunk stored as the one before (a still object): not decoded
        else:
            for at, n, m in zip(address, size, mask, strict=True):
                raw = os.pread(fd, n, at)
                if not self.filters:
                    yield self._unfiltered(raw, 0, len(raw))
                    continue
                if last is None or last[1] != m or last[0] != raw:
                    last = raw, m, self._whole(self._decode(raw, m))
                yield last[2]

    def _unfiltered(self, stored: bytes, start: int, n: int) -> tuple[bytes, int, int]:
        if n != self.chunk_bytes or start + n > len(stored):
            raise ChunkDecodeError(f"a /frames chunk is stored as {n} bytes, not "
                                   f"{self.chunk_bytes}")
        return stored, start, start + n

    @staticmethod
    def _whole(data: bytes) -> tuple[bytes, int, int]:
        return data, 0, len(data)

    def _words_of_pieces(self, pieces: list, where: list, k0: int, k1: int) -> LitWords:
        """LitWords of frames [k0, k1) from pieces of decoded chunks (bytes, whole words),
        ``where`` each began: (chunk number, word in the chunk)."""
        cf, cr, width = self.chunks
        per_row, rows, n = width // 8, self.shape[1], k1 - k0
        dtype = np.uint32 if n * rows * per_row < 2**32 else np.int64
        if not pieces:
            return LitWords(n, np.zeros(0, dtype), np.zeros(0, np.uint64))
        words = np.frombuffer(b"".join(pieces), np.uint64)
        at = np.flatnonzero(words != 0)  # (on flags: a third faster than on the words)
        chunk, word0 = np.asarray(where, np.int64).T
        sizes = np.array([len(p) // 8 for p in pieces], np.int64)
        ends = np.cumsum(sizes)
        piece = np.searchsorted(ends, at, side="right")
        if cr == rows:  # chunks of whole frames: a word's place in the frames is linear in
            # its place in the pieces (a constant a piece)
            delta = (self.index.offset[chunk, 0] - k0) * (rows * per_row) + word0 - ends + sizes
            position = at + delta[piece]
            keep = (position >= 0) & (position < n * rows * per_row)
            position = position[keep].astype(dtype)
        else:
            local = at - ends[piece] + sizes[piece] + word0[piece]  # the word in its chunk
            offset = self.index.offset[chunk[piece]]
            frame = offset[:, 0] - k0 + local // per_row // cr
            row = offset[:, 1] + local // per_row % cr
            keep = (frame >= 0) & (frame < n) & (row < rows)
            position = ((frame * rows + row) * per_row + local % per_row)[keep].astype(dtype)
        word = words[at[keep]]
        if len(position) > 1 and np.any(position[1:] < position[:-1]):  # chunks across frames
            order = np.argsort(position, kind="stable")
            position, word = position[order], word[order]
        return LitWords(n, position, word)

    def _chunk_span(self, k0: int, k1: int) -> tuple[int, int]:
        cf = self.chunks[0]
        starts = self.index.offset[:, 0]
        return (int(np.searchsorted(starts, (k0 // cf) * cf, side="left")),
                int(np.searchsorted(starts, k1, side="left")))

    def _read_contiguous(self, out: np.ndarray, k0: int, k1: int) -> None:
        frame = self.shape[1] * self.shape[2]
        raw = os.pread(self._file(), (k1 - k0) * frame, self.address + k0 * frame)
        if len(raw) != (k1 - k0) * frame:
            raise ChunkDecodeError(f"/frames [{k0}, {k1}) is cut short in the file")
        out[...] = np.frombuffer(raw, np.uint8).reshape(out.shape)

    def _read_h5py(self, out: np.ndarray, k0: int, k1: int) -> None:
        with self._lock:  # h5py serialises its calls anyway
            if self._h5 is None:
                self._h5 = h5py.File(self.path, "r")
            self._h5[self.name].read_direct(out, np.s_[k0:k1])


def _inflated_whole(raw: bytes, want: int) -> bytes:
    """One deflate stream inflated in one call, its output allocated at the chunk's size
    ``want`` (grown only if longer); a stream that does not inflate to ``want`` bytes is a
    damaged chunk."""
    try:
        data = _inflate_lib.decompress(raw, bufsize=want)
    except _inflate_lib.error as exc:
        raise ChunkDecodeError(f"a /frames chunk does not inflate: {exc}") from None
    if len(data) != want:
        raise ChunkDecodeError(f"a /frames chunk decoded to {len(data)} bytes, not {want}")
    return data


def _together(lo: int, hi: int, size: list) -> bool:
    """Whether chunks of stored ``size`` whose bytes span [lo, hi) of the file are read
    with one ``pread`` (what lies between them at most as much again, and 64 KiB)."""
    return hi - lo <= 2 * sum(size) + (1 << 16)


def _stored(fd: int, lo: int, hi: int) -> bytes:
    """The file's bytes [lo, hi) (chunks stored together), read with one ``pread``."""
    stored = os.pread(fd, hi - lo, lo)
    if len(stored) != hi - lo:
        raise ChunkDecodeError(f"/frames chunks at {lo}-{hi} are cut short in the file")
    return stored


DARK_BANDS = (16384, 2048)
"""Bytes of a decoded chunk compared with zeros at once to find its dark head and tail:
whole coarse bands first, then fine ones inside the coarse band where the light begins."""
_ZEROS = bytes(DARK_BANDS[0])


def _zeros(n: int) -> memoryview:
    """A view of n zero bytes (one buffer, grown when a longer one is asked for)."""
    global _ZERO_VIEW
    if len(_ZERO_VIEW) < n:
        _ZERO_VIEW = memoryview(bytes(n))
    return _ZERO_VIEW[:n]


_ZERO_VIEW = memoryview(bytes(1 << 17))


def _lit_span(data: bytes, start: int = 0, end: int | None = None) -> tuple[int, int]:
    """[a, b) of ``data[start:end]`` (not copied) outside which it is zeros, found by whole
    bands of DARK_BANDS from either end (memcmp); a and b are multiples of 8 when the length
    is; a == b when dark.
    (lit_words first tries the span of the chunk before: two comparisons, since an object that
    moved little keeps its rows; a span need not be the narrowest, only hold every non-zero
    byte.)"""
    end = len(data) if end is None else end
    a = start
    for band in DARK_BANDS:
        zeros = _ZEROS[:band]
        while a + band <= end and data.startswith(zeros, a):
            a += band
    if end - a < DARK_BANDS[-1] and data.endswith(_ZEROS[:end - a], start, end):  # else lit
        return end - start, end - start
    b = end
    for band in DARK_BANDS:
        zeros = _ZEROS[:band]
        while b - band >= a and data.endswith(zeros, start, b):
            b -= band
    return a - start, b - start


def in_order(ranges, work, threads: int = THREADS):
    """``work(k0, k1)`` for each (k0, k1) of ``ranges`` on ``threads`` threads, the results
    yielded in order; at most 2·threads ranges are in hand at once (memory is bounded by the
    range, not by the file)."""
    with ThreadPoolExecutor(threads, thread_name_prefix="decode") as pool:
        ahead = []
        for k0, k1 in ranges:
            ahead.append(pool.submit(work, k0, k1))
            if len(ahead) >= 2 * threads:
                yield ahead.pop(0).result()
        for future in ahead:
            yield future.result()


def aligned_ranges(count: int, step: int, chunk_frames: int):
    """[k0, k1) ranges of about ``step`` frames covering [0, count), each starting on a
    chunk boundary of ``chunk_frames`` frames (a chunk is decoded by one range only)."""
    step = max(chunk_frames, -(-step // chunk_frames) * chunk_frames)
    return [(k, min(k + step, count)) for k in range(0, count, step)]
