"""The projection blur against an analytic Gaussian PSF of σ mirrors: its moments, its peak and
the light it loses at an edge (adjointness and unit sum alone pass a blur of any width).

Expected values, from k(Δr, Δc) ∝ exp(−(Δr² + Δc²)/(2σ²)) sampled on the mirror grid and
truncated at 4σ (bench.optics.blur):

- the impulse response has unit mass, its centre of mass at the impulse, variance σ² along rows
  and along columns and no covariance. Sampling changes a Gaussian's variance by a relative
  ~exp(−2π²σ²) (Poisson summation: < 1e-8 for σ >= 1); truncating at 4σ removes the tails,
  whose share of the variance is 2·(4·φ(4) + Q(4)) = 1.13e-3. So |var/σ² − 1| <= 2e-3;
- its peak is the product of two 1-D peaks, each 1/(σ√(2π)) to the same relative accuracy;
- an impulse on a corner mirror keeps the quadrant of the (symmetric, separable) kernel that
  falls on the DMD, ((1 + g0)/2)² with g0 the 1-D peak: light beyond the edge is lost.

What it expects: the PSF's mass, centre, variance σ² (to the 4σ truncation's 2e-3), peak
1/(2πσ²), a corner keeps ((1 + g0)/2)²
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from dmdbench.bench.optics import ProjectionBlur

pytestmark = pytest.mark.oracle

TAIL_VARIANCE_SHARE = 2 * (4 * math.exp(-8) / math.sqrt(2 * math.pi)
                           + 0.5 * math.erfc(4 / math.sqrt(2)))


def _impulse_response(sigma: float, size: int = 121, at=(60, 60)) -> np.ndarray:
    image = np.zeros((1, size, size))
    image[0, at[0], at[1]] = 1.0
    return ProjectionBlur(sigma).apply(image)[0]


def _moments(k: np.ndarray):
    r, c = np.indices(k.shape, dtype=np.float64)
    mass = k.sum()
    mr, mc = (k * r).sum() / mass, (k * c).sum() / mass
    vr = (k * (r - mr) ** 2).sum() / mass
    vc = (k * (c - mc) ** 2).sum() / mass
    cov = (k * (r - mr) * (c - mc)).sum() / mass
    return mass, mr, mc, vr, vc, cov


def test_the_tail_share_used_for_the_tolerance():
    assert TAIL_VARIANCE_SHARE == pytest.approx(1.13e-3, rel=0.01)


@pytest.mark.parametrize("sigma", [1.0, 1.7, 2.5, 4.0, 6.0])
def test_impulse_response_has_the_moments_of_a_gaussian_of_sigma_mirrors(sigma):
    k = _impulse_response(sigma)
    mass, mr, mc, vr, vc, cov = _moments(k)
    assert mass == pytest.approx(1.0, abs=1e-12)
    assert (mr, mc) == (pytest.approx(60.0, abs=1e-9), pytest.approx(60.0, abs=1e-9))
    tol = 2 * TAIL_VARIANCE_SHARE
    assert abs(vr / sigma**2 - 1) <= tol and abs(vc / sigma**2 - 1) <= tol, (vr, vc)
    assert abs(cov) <= 1e-9
    g0 = 1 / (sigma * math.sqrt(2 * math.pi))
    assert k[60, 60] == pytest.approx(g0**2, rel=2 * tol)
    assert k.min() >= 0.0


@pytest.mark.parametrize("sigma", [1.5, 3.0])
def test_a_corner_mirror_keeps_one_quadrant_of_the_psf(sigma):
    k = _impulse_response(sigma, size=64, at=(0, 0))
    g0 = 1 / (sigma * math.sqrt(2 * math.pi))
    expected = ((1 + g0) / 2) ** 2
    assert k.sum() == pytest.approx(expected, rel=2 * TAIL_VARIANCE_SHARE + 1e-6)


def test_every_pattern_is_blurred_alike_and_a_plane_stays_a_plane_inside():
    # a linear ramp (an S2-like pattern) is unchanged by a symmetric unit-mass kernel away from
    # the edges, and a constant is kept: the blur does not change the moment patterns' interior
    sigma = 2.0
    rows, cols = np.indices((80, 90), dtype=np.float64)
    patterns = np.stack([np.ones((80, 90)), cols / 90.0, rows / 80.0])
    out = ProjectionBlur(sigma).apply(patterns)
    inner = (slice(10, -10), slice(10, -10))
    for p in range(3):
        np.testing.assert_allclose(out[p][inner], patterns[p][inner], rtol=0, atol=1e-12)
