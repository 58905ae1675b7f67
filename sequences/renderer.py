"""Render a Scene into the frames DMD 1 shows, with the ground truth measured from them.

Frame k shows every object where it stands at the frame's mid time t_k = (k + 0.5)·period.
Each object's centre goes moment → mirror through contracts.geometry.moment_to_mirror (1 px = 3
mirrors) and the object is rasterised only inside a box around it, the same size in every
frame (the largest the object needs), placed per frame and clamped inside the DMD, so parts
off the DMD are clipped. Coverage of mirror m is the fraction of its s × s subsamples
(``supersample`` s) inside the shape, weighted by the sprite's grey level:

    value_m = brightness · coverage_m
    uint8:  pixel = round(255 · min(1, value_m))        binary: lit ⇔ value_m >= 0.5

Convex shapes count each mirror's subsamples from the span the shape cuts out of each
subsample row (the same count as testing every subsample, s times less work); sprites test
each subsample. Objects combine by the maximum (light does not occlude). Binary boxes are
8-column aligned and packed with contracts.geometry.pack_binary, so the whole sequence is rendered
packed ((F, 768, 128) uint8); vectorised over frames in chunks of bounded memory.
"""

from __future__ import annotations

import numpy as np

from contracts import geometry
from sequences import measure
from sequences.scene import Scene, SceneError, SceneObject, load_scene
from sequences.sequence_file import Sequence

_CHUNK_SAMPLES = 1 << 21


