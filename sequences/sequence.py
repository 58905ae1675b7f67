"""The Sequence: what DMD 1 plays, F frames on one clock with their truth (the dataclass the
renderer, the sequence files and the instruments share; sequences.sequence_file reads and
writes it)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from dmdbench.contracts import geometry
from dmdbench.contracts.limits import PACKINGS
from dmdbench.sequences import measure

TRUTH_OF = ("field light", "whole object")
"""What a sequence's truth is the centroid of (a sequence file's ``/truth`` attr truth_of)."""


def frames_shape_error(frames, packing: str) -> str | None:
    """Why ``frames`` does not fit ``packing``, or None when it does."""
    if packing not in PACKINGS:
        return f"packing must be one of {', '.join(PACKINGS)}, got {packing!r}"
    want = (geometry.DMD_ROWS, measure.frame_width(packing))
    if frames.dtype != np.uint8:
        return f"frames must be uint8, got {frames.dtype}"
    if frames.ndim != 3 or frames.shape[1:] != want or frames.shape[0] < 1:
        return f"frames must be (F >= 1, {want[0]}, {want[1]}) for {packing}, got {frames.shape}"
    return None


@dataclass(eq=False)
class Sequence:
    """What DMD 1 plays: F frames, each shown for ``frame_period_ns``, and their truth."""

    frames: np.ndarray
    packing: str
    frame_period_ns: int
    truth_centroid_grid: np.ndarray
    bbox: np.ndarray | None
    scene: str | None
    source: str = ""
    truth_second_moments: np.ndarray | None = None  # (F, 3) var_x, var_y, cov (px²), optional
    # (F,) the light of each frame inside the moment field, as sequences.measure.field_light
    # gives it (known to a renderer from the pass that measures the truth; not stored in files)
    field_light: np.ndarray | None = None
    # what the truth is of (TRUTH_OF): the light inside the moment field (the renderer's), or
    # the whole object (a file's, an external tool's); for the whole object, ``whole_truth``
    # (F, 2) is the file's truth as it is, and truth_centroid_grid the same with NaN where the
    # frame's light in the field is partial (nothing there to compare with it)
    truth_of: str = "field light"
    whole_truth: np.ndarray | None = None

    def __post_init__(self):
        problem = frames_shape_error(self.frames, self.packing)
        if problem:
            raise ValueError(f"Sequence {self.source!r}: {problem}")
        self.truth_centroid_grid = np.asarray(self.truth_centroid_grid, dtype=np.float64)
        if self.truth_centroid_grid.shape != (len(self), 2):
            raise ValueError(f"truth_centroid_grid must be ({len(self)}, 2), "
                             f"got {self.truth_centroid_grid.shape}")
        if self.truth_second_moments is not None:
            self.truth_second_moments = np.asarray(self.truth_second_moments, dtype=np.float64)
            if self.truth_second_moments.ndim == 2 and len(self.truth_second_moments) != len(self):
                # frames sliced (dataclasses.replace) without their second moments: these no
                # longer describe the frames, and the truth is optional
                self.truth_second_moments = None
            elif self.truth_second_moments.shape != (len(self), 3):
                raise ValueError(f"truth_second_moments must be ({len(self)}, 3), "
                                 f"got {self.truth_second_moments.shape}")
        if self.field_light is not None:
            self.field_light = np.asarray(self.field_light, dtype=np.float64)
            if self.field_light.ndim == 1 and len(self.field_light) != len(self):
                self.field_light = None  # frames sliced without it: it no longer describes them
            elif self.field_light.shape != (len(self),):
                raise ValueError(f"field_light must be ({len(self)},), "
                                 f"got {self.field_light.shape}")

        if self.truth_of not in TRUTH_OF:
            raise ValueError(f"Sequence {self.source!r}: truth_of must be one of "
                             f"{', '.join(map(repr, TRUTH_OF))}, got {self.truth_of!r}")
        if self.whole_truth is not None:
            self.whole_truth = np.asarray(self.whole_truth, dtype=np.float64)
            if self.whole_truth.shape != (len(self), 2):
                self.whole_truth = None  # frames sliced without it: it no longer describes them

    @property
    def truth_partial(self) -> np.ndarray:
        """(F,) bool: frames whose truth is the whole object's while their light in the field
        is partial (their truth withheld: NaN in truth_centroid_grid)."""
        if self.whole_truth is None:
            return np.zeros(len(self), bool)
        return np.isfinite(self.whole_truth).all(axis=1) & np.isnan(
            self.truth_centroid_grid).any(axis=1)

    def __len__(self) -> int:
        return int(self.frames.shape[0])

    @property
    def is_binary(self) -> bool:
        return self.packing == "alp_binary_topdown"

    @property
    def duration_ns(self) -> int:
        return len(self) * int(self.frame_period_ns)

    def frame(self, k: int) -> np.ndarray:
        """Frame k as (768, 1024) uint8: 0/1 for binary, grey levels for uint8."""
        if self.is_binary:
            return geometry.unpack_binary(self.frames[k])
        return self.frames[k]
