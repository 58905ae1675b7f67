"""Recordings imported as sequences: a TIFF stack, a folder of frames or a video onto DMD 1.

    import_sequence("blob.tif", "blob.h5", frame_period_ns=45_000, binarize="otsu")

Sources (``open_recording``):

- a multi-page TIFF or OME-TIFF (tifffile): the first series, (N, H, W) or one (H, W) page;
- a folder of PNG or TIFF frames, taken in name order (every file must have one size);
- a video (imageio v3 with imageio-ffmpeg, whose wheel ships ffmpeg): any container ffmpeg
  reads; its colour frames are taken as grey (luma, ITU-R BT.601: 0.299 R + 0.587 G +
  0.114 B, rounded).

Stills must be 8-bit grey: 16-bit or RGB frames are refused with the conversion to make.

Time: each source frame is one DMD 1 frame of ``frame_period_ns``; or, with ``source_fps``,
DMD 1's frame k (mid time t_k = (k + 0.5)·period) shows the recording at t_k: ``hold`` (and
``drop``, the same rule named for a recording faster than DMD 1) shows the source frame
showing then, floor(t_k·fps), so a slower recording's frames are held and a faster one's
skipped; ``blend`` mixes the two source frames around t_k linearly (before binarizing).

Placement (``Placement``): the image is scaled to fit the moment field (``fit="field"``, 768 ×
768 mirrors, columns 128–895) or the whole DMD (``"dmd"``), keeping its aspect, centred; or
``scale`` mirrors per source pixel; then shifted by ``offset_px`` (moment px, x right, y up);
each mirror takes the source pixel under its centre (nearest). ``invert`` turns v into 255 − v
first.

Levels: ``grey`` keeps the 8-bit levels (a uint8 sequence); else binarized: ``threshold:T``
(lit where v >= T), ``otsu`` (Otsu's threshold of each placed frame), ``dither``
(Floyd–Steinberg of v/255 over the placed frame, as contracts.patterns.moments.floyd_steinberg
gives it, bit for bit; a chunk's frames at once, on threads).

The frames are read, converted and written chunk by chunk (memory is bounded by the chunk,
not by the recording; the next chunk is converted while one is written), and the truth is
measured from the frames as written (sequences.sequence_file.write_frames).
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from dmdbench.contracts import geometry
from dmdbench.contracts.checks import check_int
from dmdbench.contracts.limits import MAX_SCENE_FRAMES, STREAM_CHUNK_FRAMES
from dmdbench.sequences.frame_chunks import THREADS
from dmdbench.sequences.frames import ChunkedFrames
from dmdbench.sequences.sequence_file import write_frames

STILL_SUFFIXES = (".png", ".tif", ".tiff")
TIFF_SUFFIXES = (".tif", ".tiff")
TIME_MAPS = ("hold", "drop", "blend")
FITS = ("field", "dmd")


class RecordingError(ValueError):
    """A recording that cannot be imported: ``path`` and the message with the fix."""

    def __init__(self, path, message: str):
        self.path = str(path)
        super().__init__(f"{self.path}: {message}")


# -- sources ------------------------------------------------------------------------------------

class Recording:
    """``count`` frames of ``shape`` (H, W) uint8 grey; ``read(a, b)`` -> (b - a, H, W)."""

    path: Path
    count: int
    shape: tuple[int, int]

    def read(self, a: int, b: int) -> np.ndarray:  # pragma: no cover - each source has one
        raise NotImplementedError


def _grey_8bit(path, frame: np.ndarray, what: str) -> np.ndarray:
    """``frame`` as (H, W) uint8, or RecordingError naming the conversion to make."""
    if frame.ndim == 3 and frame.shape[-1] in (3, 4):
        raise RecordingError(path, f"{what}: RGB{'A' if frame.shape[-1] == 4 else ''} "
                             f"{frame.shape}; give 8-bit grey frames (e.g. ImageMagick `mogrify "
                             "-colorspace Gray -depth 8`, or numpy's mean over the colours)")
    if frame.ndim != 2:
        raise RecordingError(path, f"{what}: shape {frame.shape}; give 2-D grey frames")
    if frame.dtype != np.uint8:
        raise RecordingError(path, f"{what}: {frame.dtype} ({frame.dtype.itemsize * 8}-bit); "
                             "give 8-bit frames (e.g. `tiffcp`/ImageMagick `-depth 8`, or "
                             "numpy: (frame >> 8).astype(np.uint8) for 16-bit)")
    return frame


class TiffRecording(Recording):
    """The first series of a (multi-page, OME-) TIFF."""

    def __init__(self, path: Path):
        import tifffile

        self.path = path
        try:
            with tifffile.TiffFile(path) as tif:
                series = tif.series[0]
                shape, dtype, axes = tuple(series.shape), np.dtype(series.dtype), series.axes
        except Exception as exc:  # tifffile raises its own errors for a damaged file
            raise RecordingError(path, f"cannot be read as TIFF ({type(exc).__name__}: "
                                 f"{exc}); give a readable TIFF stack") from None
        if "S" in axes:  # samples per pixel: colour
            _grey_8bit(path, np.zeros((1, 1, shape[axes.index("S")]), dtype), "frames")
        _grey_8bit(path, np.zeros((1, 1), dtype), "frames")
        self.shape = (shape[axes.index("Y")], shape[axes.index("X")])
        self.count = int(np.prod(shape)) // (self.shape[0] * self.shape[1])

    def read(self, a: int, b: int) -> np.ndarray:
        import tifffile

        with tifffile.TiffFile(self.path) as tif:
            series = tif.series[0]
            frames = series.asarray(key=list(range(a, b))) if len(series.pages) > 1 else \
                series.asarray()[None]
        return np.asarray(frames, np.uint8).reshape(b - a, *self.shape)


class FolderRecording(Recording):
    """PNG / TIFF files of a folder, in name order."""

    def __init__(self, path: Path):
        self.path = path
        self.files = sorted(p for p in path.iterdir()
                            if p.is_file() and p.suffix.lower() in STILL_SUFFIXES)
        if not self.files:
            raise RecordingError(path, "holds no .png or .tif frames: give a folder of frames, "
                                 "a TIFF stack or a video")
        self.count = len(self.files)
        self.shape = self._frame(self.files[0]).shape

    def _frame(self, file: Path) -> np.ndarray:
        try:
            if file.suffix.lower() in TIFF_SUFFIXES:
                import tifffile

                frame = tifffile.imread(file)
            else:
                import imageio.v3 as iio

                frame = iio.imread(file)
        except Exception as exc:
            raise RecordingError(file, f"cannot be read ({type(exc).__name__}: {exc}); give "
                                 "a readable PNG or TIFF") from None
        return _grey_8bit(file, np.asarray(frame), "frame")

    def read(self, a: int, b: int) -> np.ndarray:
        out = np.empty((b - a, *self.shape), np.uint8)
        for i, file in enumerate(self.files[a:b]):
            frame = self._frame(file)
            if frame.shape != self.shape:
                raise RecordingError(file, f"is {frame.shape[1]} x {frame.shape[0]} px, the "
                                     f"folder's first frame {self.files[0].name} is "
                                     f"{self.shape[1]} x {self.shape[0]}: give frames of one "
                                     "size")
            out[i] = frame
        return out


class VideoRecording(Recording):
    """A video read with imageio's ffmpeg plugin, frame after frame (never held whole)."""

    def __init__(self, path: Path):
        import imageio.v3 as iio

        self.path = path
        try:
            meta = iio.immeta(path, plugin="FFMPEG")
            self.count = sum(1 for _ in iio.imiter(path, plugin="FFMPEG"))
        except Exception as exc:
            raise RecordingError(path, f"cannot be read as a video ({type(exc).__name__}: "
                                 f"{str(exc).splitlines()[0] if str(exc) else ''}); give a "
                                 "video ffmpeg reads, a TIFF stack or a folder of frames") from None
        if self.count == 0:
            raise RecordingError(path, "holds no frames: give a video with at least one")
        width, height = meta.get("size", (0, 0))
        self.shape = (int(height), int(width))
        self._iter, self._next = None, 0

    def read(self, a: int, b: int) -> np.ndarray:
        import imageio.v3 as iio

        if self._iter is None or a < self._next:  # restart: a video reads forward only
            self._iter, self._next = iter(iio.imiter(self.path, plugin="FFMPEG")), 0
        out = np.empty((b - a, *self.shape), np.uint8)
        while self._next < b:
            frame = next(self._iter)
            if self._next >= a:
                out[self._next - a] = _luma(frame)
            self._next += 1
        return out


