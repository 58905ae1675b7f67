"""Pattern and encoding edges that surviving mutants showed untested (benchmarks/mutation.py):
the dither's output type, integer input and the caller's image left alone; upsampling a grid
that is not square; the default of bitplane_encoding, its planes' dtype, a pattern set of one's
own; a plane schedule window shorter than one pass.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from contracts.patterns import moment_patterns
from contracts.patterns.bitplanes import bitplane_encoding, encoding_for, quantise
from contracts.patterns.moments import floyd_steinberg, upsample
from tests.oracle import plane_schedule
from tests.test_bitplanes import grey_equivalent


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
