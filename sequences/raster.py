"""One convex object's frames summed on the OpenCL device from its pose, never drawn.

For every frame of a scene that the renderer draws by row runs (one binary convex object:
sequences/renderer.py), raster.cl computes the row spans from the object's pose, as
renderer._row_runs does in numpy, and sums integer weight maps over the mirrors they light:

    lit_sums(plan, k0, k1, ..., maps) -> (sums (n, P) int64, box (n, 4) int32)

each frame's Σ W_p over its lit mirrors and the box rows and columns they take. The renderer
turns these into the truth (maps 1, 3x, 9x² over the moment field, weighted by 3y row by
row) and the bench into G (maps: the patterns), at the cost of the rows and never of the
mirrors; the frames exist only if something asks to see them.

Exact: the spans are the same IEEE double operations as the numpy reference, in the same order,
without fused multiply-adds (the kernel turns contraction off), so the lit mirrors are the same
bits and the sums the same integers (tests/sequences/test_raster.py, against renderer._row_runs
and sequences.measure). A device without double precision, or a supersample beyond MAX_SS, has
no raster (``available`` is False; ``_STATE["why"]`` keeps the reason): the renderer then stays
on numpy. A process that forks must not hold the context (a forked child would wait forever on
the device's threads): the renderer asks for it only when it renders.

The context is this module's own, made like bench.compute.opencl's (PYOPENCL_CTX if set,
else the first device, never prompting): the sequences layer sits below the bench.
"""

from __future__ import annotations

import threading
from importlib import resources

import numpy as np
from dmdbench.contracts import geometry

MAX_SS = 16
"""The largest supersample the kernel takes (a scene's own bound, sequences.scene)."""
LAUNCH_FRAMES = 4096
"""Frames per launch (each launch's host arrays are a few per frame)."""
LOCAL_FRAMES = 8
KERNEL_SHAPES = {"Disk": 0, "Rectangle": 1, "Ellipse": 2}
BIG = 32767

_LOCK = threading.Lock()
_STATE: dict = {}


def _context():
    """(pyopencl, context, queue) or None with the reason in _STATE['why']."""
    with _LOCK:
        if "ctx" not in _STATE:
            _STATE["ctx"] = None
            try:
                import pyopencl as cl

                ctx = cl.create_some_context(interactive=False)
                device = ctx.devices[0]
                if "cl_khr_fp64" not in device.extensions.split():
                    _STATE["why"] = f"{device.name.strip()} has no double precision"
                else:
                    _STATE["ctx"] = (cl, ctx, cl.CommandQueue(ctx))
            except Exception as exc:  # no platform, no device, no ICD: numpy renders
                _STATE["why"] = f"no OpenCL device ({exc})"
        return _STATE["ctx"]


def use_device(on: bool) -> bool:
    """Let the renderer use the OpenCL device (the default) or not (``dmdbench ... --backend
    numpy``: a run that asks for numpy touches no OpenCL device at all); returns the setting
    it replaces, for the caller to put back."""
    was = not _STATE.get("off")
    _STATE["off"] = not on
    return was


def available(obj=None, supersample: int = 4) -> bool:
    """Whether the device can sum this object's frames (a convex shape, supersample <= MAX_SS,
    an OpenCL device with double precision, not turned off by ``use_device``)."""
    if _STATE.get("off") or (obj is not None and type(obj.shape).__name__ not in KERNEL_SHAPES):
        return False
    return supersample <= MAX_SS and _context() is not None


def lanes(ss: int) -> int:
    """Vector lanes that hold a mirror row's ss subsample rows (raster.cl's VW)."""
    return next(w for w in (2, 4, 8, 16) if w >= ss)