def _box_size(half_mirrors: float, limit: int, align: int) -> int:
    """Mirrors a box needs along one axis for an object of that half extent (+ alignment)."""
    size = int(np.ceil(2.0 * half_mirrors)) + 2 + align - 1
    return min(limit, -(-size // align) * align)


def _box_origins(center: np.ndarray, half_mirrors: float, size: int, limit: int, align: int):
    """First mirror of each frame's box: covers every mirror the object touches, aligned to
    ``align`` and clamped inside [0, limit)."""
    first = np.ceil(center - half_mirrors - 0.5)
    first = np.floor(first / align) * align
    return np.clip(np.nan_to_num(first), 0, limit - size).astype(np.int64)


def _subsample_offsets(size: int, supersample: int) -> np.ndarray:
    """Fractional mirror offsets of the subsamples of ``size`` mirrors, (size·supersample,)."""
    sub = (np.arange(supersample) + 0.5) / supersample - 0.5
    return (np.arange(size)[:, None] + sub[None, :]).ravel()


def _span_counts(lo, hi, dx0, step, n_cols: int, ss: int) -> np.ndarray:
    """Subsamples per mirror inside [lo, hi] along each subsample row.

    Subsample columns sit at dx0 + j·step (j = 0 .. n_cols·ss − 1); lo, hi, dx0 are (n, rows·ss)
    and (n, 1). Returns (n, rows·ss, n_cols) int32, equal to testing every subsample."""
    limit = n_cols * ss
    j_lo = np.clip(np.ceil((lo - dx0) / step), 0, limit).astype(np.int32)
    j_hi = np.clip(np.floor((hi - dx0) / step), -1, limit - 1).astype(np.int32)
    first = (np.arange(n_cols, dtype=np.int32) * ss)[None, None, :]
    count = (np.minimum(j_hi[..., None], first + (ss - 1))
             - np.maximum(j_lo[..., None], first) + 1)
    return np.maximum(count, 0)


def _coverage(obj: SceneObject, rows0, cols0, x_px, y_px, theta, size_rc, ss) -> np.ndarray:
    """brightness·coverage (n, rows, cols) float64 of the object over each frame's box."""
    n_rows, n_cols = size_rc
    n = len(rows0)
    sub_rows = rows0[:, None] + _subsample_offsets(n_rows, ss)[None, :]
    sub_cols = cols0[:, None] + _subsample_offsets(n_cols, ss)[None, :]
    xs, _ = geometry.mirror_to_moment(0.0, sub_cols)
    _, ys = geometry.mirror_to_moment(sub_rows, 0.0)
    dx = xs - x_px[:, None]
    dy = ys - y_px[:, None]
    if hasattr(obj.shape, "row_span_px"):
        lo, hi = obj.shape.row_span_px(dy, theta[:, None])
        step = (dx[0, -1] - dx[0, 0]) / (dx.shape[1] - 1)
        counts = _span_counts(lo, hi, dx[:, :1], step, n_cols, ss)
        counts = counts.reshape(n, n_rows, ss, n_cols).sum(axis=2, dtype=np.float64)
    else:
        c, s = np.cos(theta)[:, None, None], np.sin(theta)[:, None, None]
        dx, dy = dx[:, None, :], dy[:, :, None]
        value = obj.shape.value(dx * c + dy * s, dy * c - dx * s)
        counts = value.reshape(n, n_rows, ss, n_cols, ss).sum(axis=(2, 4), dtype=np.float64)
    return counts * (obj.brightness / (ss * ss))


def _check_finite(scene: Scene, index: int, obj: SceneObject, t_us: np.ndarray) -> None:
    """Refuse an object whose mirror position or angle is not finite at some frame time (an
    overflow, or an ill-conditioned spline): it would be drawn from garbage coordinates."""
    with np.errstate(over="ignore", invalid="ignore"):
        path = geometry.moment_to_mirror(*obj.trajectory.at(t_us))
        moved = geometry.moment_to_mirror(*obj.position_px(t_us))
        theta = obj.angle_rad(t_us)
    for field, values in (("trajectory", path), ("vibration", moved),
                          ("spin_deg_per_ms", (theta,))):
        bad = np.flatnonzero(~np.logical_and.reduce([np.isfinite(v) for v in values]))
        if bad.size:
            raise SceneError(scene.source, f"objects[{index}].{field}",
                             f"not finite at t = {t_us[bad[0]]:g} µs (an overflow, or "
                             "waypoints too close in time); use smaller speeds, amplitudes "
                             "or spin, or waypoints further apart")


def _draw_object(frames: np.ndarray, obj: SceneObject, t_us: np.ndarray, ss: int,
                 binary: bool) -> None:
    """Composite one object into all frames (packed binary or uint8, in place)."""
    align = 8 if binary else 1
    x_px, y_px = obj.position_px(t_us)
    theta = obj.angle_rad(t_us)
    hx_px, hy_px = obj.shape.half_extent_px(theta)
    half_r, half_c = float(hy_px.max()) * geometry.SUPER, float(hx_px.max()) * geometry.SUPER
    size_rc = (_box_size(half_r, geometry.DMD_ROWS, 1),
               _box_size(half_c, geometry.DMD_COLS, align))
    row_c, col_c = geometry.moment_to_mirror(x_px, y_px)
    rows0 = _box_origins(row_c, half_r, size_rc[0], geometry.DMD_ROWS, 1)
    cols0 = _box_origins(col_c, half_c, size_rc[1], geometry.DMD_COLS, align)
    step = max(1, _CHUNK_SAMPLES // (size_rc[0] * size_rc[1] * ss * ss))
    for k0 in range(0, len(t_us), step):
        ks = np.arange(k0, min(k0 + step, len(t_us)))
        value = _coverage(obj, rows0[ks], cols0[ks], x_px[ks], y_px[ks], theta[ks], size_rc, ss)
        rows = rows0[ks, None, None] + np.arange(size_rc[0])[None, :, None]
        if binary:
            cols = cols0[ks, None, None] // 8 + np.arange(size_rc[1] // 8)[None, None, :]
            idx = (ks[:, None, None], rows, cols)
            frames[idx] |= geometry.pack_binary(value >= 0.5)
        else:
            cols = cols0[ks, None, None] + np.arange(size_rc[1])[None, None, :]
            idx = (ks[:, None, None], rows, cols)
            grey = np.rint(np.minimum(value, 1.0) * 255.0).astype(np.uint8)
            frames[idx] = np.maximum(frames[idx], grey)


def render(scene) -> Sequence:
    """Render a :class:`Scene` (or a scene TOML path) into a :class:`Sequence`."""
    if not isinstance(scene, Scene):
        scene = load_scene(scene)
    packing = "alp_binary_topdown" if scene.encoding == "binary" else "uint8"
    frames = np.zeros((scene.frames, geometry.DMD_ROWS, measure.frame_width(packing)), np.uint8)
    t_us = scene.frame_times_us()
    for i, obj in enumerate(scene.objects):
        _check_finite(scene, i, obj, t_us)
        _draw_object(frames, obj, t_us, scene.supersample, packing == "alp_binary_topdown")
    bbox = measure.lit_bbox(frames, packing)
    truth = measure.truth_centroids(frames, packing, bbox)
    return Sequence(frames=frames, packing=packing, frame_period_ns=scene.frame_period_ns,
                    truth_centroid_grid=truth, bbox=bbox, scene=scene.text, source=scene.source,
                    truth_second_moments=measure.truth_second_moments(frames, packing, bbox))
