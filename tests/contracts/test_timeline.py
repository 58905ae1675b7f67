import numpy as np
import pytest
from dmdbench.contracts.timeline import Clock, overlap_weights, row_sums, slots_of, time_average
from hypothesis import given, settings
from hypothesis import strategies as st


def test_clock_rejects_float_and_nonpositive_periods():
    with pytest.raises(TypeError, match="integer"):
        Clock(45e3)
    with pytest.raises(ValueError, match="> 0"):
        Clock(0)


def test_coprime_clocks_weights_sum_to_slot_duration():
    frames = Clock(45_000)
    s, e = slots_of(Clock(166_000, 0), 0, 10_000)
    w = overlap_weights(s, e, frames, 10**6)
    assert (row_sums(w) == 166_000).all()
    dense = w[[0]].toarray()[0]
    assert dense[:4].tolist() == [45_000, 45_000, 45_000, 31_000]


def test_slot_shorter_than_a_frame_and_exact_boundaries():
    frames = Clock(45_000, 0)
    w = overlap_weights(np.array([45_000, 44_000]), np.array([46_000, 46_000]), frames, 10)
    assert w.toarray()[0].tolist() == [0, 1000] + [0] * 8
    assert w.toarray()[1].tolist() == [1000, 1000] + [0] * 8


def test_frames_outside_the_sequence_are_dark_unless_looped():
    frames = Clock(10)
    w = overlap_weights(np.array([-5, 25]), np.array([5, 35]), frames, 3)
    assert row_sums(w).tolist() == [5, 5]
    w = overlap_weights(np.array([-5, 25]), np.array([5, 35]), frames, 3, loop=True)
    assert row_sums(w).tolist() == [10, 10]
    assert w.toarray().tolist() == [[5, 0, 5], [5, 0, 5]]
    long = overlap_weights(np.array([0]), np.array([100]), frames, 3, loop=True)
    assert long.toarray().tolist() == [[40, 30, 30]]


@settings(max_examples=200, deadline=None)
@given(p_frame=st.integers(1, 10**6), p_slot=st.integers(1, 10**6),
       phase_f=st.integers(-10**7, 10**7), phase_s=st.integers(-10**7, 10**7),
       first=st.integers(-1000, 1000), count=st.integers(1, 50))
def test_weights_always_sum_exactly_with_loop(p_frame, p_slot, phase_f, phase_s, first, count):
    s, e = slots_of(Clock(p_slot, phase_s), first, count)
    w = overlap_weights(s, e, Clock(p_frame, phase_f), 7, loop=True)
    assert (row_sums(w) == p_slot).all()
    assert (w.data > 0).all()


def test_time_average_skips_dark_frames():
    w = overlap_weights(np.array([0]), np.array([30]), Clock(10), 3)
    values = np.array([[1.0, 2.0], [np.nan, np.nan], [3.0, 4.0]])
    assert time_average(values, w).tolist() == [[2.0, 3.0]]
    dark = overlap_weights(np.array([10]), np.array([20]), Clock(10), 3)
    assert np.isnan(time_average(values, dark)).all()


def test_bad_windows_are_refused():
    with pytest.raises(ValueError, match="window 0"):
        overlap_weights(np.array([5]), np.array([5]), Clock(10), 3)


@pytest.mark.parametrize("field, kwargs", [("period_ns", {"period_ns": 45_000.0}),
                                           ("phase_ns", {"period_ns": 45_000, "phase_ns": 0.5}),
                                           ("period_ns", {"period_ns": True})])
def test_a_clock_of_non_integer_ns_is_refused_naming_the_field(field, kwargs):
    with pytest.raises(TypeError, match=rf"Clock\.{field} \(ns\) must be an integer"):
        Clock(**kwargs)
