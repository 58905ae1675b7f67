"""Centroid accuracy of the ideal bench: grey patterns are exact, dithered ones lie within the
error-diffusion bound derived in tests/dither_bound.py."""

import numpy as np
import pytest
from dmdbench.bench.compute import InnerProducts
from dmdbench.contracts import geometry as geo
from dmdbench.contracts.patterns import moment_patterns
from dmdbench.controller.dsp import triple_centroids
from dmdbench.sequences import parse_scene, render
from scipy import ndimage

from tests.dither_bound import centroid_error_bound_px

# The dithered centroid's error, per axis, is at most N·ε·B(f)/(lit mirrors): one mirror of
# dither error moves x by N / (lit mirrors), and the error diffusion can leave at most ε·B(f)
# mirrors of error, B(f) counting the mirrors at the frame's edges (tests/dither_bound.py).
# (Measured, for comparison: max radial 4.45 / 1.45 / 0.42 / 0.19 px for r = 2 / 5 / 10 / 25.)


def _scene_at(positions, radius_px, encoding="uint8"):
    """One frame per position: a polyline that is at waypoint k at frame k's mid time."""
    pts = ", ".join(f"[{x:.6f}, {y:.6f}]" for x, y in positions)
    times = ", ".join(f"{(k + 0.5) * 45:.1f}" for k in range(len(positions)))
    return (f'[sequence]\nframes = {len(positions)}\nencoding = "{encoding}"\n'
            f'[[objects]]\nshape = "disk"\nradius_px = {radius_px}\n'
            f'[objects.trajectory]\nkind = "polyline"\nwaypoints_px = [{pts}]\n'
            f"times_us = [{times}]\n")


def _positions(n, margin, seed):
    rng = np.random.default_rng(seed)
    return margin + (256 - 2 * margin) * rng.random((n, 2)) + 0.5


def _centroids(seq, encoding):
    weights, scale = moment_patterns().weights(encoding)
    inner = InnerProducts(weights)(seq.frames, seq.packing)
    return triple_centroids(inner.astype(np.float64), scale)


def _center_of_mass(frame):
    r, c = ndimage.center_of_mass(frame[geo.FIELD].astype(np.float64))
    return np.array(geo.mirror_to_moment(r + geo.ROW0, c + geo.COL0))


@pytest.fixture(scope="module", params=[2, 5, 10, 25])
def disks(request):
    r = request.param
    seq = render(parse_scene(_scene_at(_positions(24, r + 2, seed=r), r)))
    truth = np.array([_center_of_mass(seq.frame(k)) for k in range(len(seq))])
    return r, seq, truth


def test_grey_patterns_match_center_of_mass(disks):
    _, seq, truth = disks
    c = _centroids(seq, "grey")
    assert c.valid.all()
    assert np.abs(c.xy - truth).max() < 0.01
    np.testing.assert_allclose(c.xy, seq.truth_centroid_grid, atol=1e-9)


def test_dithered_pattern_error_by_radius(disks):
    r, seq, truth = disks
    c = _centroids(seq, "dithered")
    exact = _centroids(seq, "grey").xy
    err = np.hypot(*(c.xy - truth).T)
    bound = np.array([centroid_error_bound_px(seq.frames[k], seq.packing)
                      for k in range(len(seq))])
    print(f"dithered centroid error, radius {r} px: max {err.max():.3f} px, "
          f"rms {np.sqrt(np.mean(err ** 2)):.3f} px; derived bound per axis >= "
          f"{bound.min():.3f} px")
    assert c.valid.all()
    assert np.all(np.abs(c.xy - exact) <= bound[:, None])
    assert np.abs(c.xy - exact).max() > 0  # the dithering is really in the loop


def test_binary_frames_grey_patterns_exact():
    seq = render(parse_scene(_scene_at(_positions(6, 8, seed=3), 6, "binary")))
    c = _centroids(seq, "grey")
    np.testing.assert_allclose(c.xy, seq.truth_centroid_grid, atol=1e-9)
