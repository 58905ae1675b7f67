import numpy as np
import pytest
from dmdbench.controller.dsp import median_filter, triple_centroids


def test_centroid_from_triples_with_scale():
    c = triple_centroids(np.array([[100.0, 50.0, 25.0]]), np.array([1.0, 256.0, 256.0]))
    assert c.xy.tolist() == [[128.0, 64.0]] and c.valid.tolist() == [True]


def test_dark_and_nonfinite_triples_are_invalid_never_nan():
    t = np.array([[0.0, 0.0, 0.0], [-1.0, 5.0, 5.0], [np.nan, 1.0, 1.0], [np.inf, 1, 1],
                  [1e-300, 1e-300, 1e-300]])
    c = triple_centroids(t, np.array([1.0, 256, 256]), min_m00=1e-200)
    assert c.valid.tolist() == [False] * 5
    assert np.isfinite(c.xy).all() and np.isfinite(c.m00).all()


def test_background_subtraction():
    c = triple_centroids(np.array([[110.0, 60.0, 35.0]]), np.ones(3), background=[10, 10, 10])
    assert c.xy.tolist() == [[0.5, 0.25]]


def test_median_filter_removes_a_spike_and_ignores_invalid_rows():
    xy = np.tile([[10.0, 20.0]], (9, 1))
    xy[4] = [100.0, -50.0]
    xy[6] = [0.0, 0.0]
    valid = np.ones(9, bool)
    valid[6] = False
    out = median_filter(xy, valid, 5)
    assert out.tolist() == [[10.0, 20.0]] * 9
    assert median_filter(xy, valid, 1) is not xy


@pytest.mark.parametrize("size", [3, 5, 7])
def test_median_filter_keeps_a_ramp(size):
    xy = np.stack([np.arange(20.0), np.arange(20.0) * 2], axis=1)
    out = median_filter(xy, np.ones(20, bool), size)
    np.testing.assert_array_equal(out[size:-size], xy[size:-size])
