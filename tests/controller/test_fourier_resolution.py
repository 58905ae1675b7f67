"""issue 27, a validity that knows its resolution, for the fringe strategies: a ``fourier`` or
``fourier2`` centroid whose dithered fringes alone err more than RESOLUTION_PX (RMS, either
axis) is invalid, reason 8 "unresolved" (controller.plausibility, "The dithering's
resolution", FringeSigma).

What it expects: one mirror, a 2 × 2 block and one-mirror-thick lines (horizontal, vertical,
diagonal, lengths 20 to 300) on the ideal bench: every pass unresolved or valid within 2 px
of the truth, never a valid centroid more than 2 px off; the estimate against the decoded
error of the dithered planes (the controller's own decoding, dithered minus grey) at 150
random placements: at least 1/1.6 of it and at most 2.5 times it (|δG| counts both of δG's
parts, the phase only the one across G: about √2 more); the coarse screen keeps only shapes
resolved on the full lattice; fig5's disk: every pass valid, as before the check.
"""

from __future__ import annotations

import numpy as np
import pytest
from dmdbench.contracts import geometry as geo
from dmdbench.contracts.patterns.strategies import (
    FOURIER2_GAMMA,
    FOURIER2_WAVES,
    centroid_resolution_model,
    plan_for,
)
from dmdbench.controller.dsp import fourier2_moments, fourier_centroids
from dmdbench.controller.plausibility import (
    RESOLUTION_PX,
    SCREEN_PLACEMENTS,
    SCREEN_PX,
    UNRESOLVED,
    VALID,
    FringeSigma,
    PlacedErrors,
    error_prefix,
    fringe_resolution,
)
from dmdbench.controller.settings import RunSettings
from dmdbench.sequences import load_sequence

from dmdbench.workflows.run import run_with_controller
from tests.small_objects import frames_sequence, placed, shape

STRATEGIES = ("fourier", "fourier2")
SHAPES = [("one", 1), ("2x2", 2), ("horizontal", 20), ("horizontal", 300),
          ("vertical", 100), ("diagonal", 300), ("antidiagonal", 40)]


def run(frames: np.ndarray, strategy: str, encoding: str = "dithered"):
    """Each frame held for eight (a pass of 6 or 7 slots sees it alone or with a copy), ideal
    bench, 45 µs."""
    seq = frames_sequence(np.repeat(frames, 8, axis=0))
    return run_with_controller(seq, 45, None, settings=RunSettings(
        median=1, strategy=strategy, encoding=encoding))


@pytest.mark.parametrize("strategy", STRATEGIES)
@pytest.mark.parametrize("kind, length", SHAPES)
def test_below_the_resolution_no_valid_centroid_is_off(strategy, kind, length):
    rng = np.random.default_rng(length + len(kind))
    r = run(placed(shape(kind, length), rng, 8), strategy)
    reason, valid = np.asarray(r.reason), np.asarray(r.valid)
    err = np.hypot(*(np.asarray(r.centroid) - np.asarray(r.truth)).T)
    assert np.all((reason == UNRESOLVED) | (valid & (err <= 2.0))), (reason, err)
    assert not np.any(valid & (err > 2.0))
    if kind in ("one", "2x2"):
        assert np.all(reason == UNRESOLVED)


@pytest.mark.parametrize("strategy", STRATEGIES)
def test_grey_fringes_resolve_one_mirror(strategy):
    # exact weights: no dithering error, so no resolution model and no reason 8
    assert centroid_resolution_model(f"{strategy}+grey") is None
    r = run(placed(shape("one", 1), np.random.default_rng(1), 4), strategy, "grey")
    assert not np.any(np.asarray(r.reason) == UNRESOLVED)


def decoded(name: str, crop: np.ndarray, places) -> np.ndarray:
    """(m, 2) the controller's decoding of ``crop`` at each place (row, column on the field)
    under the encoding ``name``: the slots' readings summed by hand, then combine, scale and
    controller.dsp's phase decoding."""
    plan = plan_for(name)
    planes = np.asarray(plan.planes)[:, geo.FIELD[0], geo.FIELD[1]].astype(np.float64)
    slots = [steps[0][0] for steps in plan.layout]
    h, w = crop.shape
    reads = np.array([[np.sum(planes[p, r:r + h, c:c + w] * crop) for p in slots]
                      for r, c in places])
    moments = reads @ np.asarray(plan.combine).T * np.asarray(plan.scale)
    if name.startswith("fourier2"):
        return fourier2_moments(moments, geo.GRID_N, FOURIER2_WAVES,
                                FOURIER2_GAMMA).centroids.xy
    return fourier_centroids(moments, geo.GRID_N).centroids.xy


