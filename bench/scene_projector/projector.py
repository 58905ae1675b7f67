"""DMD 1, the scene projector: plays a sequence's frames on its clock.

Frame k is shown during clock tick k, [phase_ns + k·period_ns, phase_ns + (k + 1)·period_ns)
on the projector's time axis (t = 0 at the start of frame 0 for the default clock); before tick
0 and after the last frame the projector is dark (a run never wraps: ``loop`` is held and read
back). The bench integrates the frames over each pattern slot exactly (contracts.timeline).

``SceneProjector`` is the device model the emulated projector instrument holds: what was loaded
(a sequence, or frames uploaded box by box into a ``FrameStore``), its clock, loop flag and
state.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from dmdbench.contracts.geometry import unpack_binary
from dmdbench.contracts.limits import (
    DEFAULT_FRAME_PERIOD_NS,
    DMD_ROWS,
    MAX_SEQUENCE_BYTES,
    PACKINGS,
)
from dmdbench.contracts.ports import frames_crc32
from dmdbench.contracts.timeline.clock import Clock


class SceneProjector:
    """The DMD 1 model: the loaded frames (``source``: a sequence or a FrameStore), its clock
    (``frame_period_ns``, ``phase_ns``), ``loop`` and ``state`` (idle | loaded | running |
    done)."""

    def __init__(self, sequence=None, clock: Clock | None = None, loop: bool = False):
        self.source = sequence
        if clock is None:
            period = (int(sequence.frame_period_ns) if sequence is not None
                      else DEFAULT_FRAME_PERIOD_NS)
            clock = Clock(period, 0)
        self.frame_period_ns, self.phase_ns = clock.period_ns, clock.phase_ns
        self.loop = bool(loop)
        self.state = "idle" if sequence is None else "loaded"
        self._retimed: tuple | None = None

    @property
    def clock(self) -> Clock:
        return Clock(self.frame_period_ns, self.phase_ns)

    @property
    def frames_count(self) -> int:
        src = self.source
        return 0 if src is None else (src.count if isinstance(src, FrameStore) else len(src))

    @property
    def duration_ns(self) -> int:
        """Length of one pass through the sequence."""
        return self.frames_count * self.frame_period_ns

    def start(self) -> None:
        self.state = "running"

    def stop(self) -> None:
        self.state = "loaded" if self.source is not None else "idle"

    def sequence(self):
        """The loaded frames as a sequence whose frame_period_ns is the projector's (the same
        object while nothing changes, so the bench's inner products stay cached)."""
        src, period = self.source, self.frame_period_ns
        if isinstance(src, FrameStore):
            return src.sequence(period)
        if int(src.frame_period_ns) == period:
            return src
        if self._retimed is None or self._retimed[0] is not src or self._retimed[1] != period:
            view = SequenceView(src.frames, src.packing, period, src.truth_centroid_grid,
                                src.bbox, source=src.source)
            self._retimed = (src, period, view)
        return self._retimed[2]

    def frames_crc(self) -> int:
        src = self.source
        if src is None or self.frames_count == 0:
            return 0
        return frames_crc32(src.frames() if isinstance(src, FrameStore) else src.frames)



@dataclass(eq=False)
class SequenceView:
    """A sequences.Sequence-like with the attributes EmulatedBench reads."""

    frames: np.ndarray
    packing: str
    frame_period_ns: int
    truth_centroid_grid: np.ndarray
    bbox: np.ndarray | None = None
    scene: str | None = None
    source: str = ""

    def __len__(self) -> int:
        return int(self.frames.shape[0])

    @property
    def duration_ns(self) -> int:
        return len(self) * int(self.frame_period_ns)

    def frame(self, k: int) -> np.ndarray:
        """Frame k as (768, 1024) uint8: 0/1 for binary, grey levels for uint8."""
        if self.packing == "alp_binary_topdown":
            return unpack_binary(self.frames[k])
        return self.frames[k]


