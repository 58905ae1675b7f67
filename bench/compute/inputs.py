"""Validation of patterns, frames, packings and row ranges for the inner-product engines.

Patterns are classified once into one of three kinds:

- ``"binary"``: bool, or any integer dtype whose values are all 0 or 1 (exact popcount path);
- ``"integer"``: other integer arrays, weights that fit int32 (exact int64 path);
- ``"float"``: floating arrays, upcast to float64 (float path).

Frames come in one of ``COMPUTE_PACKINGS``: ``"alp_binary_topdown"`` (F, H, ceil(W/8)) uint8
bit-packed, ``"uint8"`` (F, H, W) uint8 grey, ``"float"`` (F, H, W) float32 or float64.
"""

from __future__ import annotations

import operator
import zlib
from dataclasses import dataclass

import numpy as np
from dmdbench.contracts.limits import PACKINGS
from dmdbench.sequences.protocol import FramesLike

COMPUTE_PACKINGS = (*PACKINGS, "float")
"""Frame packings the engines take: a sequence's (contracts.limits.PACKINGS, in its order) and
float frames (the optics' blurred frames)."""

INT32_MAX = np.iinfo(np.int32).max
INT64_MAX = np.iinfo(np.int64).max


@dataclass(frozen=True)
class Patterns:
    """Validated patterns: ``values`` is (P, H, W) uint8 0/1, int32 or float64 by ``kind``."""

    kind: str
    values: np.ndarray

    @property
    def count(self) -> int:
        return self.values.shape[0]

    @property
    def height(self) -> int:
        return self.values.shape[1]

    @property
    def width(self) -> int:
        return self.values.shape[2]


def packed_width(width: int) -> int:
    """Bytes per packed binary row of ``width`` pixels: ceil(W / 8)."""
    return (width + 7) // 8


def prepare_patterns(patterns) -> Patterns:
    """Validate ``patterns`` (P, H, W) and classify them as binary, integer or float."""
    arr = np.asarray(patterns)
    if arr.ndim != 3:
        raise ValueError(
            f"patterns: expected a (P, H, W) array, got shape {arr.shape}; "
            "wrap a single pattern as pattern[None]"
        )
    if min(arr.shape) == 0:
        raise ValueError(f"patterns: every dimension of (P, H, W) must be >= 1, got {arr.shape}")
    if arr.dtype == bool:
        return Patterns("binary", np.ascontiguousarray(arr, dtype=np.uint8))
    if np.issubdtype(arr.dtype, np.integer):
        return _integer_patterns(arr)
    if np.issubdtype(arr.dtype, np.floating):
        return Patterns("float", np.ascontiguousarray(arr, dtype=np.float64))
    raise TypeError(
        f"patterns: dtype {arr.dtype} not allowed; use bool or uint8 0/1 (binary), "
        "an integer dtype (weights within int32) or float32/float64"
    )


def _integer_patterns(arr: np.ndarray) -> Patterns:
    lo, hi = int(arr.min()), int(arr.max())
    if lo >= 0 and hi <= 1:
        return Patterns("binary", np.ascontiguousarray(arr, dtype=np.uint8))
    if lo < -INT32_MAX or hi > INT32_MAX:
        raise ValueError(
            f"patterns: integer weights must lie within +-{INT32_MAX} (int32), got [{lo}, {hi}]"
        )
    _, h, w = arr.shape
    if 255 * max(abs(lo), abs(hi)) * h * w > INT64_MAX:
        raise ValueError("patterns: 255 * max|weight| * H * W overflows int64; scale the weights")
    return Patterns("integer", np.ascontiguousarray(arr, dtype=np.int32))


def check_packing(packing: str) -> str:
    """Return ``packing`` if it is one of COMPUTE_PACKINGS, else raise naming the allowed
    values."""
    if packing not in COMPUTE_PACKINGS:
        raise ValueError(f"packing: {packing!r} not allowed; use one of "
                         f"{', '.join(COMPUTE_PACKINGS)}")
    return packing


def as_frames(frames):
    """``frames`` as an array-like with shape, dtype and slicing (ndarray, h5py dataset, memmap).

    Objects that are already sliceable arrays (h5py datasets, memmaps) are kept as they are, so
    that the engines read them chunk by chunk; anything else goes through np.asarray.
    """
    if isinstance(frames, np.ndarray):
        return frames
    if isinstance(frames, FramesLike) and len(frames.shape):
        return frames
    return np.asarray(frames)


def check_frames(frames, packing: str, patterns: Patterns) -> None:
    """Raise if ``frames`` do not match ``packing`` and the patterns' (H, W)."""
    shape, dtype = tuple(frames.shape), np.dtype(frames.dtype)
    if len(shape) != 3:
        raise ValueError(
            f"frames: expected a (F, H, X) array, got shape {shape}; wrap one frame as frame[None]"
        )
    if packing == "float":
        if dtype not in (np.float32, np.float64):
            raise TypeError(f"frames: packing 'float' needs float32 or float64, got {dtype}")
    elif dtype != np.uint8:
        raise TypeError(f"frames: packing {packing!r} needs uint8 frames, got {dtype}")
    h, w = patterns.height, patterns.width
    cols = packed_width(w) if packing == "alp_binary_topdown" else w
    what = f"ceil({w}/8) = {cols} packed bytes" if packing == "alp_binary_topdown" else f"{w}"
    if shape[1] != h or shape[2] != cols:
        raise ValueError(
            f"frames: shape {shape} does not match the patterns' H x W = {h} x {w}; "
            f"packing {packing!r} needs (F, {h}, {what})"
        )


def check_rows(rows, height: int) -> tuple[int, int]:
    """Row range [r0, r1) with 0 <= r0 <= r1 <= height; ``None`` means all rows."""
    if rows is None:
        return 0, height
    try:
        r0, r1 = (operator.index(r) for r in rows)
    except (TypeError, ValueError):
        raise TypeError(f"rows: expected None or a pair of ints (r0, r1), got {rows!r}") from None
    if not 0 <= r0 <= r1 <= height:
        raise ValueError(f"rows: need 0 <= r0 <= r1 <= {height}, got ({r0}, {r1})")
    return r0, r1


def result_dtype(kind: str, packing: str) -> np.dtype:
    """int64 for integer patterns with binary or uint8 frames (exact), float64 otherwise."""
    exact = kind in ("binary", "integer") and packing in ("alp_binary_topdown", "uint8")
    return np.dtype(np.int64 if exact else np.float64)


def weights_digest(weights: np.ndarray) -> tuple:
    """A cheap identity for a pattern array: shape, dtype and CRC-32 of its bytes."""
    w = np.ascontiguousarray(weights)
    return w.shape, str(w.dtype), zlib.crc32(w.view(np.uint8).ravel())
