"""A PNG preview of a sequence: a montage of frames and the true trajectory, for people.

Tiles are cropped around each frame's lit region (all the same size) with moment-coordinate
axes (x right, y up) and the true centroid marked; below them the true trajectory (x, y) over
the moment field, and x(t), y(t). matplotlib (Agg, no pyplot) is imported only when called.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from contracts import geometry
from contracts.files import atomic_path
from sequences.sequence_file import Sequence

_MIN_TILE_MIRRORS = 48


def _tile_window(bbox_row, size_rc) -> tuple[int, int, int, int]:
    """[r0, r1, c0, c1) of a size_rc window centred on a frame's lit box, inside the DMD."""
    r0, r1, c0, c1 = (int(v) for v in bbox_row)
    if r1 <= r0:  # dark frame: the field centre
        r0 = r1 = geometry.ROW0 + geometry.FIELD_ROWS // 2
        c0 = c1 = geometry.COL0 + geometry.FIELD_COLS // 2
    h, w = size_rc
    top = int(np.clip((r0 + r1 - h) // 2, 0, geometry.DMD_ROWS - h))
    left = int(np.clip((c0 + c1 - w) // 2, 0, geometry.DMD_COLS - w))
    return top, top + h, left, left + w


def _moment_extent(r0: int, r1: int, c0: int, c1: int) -> list[float]:
    """imshow extent [x_left, x_right, y_bottom, y_top] of mirrors [r0, r1) × [c0, c1)."""
    x_left, y_top = geometry.mirror_to_moment(r0 - 0.5, c0 - 0.5)
    x_right, y_bottom = geometry.mirror_to_moment(r1 - 0.5, c1 - 0.5)
    return [float(x_left), float(x_right), float(y_bottom), float(y_top)]


def _draw_tiles(fig, grid, seq: Sequence, ks: np.ndarray, n_cols: int) -> None:
    bbox = seq.bbox if seq.bbox is not None else np.zeros((len(seq), 4), np.int32)
    spans = np.stack([bbox[ks, 1] - bbox[ks, 0], bbox[ks, 3] - bbox[ks, 2]], axis=1)
    side = int(max(_MIN_TILE_MIRRORS, 1.4 * spans.max()))
    size_rc = (min(side, geometry.DMD_ROWS), min(side, geometry.DMD_COLS))
    vmax = 1 if seq.is_binary else 255
    for i, k in enumerate(ks):
        ax = fig.add_subplot(grid[i // n_cols, i % n_cols])
        r0, r1, c0, c1 = _tile_window(bbox[k], size_rc)
        ax.imshow(seq.frame(k)[r0:r1, c0:c1], cmap="gray", vmin=0, vmax=vmax,
                  extent=_moment_extent(r0, r1, c0, c1), origin="upper",
                  interpolation="nearest")
        ax.plot(*seq.truth_centroid_grid[k], "r+", ms=8)
        t_ms = (k + 0.5) * seq.frame_period_ns / 1e6
        ax.set_title(f"k={k}  t={t_ms:.2f} ms", fontsize=7)
        ax.tick_params(labelsize=6)


def _draw_trajectory(fig, grid_xy, grid_t, seq: Sequence, ks: np.ndarray) -> None:
    truth = seq.truth_centroid_grid
    t_ms = (np.arange(len(seq)) + 0.5) * seq.frame_period_ns / 1e6
    ax = fig.add_subplot(grid_xy)
    ax.plot(truth[:, 0], truth[:, 1], lw=0.6)
    ax.plot(truth[ks, 0], truth[ks, 1], "r.", ms=5)
    ax.set(xlim=(0.5, geometry.GRID_N + 0.5), ylim=(0.5, geometry.GRID_N + 0.5), aspect="equal",
           xlabel="x (px)", ylabel="y (px)", title="true centroid over the moment field")
    ax = fig.add_subplot(grid_t)
    ax.plot(t_ms, truth[:, 0], lw=0.6, label="x")
    ax.plot(t_ms, truth[:, 1], lw=0.6, label="y")
    ax.set(xlabel="t (ms)", ylabel="moment px", title="x(t), y(t)")
    ax.legend(fontsize=7)


def write_preview(seq: Sequence, png_path, n_frames: int = 12) -> Path:
    """Write a montage of ``n_frames`` evenly spaced frames plus the true trajectory to PNG."""
    from matplotlib.figure import Figure
    from matplotlib.gridspec import GridSpec

    ks = np.unique(np.linspace(0, len(seq) - 1, max(1, n_frames)).round().astype(np.int64))
    n_cols = min(6, len(ks))
    n_rows = -(-len(ks) // n_cols)
    fig = Figure(figsize=(2.0 * max(n_cols, 4), 2.0 * n_rows + 3.6), dpi=110)
    grid_cols = max(2, n_cols)
    grid = GridSpec(n_rows + 1, grid_cols, figure=fig, height_ratios=[1] * n_rows + [1.9],
                    hspace=0.5, wspace=0.45)
    _draw_tiles(fig, grid, seq, ks, n_cols)
    half = grid_cols // 2
    _draw_trajectory(fig, grid[n_rows, :half], grid[n_rows, half:], seq, ks)
    fig.suptitle(f"{seq.source or 'sequence'}: {len(seq)} frames × "
                 f"{seq.frame_period_ns / 1000:g} µs ({seq.packing})", fontsize=9)
    png_path = Path(png_path)
    with atomic_path(png_path, force=True) as tmp:  # the caller refused an existing file
        fig.savefig(tmp, format="png")
    return png_path
