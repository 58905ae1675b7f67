"""The controller's streaming deconvolution (controller.dsp.StreamingDeconvolution) undoes a
first-order detector: checked against the detector's closed form and a fine numerical
integration of τ·y' = u − y, not against the inverse it is built from.

For back-to-back slots of length T and a = exp(−T/τ), a detector settled at the rate of the
first slot turns charges X_n into Y_n = X_n + (y_n − X_n/T)·τ·(1 − a), with
y_{n+1} = X_n/T + (y_n − X_n/T)·a. So a step from X to 0 leaks Y = (X/T)·τ·(1 − a) into the
first dark slot, and a·(X/T)·τ·(1 − a) into the next; the deconvolution must give 0 there.

What it expects: the streaming deconvolution against the detector's closed form and a Simpson
integration of τ·y' = u − y
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from dmdbench.controller.dsp import StreamingDeconvolution
from scipy import integrate

pytestmark = pytest.mark.oracle

PERIOD = 45_000
TAU = 1e9 / (2 * math.pi * 20_000.0)


def detector(x: np.ndarray, t: float = PERIOD, tau: float = TAU, steps: int = 2000):
    """Slot integrals of τ·y' = u − y (piecewise-constant u = x/t), by the exact solution on a
    fine grid and Simpson's rule; y starts settled at the first slot's rate."""
    out, y = [], x[0] / t
    for xn in x:
        u = xn / t
        ts = np.linspace(0.0, t, steps + 1)
        ys = u + (y - u) * np.exp(-ts / tau)
        out.append(integrate.simpson(ys, x=ts))
        y = ys[-1]
    return np.array(out)


def _push_in_blocks(d: StreamingDeconvolution, y: np.ndarray, n: np.ndarray, cuts) -> np.ndarray:
    bounds = zip([0, *cuts], [*cuts, len(y)], strict=True)
    return np.concatenate([d.push(y[a:b], n[a:b]) for a, b in bounds])


def test_a_step_to_dark_is_undone_exactly():
    x = np.array([900.0] * 5 + [0.0] * 4)
    a = math.exp(-PERIOD / TAU)
    leak = 900.0 / PERIOD * TAU * (1 - a)
    y = x.copy()
    y[5], y[6], y[7], y[8] = leak, a * leak, a * a * leak, a**3 * leak
    y[4] = 900.0  # settled: equal slots do not leak
    out = StreamingDeconvolution(TAU, PERIOD).push(y, np.arange(9))
    np.testing.assert_allclose(out, x, rtol=0, atol=1e-9)


@pytest.mark.parametrize("cuts", [[], [1], [3, 4, 10], [7, 8, 9, 15, 19]])
def test_blocks_of_any_size_recover_the_charges_of_a_fine_integration(cuts):
    rng = np.random.default_rng(len(cuts))
    x = rng.uniform(0.0, 2000.0, 24)
    y = detector(x)
    d = StreamingDeconvolution(TAU, PERIOD)
    out = _push_in_blocks(d, y, np.arange(100, 124), cuts)
    np.testing.assert_allclose(out, x, rtol=1e-6, atol=1e-6)


def test_a_break_in_the_slot_indices_restarts_settled_on_the_next_slot():
    rng = np.random.default_rng(3)
    first, second = rng.uniform(100, 1000, 10), rng.uniform(100, 1000, 10)
    y = np.concatenate([detector(first), detector(second)])  # the detector restarted too
    n = np.concatenate([np.arange(10), np.arange(12, 22)])  # slots 10 and 11 were lost
    for cuts in ([], [10], [5, 15]):
        out = _push_in_blocks(StreamingDeconvolution(TAU, PERIOD), y, n, cuts)
        np.testing.assert_allclose(out, np.concatenate([first, second]), rtol=1e-6)


def test_a_longer_time_constant_changes_the_answer():
    x = np.array([1000.0, 0.0, 500.0, 500.0, 0.0])
    y = detector(x)
    right = StreamingDeconvolution(TAU, PERIOD).push(y, np.arange(5))
    wrong = StreamingDeconvolution(2 * TAU, PERIOD).push(y, np.arange(5))
    assert np.abs(right - x).max() < 1e-6 < np.abs(wrong - x).max()


@pytest.mark.parametrize("tau", [0.0, -1.0, float("nan"), float("inf")])
def test_a_time_constant_that_is_not_a_positive_number_is_refused(tau):
    with pytest.raises(ValueError, match="detector_tau_ns"):
        StreamingDeconvolution(tau, PERIOD)
