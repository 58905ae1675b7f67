"""The dark reference a controller measures before a run, as a scientist does at the bench.

With DMD 1 showing nothing (every frame dark, the object absent) and DMD 2 playing its
patterns on the run's own timing, each slot still reads the stray light, the detector's dark
counts and whatever light leaks through off mirrors. Its mean per pattern is the background
``b`` the DSP subtracts from every triple (controller.dsp.triple_centroids):

    b_p = mean over the dark run's whole triples of I_p          (after the same slot
                                                                  corrections as the run)
    σ_p = their standard deviation

σ_1 sets the controller's default validity threshold min_m00 = 5·a1·σ_1 (controller.firmware
.controller): with the background subtracted, a dark triple's m00 = a1·(I1 − b1) is noise of
spread a1·σ_1, so half the dark triples would otherwise pass m00 > 0 with a random centroid.

Nothing here knows what is behind the instruments: the dark run is an ordinary run of an
all-dark sequence, so the same code measures the emulated bench and the real one.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from dmdbench.contracts.checks import check_int
from dmdbench.contracts.limits import MAX_RUN_SAMPLES, check_size


@dataclass(eq=False)
class DarkSequence:
    """An all-dark sequence (one shared, read-only zero frame) in the shape of another."""

    frames: np.ndarray
    packing: str
    frame_period_ns: int
    truth_centroid_grid: np.ndarray
    bbox: np.ndarray
    scene: str | None = None
    source: str = "dark"

    def __len__(self) -> int:
        return int(self.frames.shape[0])

    @property
    def duration_ns(self) -> int:
        return len(self) * int(self.frame_period_ns)


def dark_frames_needed(sequence, passes: int | None, pattern_count: int,
                       pattern_period_ns: int, phase_ns: int) -> int:
    """Frames of ``sequence``'s period that hold ``passes`` whole passes of the patterns (and
    one slot to spare for a clock that runs a little slow); None: as many as ``sequence``."""
    if passes is None:
        return len(sequence)
    check_int("background passes", passes, 1, error=ValueError,
              message="background passes must be an integer >= 1, got {value!r}")
    check_size(f"background_passes = {passes}", int(passes) * pattern_count, MAX_RUN_SAMPLES,
               f"slots in the dark run ({pattern_count} a pass)",
               "measure the background over fewer passes")
    span_ns = abs(int(phase_ns)) + (int(passes) * pattern_count + 1) * int(pattern_period_ns)
    return max(1, math.ceil(span_ns / int(sequence.frame_period_ns)))


def dark_sequence(sequence, frames: int) -> DarkSequence:
    """``frames`` dark frames with ``sequence``'s packing, frame shape and frame period."""
    zero = np.zeros((1,) + tuple(sequence.frames.shape[1:]), dtype=np.uint8)
    zero.flags.writeable = False
    return DarkSequence(np.broadcast_to(zero, (frames,) + zero.shape[1:]), sequence.packing,
                        int(sequence.frame_period_ns), np.full((frames, 2), np.nan),
                        np.zeros((frames, 4), dtype=np.int32))


def dark_triples(blocks, pattern_count: int) -> np.ndarray:
    """(k, P) corrected values of the whole, unsaturated triples of the processed ``blocks``
    (controller BlockOutput); ValueError when there is none."""
    values = [b.corrected.reshape(len(b), -1) for b in blocks if len(b)]  # a pass's readings:
    if not values:  # one per slot, or two (on, off) with a two-channel detector
        raise ValueError("the dark run gave no whole triple: check the detector's triggers")
    triples = np.concatenate(values).reshape(-1, pattern_count)
    saturated = np.concatenate([b.saturated.reshape(len(b), -1) for b in blocks if len(b)])
    keep = ~saturated.any(axis=1)
    if not keep.any():
        raise ValueError("every triple of the dark run saturated the detector: lower its gain")
    return triples[keep]


def mean_per_pattern(blocks, pattern_count: int) -> tuple[float, ...]:
    """(P,) mean corrected value of each pattern over the dark run's ``dark_triples``."""
    return tuple(float(v) for v in dark_triples(blocks, pattern_count).mean(axis=0))


def std_per_pattern(blocks, pattern_count: int) -> tuple[float, ...]:
    """(P,) sample standard deviation (ddof = 1) of each pattern over the ``dark_triples``:
    σ_dark, the spread a dark triple's reading has about the background ``b`` (0 with a
    single triple)."""
    triples = dark_triples(blocks, pattern_count)
    if len(triples) < 2:
        return (0.0,) * pattern_count
    return tuple(float(v) for v in triples.std(axis=0, ddof=1))
