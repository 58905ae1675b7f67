"""Pattern encodings and DMD 2's schedule against their docstrings, written out with exact
rationals and plain loops: q = round-half-up(S·L) with S = x/N, bit-planes LSB first, the plane
layout, gains and scale of each encoding, the plane schedule of whole passes from t0, and the
slots of whole S1..SP passes on a clock of any phase.

What it expects: encodings and the plane and DMD schedules against exact rationals and loops
"""

from __future__ import annotations

import math
from fractions import Fraction

import numpy as np
import pytest
from dmdbench.bench.pattern_dmd import PatternDMDModel, pattern_schedule
from dmdbench.contracts.patterns import moment_patterns
from dmdbench.contracts.patterns.bitplanes import (
    PlaneEncoding,
    bit_planes,
    bitplane_encoding,
    check_plane_time,
    encoding_for,
    parse_encoding,
    quantise,
    single_plane_encoding,
)
from dmdbench.contracts.timeline import Clock

from tests.oracle import gains_of, grey_equivalent, plane_schedule

pytestmark = pytest.mark.oracle

N = 256


def s2_exact(col: int) -> Fraction:
    """S2 = x / N of DMD column ``col`` (x = (col − 128 + 0.5)/3 + 0.5)."""
    return (Fraction(2 * (col - 128) + 1, 6) + Fraction(1, 2)) / N


@pytest.mark.parametrize("bits", [1, 3, 8])
def test_quantised_ramps_are_rounded_half_up(bits):
    levels = 2**bits - 1
    q = quantise(moment_patterns(), bits)
    assert q.dtype == np.int64
    want = [math.floor(s2_exact(c) * levels + Fraction(1, 2)) for c in range(128, 896)]
    assert q[1][0, 128:896].tolist() == want
    assert q[2][:, 500].tolist() == [math.floor(s2_exact(895 - r) * levels + Fraction(1, 2))
                                     for r in range(768)]  # S3 of row r is S2 of column 895 − r
    assert q[0][:, 128:896].min() == q[0].max() == levels and q[0][:, :128].max() == 0


def test_bit_planes_are_lsb_first_and_refuse_what_does_not_fit():
    q = np.array([[0, 1, 2, 5, 7]])
    planes = bit_planes(q, 3)
    assert planes.dtype == np.uint8 and planes.shape == (3, 1, 5)
    assert planes[:, 0].tolist() == [[0, 1, 0, 1, 1], [0, 0, 1, 0, 1], [0, 0, 0, 1, 1]]
    for bad in (np.array([8]), np.array([-1])):
        with pytest.raises(ValueError, match="0..7"):
            bit_planes(bad, 3)
    for bits in (0, 9, True, 2.0, "3"):
        with pytest.raises(ValueError, match="1..8"):
            bit_planes(q, bits)


@pytest.mark.parametrize("bits", [1, 2, 5])
@pytest.mark.parametrize("equal", [False, True])
def test_bitplane_encoding_layout_gains_and_scale(bits, equal):
    enc = bitplane_encoding(bits, equal)
    levels = 2**bits - 1
    assert enc.name == ("bitplanes-equal:" if equal else "bitplanes:") + str(bits)
    assert enc.bits == bits and enc.pattern_count == 3
    assert enc.planes.shape == (1 + 2 * bits, 768, 1024) and not enc.planes.flags.writeable
    s1_units = bits if equal else levels
    assert enc.layout[0] == ((0, s1_units, 1),)
    for p in (1, 2):
        first = 1 + (p - 1) * bits
        assert enc.layout[p] == tuple((first + j, 1, 2**j) if equal else (first + j, 2**j, 1)
                                      for j in range(bits))
    assert enc.pattern_units == s1_units and enc.pattern_time_ns(50_000) == s1_units * 50_000
    np.testing.assert_array_equal(enc.scale, [1 / s1_units, N / levels, N / levels])
    gains = gains_of(enc, np.arange(enc.planes.shape[0]))
    assert gains.tolist() == [1.0] + ([2.0**j for j in range(bits)] * 2 if equal
                                      else [1.0] * (2 * bits))
    q = quantise(moment_patterns(), bits)
    g = grey_equivalent(enc)
    assert g.dtype == np.int64
    np.testing.assert_array_equal(g[1:], q[1:])
    np.testing.assert_array_equal(g[0], s1_units * moment_patterns().grey_weights[0])