def _program(shape: int, ss: int, maps: WeightMaps, truth: bool):
    n_maps = maps.count
    key = (shape, ss, n_maps, maps.wide, maps.rows, truth)  # a tuple: no other key is one
    cl, ctx, _ = _context()
    with _LOCK:
        if key not in _STATE:
            source = resources.files(__package__).joinpath("raster.cl").read_text()
            defines = {"SHAPE": shape, "SS": ss, "VW": lanes(ss), "N_MAPS": n_maps,
                       "GRID_N": geometry.GRID_N,
                       "ROW0": geometry.ROW0, "SUPER": geometry.SUPER,
                       "DMD_COLS": geometry.DMD_COLS}
            defines["LANES"] = ",".join(map(str, range(lanes(ss))))
            defines["MAP_T"] = "long" if maps.wide else "int"
            defines["MAP_ROWS"] = maps.rows
            defines["TRUTH"] = int(truth)
            defines["N_OUT"] = 6 if truth else n_maps
            options = ["-w", *(f"-D{k}={v}" for k, v in defines.items())]
            _STATE[key] = cl.Program(ctx, source).build(options=options)
        return _STATE[key]


class WeightMaps:
    """P integer weight maps (P, 768, 1024) and their row prefix sums, on the device:
    interleaved (a mirror's P weights side by side, so a row's sums read one cache line, not
    P), in int32 where the prefix sums fit it (else int64), and one row only when every row
    is the same (the truth's column weights)."""

    def __init__(self, maps):
        cl, ctx, _ = _context()
        values = np.asarray(maps)
        if (values.ndim != 3 or values.shape[1:] != (geometry.DMD_ROWS, geometry.DMD_COLS)
                or not (values.dtype == bool or np.issubdtype(values.dtype, np.integer))):
            raise ValueError(f"weight maps must be integer (P, {geometry.DMD_ROWS}, "
                             f"{geometry.DMD_COLS}), got {values.dtype} {values.shape}")
        values = values.astype(np.int64)
        if (values == values[:, :1, :]).all():
            values = values[:, :1, :]
        self.count, self.rows = values.shape[0], values.shape[1]
        prefix = np.zeros((self.count, self.rows, geometry.DMD_COLS + 1), np.int64)
        np.cumsum(values, axis=2, out=prefix[:, :, 1:])
        # |a prefix sum| bounds every partial sum of a row's lit mirrors (a run's sum is a
        # difference of two, an edge a single weight, a row's total at most Σ|w|)
        row_abs = np.abs(values).sum(axis=2).max()
        self.wide = bool(max(row_abs, np.abs(prefix).max()) >= 2**31 - 1)
        dtype = np.int64 if self.wide else np.int32
        flags = cl.mem_flags.READ_ONLY | cl.mem_flags.COPY_HOST_PTR
        self.values = cl.Buffer(ctx, flags, hostbuf=np.ascontiguousarray(
            values.transpose(1, 2, 0), dtype=dtype))
        self.prefix = cl.Buffer(ctx, flags, hostbuf=np.ascontiguousarray(
            prefix.transpose(1, 2, 0), dtype=dtype))


def _pose(obj, theta: np.ndarray):
    """(n, 4) the per-frame terms raster.cl's row_span takes, and the shape's constants,
    computed by the same numpy expressions (and array shapes) as shapes.py's row_span_px."""
    shape = obj.shape
    th = theta[None, :, None]  # as _row_runs passes it
    pose = np.zeros((len(theta), 4))
    kind = type(shape).__name__
    if kind == "Disk":
        return pose, (shape.radius_px, shape.radius_px**2, 0.0)
    c, s = np.cos(th), np.sin(th)
    pose[:, 0], pose[:, 1] = c.ravel(), s.ravel()
    if kind == "Rectangle":
        return pose, (shape.width_px / 2, shape.height_px / 2, 0.0)
    ia2, ib2 = 1.0 / shape.a_px**2, 1.0 / shape.b_px**2
    pose[:, 2] = (c * c * ia2 + s * s * ib2).ravel()
    pose[:, 3] = (s * s * ia2 + c * c * ib2).ravel()
    return pose, (0.0, 0.0, ia2 - ib2)


