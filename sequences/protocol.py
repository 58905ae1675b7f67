"""What a sequence is, as types: the parts every sequence has and the parts only some have.

Three classes play a sequence on DMD 1: ``sequences.Sequence`` (rendered or read from a file),
``bench.scene_projector.SequenceView`` (a sequence retimed, or frames uploaded box by box) and
``controller.firmware.background.DarkSequence`` (the dark run's all-dark frames). All three
satisfy ``SequenceLike``; only a ``Sequence`` satisfies ``SequenceTruth`` too (the truth beyond
the centroids, measured by the renderer or stored in a file).

    isinstance(seq, SequenceLike)     # frames, packing, clock, truth, bbox, scene, source
    isinstance(seq, SequenceTruth)    # and second moments, light in the field, truth_of

Both are ``runtime_checkable``: ``isinstance`` checks that the attributes are there, not their
types (a static checker checks those).
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np


@runtime_checkable
class FramesLike(Protocol):
    """(F, 768, W) uint8 frames that read chunk by chunk: an ndarray, an h5py dataset, a
    memmap or a ``sequences.frames.ChunkedFrames``."""

    @property
    def shape(self) -> tuple[int, ...]: ...

    @property
    def dtype(self) -> np.dtype: ...

    def __getitem__(self, key): ...


@runtime_checkable
class SequenceLike(Protocol):
    """What DMD 1 plays: F frames of ``packing`` shown for ``frame_period_ns`` each, the true
    centroid of each frame (NaN where unknown), each frame's lit box (None: not known) and
    where the frames came from (``scene``: the scene's TOML text or None; ``source``)."""

    frames: FramesLike
    packing: str
    frame_period_ns: int
    truth_centroid_grid: np.ndarray
    bbox: np.ndarray | None
    scene: str | None
    source: str

    def __len__(self) -> int: ...

    @property
    def duration_ns(self) -> int: ...


@runtime_checkable
class SequenceTruth(SequenceLike, Protocol):
    """A sequence with the optional truth: ``truth_second_moments`` (F, 3) or None,
    ``field_light`` (F,) or None, what the truth is of (``truth_of``, sequences.sequence
    .TRUTH_OF) and the file's own truth when it is the whole object's (``whole_truth``)."""

    truth_second_moments: np.ndarray | None
    field_light: np.ndarray | None
    truth_of: str
    whole_truth: np.ndarray | None
