"""The geometric-moment patterns S1–S3 of Zha et al. (2021), grey and dithered.

On the N × N moment grid (super-pixel centres x = j + 1, y = N − i):

    S1(x, y) = 1,    S2(x, y) = x / N,    S3(x, y) = y / N.

Each grid pattern is upsampled ×3 to the 768 × 768 mirror field with a bicubic spline
(scipy.ndimage.zoom, grid_mode=True so mirror centres sit at thirds of a super-pixel), placed in
the centre of the 1024 × 768 DMD, and dithered to binary by Floyd–Steinberg error diffusion.

The PatternSet owns the normalisation: the moment a pattern measures is
``scale · <frame, pattern>``. For the dithered binary patterns scale = (1, N, N), so
x_c = N·I2/I1. The grey patterns are kept as exact integer weights 3·S·N on the mirror grid
(a linear ramp upsampled from the grid is exactly linear in the mirror's moment coordinate,
whose centres fall on thirds) with scale = (1, 1/3, 1/3), so ideal grey runs are exact integer
sums too.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field

import numpy as np
from dmdbench.contracts import geometry as geo
from dmdbench.contracts.patterns import cache

PATTERN_NAMES = ("S1", "S2", "S3")
_PAD = 24  # super-pixels of linear continuation each side, so the spline edges stay linear
_LINEARITY_TOL = 1e-6


def grid_patterns(n: int = geo.GRID_N) -> np.ndarray:
    """S1, S2, S3 on the N × N grid (row i top to bottom, col j left to right), float64."""
    x = np.arange(1, n + 1, dtype=np.float64)
    y = np.arange(n, 0, -1, dtype=np.float64)
    s1 = np.ones((n, n))
    s2 = np.broadcast_to(x[None, :] / n, (n, n))
    s3 = np.broadcast_to(y[:, None] / n, (n, n))
    return np.stack([s1, s2, s3])


def upsample(grid: np.ndarray, factor: int = geo.SUPER, pad: int = _PAD) -> np.ndarray:
    """Bicubic ×factor upsampling (scipy.ndimage.zoom, grid_mode) of one grid pattern.

    The grid is first continued linearly by ``pad`` samples on every side (the moment patterns are
    planes) so that the spline's boundary handling does not bend the field's edges; the padding is
    cropped away afterwards.
    """
    n_rows, n_cols = grid.shape
    rows = np.arange(-pad, n_rows + pad, dtype=np.float64)
    cols = np.arange(-pad, n_cols + pad, dtype=np.float64)
    padded = _continue_plane(grid, rows, cols)
    from scipy import ndimage  # here, not at import: the patterns usually come from the cache

    up = ndimage.zoom(padded, factor, order=3, grid_mode=True, mode="grid-constant", cval=0.0)
    # "grid-constant" only matters beyond the padding; crop to the original field.
    return up[pad * factor : (pad + n_rows) * factor, pad * factor : (pad + n_cols) * factor]


def _continue_plane(grid: np.ndarray, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
    """Least-squares plane a + b·row + c·col through ``grid``, evaluated on the padded index grid,
    with the original samples kept exactly inside."""
    r, c = np.mgrid[0 : grid.shape[0], 0 : grid.shape[1]]
    design = np.stack([np.ones(r.size), r.ravel(), c.ravel()], axis=1)
    coef, *_ = np.linalg.lstsq(design, grid.ravel(), rcond=None)
    out = coef[0] + coef[1] * rows[:, None] + coef[2] * cols[None, :]
    inside = (slice(int(-rows[0]), int(-rows[0]) + grid.shape[0]),
              slice(int(-cols[0]), int(-cols[0]) + grid.shape[1]))
    out[inside] = grid
    return out


def floyd_steinberg(image: np.ndarray) -> np.ndarray:
    """Floyd–Steinberg error diffusion of a grey image (values ~[0, 1]) to 0/1 uint8.

    Serpentine-free raster order; the error e of each pixel goes 7/16 right, 3/16 down-left,
    5/16 down, 1/16 down-right. A pixel (r, c) needs the errors of (r, c − 1) and of
    (r − 1, c − 1..c + 1) only, so every pixel of an anti-diagonal 2r + c = t is dithered at
    once, after those of t − 1 (2 (rows − 1) + cols steps of numpy, each on a strided view
    of the image with a border of zeros). Each value is summed as the row-by-row loop summed
    it, to the bit: its own, + 5/16 of the error above, + 3/16 of the one above right,
    + 1/16 of the one above left, + 7/16 of the one to its left (the border's are 0: nothing
    comes from outside the image). 768 × 768: 0.05 s, not 0.13 s.
    """
    return diffused(image)[0]


def diffused(image: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(bits, errors) of ``floyd_steinberg``: each pixel's bit and its error e = v − bit."""
    work = np.asarray(image, dtype=np.float64)
    rows, cols = work.shape
    width = cols + 2  # a zero column each side, a zero row above
    value = np.zeros((rows + 1, width))
    value[1:, 1:-1] = work
    value = value.reshape(-1)
    error = np.zeros_like(value)
    bits = np.zeros(value.shape, dtype=np.uint8)
    step = width - 2  # from (r, c) to (r + 1, c − 2): the next pixel of its anti-diagonal
    for t in range(2 * (rows - 1) + cols):
        r0, r1 = max(0, (t - cols + 2) // 2), min(rows - 1, t // 2)
        first = (r0 + 1) * width + t - 2 * r0 + 1
        end = (r1 + 1) * width + t - 2 * r1 + 2
        above = first - width
        v = value[first:end:step] + error[above:end - width:step] * (5 / 16)
        v += error[above + 1:end - width + 1:step] * (3 / 16)
        v += error[above - 1:end - width - 1:step] * (1 / 16)
        v += error[first - 1:end - 1:step] * (7 / 16)
        lit = v >= 0.5
        bits[first:end:step] = lit
        error[first:end:step] = v - lit
    inside = (slice(1, None), slice(1, -1))
    return (bits.reshape(rows + 1, width)[inside].copy(),
            error.reshape(rows + 1, width)[inside].copy())


STUCKI = ((8, 4), ((2, 4, 8, 4, 2), (1, 2, 4, 2, 1)), 42)
"""Stucki's error-diffusion kernel: (ahead +1, +2), (rows below, offsets −2..+2), divisor."""


def stucki_serpentine(image: np.ndarray) -> np.ndarray:
    """Stucki error diffusion of a grey image (values ~[0, 1]) to 0/1 uint8, serpentine
    (rows alternately left to right and right to left).

    Used for the second-order patterns (contracts.patterns.strategies): their values are
    near 0 over much of the field, where Floyd–Steinberg in raster order places its sparse
    dots poorly; a region's dot count then errs by several dots and a second moment by
    h²/m00 per dot. On a 47 × 17 px bar near the centre serpentine Stucki halves that error
    (docs/strategies.md). Only the carry along a row is sequential; the rows below get their
    share of a whole row's errors with numpy."""
    (a1, a2), below, div = STUCKI
    work = np.array(image, dtype=np.float64, copy=True)
    rows, cols = work.shape
    out = np.zeros((rows, cols), dtype=np.uint8)
    w1, w2 = a1 / div, a2 / div
    for r in range(rows):
        backward = r % 2 == 1
        values = work[r, ::-1].tolist() if backward else work[r].tolist()
        bits, errors = _stucki_row(values, w1, w2)
        e = np.asarray(errors)
        out[r] = bits[::-1] if backward else bits
        for k, weights in enumerate(below, 1):
            if r + k >= rows:
                break
            target = work[r + k, ::-1] if backward else work[r + k]  # a view either way
            for off, wt in zip(range(-2, 3), weights, strict=True):
                share = e * (wt / div)
                if off > 0:
                    target[off:] += share[:-off]
                elif off < 0:
                    target[:off] += share[-off:]
                else:
                    target += share
    return out


def _stucki_row(values: list[float], w1: float, w2: float) -> tuple[list[int], list[float]]:
    bits = [0] * len(values)
    errors = [0.0] * len(values)
    c1 = c2 = 0.0
    for i, v in enumerate(values):
        v += c1
        b = 1 if v >= 0.5 else 0
        e = v - b
        bits[i] = b
        errors[i] = e
        c1, c2 = c2 + e * w1, e * w2
    return bits, errors


def place_on_dmd(field_pattern: np.ndarray, dtype=None) -> np.ndarray:
    """Put a (768, 768) field pattern in the centre of a dark (768, 1024) DMD frame."""
    frame = np.zeros((geo.DMD_ROWS, geo.DMD_COLS), dtype=dtype or field_pattern.dtype)
    frame[geo.FIELD] = field_pattern
    return frame


@dataclass(frozen=True)
class PatternSet:
    """Binary (dithered) and grey moment patterns, with their normalisation.

    Attributes (P = 3 patterns, S1, S2, S3):
      binary:       (P, 768, 1024) uint8 0/1, what DMD 2 shows.
      grey_weights: (P, 768, 1024) int32, exact grey patterns ×3N (S1: 1 inside the field).
      binary_scale: (P,) float64, moment = binary_scale · <frame, binary>.
      grey_scale:   (P,) float64, moment = grey_scale · <frame, grey_weights>.
    """

    n: int
    binary: np.ndarray
    grey_weights: np.ndarray
    binary_scale: np.ndarray
    grey_scale: np.ndarray
    names: tuple[str, ...] = field(default=PATTERN_NAMES)

    @property
    def count(self) -> int:
        return self.binary.shape[0]

    @property
    def grey(self) -> np.ndarray:
        """The grey patterns as float64 values S (S2 = x/N, S3 = y/N; 0 outside the field)."""
        g = self.grey_weights.astype(np.float64)
        g[1:] /= geo.SUPER * self.n
        return g

    def packed(self) -> np.ndarray:
        """The binary patterns bit-packed as ALP_DATA_BINARY_TOPDOWN, (P, 768, 128) uint8."""
        return geo.pack_binary(self.binary)

    def weights(self, encoding: str) -> tuple[np.ndarray, np.ndarray]:
        """(patterns, scale) for an encoding: "dithered" (binary) or "grey" (exact weights)."""
        if encoding == "dithered":
            return self.binary, self.binary_scale
        if encoding == "grey":
            return self.grey_weights, self.grey_scale
        raise ValueError(f"pattern encoding must be 'dithered' or 'grey', got {encoding!r}")


def moment_patterns(n: int = geo.GRID_N) -> PatternSet:
    """Build S1–S3 for the standard 256-grid on the 768 × 1024 DMD (cached per process)."""
    if n != geo.GRID_N:
        raise ValueError(f"the moment grid is fixed at N = {geo.GRID_N} (3×3 mirrors on 768 rows)")
    return _build_moment_patterns(n)


def _dithered(n: int) -> tuple[np.ndarray, np.ndarray]:
    """(binary, grey weights), each (3, 768, 1024): S1–S3 upsampled, dithered and exact."""
    grids = grid_patterns(n)
    binary = []
    weights = []
    for grid in grids:
        up = upsample(grid)
        thirds = up * (geo.SUPER * n)
        exact = np.rint(thirds)
        deviation = np.abs(thirds - exact).max() if grid.min() != grid.max() else 0.0
        if deviation > _LINEARITY_TOL * geo.SUPER * n:
            raise RuntimeError(f"bicubic upsampling is not linear to {_LINEARITY_TOL}: {deviation}")
        binary.append(place_on_dmd(floyd_steinberg(up)))  # uint8 0/1
        weights.append(place_on_dmd(exact.astype(np.int32)))
    weights[0] = place_on_dmd(np.ones((geo.FIELD_ROWS, geo.FIELD_COLS), np.int32))
    return np.stack(binary), np.stack(weights)


@functools.cache
def _build_moment_patterns(n: int) -> PatternSet:
    # dithered once per machine and version (contracts.patterns.cache), not once per process
    binary_arr, weight_arr = cache.load_or_make(n, _dithered)
    for a in (binary_arr, weight_arr):
        a.setflags(write=False)
    return PatternSet(
        n=n,
        binary=binary_arr,
        grey_weights=weight_arr,
        binary_scale=np.array([1.0, n, n]),
        grey_scale=np.array([1.0, 1 / geo.SUPER, 1 / geo.SUPER]),
    )
