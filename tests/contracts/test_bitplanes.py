"""Bit-plane encodings of the moment patterns: exact plane sums, timing, and what 8 bits buy."""

from __future__ import annotations

import numpy as np
import pytest
from dmdbench.contracts import geometry as geo
from dmdbench.contracts.patterns import moment_patterns
from dmdbench.contracts.patterns.bitplanes import (
    bit_planes,
    check_plane_time,
    encoding_for,
    parse_encoding,
    quantise,
)
from dmdbench.sequences.sequence_file import Sequence

from dmdbench.workflows.tradeoff import inner_for
from tests.oracle import (
    acquire_encoded,
    detector_for,
    evaluate,
    grey_equivalent,
    plane_schedule,
)

T_NS = 44_000


def disk_sequence(x: float, y: float, radius_px: float = 8.0, period_ns: int = 40_000_000):
    """One static binary disk frame shown for ``period_ns`` (long enough for 8-bit patterns)."""
    row, col = geo.moment_to_mirror(x, y)
    rr, cc = np.mgrid[0 : geo.DMD_ROWS, 0 : geo.DMD_COLS]
    frame = ((rr - row) ** 2 + (cc - col) ** 2 <= (geo.SUPER * radius_px) ** 2).astype(np.uint8)
    truth = np.array([geo.centroid_of_frame(frame)])
    return Sequence(geo.pack_binary(frame)[None], "alp_binary_topdown", period_ns, truth, None,
                    None, "disk")


@pytest.mark.parametrize("bits", [1, 2, 4, 8])
def test_plane_sum_reconstructs_the_quantised_pattern_exactly(bits):
    q = quantise(moment_patterns(), bits)
    for p in (1, 2):
        planes = bit_planes(q[p], bits)
        assert planes.dtype == np.uint8 and set(np.unique(planes)) <= {0, 1}
        total = sum((planes[j].astype(np.int64) << j) for j in range(bits))
        np.testing.assert_array_equal(total, q[p])
    assert q[1].max() == 2**bits - 1 and q[1].min() == 0


def test_quantised_ramp_is_rounded_x_over_n():
    q = quantise(moment_patterns(), 8)
    x, y = geo.moment_axes()
    field_x = x[geo.FIELD[1]]
    expect = np.floor(field_x / geo.GRID_N * 255 + 0.5).astype(np.int64)
    np.testing.assert_array_equal(q[1][geo.FIELD][5], expect)
    assert q[1][:, : geo.COL0].max() == 0  # dark outside the field


@pytest.mark.parametrize("name, s1_units", [("bitplanes:4", 15), ("bitplanes-equal:4", 4)])
def test_grey_equivalent_is_time_weighted_plane_sum(name, s1_units):
    enc = encoding_for(name)
    q = quantise(moment_patterns(), 4)
    g = grey_equivalent(enc)
    np.testing.assert_array_equal(g[0], s1_units * moment_patterns().grey_weights[0])
    np.testing.assert_array_equal(g[1:], q[1:])
    assert enc.pattern_units == s1_units


def test_schedule_planes_tile_each_pattern_slot_lsb_first():
    enc = encoding_for("bitplanes:3")
    slots, planes, owner = plane_schedule(enc, T_NS, 0, 10 * 21 * T_NS + 5)
    assert len(slots) == 30 and np.all(slots[:, 1] - slots[:, 0] == 7 * T_NS)
    np.testing.assert_array_equal(slots[1:, 0], slots[:-1, 1])
    np.testing.assert_array_equal(planes[1:, 0], planes[:-1, 1])  # back to back
    lengths = np.bincount(owner, weights=planes[:, 1] - planes[:, 0])
    np.testing.assert_array_equal(lengths, 7 * T_NS)
    s2 = planes[owner == 1]
    np.testing.assert_array_equal((s2[:, 1] - s2[:, 0]) // T_NS, [1, 2, 4])


def test_static_readings_are_exact_integer_plane_sums():
    seq = disk_sequence(100.3, 170.7)
    enc = encoding_for("bitplanes:8")
    inner = inner_for(seq, enc, "numpy")
    acq = acquire_encoded(seq, enc, T_NS, inner, detector_for(None, inner))
    frame = seq.frame(0).astype(np.int64)
    expect = T_NS * np.einsum("rc,prc->p", frame, grey_equivalent(enc))
    np.testing.assert_array_equal(acq.intensities[:3], expect.astype(np.float64))


def test_eight_bit_planes_beat_dithering_on_a_static_disk():
    errors = {}
    for name in ("dithered", "bitplanes:8", "bitplanes-equal:8", "grey"):
        seq = disk_sequence(100.3, 170.7)
        enc = encoding_for(name)
        inner = inner_for(seq, enc, "numpy")
        acq = acquire_encoded(seq, enc, T_NS, inner, detector_for(None, inner))
        res = evaluate(seq, acq, enc, median=1)
        errors[name] = float(np.hypot(*(res["xy"][0] - seq.truth_centroid_grid[0])))
    assert errors["grey"] < 1e-9
    assert errors["bitplanes:8"] < 0.25 * errors["dithered"]
    assert errors["bitplanes-equal:8"] == pytest.approx(errors["bitplanes:8"], abs=1e-9)


def test_plane_times_below_the_dlp7000_minimum_are_refused():
    assert check_plane_time(44_000) == 44_000
    with pytest.raises(ValueError, match="DLP7000.*44 µs"):
        check_plane_time(43_999)


@pytest.mark.parametrize("bad", ["bitplanes", "bitplanes:0", "bitplanes:9", "binary", "grey:2"])
def test_unknown_encodings_name_the_choices(bad):
    with pytest.raises(ValueError, match="bitplanes:k"):
        parse_encoding(bad)