@pytest.mark.parametrize("name", ["dithered", "grey"])
def test_single_plane_encodings_are_the_pattern_set(name):
    enc = encoding_for(name)
    weights, scale = moment_patterns().weights(name)
    assert enc.name == name and enc.planes is weights and enc.pattern_units == 1
    assert enc.layout == (((0, 1, 1),), ((1, 1, 1),), ((2, 1, 1),))
    np.testing.assert_array_equal(enc.scale, scale)
    assert enc.scale.dtype == np.float64
    np.testing.assert_array_equal(grey_equivalent(enc), weights.astype(np.int64))
    assert single_plane_encoding(name).layout == enc.layout


def test_patterns_of_unequal_length_are_refused():
    enc = PlaneEncoding("odd", np.zeros((2, 1, 1), np.uint8), (((0, 1, 1),), ((1, 2, 1),)),
                        np.ones(2))
    with pytest.raises(ValueError, match="unequal length"):
        enc.pattern_units  # noqa: B018 (a property that raises)


@pytest.mark.parametrize("text, parsed", [("dithered", ("dithered", 1)), ("grey", ("grey", 1)),
                                          (" bitplanes:3 ", ("bitplanes", 3)),
                                          ("bitplanes-equal:8", ("bitplanes-equal", 8)),
                                          ("bitplanes:1", ("bitplanes", 1))])
def test_encoding_names(text, parsed):
    assert parse_encoding(text) == parsed
    assert encoding_for(text).name == text.strip()


@pytest.mark.parametrize("name, t0, t1", [("bitplanes:2", 0, 9 * 3 * 3 * 44_000),
                                          ("bitplanes-equal:3", 17, 17 + 5 * 9 * 50_000 - 1),
                                          ("dithered", -1000, 200_000)])
def test_plane_schedule_is_whole_passes_back_to_back_from_t0(name, t0, t1):
    enc = encoding_for(name)
    t = 50_000 if "equal" in name else 44_000
    slots, planes, owner = plane_schedule(enc, t, t0, t1)
    pattern = enc.pattern_units * t
    passes = (t1 - t0) // (3 * pattern)
    assert slots.dtype == planes.dtype == owner.dtype == np.int64
    assert slots.tolist() == [[t0 + n * pattern, t0 + (n + 1) * pattern, n % 3]
                              for n in range(3 * passes)]
    expected, start = [], t0
    for n in range(3 * passes):
        for index, units, _ in enc.layout[n % 3]:
            expected.append(([start, start + units * t, index], n))
            start += units * t
    assert planes.tolist() == [row for row, _ in expected]
    assert owner.tolist() == [n for _, n in expected]


def test_plane_time_is_an_integer_of_at_least_44_us():
    assert check_plane_time(np.int64(44_000)) == 44_000 and type(check_plane_time(45e3)) is int
    for bad in (43_999, 0, -44_000):
        with pytest.raises(ValueError, match="44 µs"):
            check_plane_time(bad)


def whole_passes(p, period, phase, t0, t1):
    n = (t0 - phase) // period - 1
    ticks = []
    while phase + n * period < t1:
        if phase + n * period >= t0 and phase + (n + 1) * period <= t1:
            ticks.append(n)
        n += 1
    while ticks and ticks[0] % p:
        ticks.pop(0)
    ticks = ticks[: len(ticks) - len(ticks) % p]
    return [[phase + k * period, phase + (k + 1) * period, k % p] for k in ticks]


@pytest.mark.parametrize("p", [1, 2, 3, 4])
@pytest.mark.parametrize("phase", [0, 7_000, -7_000, 100_000])
@pytest.mark.parametrize("t0, t1", [(0, 3_000_000), (45_001, 2_000_000), (0, 44_999)])
def test_pattern_schedule_is_the_whole_passes_in_the_window(p, phase, t0, t1):
    got = pattern_schedule(p, Clock(45_000, phase), t0, t1)
    assert got.dtype == np.int64 and got.shape[1:] == (3,)
    assert got.tolist() == whole_passes(p, 45_000, phase, t0, t1)


def test_the_pattern_dmd_shows_its_set_on_its_clock():
    dmd = PatternDMDModel(moment_patterns().binary, pattern_period_ns=166_000, phase_ns=3_000)
    assert dmd.frame_rate_hz == pytest.approx(1e9 / (3 * 166_000))
    np.testing.assert_array_equal(dmd.schedule(0, 10**7),
                                  pattern_schedule(3, Clock(166_000, 3_000), 0, 10**7))
    assert PatternDMDModel(moment_patterns().binary).clock == Clock(45_000)
