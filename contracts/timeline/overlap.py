"""Exact overlap, in ns, of time windows (pattern slots) with the frames of a clock.

For window n = [s_n, e_n) and projector frame k = [φ + kT, φ + (k+1)T):

    W[n, k] = max(0, min(e_n, φ + (k+1)T) − max(s_n, φ + kT))        (int64 ns)

Frames tile time, so Σ_k W[n, k] = e_n − s_n exactly for every window that lies inside the
sequence (or always, with ``loop``). The matrix is sparse: a window touches
⌊(e−1−φ)/T⌋ − ⌊(s−φ)/T⌋ + 1 frames. Everything is integer arithmetic; nothing drifts.
"""

from __future__ import annotations

import numpy as np
from dmdbench.contracts.timeline.clock import Clock
from scipy import sparse


def slots_of(clock: Clock, first: int, count: int) -> tuple[np.ndarray, np.ndarray]:
    """(start_ns, end_ns) of ``count`` consecutive ticks of ``clock`` from tick ``first``."""
    start = clock.start_ns(np.arange(first, first + count, dtype=np.int64))
    return start, start + clock.period_ns


def overlap_weights(start_ns, end_ns, frames: Clock, n_frames: int, *, loop: bool = False):
    """Sparse (n_windows, n_frames) int64 CSR matrix of overlaps W[n, k] in ns.

    Frames outside 0..n_frames−1 are dark (dropped) unless ``loop``, in which case frame k shows
    sequence frame k mod n_frames.
    """
    s = np.asarray(start_ns, dtype=np.int64)
    e = np.asarray(end_ns, dtype=np.int64)
    if s.shape != e.shape or s.ndim != 1:
        raise ValueError("start_ns and end_ns must be 1-D arrays of the same length")
    if np.any(e <= s):
        bad = int(np.flatnonzero(e <= s)[0])
        raise ValueError(f"window {bad} is empty or reversed: [{s[bad]}, {e[bad]}) ns")
    if n_frames < 0:
        raise ValueError(f"n_frames must be >= 0, got {n_frames}")
    n_frames = int(n_frames)
    rows_k_w = [_overlap_chunk(s[i:j], e[i:j], frames, n_frames, loop, i)
                for i, j in _chunks(s, e, frames)]
    rows = np.concatenate([r for r, _, _ in rows_k_w]) if rows_k_w else np.zeros(0, np.int64)
    k = np.concatenate([c for _, c, _ in rows_k_w]) if rows_k_w else np.zeros(0, np.int64)
    w = np.concatenate([x for _, _, x in rows_k_w]) if rows_k_w else np.zeros(0, np.int64)
    shape = (s.size, n_frames)
    if loop:  # wrapped frames may repeat or be out of order within a row: let scipy merge them
        return sparse.csr_array(sparse.coo_array((w, (rows, k)), shape=shape).tocsr())
    indptr = np.zeros(s.size + 1, dtype=np.int64)
    np.cumsum(np.bincount(rows, minlength=s.size), out=indptr[1:])
    return sparse.csr_array((w, k, indptr), shape=shape)


_CHUNK_ELEMENTS = 1 << 22


def _chunks(s, e, frames: Clock):
    """Slot ranges whose dense (slots × frames-spanned) block stays under _CHUNK_ELEMENTS."""
    if s.size == 0:
        return []
    span = int((frames.tick_at(e - 1) - frames.tick_at(s)).max()) + 1
    step = max(1, _CHUNK_ELEMENTS // span)
    return [(i, min(i + step, s.size)) for i in range(0, s.size, step)]


def _overlap_chunk(s, e, frames: Clock, n_frames: int, loop: bool, row0: int):
    """(rows, frame indices, weights) of a chunk of windows, in row-major (CSR) order.

    Window n spans frames k0..k1; a dense (n, span) block of candidate frames is masked to
    those, so there is no per-entry repeat/gather."""
    k0 = frames.tick_at(s)
    counts = frames.tick_at(e - 1) - k0 + 1
    offsets = np.arange(int(counts.max()), dtype=np.int64)
    k = k0[:, None] + offsets[None, :]
    frame_start = frames.start_ns(k)
    w = np.minimum(e[:, None], frame_start + frames.period_ns) - np.maximum(s[:, None],
                                                                           frame_start)
    if loop and n_frames:
        k = k % n_frames
    keep = (offsets[None, :] < counts[:, None]) & (k >= 0) & (k < n_frames)
    rows = np.broadcast_to(np.arange(row0, row0 + s.size, dtype=np.int64)[:, None], k.shape)
    return rows[keep], k[keep], w[keep]


def row_sums(weights) -> np.ndarray:
    """Σ_k W[n, k] per row, exact int64."""
    c = np.concatenate([[0], np.cumsum(weights.data, dtype=np.int64)])
    return c[weights.indptr[1:]] - c[weights.indptr[:-1]]
