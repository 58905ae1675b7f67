"""Strategy ``fourier`` (Zhang et al., Opt. Express 27(24) 35394, 2019): six phase-shifted
single-period Fourier patterns, dithered like S1–S3, decoded by the phase of
C = (2I₀ − I₁ − I₂) + i√3(I₁ − I₂). The decoding is held to an independent phase computation
(a brute-force DFT of the frame over its lit mirrors, written here from the geometry's
mirror -> moment convention), on small objects at many positions, and run through the
controller on the linear-slow preset."""

from __future__ import annotations

import cmath
import math

import numpy as np
import pytest
from dmdbench.contracts import geometry as geo
from dmdbench.contracts.patterns.strategies import plan_for, strategy_encoding
from dmdbench.controller.dsp import fourier_centroids
from dmdbench.controller.plausibility import PHASE_WRAP, VALID, WEAK_FRINGE, fringe_reasons
from dmdbench.controller.settings import RunSettings
from dmdbench.sequences.sequence_file import _render_preset

from dmdbench.workflows.run import run_with_controller
from tests.dither_bound import EPSILON, edge_weight


def _square(x_px, y_px, half_mirrors):
    """A (768, 1024) frame lit on the (2h+1)² mirrors around moment point (x, y)."""
    row, col = geo.moment_to_mirror(x_px, y_px)
    r, c = int(round(row)), int(round(col))
    f = np.zeros((geo.DMD_ROWS, geo.DMD_COLS))
    f[r - half_mirrors:r + half_mirrors + 1, c - half_mirrors:c + half_mirrors + 1] = 1.0
    return f


def _readings(plan, frame):
    return np.array([(frame * plan.planes[p].astype(np.float64)).sum() for p, _ in plan.program])


def _decoded(plan, frame):
    moments = (plan.combine @ _readings(plan, frame)) * plan.scale
    return fourier_centroids(moments[None, :], geo.GRID_N).centroids.xy[0]


def _dft_position(frame):
    """Independent of the product: for each lit mirror its moment coordinates (one mirror at
    a time, through geometry.mirror_to_moment), the first Fourier coefficient of the light
    summed term by term with cmath, and its phase turned back into a position on [½, N + ½)."""
    n = geo.GRID_N
    gx = gy = 0j
    for row, col in zip(*np.nonzero(frame), strict=True):
        x, y = geo.mirror_to_moment(row, col)
        w = float(frame[row, col])
        gx += w * cmath.exp(2j * math.pi * (x - 0.5) / n)
        gy += w * cmath.exp(2j * math.pi * (y - 0.5) / n)
    return [0.5 + n * (cmath.phase(g) % (2 * math.pi)) / (2 * math.pi) for g in (gx, gy)]


@pytest.mark.parametrize("xy", [(1.5, 255.5), (20.2, 64.0), (128.5, 128.5), (200.0, 3.7),
                                (250.3, 199.9)])
def test_grey_decoding_equals_the_dft_phase_and_the_point_itself(xy):
    frame = _square(*xy, half_mirrors=1)  # 3x3 mirrors: symmetric, its circular mean = centre
    want = _dft_position(frame)
    got = _decoded(plan_for("fourier+grey"), frame)
    np.testing.assert_allclose(got, want, atol=2e-3)  # W = 2^16: rounding of the weights
    centre = geo.mirror_to_moment(*np.argwhere(frame).mean(axis=0))
    np.testing.assert_allclose(got, centre, atol=2e-3)  # sign and half-pixel convention


@pytest.mark.parametrize(("xy", "half"), [((10.0, 240.0), 7), ((64.0, 100.0), 7),
                                         ((128.5, 128.5), 3), ((190.0, 30.0), 12),
                                         ((250.0, 128.0), 1)])
def test_dithered_decoding_is_within_the_dithering_bound_of_the_dft(xy, half):
    """Floyd–Steinberg's derived bound (tests/dither_bound.py: |<f, b − P>| <= ε·B(f) for
    each pattern, P in [0, 1]) through C's rows (2, −1, −1) and √3·(1, −1): |δC| <= √28·ε·B,
    so the phase moves by at most asin(|δC|/|C|), C = (3/2)·conj(G) from the DFT."""
    frame = _square(*xy, half_mirrors=half)
    got = np.asarray(_decoded(strategy_encoding("fourier", "dithered"), frame))
    want = np.asarray(_dft_position(frame))
    delta_c = math.sqrt(28) * EPSILON * edge_weight(frame[geo.FIELD])
    n = geo.GRID_N
    for axis in (0, 1):
        modulus = 1.5 * abs(sum(np.exp(2j * np.pi * (np.array(geo.mirror_to_moment(
            *np.nonzero(frame))[axis]) - 0.5) / n)))
        bound_px = n * math.asin(min(1.0, delta_c / modulus)) / (2 * math.pi)
        error = abs((got[axis] - want[axis] + n / 2) % n - n / 2)  # on the circle
        assert error <= bound_px + 1e-9, (axis, error, bound_px)


def test_the_plan_six_binary_planes_five_rows_and_m00():
    plan = strategy_encoding("fourier", "dithered")
    assert plan.name == "fourier+dithered" and len(plan.program) == 6
    assert plan.combine.shape == (5, 6) and set(np.unique(plan.planes)) == {0, 1}
    np.testing.assert_allclose(plan.combine[1:].sum(axis=1), 0.0, atol=1e-12)
    frame = _square(100.0, 100.0, 20)
    m00 = (plan_for("fourier+grey").combine @ _readings(plan_for("fourier+grey"), frame))[0]
    assert m00 * plan_for("fourier+grey").scale[0] == pytest.approx(frame.sum(), rel=1e-4)
    assert not plan.planes[:, :, :geo.COL0].any()  # nothing outside the field


def test_weak_fringe_and_phase_wrap_reasons():
    reason = np.zeros(4, np.uint8)
    xy = np.array([[100.0, 100.0], [100.0, 100.0], [0.6, 100.0], [0.6, 100.0]])
    modulus = np.array([[50.0, 50.0], [50.0, 3.0], [50.0, 50.0], [5e4, 5e4]])
    sigma = np.ones((4, 2))
    got = fringe_reasons(reason, xy, modulus, sigma)
    # 3 <= 6.2 σ: weak; 0.1 px from the edge with σ_x = 256/(2π·50) = 0.8 px: may have wrapped;
    # the same with a modulus of 5e4 (σ_x = 0.8 mpx): not
    assert got.tolist() == [VALID, WEAK_FRINGE, PHASE_WRAP, VALID]
    assert fringe_reasons(np.array([3], np.uint8), xy[:1], modulus[:1] * 0, sigma[:1])[0] == 3


def test_fourier_on_linear_slow_at_45_us_against_moments1():
    """The must-show: ≥ 3600 centroids/s with 6 slots, RMSE within 1.5× moments1's."""
    seq = _render_preset("linear-slow")
    four = run_with_controller(seq, 45, None, settings=RunSettings(strategy="fourier", median=1))
    one = run_with_controller(seq, 45, None, settings=RunSettings(median=1))
    assert four.frame_rate_hz >= 3600 and four.strategy == "fourier"
    assert four.valid.all() and len(four.schedule) == 6 * len(four.valid)
    assert four.errors["rmse_px"]["r"] <= 1.5 * one.errors["rmse_px"]["r"]
