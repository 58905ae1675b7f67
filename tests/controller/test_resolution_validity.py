"""issue 27, validity that knows its resolution: a centroid of dithered S1–S3 whose dithering
alone errs more than RESOLUTION_PX (RMS, either axis) is invalid, reason 8 "unresolved"
(controller.plausibility, "The dithering's resolution"). One mirror, a 2 × 2 block and
one-mirror lines in three directions: never a valid centroid more than 2 px off; fig5's disk:
every pass as before, to the bit."""

from __future__ import annotations

import numpy as np
import pytest
from dmdbench.contracts import geometry as geo
from dmdbench.contracts.patterns.strategies import centroid_dither_errors
from dmdbench.controller.plausibility import (
    REASONS,
    RESOLUTION_PX,
    UNRESOLVED,
    VALID,
    SceneLight,
    dither_resolution,
    edge_sum,
    error_prefix,
    placed_error_px,
)
from dmdbench.controller.settings import RunSettings
from dmdbench.sequences import load_sequence, measure

from dmdbench.workflows.run import run_with_controller
from tests.small_objects import frames_sequence, placed, shape


def run(frames: np.ndarray, encoding: str = "dithered"):
    """Each frame held for three (one pass of S1–S3 sees it alone), ideal bench, 45 µs."""
    seq = frames_sequence(np.repeat(frames, 3, axis=0))
    return run_with_controller(seq, 45, None,
                               settings=RunSettings(median=1, encoding=encoding))


def test_the_code_is_documented():
    assert REASONS[UNRESOLVED] == "unresolved" and UNRESOLVED == 8


def test_the_hard_bound_of_one_mirror():
    # g = −1 at the mirror, c at each of its four predecessors: Σ|g| = 2
    assert edge_sum(np.ones((1, 1))) == pytest.approx(2.0)
    assert edge_sum(np.zeros((4, 4))) == 0.0


@pytest.mark.parametrize("kind", ["one", "2x2", "horizontal", "vertical", "diagonal",
                                  "antidiagonal"])
def test_below_the_resolution_no_valid_centroid_is_off(kind):
    rng = np.random.default_rng(len(kind))
    r = run(placed(shape(kind), rng, 10))
    err = np.hypot(*(np.asarray(r.centroid) - np.asarray(r.truth)).T)
    assert np.all(np.asarray(r.reason) == UNRESOLVED), np.asarray(r.reason)
    assert not np.any(np.asarray(r.valid) & (err > 2.0))


def test_grey_patterns_resolve_one_mirror():
    # exact weights: no dithering error, nothing to declare unresolved
    r = run(placed(shape("one"), np.random.default_rng(1), 6), encoding="grey")
    assert np.all(np.asarray(r.reason) == VALID)
    assert np.abs(np.asarray(r.centroid) - np.asarray(r.truth)).max() < 1e-6


@pytest.mark.parametrize("kind, crop", [
    ("one", shape("one")), ("horizontal", shape("horizontal")),
    ("diagonal", shape("diagonal")), ("thick vertical", np.ones((700, 3))),
    ("disk", None)])
def test_the_estimate_is_the_planes_own_error(kind, crop):
    """placed_error_px (a 32 × 32 lattice of placements) against the planes' error at 300
    other random placements: within a factor 1.6 either way."""
    if crop is None:  # fig5's disk: radius 15 mirrors
        rr, cc = np.mgrid[-16:17, -16:17]
        crop = ((rr - 0.3) ** 2 + (cc - 0.7) ** 2 <= 225).astype(float)
    errors = centroid_dither_errors("dithered").astype(np.float64)
    sigma = placed_error_px(crop, error_prefix(errors))
    rng = np.random.default_rng(5)
    h, w = crop.shape
    got = []
    for _ in range(300):
        r, c = rng.integers(0, 768 - h + 1), rng.integers(0, 768 - w + 1)
        got.append((errors[:, r:r + h, c:c + w] * crop).sum(axis=(1, 2)))
    rms = geo.GRID_N * np.sqrt(np.mean(np.square(got), axis=0)) / crop.sum()
    assert np.all(sigma / rms > 1 / 1.6) and np.all(sigma / rms < 1.6), (sigma, rms)


def test_a_three_mirror_line_of_700_stays_valid():
    frames = placed(np.ones((700, 3)), np.random.default_rng(7), 8)
    r = run(frames)
    assert np.all(np.asarray(r.reason) == VALID)


def test_a_short_three_mirror_line_is_unresolved():
    # 3 × 150: its dithering errs 2 px RMS (and up to 10 px): below the 1 px resolution
    r = run(placed(np.ones((3, 150)), np.random.default_rng(8), 6))
    assert np.all(np.asarray(r.reason) == UNRESOLVED)


def test_fig5_is_unchanged_to_the_bit(monkeypatch):
    import dmdbench.controller.firmware.controller as controller

    seq = load_sequence("fig5")
    light = SceneLight.of(measure.field_light(seq.frames, seq.packing, seq.bbox), 45_000,
                          dither_resolution(seq.frames, seq.packing, seq.bbox,
                                            centroid_dither_errors("dithered")))
    assert np.nanmax(light.resolution) < 0.8 * RESOLUTION_PX  # 0.65 .. 0.79 px
    new = run_with_controller(seq, 45, None, settings=RunSettings())
    monkeypatch.setattr(controller, "centroid_dither_errors", lambda name: None)
    old = run_with_controller(seq, 45, None, settings=RunSettings())
    assert int(np.sum(new.valid)) == 536 == int(np.sum(old.valid))
    for name in ("centroid", "valid", "centroid_filtered", "reason"):
        assert np.array_equal(np.asarray(getattr(new, name)), np.asarray(getattr(old, name)))
    assert round(new.rmse_raw_px.r, 3) == 1.225