class FrameStore:
    """Frames uploaded box by box (``SEQ:FRAME``): frame k is dark outside its box."""

    def __init__(self):
        self.packing: str | None = None
        self.count = 0
        self._boxes: dict[int, tuple[int, int, np.ndarray]] = {}
        self._frames: np.ndarray | None = None
        self._views: dict[int, SequenceView] = {}

    def put(self, k: int, r0: int, c0: int, rows: int, cols: int, packing: str,
            data: bytes) -> None:
        """Frame k := dark, with stored bytes ``data`` in [r0, r0+rows) × [c0, c0+cols)."""
        width = _check_box(k, r0, c0, rows, cols, packing, len(data))
        if self.packing not in (None, packing):
            raise ValueError(f"packing {packing} differs from the sequence's {self.packing}; "
                             "SEQ:CLEAR first")
        if (max(self.count, k + 1)) * DMD_ROWS * PACKINGS[packing] > MAX_SEQUENCE_BYTES:
            raise ValueError(f"frame {k}: sequence would exceed {MAX_SEQUENCE_BYTES} bytes")
        box = np.frombuffer(data, np.uint8).reshape(rows, width)
        self.packing = packing
        self._boxes[k] = (r0, c0 // 8 if packing == "alp_binary_topdown" else c0, box)
        self.count = max(self.count, k + 1)
        self._frames, self._views = None, {}

    def frames(self) -> np.ndarray:
        """(F, 768, W) uint8, built once per change."""
        if self._frames is None:
            out = np.zeros((self.count, DMD_ROWS, PACKINGS[self.packing or "uint8"]), np.uint8)
            for k, (r0, b0, box) in self._boxes.items():
                out[k, r0 : r0 + box.shape[0], b0 : b0 + box.shape[1]] = box
            out.flags.writeable = False
            self._frames = out
        return self._frames

    def bbox(self) -> np.ndarray:
        """(F, 4) int32 ``[row0, row1, col0, col1)`` of each frame's uploaded box (frames are
        dark outside it; zeros for a frame never sent), so a bench config's planner can sum
        G over the lit rows only, as it does for the host's own sequence."""
        out = np.zeros((self.count, 4), dtype=np.int32)
        per_byte = 8 if self.packing == "alp_binary_topdown" else 1
        for k, (r0, b0, box) in self._boxes.items():
            if box.size:
                out[k] = (r0, r0 + box.shape[0], b0 * per_byte,
                          (b0 + box.shape[1]) * per_byte)
        return out

    def sequence(self, frame_period_ns: int) -> SequenceView:
        """The uploaded frames as a sequence (one object per period, so G stays cached)."""
        if frame_period_ns not in self._views:
            frames = self.frames()
            self._views[frame_period_ns] = SequenceView(
                frames, self.packing, frame_period_ns, np.full((len(frames), 2), np.nan),
                self.bbox(), source="uploaded")
        return self._views[frame_period_ns]


def _check_box(k, r0, c0, rows, cols, packing, size) -> int:
    """Stored bytes per row of an upload box; ValueError naming what does not fit."""
    if packing not in PACKINGS:
        raise ValueError(f"packing must be one of {', '.join(PACKINGS)}, got {packing!r}")
    if k < 0 or r0 < 0 or c0 < 0 or rows < 0 or cols < 0:
        raise ValueError("frame index and box must be >= 0")
    if r0 + rows > DMD_ROWS or c0 + cols > 1024:
        raise ValueError(f"box rows [{r0}, {r0 + rows}) cols [{c0}, {c0 + cols}) exceeds "
                         "768 x 1024")
    binary = packing == "alp_binary_topdown"
    if binary and (c0 % 8 or cols % 8):
        raise ValueError("alp_binary_topdown boxes start and end on whole bytes: c0 and cols "
                         "must be multiples of 8")
    width = cols // 8 if binary else cols
    if size != rows * width:
        raise ValueError(f"box of {rows} x {cols} needs {rows * width} bytes, got {size}")
    return width
