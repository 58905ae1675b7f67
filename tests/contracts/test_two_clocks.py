"""Two free-running clocks, exactly: co-prime periods, slots shorter than a frame and many frames
long, phases on frame boundaries and ±1 ns, and runs of 10^7 slots.

The overlap weights of every slot sum exactly to the slot's duration, every entry equals the
integer formula W[n, k] = max(0, min(e_n, φ + (k+1)T) − max(s_n, φ + kT)) evaluated in Python
ints, and slot n starts at exactly phase + n·period (int64; no float anywhere, no drift).
"""

from __future__ import annotations

import numpy as np
import pytest
from dmdbench.bench.pattern_dmd import pattern_schedule
from dmdbench.contracts.timeline import Clock, overlap_weights, row_sums, slots_of
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

pytestmark = pytest.mark.hard


def brute_force_row(s: int, e: int, frames: Clock, n_frames: int, loop: bool = False) -> dict:
    """{k: W[n, k]} of one window, in Python ints, by walking the frames it touches."""
    T, phi = frames.period_ns, frames.phase_ns
    row: dict[int, int] = {}
    k = (s - phi) // T
    while phi + k * T < e:
        w = min(e, phi + (k + 1) * T) - max(s, phi + k * T)
        if w > 0 and (loop or 0 <= k < n_frames):
            key = k % n_frames if loop else k
            row[key] = row.get(key, 0) + w
        k += 1
    return row


def check_rows(w, s, e, frames, n_frames, rows, loop=False):
    for n in rows:
        got = dict(zip(w.indices[w.indptr[n]:w.indptr[n + 1]].tolist(),
                       w.data[w.indptr[n]:w.indptr[n + 1]].tolist(), strict=True))
        assert got == brute_force_row(int(s[n]), int(e[n]), frames, n_frames, loop), n


CASES = [  # (pattern period, frame period, pattern phase): the paper's clocks and harder ones
    (45_000, 166_000, 0),
    (166_000, 45_000, 0),
    (45_000, 166_000, 1),
    (166_000, 45_000, -1),
    (44_999, 166_001, 12_345),  # gcd 1: every relative phase occurs
    (166_001, 44_999, -77_777),
    (45_000, 45_000, 0),
    (45_000, 45_000, 1),
    (45_000, 45_000, -1),
    (10_000_000, 45_000, 3),  # a slot 222.2 frames long
    (7, 45_000, 44_993),  # slots far shorter than a frame, one ending on a frame boundary
]


@pytest.mark.parametrize("pattern_ns, frame_ns, phase_ns", CASES)
def test_weights_sum_to_the_slot_duration_and_match_the_formula(pattern_ns, frame_ns,
                                                                 phase_ns):
    frames = Clock(frame_ns)
    slots = Clock(pattern_ns, phase_ns)
    count = 200 if pattern_ns > 1_000_000 else 20_000
    s, e = slots_of(slots, 1, count)  # tick 1 on: every slot starts at t >= 0 here
    assert s[0] >= 0
    n_frames = int(frames.tick_at(e[-1] - 1)) + 1
    w = overlap_weights(s, e, frames, n_frames)
    assert w.dtype == np.int64 and (w.data > 0).all()
    assert np.array_equal(row_sums(w), e - s)
    assert (w.data <= min(pattern_ns, frame_ns)).all()
    touched = np.diff(w.indptr)
    expected = frames.tick_at(e - 1) - frames.tick_at(s) + 1
    assert np.array_equal(touched, expected)
    rng = np.random.default_rng(pattern_ns ^ frame_ns)
    check_rows(w, s, e, frames, n_frames, [0, 1, count - 1, *rng.integers(0, count, 40)])
    # every frame's light is handed out once: column sums = the frame's time under slots
    col = np.bincount(w.indices, weights=w.data, minlength=n_frames).astype(np.int64)
    inner = slice(int(frames.tick_at(s[0])) + 1, int(frames.tick_at(e[-1] - 1)))
    assert (col[inner] == frame_ns).all()