def _reach(plan, ks: np.ndarray) -> np.ndarray:
    """(n, 2) int32 [first, end) of the box rows each frame's object can light: its centre
    row ± its half height at the frame's angle, with two mirrors to spare (a subsample row
    further than the half height from the centre is outside every convex shape)."""
    _, hy_px = plan.obj.shape.half_extent_px(plan.theta[ks])
    row_c, _ = geometry.moment_to_mirror(plan.x_px[ks], plan.y_px[ks])
    half = hy_px * geometry.SUPER + 2.5
    first = np.floor(row_c - half) - plan.rows0[ks]
    end = np.ceil(row_c + half) - plan.rows0[ks] + 1
    n_rows = plan.size_rc[0]
    return np.stack([np.clip(first, 0, n_rows), np.clip(end, 0, n_rows)], 1).astype(np.int32)


def lit_sums(plan, k0: int, k1: int, ss: int, maps: WeightMaps, offsets: np.ndarray,
             frame_terms, *, truth: bool = False):
    """(sums (n, P) int64, box (n, 4) int32) of frames [k0, k1) of the renderer's object
    plan: each frame's Σ W_p over its lit mirrors, and the box rows [first, end) and columns
    [first, end) they take (BIG, −1, BIG, −1 when dark), launch by launch of LAUNCH_FRAMES
    frames. ``offsets`` are the box's subsample row offsets and ``frame_terms(plan, ks, ss)``
    gives each frame's (dx0, step), the renderer's own (renderer._row_runs uses the same).
    ``truth``: ``maps`` are 1, 3x, 9x² (one row) and the sums are six, Σ 1, 3x, 9x², 3y, 9y²,
    9xy (each row's sums of the first two weighted by the row's 3y, on the device)."""
    cl, ctx, queue = _context()
    n_rows, n_cols = plan.size_rc
    if truth and (maps.count != 3 or maps.rows != 1):
        raise ValueError("truth sums take the three column maps 1, 3x, 9x²")
    prg = _program(KERNEL_SHAPES[type(plan.obj.shape).__name__], ss, maps, truth)
    flags = cl.mem_flags.READ_ONLY | cl.mem_flags.COPY_HOST_PTR
    padded = np.zeros((n_rows, lanes(ss)))
    padded[:, :ss] = np.asarray(offsets).reshape(n_rows, ss)
    off_buf = cl.Buffer(ctx, flags, hostbuf=padded)
    sums = np.empty((k1 - k0, 6 if truth else maps.count), np.int64)
    box = np.empty((k1 - k0, 4), np.int32)
    kernel = cl.Kernel(prg, "frame_sums")
    for a in range(k0, k1, LAUNCH_FRAMES):
        b = min(a + LAUNCH_FRAMES, k1)
        ks = np.arange(a, b)
        dx0, step = frame_terms(plan, ks, ss)
        pose, (c0, c1, c2) = _pose(plan.obj, plan.theta[ks])
        host = [np.ascontiguousarray(v) for v in
                (plan.rows0[ks].astype(np.int64), plan.cols0[ks].astype(np.int64),
                 plan.y_px[ks].astype(np.float64), dx0.ravel(), step.ravel(), pose,
                 _reach(plan, ks))]
        bufs = [cl.Buffer(ctx, flags, hostbuf=v) for v in host]
        out_s, out_b = sums[a - k0:b - k0], box[a - k0:b - k0]
        s_buf = cl.Buffer(ctx, cl.mem_flags.WRITE_ONLY, out_s.nbytes)
        b_buf = cl.Buffer(ctx, cl.mem_flags.WRITE_ONLY, out_b.nbytes)
        kernel(queue, (-(-(b - a) // LOCAL_FRAMES) * LOCAL_FRAMES,), (LOCAL_FRAMES,),
               np.int32(b - a), np.int32(n_rows), np.int32(n_cols), off_buf, *bufs[:6],
               np.float64(c0), np.float64(c1), np.float64(c2),
               np.float64(plan.obj.brightness / (ss * ss)), maps.prefix, maps.values, bufs[6],
               s_buf, b_buf)
        cl.enqueue_copy(queue, out_s, s_buf)
        cl.enqueue_copy(queue, out_b, b_buf)
    queue.finish()
    return sums, box
