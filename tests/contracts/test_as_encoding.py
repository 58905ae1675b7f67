"""contracts.patterns.bitplanes.as_encoding: a PlaneEncoding passes as itself, a PatternSet
is encoded from its own planes (not the moment patterns), ``dithered`` by default, and a
``<strategy>+<encoding>`` name is the strategy's plan.

What it expects: as_encoding: a PlaneEncoding as itself, a PatternSet encoded from its own
planes (not the moment patterns), dithered by default, a strategy name its plan
"""

from __future__ import annotations

import numpy as np
import pytest
from dmdbench.contracts import geometry
from dmdbench.contracts.patterns.bitplanes import PlaneEncoding, encoding_for
from dmdbench.contracts.patterns.moments import PatternSet
from dmdbench.contracts.patterns.strategies import as_encoding, plan_for

SHAPE = (3, geometry.DMD_ROWS, geometry.DMD_COLS)


def _own_patterns() -> PatternSet:
    """Three planes no moment pattern is: stripes, a block, a checkerboard."""
    rows, cols = np.indices(SHAPE[1:])
    binary = np.stack([(cols % 3 == 0), (rows < 100) & (cols < 50), (rows + cols) % 2 == 1])
    binary = binary.astype(np.uint8)
    return PatternSet(n=7, binary=binary, grey_weights=binary.astype(np.int32) * 5,
                      binary_scale=np.array([1.0, 2.0, 3.0]),
                      grey_scale=np.array([0.5, 0.25, 0.125]))


def test_a_plane_encoding_is_taken_as_it_is():
    enc = encoding_for("bitplanes:2")
    assert as_encoding(enc) is enc and as_encoding(enc, "grey") is enc


@pytest.mark.parametrize("name, planes, scale", [
    ("dithered", "binary", "binary_scale"), ("grey", "grey_weights", "grey_scale")])
def test_a_pattern_set_is_encoded_from_its_own_planes(name, planes, scale):
    ps = _own_patterns()
    enc = as_encoding(ps, name)
    assert isinstance(enc, PlaneEncoding) and enc.name == name
    np.testing.assert_array_equal(enc.planes, getattr(ps, planes))
    np.testing.assert_array_equal(enc.scale, getattr(ps, scale))
    assert enc.layout == (((0, 1, 1),), ((1, 1, 1),), ((2, 1, 1),))


def test_dithered_is_the_default():
    ps = _own_patterns()
    np.testing.assert_array_equal(as_encoding(ps).planes, ps.binary)
    assert as_encoding(ps).name == "dithered"


@pytest.mark.parametrize("name", ["moments2+grey", "complementary+dithered"])
def test_a_strategy_name_is_the_strategys_plan(name):
    enc, want = as_encoding(_own_patterns(), name), plan_for(name)
    assert enc.name == want.name and enc.layout == want.layout
    np.testing.assert_array_equal(enc.planes, want.planes)
    np.testing.assert_array_equal(enc.scale, want.scale)