def disk(radius: float) -> np.ndarray:
    r = int(np.ceil(radius)) + 1
    rr, cc = np.mgrid[-r:r + 1, -r:r + 1]
    return ((rr - 0.3) ** 2 + (cc - 0.7) ** 2 <= radius * radius).astype(float)


@pytest.mark.oracle
@pytest.mark.parametrize("strategy", STRATEGIES)
@pytest.mark.parametrize("kind", ["vertical", "three thick", "diagonal", "block", "disk"])
def test_the_estimate_is_the_decoded_error(strategy, kind):
    crop = {"vertical": np.ones((150, 1)), "three thick": np.ones((3, 150)),
            "diagonal": np.eye(100), "block": np.ones((6, 6)), "disk": disk(15)}[kind]
    model = centroid_resolution_model(f"{strategy}+dithered")
    fringe = FringeSigma(model)
    sigma = fringe.px(PlacedErrors(error_prefix(model.errors)).rms(crop)[None],
                      fringe.moduli(crop[None]))[0]
    rng = np.random.default_rng(5)
    h, w = crop.shape
    places = [(rng.integers(40, 768 - h - 40), rng.integers(40, 768 - w - 40))
              for _ in range(150)]
    err = (decoded(f"{strategy}+dithered", crop, places)
           - decoded(f"{strategy}+grey", crop, places))
    rms = np.sqrt(np.mean(err**2, axis=0))
    assert np.all(sigma / rms > 1 / 1.6) and np.all(sigma / rms < 2.5), (sigma, rms)


@pytest.mark.parametrize("strategy", STRATEGIES)
def test_the_coarse_screen_keeps_only_resolved_shapes(strategy):
    model = centroid_resolution_model(f"{strategy}+dithered")
    fringe = FringeSigma(model)
    placed_errors = PlacedErrors(error_prefix(model.errors))
    shapes = [disk(r) for r in (3, 6, 10, 15)]
    shapes += [np.ones((a, b)) for a, b in ((4, 4), (8, 30), (2, 300), (20, 20), (5, 120))]
    shapes += [np.eye(n) for n in (50, 200)]
    kept = 0
    for crop in shapes:
        moduli = fringe.moduli(crop[None])
        coarse = fringe.px(placed_errors.rms(crop, SCREEN_PLACEMENTS)[None], moduli)[0]
        full = fringe.px(placed_errors.rms(crop)[None], moduli)[0]
        if np.all(coarse <= SCREEN_PX):
            kept += 1
            assert np.all(full <= RESOLUTION_PX), (crop.shape, coarse, full)
    assert kept >= 3  # the screen does keep some


def test_fringe_resolution_of_frames():
    # one frame dark, one a mirror, one a disk: 0, unresolved, resolved
    frames = placed(shape("one", 1), np.random.default_rng(2), 3)
    frames[0] = 0
    frames[2] = 0
    d = disk(15)
    frames[2, geo.FIELD[0].start + 300:geo.FIELD[0].start + 300 + d.shape[0],
           geo.FIELD[1].start + 200:geo.FIELD[1].start + 200 + d.shape[1]] = d * 255
    seq = frames_sequence(frames)
    for strategy in STRATEGIES:
        got = fringe_resolution(seq.frames, seq.packing, seq.bbox,
                                centroid_resolution_model(f"{strategy}+dithered"))
        assert np.all(got[0] == 0)
        assert np.all(got[1] > 5 * RESOLUTION_PX)
        assert np.all(got[2] < 0.5 * RESOLUTION_PX)


@pytest.mark.parametrize("strategy, passes", [("fourier", 268), ("fourier2", 229)])
def test_fig5_keeps_every_pass_valid(strategy, passes):
    r = run_with_controller(load_sequence("fig5"), 45, None,
                            settings=RunSettings(strategy=strategy))
    reason = np.asarray(r.reason)
    assert len(reason) == passes and np.all(reason == VALID)
