"""fourier2: positions from the phases and second moments from the moduli of three Fourier
fringes (contracts.patterns.strategies ``_fourier2``, controller.dsp ``fourier2_moments``).

What it expects: the planes and combine give each fringe's G_w = Σ f·e^{iθ_w} as a brute-force
complex sum over the frame's mirrors gives it; the decoded position of small squares is their
centroid anywhere on the field (the lattice of the waves is Z²: one position, not two); the
covariance of uniform ellipses off the centre is their exact covariance (γ = 1 is exact for an
ellipse to fourth order) and does not depend on where the ellipse is; waves that do not span
Z² are refused; the motion bound holds the change a moving object's pass makes.
"""

from __future__ import annotations

import numpy as np
import pytest
from dmdbench.contracts import geometry as geo
from dmdbench.contracts.patterns.strategies import (
    FOURIER2_GAMMA,
    FOURIER2_ORDER,
    FOURIER2_WAVES,
    STRATEGY_NAMES,
    dither_px2_of,
    fourier2_dither_px2,
    strategy_encoding,
)
from dmdbench.controller.dsp import fourier2_moments, fourier2_motion, wave_inverse

N = geo.GRID_N
X3, Y3 = geo.moment_axes_thirds()
XF = X3[geo.FIELD[1]] / 3.0  # moment x of the field's mirror columns
YF = Y3[geo.FIELD[0]] / 3.0


def _frame(mask_of_xy) -> np.ndarray:
    """(768, 1024) 0/1 frame: the field mirrors whose (x, y) centre the mask takes."""
    frame = np.zeros((geo.DMD_ROWS, geo.DMD_COLS), np.int64)
    frame[geo.FIELD] = mask_of_xy(XF[None, :], YF[:, None])
    return frame


def _ellipse(xc, yc, a, b, deg):
    t = np.radians(deg)

    def mask(x, y):
        dx, dy = x - xc, y - yc
        u = dx * np.cos(t) + dy * np.sin(t)
        v = -dx * np.sin(t) + dy * np.cos(t)
        return ((u / a) ** 2 + (v / b) ** 2 <= 1).astype(np.int64)
    return _frame(mask)


def _decode(frame, base="grey"):
    plan = strategy_encoding("fourier2", base)
    planes = np.asarray(plan.planes, dtype=np.float64)
    slots = np.array([(frame * planes[p]).sum() for p, _ in plan.program])
    moments = (plan.combine @ slots) * plan.scale
    return moments, fourier2_moments(moments[None], N, FOURIER2_WAVES, FOURIER2_GAMMA)


def _brute_force(frame):
    """G_w over the frame's lit mirrors, straight from their coordinates (complex exp)."""
    rows, cols = np.nonzero(frame[geo.FIELD])
    x, y, f = XF[cols], YF[rows], frame[geo.FIELD][rows, cols]
    return np.array([(f * np.exp(2j * np.pi * (wx * (x - 0.5) + wy * (y - 0.5)) / N)).sum()
                     for wx, wy in FOURIER2_WAVES])


def _exact_covariance(frame):
    rows, cols = np.nonzero(frame[geo.FIELD])
    x, y = XF[cols], YF[rows]
    return np.array([x.var(), y.var(), ((x - x.mean()) * (y - y.mean())).mean()]), \
        np.array([x.mean(), y.mean()])


def _angle(cov):
    return np.degrees(0.5 * np.arctan2(2 * cov[2], cov[0] - cov[1]))


def test_fourier2_is_a_strategy_of_seven_slots():
    assert "fourier2" in STRATEGY_NAMES
    for base in ("dithered", "grey"):
        plan = strategy_encoding("fourier2", base)
        assert len(plan.program) == 7 and plan.combine.shape == (7, 7)
        assert [p for p, _ in plan.program] == list(FOURIER2_ORDER)
    assert 1e9 / (7 * 45_000) >= 3000  # the rate the issue asks at 45 µs
    assert dither_px2_of("fourier2+dithered") == fourier2_dither_px2() > 0
    assert dither_px2_of("fourier2+grey") == 0.0


@pytest.mark.parametrize("base", ["grey", "dithered"])
def test_the_fringes_are_the_brute_force_complex_sums(base):
    """Grey: to the weights' rounding (2^-16 of a mirror each); dithered: within the planes'
    Floyd–Steinberg error over the object (a few mirrors of a 2 000-mirror ellipse)."""
    frame = _ellipse(150.2, 101.7, 20, 8, 33)
    moments, _ = _decode(frame, base)
    g = _brute_force(frame)
    m00 = frame.sum()
    assert moments[0] == pytest.approx(m00)
    got = moments[1::2] + 1j * moments[2::2]
    tol = 1e-4 * m00 if base == "grey" else 0.01 * m00
    np.testing.assert_allclose(got, g, atol=tol, rtol=0)


@pytest.mark.parametrize("xy", [(20.3, 230.6), (128.5, 128.5), (201.0, 40.0), (3.0, 3.0),
                                (250.0, 129.0)])
