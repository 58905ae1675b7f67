"""Time averages of per-frame quantities over windows, weighted by exact ns overlaps."""

from __future__ import annotations

import numpy as np


def time_average(values: np.ndarray, weights) -> np.ndarray:
    """Σ_k W[n, k]·v_k / Σ_k W[n, k] over the frames whose value is finite.

    ``values`` is (F,) or (F, d); ``weights`` the CSR overlap matrix (n, F). A window that
    overlaps no frame with a finite value gives NaN (there is no truth to average there).
    """
    v = np.asarray(values, dtype=np.float64)
    flat = v.reshape(v.shape[0], -1)
    finite = np.all(np.isfinite(flat), axis=1)
    rows = np.repeat(np.arange(weights.shape[0]), np.diff(weights.indptr))
    w = weights.data.astype(np.float64) * finite[weights.indices]
    total = np.bincount(rows, weights=w, minlength=weights.shape[0])
    safe = np.where(finite[:, None], flat, 0.0)
    out = np.stack(
        [np.bincount(rows, weights=w * safe[weights.indices, j], minlength=weights.shape[0])
         for j in range(flat.shape[1])], axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        out = np.where(total[:, None] > 0, out / np.where(total > 0, total, 1)[:, None], np.nan)
    return out.reshape((weights.shape[0],) + v.shape[1:])
