"""controller.dsp.triple_centroids against its definition, row by row in plain Python:
m00 = a1·(I1 − b1), x = a2·(I2 − b2)/m00, y = a3·(I3 − b3)/m00; a row is valid when all three
moments are finite and m00 > min_m00, and an invalid row is (0, 0) — and a bad row never
spoils the rows around it.

What it expects: triple centroids row by row.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from dmdbench.controller.dsp import triple_centroids

pytestmark = pytest.mark.oracle


def expected_row(row, scale, background, min_m00):
    t = [v - b for v, b in zip(row, background, strict=True)]
    m = [a * v for a, v in zip(scale, t, strict=True)]
    finite = all(math.isfinite(v) for v in m)
    valid = finite and m[0] > min_m00
    xy = (m[1] / m[0], m[2] / m[0]) if valid else (0.0, 0.0)
    return xy, valid, (m[0] if finite else 0.0)


@pytest.mark.filterwarnings("ignore:overflow encountered")  # row 12: a moment beyond float64
@pytest.mark.parametrize("min_m00", [0.0, 50.0])
@pytest.mark.parametrize("background", [None, (10.0, 4.0, 6.0)])
def test_every_row_is_its_own_definition(min_m00, background):
    rng = np.random.default_rng(int(min_m00) + (background is None))
    triples = rng.uniform(-20, 500, size=(40, 3))
    triples[3] = [np.nan, 5, 5]
    triples[7] = [100, np.inf, 1]
    triples[11] = [0, 0, 0]
    triples[12] = [10, 1e308, 1e308]
    scale = np.array([1.0, 256.0, 256.0])
    c = triple_centroids(triples, scale, min_m00=min_m00, background=background)
    b = background or (0.0, 0.0, 0.0)
    for i, row in enumerate(triples.tolist()):
        xy, valid, m00 = expected_row(row, scale.tolist(), b, min_m00)
        assert bool(c.valid[i]) is valid, i
        assert c.xy[i].tolist() == pytest.approx(list(xy), rel=1e-15, abs=0), i
        assert c.m00[i] == pytest.approx(m00, rel=1e-15, abs=0), i
    assert c.valid.sum() > 20 and np.isfinite(c.xy).all() and np.isfinite(c.m00).all()
    assert c.xy.dtype == c.m00.dtype == np.float64 and c.xy.shape == (40, 2)


def test_flat_input_and_integer_codes():
    codes = np.array([1000, 500, 250, 2000, 1000, 1500], dtype=np.int32)  # two triples, flat
    c = triple_centroids(codes, [1, 256, 256])
    assert c.xy.tolist() == [[128.0, 64.0], [128.0, 192.0]]
    assert c.m00.tolist() == [1000.0, 2000.0] and c.valid.all()
