"""DMD 1, the scene projector: plays a Sequence's frames on a clock.

Frame k is shown during clock tick k, [phase_ns + k·period_ns, phase_ns + (k + 1)·period_ns)
on the projector's time axis (t = 0 at the start of frame 0 for the default clock). Before tick
0, and after the last frame unless ``loop``, the projector is dark (index −1, a black frame).
With ``loop`` tick k shows frame k mod F.

The schedule queries (frame_index_at, frame_at) describe a started playback and do not depend
on the start()/stop() state, which is bookkeeping for the controller's Projector port.
"""

from __future__ import annotations

import numpy as np

from contracts.geometry import DMD_COLS, DMD_ROWS
from contracts.timeline.clock import Clock

DARK = -1


class SceneProjector:
    """The DMD 1 model: which frame of ``sequence`` is on at time t (integer ns)."""

    def __init__(self, sequence, clock: Clock | None = None, loop: bool = False):
        self.sequence = sequence
        self.clock = clock if clock is not None else Clock(int(sequence.frame_period_ns), 0)
        self.loop = bool(loop)
        self._running = False

    @property
    def frames_count(self) -> int:
        return len(self.sequence)

    @property
    def duration_ns(self) -> int:
        """Length of one pass through the sequence."""
        return self.frames_count * self.clock.period_ns

    @property
    def running(self) -> bool:
        return self._running

    def start(self) -> None:
        self._running = True

    def stop(self) -> None:
        self._running = False

    def frame_index_at(self, t_ns):
        """Index of the frame shown at t_ns (int64, same shape as t_ns); −1 where dark."""
        tick = self.clock.tick_at(t_ns)
        if self.loop:
            index = np.where(tick >= 0, tick % self.frames_count, DARK)
        else:
            index = np.where((tick >= 0) & (tick < self.frames_count), tick, DARK)
        return index.astype(np.int64)

    def frame_at(self, t_ns: int) -> np.ndarray:
        """The (768, 1024) uint8 frame shown at one time t_ns; zeros when dark."""
        k = int(self.frame_index_at(t_ns))
        if k == DARK:
            return np.zeros((DMD_ROWS, DMD_COLS), dtype=np.uint8)
        return self.sequence.frame(k)
