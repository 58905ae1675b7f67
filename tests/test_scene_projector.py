"""DMD 1, the scene projector: which frame is on at time t."""

from __future__ import annotations

import numpy as np
import pytest

from bench.scene_projector import DARK, SceneProjector
from contracts.geometry import pack_binary
from contracts.timeline.clock import Clock
from sequences import Sequence

PERIOD_NS = 45_000


@pytest.fixture
def seq() -> Sequence:
    """Three frames; frame k lights k + 1 mirrors of row 0."""
    frames = np.zeros((3, 768, 1024), dtype=np.uint8)
    for k in range(3):
        frames[k, 0, : k + 1] = 1
    return Sequence(pack_binary(frames), "alp_binary_topdown", PERIOD_NS,
                    np.zeros((3, 2)), None, None, "test")


def test_frame_index_at_boundaries(seq):
    proj = SceneProjector(seq)
    t = np.array([-1, 0, PERIOD_NS - 1, PERIOD_NS, 2 * PERIOD_NS, 3 * PERIOD_NS - 1,
                  3 * PERIOD_NS, 10 * PERIOD_NS])
    np.testing.assert_array_equal(proj.frame_index_at(t), [DARK, 0, 0, 1, 2, 2, DARK, DARK])
    assert proj.frames_count == 3 and proj.duration_ns == 3 * PERIOD_NS
    assert proj.clock == Clock(PERIOD_NS, 0)


def test_frame_index_at_keeps_shape_and_dtype(seq):
    t = np.arange(12, dtype=np.int64).reshape(3, 4) * 20_000
    index = SceneProjector(seq).frame_index_at(t)
    assert index.shape == (3, 4) and index.dtype == np.int64
    assert int(SceneProjector(seq).frame_index_at(50_000)) == 1


def test_loop_wraps_but_is_dark_before_start(seq):
    proj = SceneProjector(seq, loop=True)
    t = np.array([-1, 3 * PERIOD_NS, 4 * PERIOD_NS + 5, 302 * PERIOD_NS, 3000 * PERIOD_NS - 1])
    np.testing.assert_array_equal(proj.frame_index_at(t), [DARK, 0, 1, 2, 2])


def test_clock_phase_and_period(seq):
    proj = SceneProjector(seq, Clock(10_000, 1_000))
    np.testing.assert_array_equal(proj.frame_index_at([999, 1_000, 10_999, 11_000, 31_000]),
                                  [DARK, 0, 0, 1, DARK])
    assert proj.duration_ns == 30_000


def test_frame_at_shows_frames_and_dark(seq):
    proj = SceneProjector(seq)
    assert proj.frame_at(PERIOD_NS + 7).sum() == 2
    np.testing.assert_array_equal(proj.frame_at(PERIOD_NS), seq.frame(1))
    dark = proj.frame_at(-5)
    assert dark.shape == (768, 1024) and dark.dtype == np.uint8 and not dark.any()
    assert not proj.frame_at(3 * PERIOD_NS).any()


def test_start_stop_state(seq):
    proj = SceneProjector(seq)
    assert not proj.running
    proj.start()
    assert proj.running
    proj.stop()
    assert not proj.running
