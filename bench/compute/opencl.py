"""PyOpenCL inner products G[k, p] = <frame k, pattern p>: context, program cache, engine.

One work item per (frame, row) computes that row's partial sum for every pattern (the integer
kernels take three patterns per pass, so each frame word is loaded once for all three); a second
pass adds the rows of each (frame, pattern) in ascending order. Binary x binary, the hot path
of every binary sequence, instead streams contiguous spans of the flat band, FRAME_BLOCKS frames
per work item, several spans per frame only when a launch has too few frames to keep every core
busy (span_split), and the second pass adds the spans. No local memory and no barriers
(PoCL has miscompiled local reductions); work-group sizes are fixed and global sizes rounded up
to them, the kernels skipping the extra items.

Frames stream in chunks of at most DEFAULT_CHUNK_BYTES (and MAX_CHUNK_FRAMES frames) per launch:
copied into one reused device buffer, or, where the device shares host memory (PoCL's CPU
device), wrapped in place with USE_HOST_PTR so that no copy is made at all.

The context is created once per process (``create_some_context(interactive=False)`` honours
PYOPENCL_CTX and never prompts) and each program (.cl file) is built once per context.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass
from importlib import resources

import numpy as np
import pyopencl as cl

from .inputs import Patterns, packed_width, result_dtype

DEFAULT_CHUNK_BYTES = 64 << 20
"""Device bytes of frames per launch; chunks hold at most MAX_CHUNK_FRAMES frames."""
MAX_CHUNK_FRAMES = 1024
LOCAL_ROWS = 32
LOCAL_FRAMES = 16
"""Fixed work-group sizes (global sizes rounded up, kernels skip the extra items): PoCL compiles a
work-group function per local size, so letting the runtime choose it would recompile for every new
chunk or row-band shape."""
FRAME_BLOCKS = {"span_bits_bits": 8, "span_u8_bits": 4}
"""Frames per work item of each span kernel (integer.cl's BITS_BLOCK, U8_BLOCK): each pattern
word it loads serves that many frames."""
SPAN_ITEMS = 64
"""span_bits_bits splits each frame's band into spans until a launch has about this many work
items (so that every core has work, with room to balance, even for a single frame) ..."""
MIN_SPAN_WORDS = 2048
"""... but no span shorter than this many 64-bit words (16 KiB), where the per-item overhead
would start to show."""
PATTERN_GROUP = 3
"""integer.cl takes the patterns three at a time (the count is padded with zero patterns)."""

_CONTEXT: cl.Context | None = None
_QUEUES: dict[cl.Context, cl.CommandQueue] = {}
_PROGRAMS: dict[tuple[cl.Context, str], cl.Program] = {}
ROW_MACROS_FILE = "row_macros.cl"
BUILD_COUNTS: Counter = Counter()
"""Number of times each (context, program name) was built; the cache keeps it at 1."""


def default_context() -> cl.Context:
    """The process-wide context: PYOPENCL_CTX if set, else the first device; never prompts."""
    global _CONTEXT
    if _CONTEXT is None:
        _CONTEXT = cl.create_some_context(interactive=False)
    return _CONTEXT


def queue_for(context: cl.Context) -> cl.CommandQueue:
    """The cached in-order profiling queue of ``context`` (first device)."""
    if context not in _QUEUES:
        props = cl.command_queue_properties.PROFILING_ENABLE
        _QUEUES[context] = cl.CommandQueue(context, properties=props)
    return _QUEUES[context]


def program(context: cl.Context, name: str) -> cl.Program:
    """The program built from ``<name>.cl`` next to this module, built once per context.

    ROW_MACROS_FILE (the macros every row kernel uses) is prepended to the source."""
    key = (context, name)
    if key not in _PROGRAMS:
        files = resources.files(__package__)
        source = "\n".join(files.joinpath(f).read_text() for f in (ROW_MACROS_FILE, f"{name}.cl"))
        # -w: the compiler's warnings (PoCL's clang notes that long8 arguments change the AVX
        # ABI) would be printed on stderr at every cold-cache build; the kernels are checked
        # against the numpy reference instead
        _PROGRAMS[key] = cl.Program(context, source).build(options=["-w"])
        BUILD_COUNTS[key] += 1
    return _PROGRAMS[key]


def has_fp64(device: cl.Device) -> bool:
    """Whether ``device`` advertises cl_khr_fp64 (double precision)."""
    return "cl_khr_fp64" in device.extensions.split()


def device_label(device: cl.Device) -> str:
    """'<platform> / <device>', e.g. 'Portable Computing Language / pthread-Intel(R) Xeon(R)'."""
    return f"{device.platform.name.strip()} / {device.name.strip()}"


def opencl_device_info(context: cl.Context | None = None) -> dict:
    """Platform and device names of the (default) context's device and whether it has fp64."""
    device = (context or default_context()).devices[0]
    return {
        "platform": device.platform.name.strip(),
        "device": device.name.strip(),
        "fp64": has_fp64(device),
    }


@dataclass(frozen=True)
class LaunchPlan:
    """How one (pattern kind, frame packing, frame dtype) runs on the device.

    ``cols`` is the device row length in elements of ``dtype``; ``unpack`` says the host unpacks
    bits to values; ``args`` are the kernel's extra int arguments; ``merge`` is 'long', 'double'
    (second-pass kernel), 'host' (compensated float32 partials merged on the host) or 'spans'
    (int64 span sums added on the host once the queue has finished: one command fewer a chunk,
    each of which can wait a scheduler tick on a loaded machine); ``spans`` says the kernel takes
    work item (frames, span) over the flat band (span_bits_bits, span_u8_bits) rather than
    (frame, row).
    """

    program: str
    kernel: str
    dtype: np.dtype
    cols: int
    unpack: bool
    patterns: str
    args: tuple[int, ...]
    merge: str
    spans: bool = False


class OpenCLInnerProducts:
    """Device side of InnerProducts: patterns uploaded once, frames streamed in chunks."""

    def __init__(
        self,
        patterns: Patterns,
        context: cl.Context | None = None,
        chunk_bytes: int = DEFAULT_CHUNK_BYTES,
        fp64: bool | None = None,
        zero_copy: bool | None = None,
    ):
        self.context = context or default_context()
        self.queue = queue_for(self.context)
        self.patterns = patterns
        self.chunk_bytes = int(chunk_bytes)
        self.fp64 = _resolve_fp64(self.context.devices[0], fp64)
        self.device = device_label(self.context.devices[0])
        self.zero_copy = _resolve_zero_copy(self.context.devices[0], zero_copy)
        self.last_timings: dict[str, float] = {}
        self._pattern_buffers: dict[str, cl.Buffer] = {}
        self._buffers: dict[str, cl.Buffer] = {}
        self._kernels: dict[str, cl.Kernel] = {}
        self._staging: dict[tuple, np.ndarray] = {}
        self._prepare(patterns)

    # -- preparation (once) -------------------------------------------------------------------

    def _prepare(self, patterns: Patterns) -> None:
        if patterns.kind == "binary":
            self._pattern_buffer("bits")  # the byte masks of uint8 frames are made when needed
            program(self.context, "integer")
        elif patterns.kind == "integer":
            self._pattern_buffer("int32")
            program(self.context, "integer")
        else:
            self._pattern_buffer(self._float_patterns())
            program(self.context, self._float_program())

    def _float_program(self) -> str:
        return "float64" if self.fp64 else "float32c"

    def _float_patterns(self) -> str:
        return "float64" if self.fp64 else "float32"

    def _pattern_buffer(self, form: str) -> cl.Buffer:
        """The patterns on the device in ``form`` (bits, bytes, int32, float64, float32), made
        once."""
        if form not in self._pattern_buffers:
            host = pattern_layout(self.patterns.values, form)
            flags = cl.mem_flags.READ_ONLY | cl.mem_flags.COPY_HOST_PTR
            self._pattern_buffers[form] = cl.Buffer(self.context, flags, hostbuf=host)
        return self._pattern_buffers[form]

    def _kernel(self, prog: str, name: str) -> cl.Kernel:
        if name not in self._kernels:
            self._kernels[name] = cl.Kernel(program(self.context, prog), name)
        return self._kernels[name]

    def _buffer(self, name: str, nbytes: int, flags) -> cl.Buffer:
        """A device buffer of at least ``nbytes``, reused across chunks and calls."""
        buf = self._buffers.get(name)
        if buf is None or buf.size < nbytes:
            buf = cl.Buffer(self.context, flags, size=max(int(nbytes), 1))
            self._buffers[name] = buf
        return buf

    # -- plans ----------------------------------------------------------------------------------

    def plan(self, packing: str, frame_dtype: np.dtype) -> LaunchPlan:
        """The kernel, device frame layout and pattern form for this combination."""
        kind, width = self.patterns.kind, self.patterns.width
        nb = packed_width(width)
        nq = (nb + 7) // 8
        u8 = np.dtype(np.uint8)
        if result_dtype(kind, packing) == np.int64:
            table = {
                ("binary", "alp_binary_topdown"): ("span_bits_bits", nq * 8, "bits", (nq,)),
                ("integer", "alp_binary_topdown"): ("rows_bits_int", nb, "int32", (nb,)),
                ("binary", "uint8"): ("span_u8_bits", nb * 8, "bytes", (nb,)),
                ("integer", "uint8"): ("rows_u8_int", nb * 8, "int32", (nb,)),
            }
            kernel, cols, form, args = table[(kind, packing)]
            spans = kernel.startswith("span_")
            merge = "spans" if spans else "long"
            return LaunchPlan("integer", kernel, u8, cols, False, form, args, merge, spans)
        unpack = packing == "alp_binary_topdown"
        if not self.fp64:
            f32 = np.dtype(np.float32)
            return LaunchPlan("float32c", "rows_f32c", f32, width, unpack, "float32", (width,),
                              "host")
        wide = packing == "float" and np.dtype(frame_dtype) == np.float64
        dtype = np.dtype(np.float64 if wide else np.float32)
        kernel = "rows_f64" if wide else "rows_f32"
        return LaunchPlan("float64", kernel, dtype, width, unpack, "float64", (width,), "double")

    # -- run ------------------------------------------------------------------------------------

    def __call__(self, frames, packing: str, rows: tuple[int, int]) -> np.ndarray:
        """G (F, P) of validated ``frames`` over rows [r0, r1), streamed in chunks."""
        plan = self.plan(packing, frames.dtype)
        n_frames, n_pat = frames.shape[0], self.patterns.count
        out = np.zeros((n_frames, n_pat), dtype=result_dtype(self.patterns.kind, packing))
        r0, r1 = rows
        nrows = r1 - r0
        self.last_timings = {"upload_s": 0.0, "kernel_s": 0.0, "download_s": 0.0}
        if n_frames == 0 or nrows == 0:
            return out
        step = self.chunk_frames(plan, nrows, n_frames)
        events: list[tuple[str, cl.Event]] = []
        keep: list = []
        readers: list[cl.Event | None] = [None, None]
        spans: list[tuple[np.ndarray, np.ndarray]] = []
        full = nrows == frames.shape[1]
        for i, k0 in enumerate(range(0, n_frames, step)):
            chunk = frames[k0 : k0 + step] if full else frames[k0 : k0 + step, r0:r1]
            host = self._stage(np.asarray(chunk), plan, step, nrows, i % 2, readers[i % 2])
            fbuf, reader = self._frames_buffer(host, step, events, keep)
            view = out[k0 : k0 + len(host)]
            self._launch(fbuf, host.shape, plan, rows, view, step, events, spans)
            readers[i % 2] = reader or events[-1][1]
        self.queue.finish()
        for view, partial in spans:
            view[...] = partial.sum(axis=1)[:, : view.shape[1]]
        self._record(events)
        return out

    def chunk_frames(self, plan: LaunchPlan, nrows: int, n_frames: int) -> int:
        """Frames per launch: chunk_bytes of device frames, 1 .. MAX_CHUNK_FRAMES."""
        frame_bytes = nrows * plan.cols * plan.dtype.itemsize
        step = int(np.clip(self.chunk_bytes // frame_bytes, 1, MAX_CHUNK_FRAMES))
        return min(step, n_frames)

    def _stage(self, chunk, plan: LaunchPlan, step: int, nrows: int, slot: int, reader
               ) -> np.ndarray:
        """The chunk in the device layout: as it is when it already fits, else a staging copy.

        Two staging arrays alternate; ``reader`` is the last device command still reading this one.
        """
        if not plan.unpack and chunk.dtype == plan.dtype and chunk.shape[2] == plan.cols:
            return np.ascontiguousarray(chunk)
        key = (slot, plan.dtype.str, plan.cols)
        need = step * nrows * plan.cols
        if key not in self._staging or self._staging[key].size < need:
            self._staging[key] = np.zeros(need, dtype=plan.dtype)
        if reader is not None:
            reader.wait()
        n = len(chunk)
        stage = self._staging[key][: n * nrows * plan.cols].reshape(n, nrows, plan.cols)
        if plan.unpack:
            stage[...] = np.unpackbits(chunk, axis=-1, count=plan.cols)
        else:
            cols = chunk.shape[2]
            stage[:, :, :cols] = chunk
            stage[:, :, cols:] = 0
        return stage

    def _frames_buffer(self, host: np.ndarray, step: int, events, keep):
        """The chunk on the device: wrapped in place (zero copy) or copied to a reused buffer.

        Returns the buffer and the upload event (None when zero copy: the kernel reads the host
        memory itself, so the kernel is the last reader of ``host``).
        """
        mf = cl.mem_flags
        if self.zero_copy:
            buf = cl.Buffer(self.context, mf.READ_ONLY | mf.USE_HOST_PTR, hostbuf=host)
            keep.append(buf)
            return buf, None
        buf = self._buffer("frames", step * host[0].nbytes, mf.READ_ONLY)
        upload = cl.enqueue_copy(self.queue, buf, host, is_blocking=False)
        keep.append(host)
        events.append(("upload_s", upload))
        return buf, upload

    def _launch(self, fbuf, shape, plan: LaunchPlan, rows, out_view, step: int, events,
                spans: list) -> None:
        """Run the row (or span) kernel and the merge of one chunk; the kernel's event is
        events[-1]. Span sums are read back into a new array, appended to ``spans`` with
        ``out_view`` for the caller to add up once the queue has finished."""
        n, nrows = shape[0], shape[1]
        n_pat, height = self.patterns.count, self.patterns.height
        npad = padded_count(n_pat) if plan.program == "integer" else n_pat
        kernel = self._kernel(plan.program, plan.kernel)
        if plan.spans:
            blocks = -(-n // FRAME_BLOCKS[plan.kernel])
            seg, parts = span_split(nrows * plan.args[0], blocks)
            sizes = [height, rows[0], nrows, *plan.args, seg, parts, npad, n]
            grid, local = (blocks, parts), (1, 1)
        else:
            parts = nrows
            sizes = [height, rows[0], nrows, *plan.args, npad]
            grid, local = (n, round_up(nrows, LOCAL_ROWS)), (1, LOCAL_ROWS)
        pbuf = self._buffer("partial", n * parts * npad * 8, cl.mem_flags.READ_WRITE)
        args = (fbuf, self._pattern_buffer(plan.patterns), pbuf, *map(np.int32, sizes))
        kernel_event = kernel(self.queue, grid, local, *args)
        if plan.merge == "spans":
            partial = np.empty((n, parts, npad), dtype=np.int64)
            download = cl.enqueue_copy(self.queue, partial, pbuf, is_blocking=False)
            events.append(("download_s", download))
            spans.append((out_view, partial))
        elif plan.merge == "host":
            partial = np.empty((n, nrows, n_pat, 2), dtype=np.float32)
            events.append(("download_s", cl.enqueue_copy(self.queue, partial, pbuf)))
            out_view[...] = merge_compensated(partial)
        else:
            obuf = self._buffer("out", step * n_pat * 8, cl.mem_flags.WRITE_ONLY)
            merge = self._kernel(plan.program, f"sum_rows_{plan.merge}")
            sizes = map(np.int32, (n, parts, n_pat, npad))
            grid = (round_up(n, LOCAL_FRAMES),)
            merge_event = merge(self.queue, grid, (LOCAL_FRAMES,), pbuf, obuf, *sizes)
            events.append(("kernel_s", merge_event))
            download = cl.enqueue_copy(self.queue, out_view, obuf, is_blocking=False)
            events.append(("download_s", download))
        events.append(("kernel_s", kernel_event))

    def _record(self, events) -> None:
        for name, event in events:
            self.last_timings[name] += (event.profile.end - event.profile.start) * 1e-9


def _resolve_fp64(device: cl.Device, fp64: bool | None) -> bool:
    available = has_fp64(device)
    if fp64 and not available:
        raise ValueError(f"fp64=True but {device_label(device)} lacks cl_khr_fp64")
    return available if fp64 is None else bool(fp64)


def _resolve_zero_copy(device: cl.Device, zero_copy: bool | None) -> bool:
    """Wrap host frames in place (USE_HOST_PTR) by default only where the device shares host
    memory (CPU devices such as PoCL's), where a copy would only cost time."""
    if zero_copy is None:
        return bool(device.host_unified_memory)
    return bool(zero_copy)


def pattern_layout(values: np.ndarray, form: str) -> np.ndarray:
    """Patterns (P, H, W) in a device form, rows zero-padded as the kernels expect.

    bits: np.packbits rows padded to a multiple of 8 bytes (ulong words); bytes: byte masks, 0xFF
    where the bit is set, rows padded to a multiple of 8 columns (ulong words of 8 pixels);
    int32: rows padded to a multiple of 8 columns; all three with zero patterns appended up to a
    multiple of PATTERN_GROUP. float64 / float32: as they are.
    """
    n_pat, height, width = values.shape
    nb = packed_width(width)
    if form == "bits":
        out = np.zeros((padded_count(n_pat), height, (nb + 7) // 8 * 8), dtype=np.uint8)
        out[:n_pat, :, :nb] = np.packbits(values.astype(bool), axis=-1)
        return out
    if form == "bytes":
        out = np.zeros((padded_count(n_pat), height, nb * 8), dtype=np.uint8)
        out[:n_pat, :, :width] = np.where(values.astype(bool), np.uint8(0xFF), np.uint8(0))
        return out
    if form == "int32":
        out = np.zeros((padded_count(n_pat), height, nb * 8), dtype=np.int32)
        out[:n_pat, :, :width] = values
        return out
    return np.ascontiguousarray(values, dtype=np.dtype(form))


def span_split(words: int, blocks: int) -> tuple[int, int]:
    """(seg, nseg): each frame's ``words`` 64-bit words cut into nseg spans of seg words (the last
    one shorter), nseg * blocks (of FRAME_BLOCKS frames) about SPAN_ITEMS work items, no span
    under MIN_SPAN_WORDS words."""
    want = -(-SPAN_ITEMS // max(blocks, 1))
    nseg = max(1, min(want, words // MIN_SPAN_WORDS))
    seg = -(-words // nseg)
    return seg, -(-words // seg)


def round_up(n: int, multiple: int) -> int:
    """Smallest multiple of ``multiple`` that is >= n."""
    return -(-n // multiple) * multiple


def padded_count(n_pat: int) -> int:
    """Pattern count rounded up to a multiple of PATTERN_GROUP."""
    return round_up(n_pat, PATTERN_GROUP)


def merge_compensated(partial: np.ndarray) -> np.ndarray:
    """G (n, P) from float32 (sum, compensation) row partials (n, rows, P, 2), rows in order."""
    rows = partial[..., 0].astype(np.float64) + partial[..., 1].astype(np.float64)
    return np.cumsum(rows, axis=1)[:, -1]
