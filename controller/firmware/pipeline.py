"""DSP of one block of whole triples: centroids, median filter (streamed), run-file rows, truth.

For triple j with S1 in slot n0_j and intensities (I1, I2, I3), with the PatternSet's scale:

    x_j = a2·(I2 − b2) / (a1·(I1 − b1)),   y_j = a3·(I3 − b3) / (a1·(I1 − b1))

(``controller.dsp.triple_centroids``; b the optional background; valid only where a1·(I1 − b1)
> min_m00 and no slot of the triple saturated). I are the triples' ``corrected`` values (the
detector deconvolved, when the controller is told its time constant); the run file keeps the
measured ones in ``intensities``. The filtered track is
``StreamingMedian(median)`` of (x, y), equal to the whole-run median filter.

The run-file rows ``/schedule`` [start_ns, end_ns, pattern_index] are the slots as they
happened: each slot's observed start, its end the next slot's observed start (the run's last
slot: start + the tracked period), pattern_index its place in the triple.

Truth is host-side bookkeeping, not device I/O: the true centroid averaged over the triple's
window [start of S1, end of S3) of those same rows, with exact ns overlaps of the projector
frames (``contracts.timeline.overlap_weights`` + ``time_average``), when the sequence carries it.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from contracts.timeline import Clock, overlap_weights, time_average
from controller.dsp import StreamingMedian, triple_centroids
from controller.firmware.schedule import SlotSchedule
from controller.firmware.triples import Triples


@dataclass
class BlockOutput:
    """Rows of one processed block, in run-file stream names (centroid_filtered lags)."""

    schedule: np.ndarray  # (3k, 3) int64
    intensities: np.ndarray  # (3k,) float64
    saturated: np.ndarray  # (3k,) bool
    centroid: np.ndarray  # (k, 2)
    valid: np.ndarray  # (k,)
    truth: np.ndarray  # (k, 2)
    centroid_filtered: np.ndarray  # (j, 2)
    corrected: np.ndarray | None = None  # (3k,) the intensities the centroids were made of
    stats: dict = field(default_factory=dict)

    def __post_init__(self):
        if self.corrected is None:
            self.corrected = self.intensities

    def streams(self) -> dict[str, np.ndarray]:
        return {k: getattr(self, k) for k in ("schedule", "intensities", "saturated",
                                              "centroid", "centroid_filtered", "valid", "truth")}

    def __len__(self) -> int:
        return len(self.valid)


@dataclass
class TruthTable:
    """The sequence's per-frame true centroid on the projector's clock (no sequence: NaN)."""

    centroid_grid: np.ndarray | None
    frame_period_ns: int

    def window_average(self, start_ns: np.ndarray, end_ns: np.ndarray) -> np.ndarray:
        if self.centroid_grid is None or len(start_ns) == 0:
            return np.full((len(start_ns), 2), np.nan)
        w = overlap_weights(start_ns, end_ns, Clock(self.frame_period_ns), len(self.centroid_grid))
        return time_average(self.centroid_grid, w)


class BlockDSP:
    """Stateful across blocks only through the streaming median."""

    def __init__(self, schedule: SlotSchedule, scale: np.ndarray, truth: TruthTable, *,
                 median: int = 5, min_m00: float = 0.0, background=None, combine=None):
        self.schedule, self.truth = schedule, truth
        self.combine = None if combine is None else np.asarray(combine, dtype=np.float64)
        self.scale = np.asarray(scale, dtype=np.float64)
        self.min_m00, self.background = float(min_m00), background
        self.median = StreamingMedian(median)

    def process(self, triples: Triples) -> BlockOutput:
        p = self.schedule.pattern_count
        readings, background = triples.corrected, self.background
        if self.combine is not None:  # the pass's S slots → the P moments' readings
            if background is not None:
                readings = readings - np.asarray(background, dtype=np.float64)
            readings, background = readings @ self.combine.T, None
        cents = triple_centroids(readings, self.scale, min_m00=self.min_m00,
                                 background=background)
        valid = cents.valid & ~triples.saturated.any(axis=1)
        xy = np.where(valid[:, None], cents.xy, 0.0)
        k = len(triples.n0)
        rows = np.stack([triples.start_ns.ravel(), triples.end_ns.ravel(),
                         np.tile(np.arange(p, dtype=np.int64), k)], axis=1)
        truth = self.truth.window_average(triples.start_ns[:, 0], triples.end_ns[:, -1])
        return BlockOutput(rows, triples.values.ravel(), triples.saturated.ravel(), xy, valid,
                           truth, self.median.push(xy, valid), triples.corrected.ravel())

    def flush(self) -> BlockOutput:
        """The filtered rows still held back by the median's window, at the end of the run."""
        return BlockOutput(np.zeros((0, 3), np.int64), np.zeros(0), np.zeros(0, bool),
                           np.zeros((0, 2)), np.zeros(0, bool), np.zeros((0, 2)),
                           self.median.flush())
