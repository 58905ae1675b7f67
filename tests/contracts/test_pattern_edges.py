"""Pattern and encoding edges that surviving mutants showed untested (benchmarks/mutation.py):
the dither's output type, integer input and the caller's image left alone; upsampling a grid
that is not square; the default of bitplane_encoding, its planes' dtype, a pattern set of one's
own; a plane schedule window shorter than one pass; the spline's linearity guard at its
tolerance (a spline bent by scipy would otherwise give grey weights that are not the ramps).
"""

from __future__ import annotations

import dataclasses

import dmdbench.contracts.patterns.moments as moments
import numpy as np
import pytest
from dmdbench.contracts import geometry as geo
from dmdbench.contracts.patterns import moment_patterns
from dmdbench.contracts.patterns.bitplanes import bitplane_encoding, encoding_for, quantise
from dmdbench.contracts.patterns.moments import floyd_steinberg, upsample

from tests.oracle import grey_equivalent, plane_schedule

pytestmark = pytest.mark.mutation


def test_the_dither_returns_uint8_takes_integers_and_leaves_its_input_alone():
    rng = np.random.default_rng(0)
    image = rng.random((9, 11))
    before = image.copy()
    bits = floyd_steinberg(image)
    assert bits.dtype == np.uint8 and set(np.unique(bits)) <= {0, 1}
    np.testing.assert_array_equal(image, before)
    binary = (rng.random((6, 7)) > 0.5).astype(np.int64)  # already binary: kept as it is
    np.testing.assert_array_equal(floyd_steinberg(binary), binary)


def test_a_grid_that_is_not_square_is_upsampled_as_its_plane():
    n_rows, n_cols = 12, 20
    i, j = np.indices((n_rows, n_cols), dtype=np.float64)
    fine = upsample(0.1 + 0.03 * i + 0.01 * j)
    assert fine.shape == (36, 60)
    fi, fj = np.indices(fine.shape, dtype=np.float64)
    np.testing.assert_allclose(fine, 0.1 + 0.03 * (fi - 1) / 3 + 0.01 * (fj - 1) / 3,
                               rtol=0, atol=1e-9)


def test_bitplane_encoding_defaults_to_binary_weighted_time_and_uint8_planes():
    enc = bitplane_encoding(3)
    assert enc.name == "bitplanes:3" and enc.pattern_units == 7
    assert enc.planes.dtype == np.uint8
    assert encoding_for("bitplanes-equal:2").planes.dtype == np.uint8


def test_encodings_are_made_of_the_pattern_set_they_are_given():
    ps = moment_patterns()
    swapped = dataclasses.replace(ps, binary=ps.binary[[0, 2, 1]],
                                  grey_weights=ps.grey_weights[[0, 2, 1]])
    dithered = encoding_for("dithered", swapped)
    np.testing.assert_array_equal(dithered.planes, swapped.binary)
    q = quantise(swapped, 4)
    for name in ("bitplanes:4", "bitplanes-equal:4"):
        enc = encoding_for(name, swapped)
        np.testing.assert_array_equal(grey_equivalent(enc)[1:], q[1:])
        assert not np.array_equal(grey_equivalent(enc)[1:], quantise(ps, 4)[1:])


def test_a_window_shorter_than_one_pass_has_no_planes():
    enc = encoding_for("bitplanes:2")  # a pass is 3 patterns x 3 planes-times
    slots, planes, owner = plane_schedule(enc, 44_000, 0, 9 * 44_000 - 1)
    assert slots.shape == (0, 3) and planes.shape == (0, 3) and owner.shape == (0,)
    slots, planes, owner = plane_schedule(enc, 44_000, 0, 9 * 44_000)
    assert len(slots) == 3 and len(planes) == 1 + 2 + 2 and owner.tolist() == [0, 1, 1, 2, 2]


# The guard's rule (contracts/patterns/moments.py): the spline's output, in units of the pattern
# (S = x/N), may sit at most 1e-6 from the integer thirds 3·N·S it stands for, on S2 and S3;
# S1 is not held to it, its grey weights are the exact ones by construction.
TOL = 1e-6
THIRDS = geo.SUPER * geo.GRID_N  # 768: a pattern value → thirds


def _dithered_with(monkeypatch, bend):
    """moments._dithered with the spline's output replaced by ``bend(grid, up)``; the dither is
    a threshold here (the guard does not involve it, and Floyd–Steinberg takes a second)."""
    spline = moments.upsample
    monkeypatch.setattr(moments, "upsample", lambda grid: bend(grid, spline(grid).copy()))
    monkeypatch.setattr(moments, "floyd_steinberg", lambda up: (up >= 0.5).astype(np.uint8))
    return moments._dithered(geo.GRID_N)


def _ramps_bent_by(delta):
    def bend(grid, up):
        if grid.min() != grid.max():
            up[100, 200] += delta
        return up
    return bend


def test_a_ramp_bent_by_more_than_the_tolerance_is_refused(monkeypatch):
    with pytest.raises(RuntimeError, match="not linear"):
        _dithered_with(monkeypatch, _ramps_bent_by(1.1 * TOL))


def test_a_ramp_bent_by_less_than_the_tolerance_rounds_to_the_exact_thirds(monkeypatch):
    _, weights = _dithered_with(monkeypatch, _ramps_bent_by(0.9 * TOL))
    cols = np.arange(geo.FIELD_COLS)
    rows = np.arange(geo.FIELD_ROWS)
    # the mirror's moment coordinate in thirds: 3·x = col + 2 for S2, 3·y = 3N + 1 − row for S3
    np.testing.assert_array_equal(weights[1][geo.FIELD], np.broadcast_to(cols + 2, (768, 768)))
    np.testing.assert_array_equal(weights[2][geo.FIELD],
                                  np.broadcast_to((THIRDS + 1 - rows)[:, None], (768, 768)))


def test_a_deviation_of_exactly_the_tolerance_is_accepted(monkeypatch):
    bound = TOL * geo.SUPER * geo.GRID_N  # the guard's bound, in thirds, as it computes it
    u = bound / THIRDS
    while u * THIRDS != bound:  # a value whose thirds are the bound exactly (and round to 0)
        u = np.nextafter(u, np.inf if u * THIRDS < bound else 0.0)

    def bend(grid, up):
        if grid.min() != grid.max():
            up[0, 0] = u
        return up

    _dithered_with(monkeypatch, bend)  # no error: only "more than" the tolerance is refused


def test_s1_is_exact_whatever_the_spline_does_to_a_constant(monkeypatch):
    def bend(grid, up):
        return up + 0.01 if grid.min() == grid.max() else up

    _, weights = _dithered_with(monkeypatch, bend)
    expected = np.zeros((geo.DMD_ROWS, geo.DMD_COLS), np.int32)
    expected[geo.FIELD] = 1
    np.testing.assert_array_equal(weights[0], expected)
