"""controller.dsp.triple_centroids at the limits of float64, where its docstring says a row
is not finite and so invalid: the moments computed there warn about nothing (a run's log
would fill with numpy's RuntimeWarnings, one per chunk) and give xy = 0, valid False.

What it expects: triple_centroids beyond float64 (a product or a background subtraction that
overflows, inf × 0): the row invalid, xy 0, and no RuntimeWarning (warnings are errors in the
test)
"""

from __future__ import annotations

import warnings

import numpy as np
from dmdbench.controller.dsp import triple_centroids


def _quiet(*args, **kwargs):
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # any RuntimeWarning fails the test
        return triple_centroids(*args, **kwargs)


def test_a_product_beyond_float64_overflows_quietly_into_an_invalid_row():
    triples = np.array([[1e308, 5e307, 5e307],  # x 10: beyond float64's 1.8e308
                        [100.0, 250.0, 300.0]])
    c = _quiet(triples, np.array([10.0, 10.0, 10.0]))
    np.testing.assert_array_equal(c.valid, [False, True])
    np.testing.assert_array_equal(c.xy, [[0.0, 0.0], [2.5, 3.0]])
    assert c.m00[0] == 0.0 and c.m00[1] == 1000.0


def test_an_infinite_reading_times_a_zero_weight_is_quietly_invalid():
    """inf × 0, the one product that is invalid (NaN) rather than an overflow."""
    triples = np.array([[np.inf, 1.0, 2.0], [4.0, 8.0, 12.0]])
    c = _quiet(triples, np.array([0.0, 1.0, 1.0]))
    assert not c.valid[0] and c.xy[0].tolist() == [0.0, 0.0] and c.m00[0] == 0.0
    # the second row's m00 is 4 × 0 = 0: not above min_m00 = 0, so invalid too, and finite
    assert not c.valid[1] and c.m00[1] == 0.0


def test_a_background_that_leaves_a_row_beyond_float64_is_quiet_too():
    """The subtraction overflows before the product does (1.5e308 − (−1e308))."""
    c = _quiet(np.array([[1.5e308, 1e308, 1e308]]), np.array([1.0, 1.0, 1.0]),
               background=np.array([-1e308, 0.0, 0.0]))
    assert c.valid.tolist() == [False] and c.xy.tolist() == [[0.0, 0.0]]
    c = _quiet(np.array([[10.0, 20.0, 30.0]]), np.array([2.0, 2.0, 2.0]),
               background=np.array([6.0, 1.0, 2.0]))
    assert c.valid.tolist() == [True] and c.xy.tolist() == [[38 / 8, 56 / 8]]
