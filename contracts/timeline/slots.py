"""Slot lengths and gaps of a schedule: (n, 3) int64 ``[start_ns, end_ns, pattern_index]``."""

from __future__ import annotations

import numpy as np


def slot_lengths_ns(slot_ns) -> np.ndarray:
    """(n,) int64 slot lengths from a schedule (n, 3) or from an (n,) array of lengths."""
    a = np.asarray(slot_ns)
    if a.ndim == 2 and a.shape[1] >= 2:
        return (a[:, 1] - a[:, 0]).astype(np.int64)
    if a.ndim == 1:
        return a.astype(np.int64)
    raise ValueError(f"slot_ns must be a schedule (n, 3) or slot lengths (n,), got {a.shape}")


def slot_gaps_ns(slot_ns) -> np.ndarray:
    """(n,) dark gap after each slot before the next one starts (0 for back-to-back slots)."""
    a = np.asarray(slot_ns)
    if a.ndim == 2 and len(a) > 1:
        return np.concatenate([a[1:, 0] - a[:-1, 1], [0]]).astype(np.int64)
    return np.zeros(len(a), dtype=np.int64)