def test_phase_on_a_frame_boundary_and_one_ns_either_side():
    frames = Clock(45_000)
    for phase, first_frame, split in ((0, 0, None), (1, 0, (44_999, 1)), (-1, 0, (1, 44_999)),
                                      (90_000, 2, None), (90_001, 2, (44_999, 1))):
        slots = Clock(45_000, phase)
        s, e = slots_of(slots, 1 if phase < 0 else 0, 6)
        w = overlap_weights(s, e, frames, 20).toarray()
        k0 = first_frame if phase >= 0 else 0
        for n in range(6):
            row = w[n][w[n] > 0].tolist()
            assert row == ([45_000] if split is None else list(split)), (phase, n, row)
            assert np.flatnonzero(w[n])[0] == k0 + n
    # pattern_schedule keeps only whole slots inside [0, duration): phase -1 drops tick 0, and
    # the first S1 is tick 3 (tick n shows pattern n mod 3)
    sched = pattern_schedule(3, Clock(45_000, -1), 0, 45_000 * 20)
    assert sched[0].tolist() == [3 * 45_000 - 1, 4 * 45_000 - 1, 0]
    assert sched[-1, 1] <= 45_000 * 20 and len(sched) % 3 == 0
    assert pattern_schedule(3, Clock(45_000, 0), 0, 45_000 * 20)[-1].tolist() == [
        17 * 45_000, 18 * 45_000, 2]
    # the clocks run free in both directions: a phase of a whole number of passes (3 slots)
    # shifts only the tick numbers, never the schedule
    for phase in (7, 45_000 * 20):
        assert np.array_equal(pattern_schedule(3, Clock(45_000, phase + 3 * 45_000 * 11), 0,
                                               45_000 * 20),
                              pattern_schedule(3, Clock(45_000, phase), 0, 45_000 * 20))


def test_slot_starts_do_not_drift_over_ten_million_slots():
    n_slots, chunk = 10**7, 10**6
    for period, phase in ((45_000, 0), (166_000, 12_345), (44_999, -7)):
        clock = Clock(period, phase)
        prev_end = None
        for first in range(0, n_slots, chunk):
            s, e = slots_of(clock, first, chunk)
            assert s.dtype == e.dtype == np.int64
            assert int(s[0]) == phase + first * period  # Python ints: exact reference
            assert int(s[-1]) == phase + (first + chunk - 1) * period
            assert (np.diff(s) == period).all() and (e - s == period).all()
            assert prev_end is None or int(s[0]) == prev_end  # slots tile time, no gap
            prev_end = int(e[-1])
        assert prev_end == phase + n_slots * period
        n = np.array([0, 1, 2, 3, 10**6 + 1, 9_999_999])
        assert clock.tick_at(clock.start_ns(n)).tolist() == n.tolist()
        assert clock.tick_at(clock.start_ns(n) - 1).tolist() == (n - 1).tolist()


def _check_weights_of_slots(clock, frames, first, count):
    s, e = slots_of(clock, first, count)
    n_frames = int(frames.tick_at(e[-1] - 1)) + 1
    w = overlap_weights(s, e, frames, n_frames)
    assert np.array_equal(row_sums(w), e - s)
    check_rows(w, s, e, frames, n_frames, [0, count // 2, count - 1])
    return int(w.nnz)


@pytest.mark.parametrize("pattern_ns, frame_ns", [(45_000, 166_000), (166_000, 45_000)])
def test_weights_at_the_start_and_the_far_end_of_ten_million_slots(pattern_ns, frame_ns):
    clock, frames = Clock(pattern_ns, 999), Clock(frame_ns)
    for first in (0, 9 * 10**6):  # slot 9 999 999 ends at ~1.7e12 ns: still exact
        _check_weights_of_slots(clock, frames, first, 10**6)


def test_weights_of_all_ten_million_slots():
    clock, frames = Clock(45_000, 999), Clock(166_000)
    total = sum(_check_weights_of_slots(clock, frames, first, 10**6)
                for first in range(0, 10**7, 10**6))
    assert total > 10**7


@pytest.mark.slow
def test_weights_of_all_ten_million_slots_over_short_frames():
    clock, frames = Clock(166_000, -1), Clock(45_000)
    for first in range(0, 10**7, 10**6):
        _check_weights_of_slots(clock, frames, first + 1, 10**6)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(frame_ns=st.integers(1, 200_000), slot_ns=st.integers(1, 600_000),
       phase_ns=st.integers(-10**6, 10**6), frame_phase_ns=st.integers(-10**5, 10**5),
       n_frames=st.integers(1, 40), loop=st.booleans(), first=st.integers(-5, 50))
def test_weights_equal_the_brute_force_formula(frame_ns, slot_ns, phase_ns, frame_phase_ns,
                                               n_frames, loop, first):
    frames = Clock(frame_ns, frame_phase_ns)
    s, e = slots_of(Clock(slot_ns, phase_ns), first, 8)
    if (e - s).max() // frame_ns > 50_000:
        return  # a dense chunk per slot that long is the engine's cost, not a hard case
    w = overlap_weights(s, e, frames, n_frames, loop=loop)
    check_rows(w, s, e, frames, n_frames, range(8), loop)
    inside = (s >= frames.start_ns(0)) & (e <= frames.start_ns(n_frames))
    assert np.array_equal(row_sums(w)[inside | loop], (e - s)[inside | loop])
