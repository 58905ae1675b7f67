"""Mirror and moment-grid coordinates: the one place where they are converted.

Mirror coordinates are ``(row, col)``, origin at the top-left mirror of the 768 × 1024 DMD.
The moment grid is N × N super-pixels of ``SUPER`` × ``SUPER`` mirrors, centred on the DMD
(N = 256, 3 × 3 mirrors: columns 128–895, all 768 rows).

Moment coordinates follow the paper (first quadrant, y up):
x = column index 1..N left to right, y = N..1 top to bottom. The centre of mirror (row, col) is

    x = (col − COL0 + 0.5) / SUPER + 0.5
    y = N + 0.5 − (row − ROW0 + 0.5) / SUPER

so super-pixel (i, j) (0-based, top-left) has its centre at x = j + 1, y = N − i.

Binary frames are packed as ViALUX ALP-4's ALP_DATA_BINARY_TOPDOWN: rows top first, bit 7 of
each byte is the leftmost pixel, 128 bytes per 1024-pixel row (``np.packbits(frame, axis=-1)``).
"""

from __future__ import annotations

import numpy as np
from dmdbench.contracts.limits import DMD_COLS, DMD_ROWS, PACKINGS

ROW_BYTES = PACKINGS["alp_binary_topdown"]
GRID_N = 256
SUPER = 3
FIELD_ROWS = GRID_N * SUPER
FIELD_COLS = GRID_N * SUPER
ROW0 = (DMD_ROWS - FIELD_ROWS) // 2  # 0
COL0 = (DMD_COLS - FIELD_COLS) // 2  # 128
FIELD = (slice(ROW0, ROW0 + FIELD_ROWS), slice(COL0, COL0 + FIELD_COLS))
"""The mirrors the moment patterns cover, as a numpy index of a (768, 1024) frame."""


def mirror_to_moment(row, col):
    """Moment coordinates (x, y) of the centre (or any fractional point) of mirror (row, col)."""
    row = np.asarray(row, dtype=np.float64)
    col = np.asarray(col, dtype=np.float64)
    x = (col - COL0 + 0.5) / SUPER + 0.5
    y = GRID_N + 0.5 - (row - ROW0 + 0.5) / SUPER
    return x, y


def moment_to_mirror(x, y):
    """Fractional mirror (row, col) of moment point (x, y); the inverse of mirror_to_moment."""
    x = np.asarray(x, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    col = (x - 0.5) * SUPER - 0.5 + COL0
    row = (GRID_N + 0.5 - y) * SUPER - 0.5 + ROW0
    return row, col


def moment_axes():
    """x of every DMD column and y of every DMD row, each a 1-D float64 array."""
    x, _ = mirror_to_moment(0, np.arange(DMD_COLS))
    _, y = mirror_to_moment(np.arange(DMD_ROWS), 0)
    return x, y


def moment_axes_thirds():
    """3·x of every column and 3·y of every row, as exact int64 (centres fall on thirds)."""
    cols = np.arange(DMD_COLS, dtype=np.int64)
    rows = np.arange(DMD_ROWS, dtype=np.int64)
    return cols - COL0 + 2, SUPER * GRID_N + 1 - (rows - ROW0)


def in_moment_field(xy) -> np.ndarray:
    """(n,) bool: each (x, y) of ``xy`` (n, 2) finite and within the moment field [0.5,
    N + 0.5] px, where the centroid of any light inside the field lies (a truth outside it,
    a file's truth of an object leaving the field, cannot be compared with a centroid)."""
    xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    with np.errstate(invalid="ignore"):
        return np.all((xy >= 0.5) & (xy <= GRID_N + 0.5), axis=1)


def pack_binary(frames: np.ndarray) -> np.ndarray:
    """Pack 0/1 frames (..., rows, cols) into ALP_DATA_BINARY_TOPDOWN bytes (..., rows, cols/8)."""
    frames = np.asarray(frames)
    return np.packbits(frames.astype(bool, copy=False), axis=-1)


def unpack_binary(packed: np.ndarray, cols: int = DMD_COLS) -> np.ndarray:
    """Inverse of pack_binary: uint8 0/1 frames (..., rows, cols)."""
    return np.unpackbits(np.asarray(packed, dtype=np.uint8), axis=-1, count=cols)


def centroid_of_frame(frame: np.ndarray) -> tuple[float, float]:
    """Intensity-weighted centroid (x, y) in moment coordinates over the pattern field.

    ``frame`` is a (768, 1024) array of any numeric dtype. Returns (nan, nan) for a dark field.
    The sums are exact integers for integer frames (weights are 3·x and 3·y, integers).
    """
    f = np.asarray(frame)[FIELD]
    x3, y3 = moment_axes_thirds()
    x3 = x3[FIELD[1]]
    y3 = y3[FIELD[0]]
    if np.issubdtype(f.dtype, np.integer) or f.dtype == bool:
        f = f.astype(np.int64)
    total = f.sum()
    if total <= 0:
        return float("nan"), float("nan")
    cx = (f.sum(axis=0) * x3).sum() / (SUPER * total)
    cy = (f.sum(axis=1) * y3).sum() / (SUPER * total)
    return float(cx), float(cy)
