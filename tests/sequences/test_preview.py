"""sequences.preview: frames chosen so that they do not alias with the motion, tiles on the
whole moment field with axes, a legend for the markers, a Figure without pyplot."""

from __future__ import annotations

import numpy as np
import pytest
from dmdbench.contracts import geometry
from dmdbench.sequences import load_sequence
from dmdbench.sequences.preview import frame_states, preview_figure, preview_frames, write_preview
from matplotlib.figure import Figure


def circling(frames: int, period_frames: float, radius_px: float = 20.0) -> np.ndarray:
    k = np.arange(frames)
    phase = 2 * np.pi * k / period_frames
    return np.column_stack([128.5 + radius_px * np.cos(phase),
                            128.5 + radius_px * np.sin(phase)])


def largest_phase_gap(ks: np.ndarray, period_frames: float) -> float:
    """The widest arc of one period's phase that no shown frame falls in (1: all at one)."""
    phase = np.sort((ks % period_frames) / period_frames)
    return float(np.diff(np.r_[phase, phase[0] + 1.0]).max())


@pytest.mark.parametrize("frames", [199, 331, 1607])  # 11·m + 1: an even step of m
def test_evenly_spaced_frames_alias_where_the_chosen_ones_do_not(frames):
    """Periods that divide the even step (one to a tile, two, three...), and others: every
    tile shows a different phase, the widest gap under a quarter of the period."""
    step = (frames - 1) / 11
    even = np.unique(np.linspace(0, frames - 1, 12).round().astype(np.int64))
    aliased = 0
    for period in (step, step / 2, step / 3, 2 * step / 3, 13.7, 20.0, frames / 34):
        if period < 5:
            continue
        ks = preview_frames(circling(frames, period), 12)
        assert largest_phase_gap(ks, period) <= 0.25, period
        aliased += largest_phase_gap(even, period) > 0.9
    assert aliased >= 3  # the even choice puts every tile at one phase for these periods


@pytest.mark.parametrize("frames", [7, 12, 13, 600])
def test_frames_are_increasing_distinct_and_cover_the_sequence(frames):
    ks = preview_frames(circling(frames, 50.0), 12)
    assert ks.dtype == np.int64 and ks[0] == 0
    assert np.all(np.diff(ks) > 0) and ks[-1] < frames
    assert len(ks) == min(frames, 12)
    if frames > 12:  # one frame in each twelfth of the sequence
        spans = np.array_split(np.arange(frames), 12)
        assert [k in span for k, span in zip(ks, spans, strict=True)] == [True] * 12


def test_a_still_object_shows_evenly_spaced_frames():
    ks = preview_frames(np.full((1200, 2), 128.5), 12)
    spans = np.array_split(np.arange(1200), 12)
    assert list(ks[1:]) == [s[len(s) // 2] for s in spans[1:]]


def test_a_spinning_bar_is_told_apart_by_its_shape():
    seq = load_sequence("spinning-bar")
    states = frame_states(seq)
    assert states.shape == (len(seq), 4)
    assert np.ptp(states[:, 2:], axis=0).max() > 10.0  # the elongation turns, in px
    disk = frame_states(load_sequence("static-disk"))
    assert np.allclose(disk[:, 2:] if disk.shape[1] == 4 else 0.0, 0.0, atol=1e-6)


def test_no_frames_is_refused():
    with pytest.raises(ValueError, match="0 frames"):
        preview_frames(np.zeros((0, 2)), 12)


@pytest.fixture(scope="module")
def linear():
    return load_sequence("linear-slow")


def test_tiles_show_the_whole_field_with_axes_and_the_markers_have_a_legend(linear):
    fig = preview_figure(linear, n_frames=5)
    assert isinstance(fig, Figure) and len(fig.axes) == 5 + 2
    field = (0.5, geometry.GRID_N + 0.5)
    for tile in fig.axes[:5]:
        assert tile.get_xlim() == field and tile.get_ylim() == field
        assert len(tile.get_xticks()) == 3 and tile.images
    trajectory, against_time = fig.axes[5:]
    assert [t.get_text() for t in trajectory.get_legend().get_texts()] == [
        "true path", "frames shown (numbered)"]
    assert "frames shown" in [t.get_text() for t in against_time.get_legend().get_texts()]
    assert "○" in fig.get_suptitle()


def test_the_preview_draws_into_given_axes(linear):
    mine = Figure()
    axes = mine.subplots(1, 4 + 2)
    assert preview_figure(linear, n_frames=4, ax=axes) is mine
    with pytest.raises(ValueError, match="must be 6 Axes"):
        preview_figure(linear, n_frames=4, ax=axes[:5])


def test_write_preview_is_a_png(tmp_path, linear):
    path = write_preview(linear, tmp_path / "p.png", n_frames=3)
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
