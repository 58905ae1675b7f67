"""Sub-super-pixel motion: uint8 disks rendered at x = x0 + 0.1·k.

Grey patterns: the centroid equals the rendered truth (1e-9), lies within the rendering bound
of the disk centre (conftest.rendering_bound_px, derived, not fitted) and so follows the 0.1 px
steps monotonically. Dithered patterns: the error, and so each 0.1 px step, lies within the
error-diffusion bound derived in tests/dither_bound.py (one mirror of dither error moves x by
N / lit mirrors; the diffusion leaves at most ε·B(f) mirrors of error, B(f) from the frame's
edges), which is far above 0.05 px for these disks: the dithered x need not rise at every
step, and nothing is asserted about whether it does.
"""

from __future__ import annotations

import numpy as np
import pytest

pytestmark = pytest.mark.hard

X0, Y0, STEPS = 100.37, 140.71, 21
DITHER_RADII = (3, 5, 10, 25)


def steps_scene(hc, radius_px, supersample):
    xs = X0 + 0.1 * np.arange(STEPS)
    seq = hc.render_text(hc.disk_scene([(x, Y0) for x in xs], radius_px, "uint8", supersample))
    return xs, seq


@pytest.mark.parametrize("radius_px, supersample", [(10, 16), (5, 4), (10, 4), (3, 4)])
def test_grey_centroid_follows_tenth_pixel_steps(hc, patterns, radius_px, supersample):
    xs, seq = steps_scene(hc, radius_px, supersample)
    g1 = hc.inner(seq.frames, "uint8", patterns.grey_weights)[:, 0]
    xy, valid = hc.centroids(seq.frames, "uint8", "grey")
    assert valid.all()
    np.testing.assert_allclose(xy, seq.truth_centroid_grid, rtol=0, atol=1e-9)
    bound = np.array([hc.rendering_bound_px(g, radius_px, supersample) for g in g1])
    err = np.abs(xy - np.stack([xs, np.full(STEPS, Y0)], axis=1)).max(axis=1)
    steps = np.diff(xy[:, 0])
    print(f"\nr = {radius_px} px, supersample {supersample}: |centroid - centre| <= "
          f"{err.max():.4f} px (derived bound {bound.min():.4f}); steps {steps.min():.4f} .. "
          f"{steps.max():.4f} px; y drift {np.ptp(xy[:, 1]):.4f} px")
    assert (err <= bound).all()
    assert (np.abs(steps - 0.1) <= bound[1:] + bound[:-1]).all()  # derived
    assert (steps > 0).all()  # monotonic: proven by the bound when it is < 0.05 px
    assert (np.abs(steps - 0.1) < 0.005).all()  # measured: 0.0975 .. 0.1040


@pytest.mark.parametrize("radius_px", DITHER_RADII)
def test_dithered_centroid_error_is_within_the_derived_bound(hc, radius_px):
    from tests.dither_bound import centroid_error_bound_px

    _, seq = steps_scene(hc, radius_px, 4)
    xy, valid = hc.centroids(seq.frames, "uint8", "dithered")
    assert valid.all()
    bound = np.array([centroid_error_bound_px(f, "uint8") for f in seq.frames])
    dev = np.abs(xy - seq.truth_centroid_grid)
    err = np.hypot(*dev.T)
    steps = np.diff(xy[:, 0])
    print(f"\ndithered, r = {radius_px} px: max error {err.max():.3f} px, rms "
          f"{np.sqrt(np.mean(err**2)):.3f} px (derived bound per axis {bound.min():.3f} px); "
          f"x steps {steps.min():.3f} .. {steps.max():.3f}")
    assert np.all(dev <= bound[:, None])
    assert (np.abs(steps - 0.1) <= bound[1:] + bound[:-1]).all()
    assert dev.max() > 0  # the dither is really in the loop
