"""Objects at and below the dithering's resolution, as frames (the resolution tests of the
moments and of the fringe strategies share them): one mirror, a 2 × 2 block and
one-mirror-thick lines, placed at random in the moment field."""

from __future__ import annotations

import numpy as np
from dmdbench.contracts import geometry as geo
from dmdbench.sequences import Sequence, measure

ROW0, COL0 = geo.FIELD[0].start, geo.FIELD[1].start


def shape(kind: str, length: int = 150) -> np.ndarray:
    """The lit mirrors of ``kind`` in a box of their own: "one" (one mirror), "2x2", or a
    one-mirror-thick line of ``length`` mirrors, "horizontal", "vertical", "diagonal" or
    "antidiagonal"."""
    if kind == "one":
        return np.ones((1, 1))
    if kind == "2x2":
        return np.ones((2, 2))
    if kind == "horizontal":
        return np.ones((1, length))
    if kind == "vertical":
        return np.ones((length, 1))
    k = np.arange(length)
    out = np.zeros((length, length))
    out[k, k if kind == "diagonal" else length - 1 - k] = 1
    return out


def placed(crop: np.ndarray, rng, count: int) -> np.ndarray:
    """(count, 768, 1024) frames with ``crop`` at random places inside the field, at least
    three moment-grid px from its edges (an outside-field centroid is another reason)."""
    h, w = crop.shape
    frames = np.zeros((count, geo.DMD_ROWS, geo.DMD_COLS), np.uint8)
    for f in frames:
        r = rng.integers(9, geo.FIELD_ROWS - h - 8)
        c = rng.integers(9, geo.FIELD_COLS - w - 8)
        f[ROW0 + r:ROW0 + r + h, COL0 + c:COL0 + c + w] = (crop * 255).astype(np.uint8)
    return frames


def frames_sequence(frames: np.ndarray, period_ns: int = 45_000) -> Sequence:
    """A uint8 Sequence of ``frames`` with its lit boxes and truth measured."""
    frames = np.ascontiguousarray(frames, dtype=np.uint8)
    bbox = measure.lit_bbox(frames, "uint8")
    truth = measure.truth_centroids(frames, "uint8", bbox)
    return Sequence(frames, "uint8", period_ns, truth, bbox, None, "frames")