def test_a_small_square_decodes_to_its_centroid_anywhere(xy):
    """3 × 3 mirrors: the phases' position is the centroid (a symmetric object), on both halves
    of the field, where the |w| = 2 fringes alone repeat every N/2."""
    frame = _frame(lambda x, y: ((np.abs(x - xy[0]) < 0.5) & (np.abs(y - xy[1]) < 0.5))
                   .astype(np.int64))
    _, exact = _exact_covariance(frame)
    _, f2 = _decode(frame)
    assert f2.centroids.valid[0]
    np.testing.assert_allclose(f2.centroids.xy[0], exact, atol=2e-3)


@pytest.mark.parametrize("where", [(128.5, 128.5), (143.5, 128.5), (168.5, 90.0),
                                   (60.0, 200.0)])
def test_an_ellipse_has_its_covariance_wherever_it_is(where):
    """A uniform 24 × 9 px (semi-axes) ellipse at 35°: σ within 0.5 % of the largest (0.4 %
    measured: the sixth-order term remains, and the rasterised ellipse is not quite
    uniform), its angle within 0.02° (0.004–0.009°), the same wherever it lies."""
    frame = _ellipse(*where, 24, 9, 35)
    exact, centre = _exact_covariance(frame)
    _, f2 = _decode(frame)
    np.testing.assert_allclose(f2.covariance[0], exact, atol=0.005 * exact.max())
    assert _angle(f2.covariance[0]) == pytest.approx(_angle(exact), abs=0.02)
    np.testing.assert_allclose(f2.centroids.xy[0], centre, atol=2e-3)  # symmetric: centroid


def test_without_the_fourth_cumulant_term_an_ellipse_is_biased():
    """γ matters: the second-order term alone is off by 4.6 % of the largest σ (0.08° in the
    angle), ten times the fourth-order fit's error."""
    frame = _ellipse(128.5, 128.5, 24, 9, 35)
    exact, _ = _exact_covariance(frame)
    moments, _ = _decode(frame)
    plain = fourier2_moments(moments[None], N, FOURIER2_WAVES, 0.0).covariance[0]
    assert np.abs(plain - exact).max() > 5 * 0.005 * exact.max()


def test_waves_that_do_not_span_the_lattice_are_refused():
    with pytest.raises(ValueError, match="span"):
        wave_inverse(np.array([(2, 0), (0, 2), (2, 2)], dtype=np.float64))
    c = wave_inverse(np.asarray(FOURIER2_WAVES, dtype=np.float64))
    np.testing.assert_array_equal(c @ np.asarray(FOURIER2_WAVES), np.eye(2))


def _pattern(plane, x, y):
    if plane == 0:
        return np.ones_like(x)
    wx, wy = FOURIER2_WAVES[(plane - 1) // 2]
    theta = 2 * np.pi * (wx * (x - 0.5) + wy * (y - 0.5)) / N
    return (1 + (np.cos(theta) if plane % 2 else np.sin(theta))) / 2


@pytest.mark.parametrize("v", [(0.3, 0.0), (0.0, 0.8), (1.3, -0.9)])
def test_the_motion_bound_holds_a_moving_cloud(v):
    """A rigid elliptical cloud moving v px per slot: each slot reads its own shifted cloud
    (the analytic patterns); the anisotropy the pass then shows differs from the still
    cloud's by no more than fourier2_motion's B, and B is within 20× of the change."""
    rng = np.random.default_rng(3)
    u = rng.uniform(-1, 1, (40_000, 2))
    u = u[(u**2).sum(axis=1) <= 1] * [20, 7]
    t = np.radians(25)
    cloud = u @ np.array([[np.cos(t), np.sin(t)], [-np.sin(t), np.cos(t)]]) + [150.0, 110.0]

    def decode(speed):
        times = np.arange(7) - 3
        slots = []
        for plane, ts in zip(FOURIER2_ORDER, times, strict=True):
            pos = cloud + np.asarray(speed) * ts
            slots.append(_pattern(plane, pos[:, 0], pos[:, 1]).sum())
        plan = strategy_encoding("fourier2", "dithered")
        m = plan.combine @ np.asarray(slots)
        return fourier2_moments(m[None], N, FOURIER2_WAVES, FOURIER2_GAMMA).covariance[0]

    def anisotropy(c):
        return np.hypot((c[0] - c[1]) / 2, c[2])

    still, moving = decode((0.0, 0.0)), decode(v)
    change = np.hypot((moving[0] - still[0] - moving[1] + still[1]) / 2, moving[2] - still[2])
    slot = {plane: s - 3 for s, plane in enumerate(FOURIER2_ORDER)}
    times = np.array([[slot[1 + 2 * j], slot[2 + 2 * j]] for j in range(3)])
    bound = fourier2_motion(np.abs([v]), np.zeros((1, 2)), FOURIER2_WAVES, times, N)[0]
    assert abs(anisotropy(moving) - anisotropy(still)) <= change <= bound
    assert bound <= 20 * change
