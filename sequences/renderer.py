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

import threading
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np
from dmdbench.contracts import geometry
from dmdbench.contracts.limits import STREAM_CHUNK_FRAMES
from dmdbench.sequences import measure, raster
from dmdbench.sequences.frames import ChunkedFrames, RowRuns
from dmdbench.sequences.scene import Scene, SceneError, SceneObject, load_scene
from dmdbench.sequences.sequence import Sequence
from dmdbench.sequences.shapes import ROW_SPAN_SHAPES

_CHUNK_SAMPLES = 1 << 21
_RUNS_KEPT_BYTES = 192 << 20
_MEASURE_THREADS = 2
_RASTER_BLOCK = 1 << 16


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


def _coverage(obj: SceneObject, rows0, cols0, x_px, y_px, theta, size_rc, ss,
              step=None) -> np.ndarray:
    """brightness·coverage (n, rows, cols) float64 of the object over each frame's box;
    ``step`` (n, 1) is the subsample pitch in px of each frame's group (_ObjectPlan; None:
    the first frame's)."""
    n_rows, n_cols = size_rc
    n = len(rows0)
    sub_rows = rows0[:, None] + _subsample_offsets(n_rows, ss)[None, :]
    sub_cols = cols0[:, None] + _subsample_offsets(n_cols, ss)[None, :]
    xs, _ = geometry.mirror_to_moment(0.0, sub_cols)
    _, ys = geometry.mirror_to_moment(sub_rows, 0.0)
    dx = xs - x_px[:, None]
    dy = ys - y_px[:, None]
    if isinstance(obj.shape, ROW_SPAN_SHAPES):
        lo, hi = obj.shape.row_span_px(dy, theta[:, None])
        if step is None:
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


@dataclass(frozen=True)
class _ObjectPlan:
    """Where one object is drawn in every frame: its box (the same size in every frame, the
    largest the object needs), each frame's box origin, position and angle, and the subsample
    pitch ``step_px`` of each frame. Frames are worked in groups of ``group`` (as many as
    _CHUNK_SAMPLES subsamples allow); the pitch is measured on each group's first frame, so a
    frame's coverage does not depend on which chunk of frames it is rendered in."""

    obj: SceneObject
    size_rc: tuple[int, int]
    rows0: np.ndarray
    cols0: np.ndarray
    x_px: np.ndarray
    y_px: np.ndarray
    theta: np.ndarray
    step_px: np.ndarray
    group: int