def _luma(frame: np.ndarray) -> np.ndarray:
    """A decoded video frame as grey levels (BT.601 luma, rounded)."""
    if frame.ndim == 2:
        return frame.astype(np.uint8)
    rgb = frame[..., :3].astype(np.float32)
    return np.rint(rgb @ np.array([0.299, 0.587, 0.114], np.float32)).clip(0, 255).astype(
        np.uint8)


def open_recording(source) -> Recording:
    """The recording at ``source``: a folder of frames, a TIFF, or a video (anything else)."""
    path = Path(source)
    if not path.exists():
        raise RecordingError(path, "no such file or folder: give a TIFF stack, a folder of "
                             "PNG/TIFF frames or a video")
    if path.is_dir():
        return FolderRecording(path)
    if not path.is_file():
        raise RecordingError(path, "is not a regular file (a FIFO or a device): give a file")
    if path.suffix.lower() in TIFF_SUFFIXES:
        return TiffRecording(path)
    return VideoRecording(path)


# -- time, placement, levels --------------------------------------------------------------------

@dataclass(frozen=True)
class Timing:
    """DMD 1's frames from the source's: ``frame_period_ns``, and (optionally) the source's
    rate ``source_fps`` with ``time_map`` (module docstring)."""

    frame_period_ns: int
    source_fps: float | None = None
    time_map: str = "hold"

    def dmd_frames(self, source_frames: int) -> int:
        if self.source_fps is None:
            return source_frames
        duration_ns = source_frames / self.source_fps * 1e9
        return int(duration_ns // self.frame_period_ns)

    def sources(self, k0: int, k1: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(i0, i1, w) for DMD frames [k0, k1): each is (1 − w)·source i0 + w·source i1."""
        k = np.arange(k0, k1, dtype=np.float64)
        if self.source_fps is None:
            i = k.astype(np.int64)
            return i, i, np.zeros(len(k))
        position = (k + 0.5) * self.frame_period_ns * 1e-9 * self.source_fps
        if self.time_map == "blend":  # between the frames' own mid times
            centre = np.maximum(position - 0.5, 0.0)
            i0 = np.floor(centre).astype(np.int64)
            return i0, i0 + 1, centre - i0
        i = np.floor(position).astype(np.int64)
        return i, i, np.zeros(len(k))


@dataclass(frozen=True)
class Placement:
    """Where the source's pixels land on DMD 1 (module docstring)."""

    fit: str = "field"
    scale: float | None = None  # mirrors per source pixel (None: from ``fit``)
    offset_px: tuple[float, float] = (0.0, 0.0)
    invert: bool = False

    def mirrors_per_pixel(self, shape: tuple[int, int]) -> float:
        if self.scale is not None:
            return float(self.scale)
        height, width = geometry.FIELD_ROWS, (geometry.FIELD_COLS if self.fit == "field"
                                              else geometry.DMD_COLS)
        return min(height / shape[0], width / shape[1])

    def index_maps(self, shape: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
        """(rows (768,), cols (1024,)) int64: the source row / column under each mirror row /
        column (−1 where none)."""
        s = self.mirrors_per_pixel(shape)
        centre_r = geometry.ROW0 + geometry.FIELD_ROWS / 2 - self.offset_px[1] * geometry.SUPER
        centre_c = geometry.COL0 + geometry.FIELD_COLS / 2 + self.offset_px[0] * geometry.SUPER
        if self.fit == "dmd" and self.scale is None:
            centre_c = geometry.DMD_COLS / 2 + self.offset_px[0] * geometry.SUPER
        rows = np.floor((np.arange(geometry.DMD_ROWS) + 0.5 - centre_r) / s + shape[0] / 2)
        cols = np.floor((np.arange(geometry.DMD_COLS) + 0.5 - centre_c) / s + shape[1] / 2)
        rows = np.where((rows >= 0) & (rows < shape[0]), rows, -1).astype(np.int64)
        cols = np.where((cols >= 0) & (cols < shape[1]), cols, -1).astype(np.int64)
        return rows, cols


def parse_binarize(text: str | None) -> tuple[str, int | None]:
    """``threshold:T`` (T a whole number 0..255), ``otsu`` or ``dither``; ValueError else."""
    text = (text or "").strip()
    if text in ("otsu", "dither"):
        return text, None
    name, _, value = text.partition(":")
    if name == "threshold":
        try:
            level = int(value)
        except ValueError:
            level = -1
        if 0 <= level <= 255:
            return name, level
    raise ValueError(f"--binarize {text!r}: give threshold:T (T a whole number 0..255), otsu "
                     "or dither (or --grey for 8-bit levels)")


def otsu_threshold(levels: np.ndarray) -> int:
    """Otsu's threshold of uint8 ``levels``: lit where v >= it (the between-class variance
    of [0, t) and [t, 256) largest; 256 when every level is the same: nothing lit)."""
    return _otsu_of_histogram(np.bincount(levels.reshape(-1), minlength=256).astype(np.float64))


def _otsu_of_histogram(hist: np.ndarray) -> int:
    """otsu_threshold of the levels whose histogram (256,) float64 is ``hist``."""
    total = hist.sum()
    below = np.cumsum(hist)[:-1]  # pixels below t = 1..255
    mass = np.cumsum(hist * np.arange(256))[:-1]
    above = total - below
    with np.errstate(divide="ignore", invalid="ignore"):
        mean_lo, mean_hi = mass / below, (mass[-1] + 255 * hist[255] - mass) / above
        between = below * above * (mean_lo - mean_hi) ** 2
    between = np.where((below > 0) & (above > 0), between, -1.0)
    return int(np.argmax(between)) + 1 if between.max() > 0 else 256


# -- the import ---------------------------------------------------------------------------------

class _Converted:
    """DMD 1's frames [k0, k1) from the recording (ChunkedFrames' producer).

    A chunk is converted at once, in the source's own size where the levels allow: a
    threshold (or Otsu's, from the histogram of the placed image: each source pixel counted
    as often as mirrors show it) binarizes the source frames, whose bits are then placed
    (nearest: each mirror the source pixel under its centre) and packed with numpy.packbits;
    grey levels are placed as they are. Dithering works on the placed frames (the error
    diffuses across the mirrors, so it cannot come before placing): Floyd-Steinberg of
    v/255 for every frame of the chunk at once (_floyd_steinberg_frames). The frames are the
    same, bit for bit, as placing each frame at full size and binarizing it there."""

    def __init__(self, recording: Recording, first: int, timing: Timing, placement: Placement,
                 grey: bool, binarize: tuple[str, int | None]):
        self.recording, self.first, self.timing = recording, first, timing
        self.placement, self.grey, self.binarize = placement, grey, binarize
        self.rows, self.cols = placement.index_maps(recording.shape)
        r, c = np.flatnonzero(self.rows >= 0), np.flatnonzero(self.cols >= 0)
        # the image's mirrors are one block: the maps are monotonic
        self.block = (int(r[0]), int(r[-1]) + 1, int(c[0]), int(c[-1]) + 1) \
            if len(r) and len(c) else None
        self.source_rows, self.source_cols = self.rows[r], self.cols[c]
        # the source rows shown, and where each DMD row of the image finds its own among them
        self.shown_rows = np.unique(self.source_rows)
        self.row_at = np.searchsorted(self.shown_rows, self.source_rows)
        # how many mirrors show each source pixel (Otsu's histogram of the placed image)
        self.shown = np.outer(np.bincount(self.source_rows, minlength=recording.shape[0]),
                              np.bincount(self.source_cols, minlength=recording.shape[1])
                              ).astype(np.float64)

    def __call__(self, k0: int, k1: int) -> np.ndarray:
        i0, i1, w = self.timing.sources(k0, k1)
        a = int(i0.min())
        b = min(int(max(i0.max(), i1.max())) + 1, self.recording.count - self.first)
        source = self.recording.read(self.first + a, self.first + b)
        lo, hi = np.clip(i0 - a, 0, b - a - 1), np.clip(i1 - a, 0, b - a - 1)
        if np.any(w > 0):
            mixed = (source[lo].astype(np.float32) * (1 - w[:, None, None]).astype(np.float32)
                     + source[hi].astype(np.float32) * w[:, None, None].astype(np.float32))
            levels = np.rint(mixed).astype(np.uint8)
        else:
            levels = source[lo]
        if self.placement.invert:
            levels = 255 - levels
        return self._frames(levels)

    def _place(self, source: np.ndarray, width: int) -> np.ndarray:
        """Source frames (n, H, W) (any dtype) on DMD 1's rows: (n, 768, ``width``), the
        source's columns placed first (on its own rows), then its rows repeated."""
        n = len(source)
        out = np.zeros((n, geometry.DMD_ROWS, width), source.dtype)
        if self.block is not None:
            r0, r1, c0, c1 = self.block
            out[:, r0:r1, c0:c1] = np.take(np.take(source, self.source_cols, axis=2),
                                           self.source_rows, axis=1)
        return out

    def _frames(self, levels: np.ndarray) -> np.ndarray:
        """Source frames (n, H, W) placed on DMD 1, binarized (or kept grey)."""
        if self.grey:
            return self._place(levels, geometry.DMD_COLS)
        kind, level = self.binarize
        if kind == "dither":
            placed = self._place(levels, geometry.DMD_COLS)
            parts = np.array_split(placed, min(THREADS, len(placed)))
            with ThreadPoolExecutor(len(parts), thread_name_prefix="dither") as pool:
                # numpy releases the GIL in each wavefront's arithmetic: the parts overlap
                bits = list(pool.map(_floyd_steinberg_frames, parts))
            return np.packbits(np.concatenate(bits), axis=-1)
        if kind == "threshold":
            thresholds = np.full(len(levels), level)
        else:
            thresholds = np.array([_otsu_of_histogram(h) for h in self._histograms(levels)])
        # level 0 is never lit: the DMD around the image stays dark
        out = np.zeros((len(levels), geometry.DMD_ROWS, geometry.ROW_BYTES), np.uint8)
        if self.block is None:
            return out
        r0, r1, c0, c1 = self.block
        shown = np.take(levels, self.shown_rows, axis=1)  # the source rows any mirror shows
        lit = shown >= np.maximum(thresholds, 1)[:, None, None]
        bits = np.zeros((*lit.shape[:2], geometry.DMD_COLS), bool)
        bits[:, :, c0:c1] = np.take(lit, self.source_cols, axis=2)
        packed = np.packbits(bits, axis=-1)  # (n, rows shown, 128)
        out[:, r0:r1] = np.take(packed, self.row_at, axis=1)
        return out

    def _histograms(self, levels: np.ndarray) -> np.ndarray:
        """(n, 256) float64 histograms of the placed images (the mirrors of each level)."""
        n = len(levels)
        bins = (np.arange(n, dtype=np.int64)[:, None, None] * 256 + levels).reshape(-1)
        weights = np.broadcast_to(self.shown, levels.shape).reshape(-1)
        return np.bincount(bins, weights=weights, minlength=256 * n).reshape(n, 256)


def _floyd_steinberg_frames(placed: np.ndarray) -> np.ndarray:
    """contracts.patterns.moments.floyd_steinberg of v/255 for each of the frames ``placed``
    (n, R, C) uint8, all at once, with the same float64 operations in the same order, so
    the same bits (n, R, C) uint8 0/1.

    Pixel (r, i) needs the error of (r, i − 1) (the carry, 7/16) and of (r − 1, i − 1),
    (r − 1, i), (r − 1, i + 1) (1/16, 5/16, 3/16): every pixel of the wavefront i + 2r = t
    has its inputs from the wavefronts t − 1, t − 2, t − 3, so the C + 2R − 2 wavefronts
    are done one after the other, each over its pixels of every frame as numpy arrays. The
    value is summed as the row-by-row loop sums it: ((level/255 + 5/16·e(r−1, i)) +
    3/16·e(r−1, i+1)) + 1/16·e(r−1, i−1), then the carry; a term of a pixel outside the
    frame (or a row above the first) is an added 0.0, which changes no value. The frames
    are laid pixel-major (R, C, n) so that a wavefront is a strided view, not a gather."""
    n, rows, cols = placed.shape
    out = np.zeros((rows, cols, n), np.uint8)
    if n == 0 or rows == 0 or cols == 0:
        return out.transpose(2, 0, 1)
    levels = np.ascontiguousarray(placed.transpose(1, 2, 0)).reshape(-1)
    bits = out.reshape(-1)
    value_of = np.arange(256) / 255.0  # the same division as frame / 255.0
    # errors of the last wavefronts by row, index r + 1 (index 0: the row above the first)
    e1, e2, e3, spare = (np.zeros((rows + 1, n)) for _ in range(4))
    stale = [(0, 0)] * 4  # the row span each buffer was written over
    step = (cols - 2) * n  # from pixel (r, t − 2r) to (r + 1, t − 2r − 2)
    strided = np.lib.stride_tricks.as_strided
    v = np.empty((rows, n))
    term = np.empty((rows, n))
    for t in range(cols + 2 * rows - 2):
        lo, hi = max(0, -(-(t - cols + 1) // 2)), min(rows - 1, t // 2)  # rows on wavefront t
        k = hi - lo + 1
        start = (lo * cols + t - 2 * lo) * n
        here = (k, n), (step, 1)
        vk, tk = v[:k], term[:k]
        np.take(value_of, strided(levels[start:], *here), out=vk)
        np.multiply(e2[lo:hi + 1], 5 / 16, out=tk)  # e(r − 1, i): row r − 1 is index r
        vk += tk
        np.multiply(e1[lo:hi + 1], 3 / 16, out=tk)  # e(r − 1, i + 1)
        vk += tk
        np.multiply(e3[lo:hi + 1], 1 / 16, out=tk)  # e(r − 1, i − 1)
        vk += tk
        np.multiply(e1[lo + 1:hi + 2], 7 / 16, out=tk)  # the carry e(r, i − 1)
        vk += tk
        lit = vk >= 0.5
        strided(bits[start:], *here)[...] = lit
        e0 = spare
        a, b = stale[3]
        e0[a:b] = 0.0  # what this buffer held three wavefronts ago
        np.subtract(vk, lit, out=e0[lo + 1:hi + 2])
        stale = [(lo + 1, hi + 2), *stale[:3]]
        e1, e2, e3, spare = e0, e1, e2, e3
    return out.transpose(2, 0, 1)


def frame_range(text: str | None, count: int) -> tuple[int, int]:
    """``A:B`` (either may be left out, negatives count from the end, as Python slices) over
    ``count`` source frames; ValueError when it holds no frame."""
    if not text:
        return 0, count
    parts = text.split(":")
    try:
        if len(parts) != 2:
            raise ValueError
        a, b = (int(p) if p.strip() else None for p in parts)
    except ValueError:
        raise ValueError(f"--frames {text!r}: give A:B, two whole numbers (either may be "
                         "left out)") from None
    start, stop, _ = slice(a, b).indices(count)
    if stop <= start:
        raise ValueError(f"--frames {text!r} holds no frame of the {count} in the recording")
    return start, stop


def import_sequence(source, out, *, frame_period_ns: int, source_fps: float | None = None,
                    time_map: str = "hold", binarize: str | None = "otsu", grey: bool = False,
                    placement: Placement = Placement(), frames: str | None = None,
                    force: bool = False, progress=None) -> Path:
    """Import the recording ``source`` (module docstring) as the sequence file ``out``.

    Parameters
    ----------
    frame_period_ns : DMD 1's frame period (a whole number of ns).
    source_fps : the recording's frame rate; with it, ``time_map`` (hold, drop, blend) maps
        its time onto DMD 1's frames. None: one source frame per DMD 1 frame.
    binarize : threshold:T, otsu or dither (binary frames); ignored when ``grey``.
    grey : keep 8-bit levels (a uint8 sequence).
    placement : fit, scale, offset and inversion of the image on DMD 1.
    frames : ``A:B``, the source frames to take (Python slice rules).
    progress : called with the frames written after each chunk.

    Returns
    -------
    Path : ``out``, written atomically; its truth is measured from the frames as written.

    Examples
    --------
    >>> import_sequence("blob.tif", "blob.h5", frame_period_ns=45_000)  # doctest: +SKIP
    """
    timing = _checked_timing(frame_period_ns, source_fps, time_map)
    kind = parse_binarize(binarize) if not grey else ("grey", None)
    _check_placement(placement)
    recording = open_recording(source)
    first, stop = frame_range(frames, recording.count)
    count = timing.dmd_frames(stop - first)
    if not 1 <= count <= MAX_SCENE_FRAMES:
        raise RecordingError(source, f"gives {count:,} DMD frames: between 1 and "
                             f"{MAX_SCENE_FRAMES:,} are allowed (check --frames, "
                             "--source-fps and --frame-period-us)")
    packing = "uint8" if grey else "alp_binary_topdown"
    produce = _Converted(recording, first, timing, placement, grey, kind)
    width = geometry.DMD_COLS if grey else geometry.ROW_BYTES
    # the next chunk is converted on a worker while this one is measured and compressed
    # (one producer call at a time, in order: a video is still read forward)
    frames_in = ChunkedFrames(count, width, produce, STREAM_CHUNK_FRAMES)
    return write_frames(out, frames_in, packing, timing.frame_period_ns, force=force,
                        progress=progress)


def _checked_timing(frame_period_ns, source_fps, time_map: str) -> Timing:
    check_int("frame period", frame_period_ns, 1, 10**12, error=ValueError,
              message="frame period {value!r} ns: give a whole number of ns in (0, 10^12] "
                      "(--frame-period-us 45 is 45000 ns)")
    if time_map not in TIME_MAPS:
        raise ValueError(f"time map {time_map!r}: give one of {', '.join(TIME_MAPS)}")
    if source_fps is not None and not (np.isfinite(source_fps) and 0 < source_fps <= 1e9):
        raise ValueError(f"--source-fps {source_fps!r}: give a rate in frames/s, > 0")
    return Timing(int(frame_period_ns), None if source_fps is None else float(source_fps),
                  time_map)


def _check_placement(p: Placement) -> None:
    if p.fit not in FITS:
        raise ValueError(f"--fit {p.fit!r}: give field or dmd")
    if p.scale is not None and not (np.isfinite(p.scale) and 0 < p.scale <= 1000):
        raise ValueError(f"--scale {p.scale!r}: give mirrors per source pixel, in (0, 1000]")
    if not all(np.isfinite(v) and abs(v) <= 10_000 for v in p.offset_px):
        raise ValueError(f"--offset-px {p.offset_px!r}: give DX,DY in moment px, each within "
                         "±10000")
