"""A PNG preview of a sequence: a montage of frames and the true trajectory, for people.

Each tile shows one frame on the whole moment field (x 1..256 right, y 1..256 up, the axes of
every other picture), with the true path of the whole sequence drawn faintly and the frame's
true centroid circled, numbered as its marker on the trajectory below. The frames are picked
one per span of time, by their state (``preview_frames``), not at even steps: a motion whose
period divides the step does not show the same phase in every tile. Below the tiles: the
true trajectory over the moment field and x(t), y(t), the shown frames marked on both.
matplotlib (a Figure, no pyplot, the backend left alone) is imported only when called.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from dmdbench.contracts import geometry
from dmdbench.contracts.files import atomic_path
from dmdbench.sequences.sequence import Sequence

_PATH = {"color": "#17becf", "lw": 0.6}
_CENTROID = {"marker": "o", "ms": 9, "mfc": "none", "mec": "red", "mew": 1.2, "ls": "none"}
_N_COLS = 6


def frame_states(seq: Sequence) -> np.ndarray:
    """(F, 2) or (F, 4): what tells one frame from another in a preview, in moment-grid px:
    the true centroid, and, where the sequence knows its second moments, the shape's
    elongation ((var_x − var_y), 2 cov) / sqrt(var_x + var_y) (zero for a round object; it
    turns with twice the long axis's angle, so a spinning bar's frames differ too)."""
    xy = np.asarray(seq.truth_centroid_grid, dtype=np.float64)
    second = seq.truth_second_moments
    if second is None:
        return xy
    vx, vy, cov = np.asarray(second, dtype=np.float64).T
    size = np.sqrt(np.maximum(vx + vy, 1e-12))
    return np.column_stack([xy, (vx - vy) / size, 2.0 * cov / size])


def preview_frames(states, n_frames: int = 12) -> np.ndarray:
    """The frames a preview shows: one in each of ``n_frames`` equal spans of the sequence,
    the first frame first, then in each span the frame whose state is farthest from every
    frame already chosen (a still object: the span's middle frame).

    Parameters
    ----------
    states : (F, d) array
        Each frame's state (``frame_states``: its true centroid, and its elongation).
    n_frames : int

    Returns
    -------
    (min(F, n_frames),) int64 array, increasing

    Evenly spaced frames alias with a motion whose period divides their step (every tile the
    same phase, the markers on two or three spots); choosing by state inside each span covers
    the whole sequence in time and spreads the tiles over the path and over each period."""
    states = np.asarray(states, dtype=np.float64)
    if len(states) == 0:
        raise ValueError("preview: a sequence of 0 frames has nothing to show")
    states = states.reshape(len(states), -1)
    if len(states) <= n_frames:
        return np.arange(len(states), dtype=np.int64)
    chosen = [0]
    nearest = np.linalg.norm(states - states[0], axis=1)  # to the closest frame chosen
    for span in np.array_split(np.arange(len(states)), max(1, n_frames))[1:]:
        far = nearest[span]
        candidates = span[far >= far.max() - 1e-6]  # ties within a µpx: a still object
        k = int(candidates[np.argmin(np.abs(candidates - span[len(span) // 2]))])
        chosen.append(k)
        nearest = np.minimum(nearest, np.linalg.norm(states - states[k], axis=1))
    return np.asarray(chosen, dtype=np.int64)


def _field_extent() -> list[float]:
    """imshow extent [x_left, x_right, y_bottom, y_top] of the moment field's mirrors."""
    rows, cols = geometry.FIELD
    x_left, y_top = geometry.mirror_to_moment(rows.start - 0.5, cols.start - 0.5)
    x_right, y_bottom = geometry.mirror_to_moment(rows.stop - 0.5, cols.stop - 0.5)
    return [float(x_left), float(x_right), float(y_bottom), float(y_top)]


def _on_the_grid(frame: np.ndarray) -> np.ndarray:
    """The moment field of a (768, 1024) frame as the moment grid sees it: the mean of each
    super-pixel's SUPER × SUPER mirrors (a tile is ~250 px wide: 768 mirrors would only be
    resampled, slowly)."""
    n, s = geometry.GRID_N, geometry.SUPER
    return frame[geometry.FIELD].reshape(n, s, n, s).mean(axis=(1, 3))


def _field_axes(ax) -> None:
    n = geometry.GRID_N
    ax.set(xlim=(0.5, n + 0.5), ylim=(0.5, n + 0.5), aspect="equal")
    ax.set_xticks([1, n // 2, n])
    ax.set_yticks([1, n // 2, n])


def _draw_tiles(axes, seq: Sequence, ks: np.ndarray) -> None:
    truth = seq.truth_centroid_grid
    vmax = 1 if seq.is_binary else 255
    for i, (ax, k) in enumerate(zip(axes, ks, strict=True)):
        ax.imshow(_on_the_grid(seq.frame(k)), cmap="gray", vmin=0, vmax=vmax,
                  extent=_field_extent(), origin="upper", interpolation="nearest")
        ax.plot(truth[:, 0], truth[:, 1], **_PATH, alpha=0.6)
        ax.plot(*truth[k], **_CENTROID)
        t_ms = (k + 0.5) * seq.frame_period_ns / 1e6
        ax.set_title(f"{i + 1}: frame {k}, t = {t_ms:.2f} ms", fontsize=7)
        _field_axes(ax)
        ax.tick_params(labelsize=6)


def _draw_trajectory(ax_xy, ax_t, seq: Sequence, ks: np.ndarray) -> None:
    truth = seq.truth_centroid_grid
    t_ms = (np.arange(len(seq)) + 0.5) * seq.frame_period_ns / 1e6
    ax_xy.plot(truth[:, 0], truth[:, 1], **_PATH, label="true path")
    ax_xy.plot(truth[ks, 0], truth[ks, 1], **_CENTROID, label="frames shown (numbered)")
    numbered: list[np.ndarray] = []
    for i, k in enumerate(ks):  # a number only where it does not sit on an earlier one
        if all(np.hypot(*(truth[k] - q)) > 6.0 for q in numbered):
            numbered.append(truth[k])
            ax_xy.annotate(str(i + 1), truth[k], textcoords="offset points", xytext=(5, 4),
                           fontsize=7, color="red")
    _field_axes(ax_xy)
    ax_xy.set(xlabel="x (moment-grid px)", ylabel="y (moment-grid px, up)",
              title="true centroid over the moment field")
    ax_xy.legend(fontsize=7, loc="upper right")
    ax_t.plot(t_ms, truth[:, 0], lw=0.7, color="#1f77b4", label="x")
    ax_t.plot(t_ms, truth[:, 1], lw=0.7, color="#ff7f0e", label="y")
    for j in range(2):
        ax_t.plot(t_ms[ks], truth[ks, j], **_CENTROID,
                  label="frames shown" if j == 0 else None)
    ax_t.set(xlabel="t (ms)", ylabel="moment-grid px", title="x(t), y(t)")
    ax_t.legend(fontsize=7)


def _new_montage(n_tiles: int):
    """A Figure with ``n_tiles`` tiles, six to a row, and the two trajectory panels below."""
    from matplotlib.figure import Figure

    n_cols = max(2, min(_N_COLS, n_tiles))
    n_rows = -(-n_tiles // n_cols)
    # a fixed grid, not constrained layout: that would cost a second for 14 panels
    fig = Figure(figsize=(2.1 * max(n_cols, 4), 2.25 * n_rows + 3.9))
    grid = fig.add_gridspec(n_rows + 1, n_cols, height_ratios=[1] * n_rows + [1.9],
                            hspace=0.45, wspace=0.35, left=0.06, right=0.98, bottom=0.06,
                            top=0.93)
    tiles = [fig.add_subplot(grid[i // n_cols, i % n_cols]) for i in range(n_tiles)]
    half = n_cols // 2
    return fig, tiles + [fig.add_subplot(grid[n_rows, :half]),
                         fig.add_subplot(grid[n_rows, half:])]


def preview_figure(seq: Sequence, n_frames: int = 12, ax=None):
    """The preview as a matplotlib Figure.

    Parameters
    ----------
    seq : Sequence
    n_frames : int
        How many frames to show (``preview_frames``).
    ax : sequence of Axes, optional
        One per shown frame, then the trajectory's and x(t)'s: ``min(len(seq), n_frames) + 2``
        Axes; None: a new Figure.

    Returns
    -------
    matplotlib.figure.Figure
    """
    ks = preview_frames(frame_states(seq), n_frames)
    if ax is None:
        fig, axes = _new_montage(len(ks))
    else:
        axes = list(np.asarray(ax, dtype=object).ravel())
        if len(axes) != len(ks) + 2:
            raise ValueError(f"preview: ax must be {len(ks) + 2} Axes ({len(ks)} frames and "
                             f"two trajectory panels), got {len(axes)}")
        fig = axes[0].figure
    _draw_tiles(axes[:-2], seq, ks)
    _draw_trajectory(axes[-2], axes[-1], seq, ks)
    if ax is None:
        fig.suptitle(f"{seq.source or 'sequence'}: {len(seq)} frames × "
                     f"{seq.frame_period_ns / 1000:g} µs ({seq.packing}); tiles: the whole "
                     "moment field, ○ the frame's true centroid, the line its true path",
                     fontsize=9)
    return fig


def write_preview(seq: Sequence, png_path, n_frames: int = 12) -> Path:
    """Write ``preview_figure(seq, n_frames)`` to PNG (replacing ``png_path`` atomically: the
    caller refused an existing file)."""
    fig = preview_figure(seq, n_frames)
    png_path = Path(png_path)
    with atomic_path(png_path, force=True) as tmp:
        fig.savefig(tmp, format="png", dpi=110, bbox_inches="tight")
    return png_path
