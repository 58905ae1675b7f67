"""contracts.checks.check_int, the one "an integer, not a bool" check, and the checks that call
it with their own exception and wording (issue 29, item 2).

What it expects: bools, numpy bools and floats refused; numpy integers taken as ints; the
bounds inclusive; ``error`` and ``message`` change only what is raised, each caller's message
and exception as before it called check_int."""

from __future__ import annotations

import numpy as np
import pytest
from dmdbench.contracts.checks import check_int
from dmdbench.contracts.patterns.bitplanes import _levels
from dmdbench.controller.firmware.background import dark_frames_needed
from dmdbench.controller.firmware.controller import median_for_span
from dmdbench.controller.settings import _whole
from dmdbench.sequences.recordings import _checked_timing


@pytest.mark.parametrize("bad", [True, False, np.bool_(True), 3.0, "3", None])
def test_a_non_integer_is_a_type_error_naming_it(bad):
    with pytest.raises(TypeError, match=f"n must be an integer, got {bad!r}"):
        check_int("n", bad, 0, 9)


def test_the_bounds_are_inclusive_and_an_int_comes_back():
    assert check_int("n", 0, 0, 9) == 0 and check_int("n", 9, 0, 9) == 9
    out = check_int("n", np.int64(5), 0, 9)
    assert out == 5 and type(out) is int
    for bad in (-1, 10):
        with pytest.raises(ValueError, match=rf"n must be in \[0, 9\], got {bad}"):
            check_int("n", bad, 0, 9)
    assert check_int("n", -10**30) == -10**30  # no bound given: none applied


def test_error_and_message_replace_only_what_is_raised():
    for bad in (True, 1.5, 0, 7):
        with pytest.raises(KeyError, match=f"k is {bad!r}, not 1..6"):
            check_int("k", bad, 1, 6, error=KeyError, message="k is {value!r}, not 1..6")
    assert check_int("k", 6, 1, 6, error=KeyError, message="k is {value!r}") == 6
    with pytest.raises(ValueError, match=r"got \{'a': 1\}"):  # braces in the value are kept
        check_int("k", {"a": 1}, error=ValueError, message="got {value!r}")


@pytest.mark.parametrize("bad", [True, 0, 9, 2.0, np.bool_(True)])
def test_bit_plane_counts(bad):
    with pytest.raises(ValueError, match=f"bit-plane count must be an integer 1..8, got {bad!r}"):
        _levels(bad)
    assert _levels(np.int64(3)) == 7 and _levels(8) == 255


@pytest.mark.parametrize("bad", [True, 0, -45_000, 10**12 + 1, 45_000.0])
def test_frame_periods_of_a_recording(bad):
    with pytest.raises(ValueError, match=rf"frame period {bad!r} ns: give a whole number of ns in "
                                         r"\(0, 10\^12\] \(--frame-period-us 45 is 45000 ns\)"):
        _checked_timing(bad, None, "hold")


@pytest.mark.parametrize("bad", [True, 2.0, "2"])
def test_whole_settings(bad):
    with pytest.raises(ValueError, match=f"median = {bad!r}: must be a whole number"):
        _whole("median", bad)
    assert _whole("median", np.int32(3)) == 3
    assert _whole("a {odd} name", 4) == 4
    with pytest.raises(ValueError, match="a {odd} name = 4.5: must be a whole number"):
        _whole("a {odd} name", 4.5)


@pytest.mark.parametrize("bad", [True, -1, 675_000.0])
def test_median_spans(bad):
    with pytest.raises(ValueError,
                       match=f"median_span_ns must be a whole number of ns >= 0, got {bad!r}"):
        median_for_span(bad, 135_000)
    assert median_for_span(np.int64(675_000), 135_000) == 5 and median_for_span(0, 135_000) == 1


@pytest.mark.parametrize("bad", [True, 0, 2.0])
def test_background_passes(bad):
    with pytest.raises(ValueError, match=f"background passes must be an integer >= 1, got {bad!r}"):
        dark_frames_needed([0] * 10, bad, 3, 45_000, 0)
    assert dark_frames_needed([0] * 10, None, 3, 45_000, 0) == 10