def _plan_object(obj: SceneObject, t_us: np.ndarray, ss: int, binary: bool) -> _ObjectPlan:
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
    group = max(1, _CHUNK_SAMPLES // (size_rc[0] * size_rc[1] * ss * ss))
    offsets = _subsample_offsets(size_rc[1], ss)
    first = np.arange(0, len(t_us), group)
    x_first, _ = geometry.mirror_to_moment(0.0, cols0[first, None] + offsets[[0, -1]][None, :])
    dx = x_first - x_px[first, None]
    step = (dx[:, 1] - dx[:, 0]) / (len(offsets) - 1)
    step_px = np.repeat(step, group)[:len(t_us)]
    return _ObjectPlan(obj, size_rc, rows0, cols0, x_px, y_px, theta, step_px, group)


def _draw_chunk(out: np.ndarray, plan: _ObjectPlan, k0: int, ss: int, binary: bool) -> None:
    """Composite one object into frames [k0, k0 + len(out)) (packed binary or uint8, in
    place), group by group."""
    size_rc, k1 = plan.size_rc, k0 + len(out)
    for g0 in range(k0 - k0 % plan.group, k1, plan.group):
        ks = np.arange(max(g0, k0), min(g0 + plan.group, k1))
        value = _coverage(plan.obj, plan.rows0[ks], plan.cols0[ks], plan.x_px[ks],
                          plan.y_px[ks], plan.theta[ks], size_rc, ss, plan.step_px[ks, None])
        rows = plan.rows0[ks, None, None] + np.arange(size_rc[0])[None, :, None]
        local = (ks - k0)[:, None, None]
        if binary:
            cols = plan.cols0[ks, None, None] // 8 + np.arange(size_rc[1] // 8)[None, None, :]
            out[local, rows, cols] |= geometry.pack_binary(value >= 0.5)
        else:
            cols = plan.cols0[ks, None, None] + np.arange(size_rc[1])[None, None, :]
            grey = np.rint(np.minimum(value, 1.0) * 255.0).astype(np.uint8)
            out[local, rows, cols] = np.maximum(out[local, rows, cols], grey)


@dataclass(frozen=True)
class _RowRuns:
    """The lit mirrors of frames [k0, k0 + n) of one convex object, row by row of its box
    (box coordinates): a core run [a, b) of fully covered mirrors where ``core_lit``, and the
    partly covered mirrors that are lit, (``edge_fr``: frame·rows + row, ``edge_c``: column)."""

    n: int
    rows: int
    core_a: np.ndarray
    core_b: np.ndarray
    core_lit: np.ndarray
    edge_fr: np.ndarray
    edge_c: np.ndarray

    @property
    def nbytes(self) -> int:
        return sum(a.nbytes for a in (self.core_a, self.core_b, self.core_lit, self.edge_fr,
                                      self.edge_c))


def _frame_terms(plan: _ObjectPlan, ks: np.ndarray, ss: int):
    """(dx0 (n, 1), step (n, 1)) of frames ``ks``: the x of each box's first subsample column
    minus the object's x, and the subsample pitch, in px."""
    first_col = plan.cols0[ks] + _subsample_offsets(plan.size_rc[1], ss)[0]
    xs0, _ = geometry.mirror_to_moment(0.0, first_col)
    return (xs0 - plan.x_px[ks])[:, None], plan.step_px[ks, None]


def _row_runs(plan: _ObjectPlan, k0: int, k1: int, ss: int) -> _RowRuns:
    """The binary coverage of frames [k0, k1) as row runs, bit for bit what _coverage gives
    (value = brightness·count/ss² >= 0.5), at the cost of the box's rows and its edge
    mirrors instead of all its mirrors.

    A mirror's count is Σ_s |[j_lo_s, j_hi_s] ∩ [c·ss, c·ss + ss − 1]| over its subsample
    rows s. Mirrors inside every non-empty subsample row's span (the core) count ss per such
    row; mirrors outside all of them count 0; only those in between are counted one by one."""
    obj, (n_rows, n_cols) = plan.obj, plan.size_rc
    ks = np.arange(k0, k1)
    n, limit = len(ks), n_cols * ss
    sub_rows = plan.rows0[ks, None] + _subsample_offsets(n_rows, ss)[None, :]
    _, ys = geometry.mirror_to_moment(sub_rows, 0.0)
    dx0, step = _frame_terms(plan, ks, ss)
    # subsample rows s major: (ss, n·rows), so the reductions over s are elementwise
    dy = (ys - plan.y_px[ks, None]).reshape(n, n_rows, ss).transpose(2, 0, 1)
    lo, hi = obj.shape.row_span_px(dy, plan.theta[None, ks, None])
    j_lo = np.clip(np.ceil((lo - dx0[None]) / step[None]), 0, limit).astype(np.int32)
    j_hi = np.clip(np.floor((hi - dx0[None]) / step[None]), -1, limit - 1).astype(np.int32)
    j_lo, j_hi = j_lo.reshape(ss, n * n_rows), j_hi.reshape(ss, n * n_rows)
    full = j_hi >= j_lo
    k = full.sum(axis=0, dtype=np.int32)
    lo_min = np.where(full, j_lo, limit).min(axis=0) // ss
    lo_max = -(-np.where(full, j_lo, -1).max(axis=0) // ss)
    hi_min = (np.where(full, j_hi, limit).min(axis=0) + 1) // ss
    end = np.where(k > 0, np.where(full, j_hi, -1).max(axis=0) // ss + 1, lo_min)
    has_core = (k > 0) & (lo_max < hi_min)
    scale = obj.brightness / (ss * ss)
    core_lit = has_core & ((ss * k).astype(np.float64) * scale >= 0.5)
    left_end = np.where(has_core, lo_max, end)
    starts = np.stack([lo_min, hi_min], axis=1).ravel()
    widths = np.stack([np.where(k > 0, left_end - lo_min, 0),
                       np.where(has_core, end - hi_min, 0)], axis=1).ravel()
    seg = np.repeat(np.arange(len(widths)), widths)
    offset = np.arange(len(seg)) - np.repeat(np.cumsum(widths) - widths, widths)
    edge_c = starts[seg] + offset
    edge_fr = seg // 2
    first = edge_c * ss
    count = np.zeros(len(edge_c), np.int32)
    for s in range(ss):  # exact integer counts, one subsample row at a time
        count += np.maximum(np.minimum(j_hi[s, edge_fr], first + (ss - 1))
                            - np.maximum(j_lo[s, edge_fr], first) + 1, 0)
    lit = count.astype(np.float64) * scale >= 0.5
    shape = (n, n_rows)  # compact: runs may be kept between the measuring and drawing passes
    return _RowRuns(n, n_rows, lo_max.reshape(shape).astype(np.int16),
                    hi_min.reshape(shape).astype(np.int16), core_lit.reshape(shape),
                    edge_fr[lit].astype(np.int32), edge_c[lit].astype(np.int16))


def _runs_packed(runs: _RowRuns, plan: _ObjectPlan, k0: int, out: np.ndarray) -> None:
    """Write the runs of frames [k0, k0 + n) into ``out`` (n, 768, 128) packed bytes."""
    n_bytes = plan.size_rc[1] // 8
    a = np.where(runs.core_lit, runs.core_a, 0)[..., None]
    b = np.where(runs.core_lit, runs.core_b, 0)[..., None]
    j = (np.arange(n_bytes, dtype=np.int32) * 8)[None, None, :]
    p, q = np.clip(a - j, 0, 8), np.clip(b - j, 0, 8)
    box = (np.right_shift(0xFF, p) & ~np.right_shift(0xFF, q)).astype(np.int64).ravel()
    where = runs.edge_fr * n_bytes + runs.edge_c // 8
    bits = np.left_shift(1, 7 - runs.edge_c % 8)
    box += np.bincount(where, weights=bits, minlength=box.size).astype(np.int64)
    box = box.astype(np.uint8).reshape(runs.n, runs.rows, n_bytes)
    for i in range(runs.n):
        r0, b0 = plan.rows0[k0 + i], plan.cols0[k0 + i] // 8
        out[i, r0:r0 + runs.rows, b0:b0 + n_bytes] = box[i]


def _truth_maps() -> np.ndarray:
    """(3, 768, 1024) int64: 1, 3x and 9x² of each mirror inside the moment field, 0 outside,
    the same on every row. Summed over a frame's lit mirrors row by row, with each row's sums
    also weighted by its 3y and 9y², they give its light, centroid and second moments."""
    x3, _ = geometry.moment_axes_thirds()
    in_field = np.zeros(geometry.DMD_COLS, np.int64)
    in_field[geometry.FIELD[1]] = 1
    cols = np.stack([in_field * x3**p for p in range(3)])
    return np.broadcast_to(cols[:, None, :], (3, geometry.DMD_ROWS, geometry.DMD_COLS))


def _runs_frames(runs: _RowRuns, plan: _ObjectPlan, k0: int):
    """(sums (n, 6) int64, box (n, 4)) of frames [k0, k0 + n) from their runs: Σ 1, 3x, 9x²,
    3y, 9y², 9xy over each frame's lit mirrors in the field, and the box rows [first, end) and
    columns [first, end) its lit mirrors take (raster.BIG, −1, raster.BIG, −1 when dark): what
    raster.lit_sums gives on the device with _truth_maps and ``truth``."""
    n, n_rows = runs.n, runs.rows
    ks = np.arange(k0, k0 + n)
    cols0 = plan.cols0[ks]
    x_maps = _truth_maps()[:, 0]  # 1, 3x, 9x² (in the field), the same on every row
    prefix = [np.concatenate([[0], np.cumsum(m)]) for m in x_maps]
    lit = runs.core_lit
    a = np.where(lit, runs.core_a + cols0[:, None], 0)
    b = np.where(lit, runs.core_b + cols0[:, None], 0)
    edge_col = runs.edge_c + cols0[runs.edge_fr // n_rows]
    row_sums = np.empty((3, n, n_rows), np.int64)
    for p in range(3):
        row_sums[p] = prefix[p][b] - prefix[p][a]
        row_sums[p] += np.bincount(runs.edge_fr, weights=x_maps[p][edge_col],
                                   minlength=n * n_rows).reshape(n, n_rows).astype(np.int64)
    _, y3 = geometry.moment_axes_thirds()
    y = y3[plan.rows0[ks, None] + np.arange(n_rows)[None, :]]
    sums = np.stack([row_sums[0].sum(axis=1), row_sums[1].sum(axis=1),
                     row_sums[2].sum(axis=1), (row_sums[0] * y).sum(axis=1),
                     (row_sums[0] * y * y).sum(axis=1), (row_sums[1] * y).sum(axis=1)], 1)
    first = np.where(lit, runs.core_a, raster.BIG).astype(np.int64).ravel()
    last = np.where(lit, runs.core_b, -1).astype(np.int64).ravel()
    if len(runs.edge_fr):  # edges come row by row (sorted): reduce each row's run of them
        starts = np.flatnonzero(np.r_[True, runs.edge_fr[1:] != runs.edge_fr[:-1]])
        where = runs.edge_fr[starts]
        first[where] = np.minimum(first[where], np.minimum.reduceat(runs.edge_c, starts))
        last[where] = np.maximum(last[where], np.maximum.reduceat(runs.edge_c, starts) + 1)
    first, last = first.reshape(n, n_rows), last.reshape(n, n_rows)
    row_lit = last >= 0
    any_lit = row_lit.any(axis=1)
    box = np.stack([np.where(any_lit, np.argmax(row_lit, axis=1), raster.BIG),
                    np.where(any_lit, n_rows - np.argmax(row_lit[:, ::-1], axis=1), -1),
                    first.min(axis=1), last.max(axis=1)], axis=1)
    return sums, box


def _frames_truth(sums, box, plan: _ObjectPlan, k0: int, bbox, truth, second, light) -> None:
    """bbox (as measure.lit_bbox), centroid, second moments and light in the field (as
    measure.truth_centroids, truth_second_moments and field_light: the same integer sums and
    divisions) of frames [k0, k0 + n), into the (F, ·) arrays given, from each frame's sums
    Σ 1, 3x, 9x², 3y, 9y², 9xy over its lit mirrors in the field and the box rows and columns
    they take."""
    n = len(sums)
    ks = np.arange(k0, k0 + n)
    total, sx, sxx, sy, syy, sxy = (sums[:, p] for p in range(6))
    with np.errstate(invalid="ignore", divide="ignore"):
        cx = sx / (geometry.SUPER * total)
        cy = sy / (geometry.SUPER * total)
    dark = total == 0
    light[ks] = total
    truth[ks] = np.where(dark[:, None], np.nan, np.stack([cx, cy], axis=1))
    second[ks] = np.nan
    # central moments N·Σx² − (Σx)² over (3N)², as measure.truth_second_moments: in int64
    # (a binary field has N <= 768², 3x, 3y <= 769, so N·Σx² < 2.1e17 cannot overflow) and
    # divided in float64 where numerator and denominator are below 2^53 (then exact, so the
    # quotient is the correctly rounded one Python's int division gives); else in Python ints
    norm = geometry.SUPER**2 * total * total
    nums = np.stack([total * sxx - sx * sx, total * syy - sy * sy, total * sxy - sx * sy], 1)
    small = (~dark & (norm < 2**53) & (np.abs(nums) < 2**53).all(axis=1))
    with np.errstate(invalid="ignore", divide="ignore"):
        second[ks[small]] = nums[small].astype(np.float64) / norm[small, None].astype(np.float64)
    for i in np.flatnonzero(~dark & ~small):
        t, ssx, ssy = int(total[i]), int(sx[i]), int(sy[i])
        norm_i = geometry.SUPER**2 * t * t
        second[k0 + i] = ((t * int(sxx[i]) - ssx * ssx) / norm_i,
                          (t * int(syy[i]) - ssy * ssy) / norm_i,
                          (t * int(sxy[i]) - ssx * ssy) / norm_i)
    lit = box[:, 1] >= 0
    rows0, cols0 = plan.rows0[ks], plan.cols0[ks]
    out = np.stack([rows0 + box[:, 0], rows0 + box[:, 1], cols0 + box[:, 2], cols0 + box[:, 3]],
                   axis=1)
    bbox[ks] = np.where(lit[:, None], out, 0)


class _Rendering:
    """Frames [k0, k1) of a scene on demand (``frames``), and in one pass over them the
    bbox, truth and second moments of every frame (``measure``). The row runs measured are
    kept, up to _RUNS_KEPT_BYTES, for the first drawing of their chunk (then dropped), so a
    run draws each chunk without computing its runs twice; past that bound they are made
    again: memory stays bounded whatever the sequence's length."""

    def __init__(self, scene: Scene):
        self.scene = scene
        self.binary = scene.encoding == "binary"
        self.packing = "alp_binary_topdown" if self.binary else "uint8"
        t_us = scene.frame_times_us()
        for i, obj in enumerate(scene.objects):
            _check_finite(scene, i, obj, t_us)
        self.plans = [_plan_object(o, t_us, scene.supersample, self.binary)
                      for o in scene.objects]
        self.runs = (self.binary and len(self.plans) == 1
                     and isinstance(self.plans[0].obj.shape, ROW_SPAN_SHAPES))
        # the runs summed on the OpenCL device from the pose (sequences.raster), where it can
        self.raster = self.runs and raster.available(self.plans[0].obj, scene.supersample)
        self._kept: dict[tuple[int, int], _RowRuns] = {}
        self._kept_bytes = 0
        self._lock = threading.Lock()

    def _keep(self, k0: int, k1: int, runs: _RowRuns) -> None:
        with self._lock:
            if self._kept_bytes + runs.nbytes <= _RUNS_KEPT_BYTES:
                self._kept[k0, k1] = runs
                self._kept_bytes += runs.nbytes

    def _runs_of(self, k0: int, k1: int) -> _RowRuns:
        with self._lock:
            runs = self._kept.pop((k0, k1), None)
            if runs is not None:
                self._kept_bytes -= runs.nbytes
        return runs if runs is not None else _row_runs(self.plans[0], k0, k1,
                                                       self.scene.supersample)

    def frames(self, k0: int, k1: int) -> np.ndarray:
        out = np.zeros((k1 - k0, geometry.DMD_ROWS, measure.frame_width(self.packing)),
                       np.uint8)
        ss = self.scene.supersample
        if self.runs:
            _runs_packed(self._runs_of(k0, k1), self.plans[0], k0, out)
            return out
        for plan in self.plans:
            _draw_chunk(out, plan, k0, ss, self.binary)
        return out

    def row_runs(self, k0: int, k1: int) -> RowRuns:
        """Frames [k0, k1) as sequences.frames.RowRuns (mirror coordinates)."""
        runs, plan = self._runs_of(k0, k1), self.plans[0]
        ks = np.arange(k0, k1)
        cols0 = plan.cols0[ks, None].astype(np.int64)
        frame = runs.edge_fr // runs.rows
        return RowRuns(runs.n, plan.rows0[ks, None] + np.arange(runs.rows)[None, :],
                       runs.core_a + cols0, runs.core_b + cols0, runs.core_lit, frame,
                       plan.rows0[k0 + frame] + runs.edge_fr % runs.rows,
                       runs.edge_c + cols0[frame, 0])

    def measure(self):
        """(bbox (F, 4) int32, truth (F, 2), second moments (F, 3), light in the field (F,))
        of every frame, chunk by chunk on two threads (numpy releases the GIL; each chunk fills
        its own rows)."""
        n = self.scene.frames
        bbox = np.zeros((n, 4), np.int32)
        truth, second = np.full((n, 2), np.nan), np.full((n, 3), np.nan)
        light = np.zeros(n)

        def one(k0: int) -> None:
            k1 = min(k0 + STREAM_CHUNK_FRAMES, n)
            if self.runs:
                runs = _row_runs(self.plans[0], k0, k1, self.scene.supersample)
                sums, box = _runs_frames(runs, self.plans[0], k0)
                _frames_truth(sums, box, self.plans[0], k0, bbox, truth, second, light)
                self._keep(k0, k1, runs)
                return
            (bbox[k0:k1], truth[k0:k1], second[k0:k1],
             light[k0:k1]) = _measured(self.frames(k0, k1), self.packing)

        if self.raster:
            plan, ss = self.plans[0], self.scene.supersample
            maps, offsets = raster.WeightMaps(_truth_maps()), _subsample_offsets(plan.size_rc[0],
                                                                                  ss)
            for k0 in range(0, n, _RASTER_BLOCK):  # blocks: the sums' memory stays bounded
                k1 = min(k0 + _RASTER_BLOCK, n)
                sums, box = raster.lit_sums(plan, k0, k1, ss, maps, offsets, _frame_terms,
                                            truth=True)
                _frames_truth(sums, box, plan, k0, bbox, truth, second, light)
            return bbox, truth, second, light
        with ThreadPoolExecutor(_MEASURE_THREADS) as pool:
            list(pool.map(one, range(0, n, STREAM_CHUNK_FRAMES)))
        return bbox, truth, second, light

    def lit_sums(self, weights) -> np.ndarray:
        """(F, P) int64: Σ of each integer weight map (P, 768, 1024) over every frame's lit
        mirrors, exact, from the device without drawing a frame (the renderer's raster)."""
        plan, ss = self.plans[0], self.scene.supersample
        sums, _box = raster.lit_sums(plan, 0, self.scene.frames, ss, raster.WeightMaps(weights),
                                     _subsample_offsets(plan.size_rc[0], ss), _frame_terms)
        return sums


def _measured(frames: np.ndarray, packing: str):
    """(bbox, truth, second moments, light in the field) of rendered frames, by
    sequences.measure."""
    bbox = measure.lit_bbox(frames, packing)
    return (bbox, measure.truth_centroids(frames, packing, bbox),
            measure.truth_second_moments(frames, packing, bbox),
            measure.field_light(frames, packing, bbox))


def render(scene, *, materialize: bool = False) -> Sequence:
    """Render a :class:`Scene` (or a scene TOML path) into a :class:`Sequence` whose frames
    are made chunk by chunk as they are read (sequences.frames.ChunkedFrames); the bbox and
    the truth are measured in one pass now. A scene drawn mirror by mirror (not by row runs:
    several objects, sprites, grey) whose frames fit in _RUNS_KEPT_BYTES is drawn once into
    an ndarray instead. ``materialize``: the frames as one ndarray."""
    if not isinstance(scene, Scene):
        scene = load_scene(scene)
    rendering = _Rendering(scene)
    width = measure.frame_width(rendering.packing)
    if not rendering.runs and scene.frames * geometry.DMD_ROWS * width <= _RUNS_KEPT_BYTES:
        # drawn mirror by mirror and small: drawn once and held, not drawn again per read
        frames = np.concatenate([rendering.frames(k0, min(k0 + STREAM_CHUNK_FRAMES,
                                                          scene.frames))
                                 for k0 in range(0, scene.frames, STREAM_CHUNK_FRAMES)])
        bbox, truth, second, light = _measured(frames, rendering.packing)
    else:
        bbox, truth, second, light = rendering.measure()
        frames = ChunkedFrames(scene.frames, width, rendering.frames,
                               row_runs=rendering.row_runs if rendering.runs else None,
                               lit_sums=rendering.lit_sums if rendering.raster else None)
    if materialize:
        frames = np.asarray(frames)
    return Sequence(frames=frames, packing=rendering.packing,
                    frame_period_ns=scene.frame_period_ns, truth_centroid_grid=truth,
                    bbox=bbox, scene=scene.text, source=scene.source,
                    truth_second_moments=second, field_light=light)
