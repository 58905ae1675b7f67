"""sequences.protocol: the three sequence classes satisfy SequenceLike; only a Sequence holds
the optional truth (SequenceTruth); what lacks a part is not a sequence."""

from __future__ import annotations

import types

import h5py
import numpy as np
import pytest
from dmdbench.bench.scene_projector.projector import FrameStore, SequenceView
from dmdbench.controller.firmware.background import DarkSequence, dark_sequence
from dmdbench.sequences import Sequence, read_sequence, write_sequence
from dmdbench.sequences.frames import ChunkedFrames
from dmdbench.sequences.protocol import FramesLike, SequenceLike, SequenceTruth

F = 3


def _sequence() -> Sequence:
    frames = np.zeros((F, 768, 128), np.uint8)
    frames[:, 380:390, 60:64] = 0xFF
    return Sequence(frames, "alp_binary_topdown", 45_000, np.full((F, 2), 128.5), None, None,
                    source="test")


def _view() -> SequenceView:
    seq = _sequence()
    return SequenceView(seq.frames, seq.packing, 30_000, seq.truth_centroid_grid)


def _uploaded() -> SequenceView:
    store = FrameStore()
    store.put(0, 0, 0, 8, 8, "alp_binary_topdown", b"\xff" * 8)
    return store.sequence(45_000)


MAKERS = {"Sequence": _sequence, "SequenceView": _view, "uploaded": _uploaded,
          "DarkSequence": lambda: dark_sequence(_sequence(), F)}


@pytest.mark.parametrize("name", MAKERS)
def test_each_sequence_class_is_sequence_like(name):
    seq = MAKERS[name]()
    assert isinstance(seq, SequenceLike)
    assert isinstance(seq.frames, FramesLike)
    assert len(seq) == seq.frames.shape[0] and seq.duration_ns == len(seq) * seq.frame_period_ns


def test_only_a_sequence_holds_the_optional_truth():
    assert isinstance(_sequence(), SequenceTruth)
    assert not isinstance(_view(), SequenceTruth)
    assert not isinstance(dark_sequence(_sequence(), F), SequenceTruth)
    assert isinstance(dark_sequence(_sequence(), F), DarkSequence)


@pytest.mark.parametrize("missing", ["frames", "packing", "frame_period_ns",
                                     "truth_centroid_grid", "bbox", "scene", "source"])
def test_an_object_missing_one_part_is_not_a_sequence(missing):
    seq = _sequence()
    parts = {k: getattr(seq, k) for k in ("frames", "packing", "frame_period_ns",
                                           "truth_centroid_grid", "bbox", "scene", "source")}
    del parts[missing]
    duck = type("Duck", (), {"__len__": lambda self: F, "duration_ns": 1})()
    vars(duck).update(parts)
    assert not isinstance(duck, SequenceLike)
    vars(duck)[missing] = getattr(seq, missing)
    assert isinstance(duck, SequenceLike)


def test_frames_like(tmp_path):
    with h5py.File(tmp_path / "f.h5", "w") as f:
        ds = f.create_dataset("x", data=np.zeros((1, 768, 128), np.uint8))
        assert isinstance(ds, FramesLike)
    chunked = ChunkedFrames(2, 128, lambda k0, k1: np.zeros((k1 - k0, 768, 128), np.uint8),
                            prefetch=False)
    assert isinstance(chunked, FramesLike) and isinstance(np.zeros(3), FramesLike)
    assert not isinstance([[0]], FramesLike) and not isinstance(types.SimpleNamespace(), FramesLike)


def test_any_sequence_like_is_written_its_missing_truth_measured(tmp_path):
    view = _view()  # no second moments of its own: the file's are measured from the frames
    back = read_sequence(write_sequence(tmp_path / "v.h5", view))
    assert np.array_equal(np.asarray(back.frames), view.frames)
    assert back.frame_period_ns == 30_000 and back.truth_second_moments is not None
    seq = _sequence()
    again = read_sequence(write_sequence(tmp_path / "s.h5", seq))
    np.testing.assert_array_equal(again.truth_centroid_grid, seq.truth_centroid_grid)
