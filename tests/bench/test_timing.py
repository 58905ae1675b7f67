"""The timing effects (bench.effects.timing) against their docstrings' definitions, written out
here as plain loops: the drifting clock's schedule for any phase (also beyond a period, and
negative) and for windows that end exactly on a pass; the trigger jitter of edges that are not
shared (dark gaps), with a stated false-alarm rate; what happens at the edges of the input
(one slot, slots shorter than the jitter, int32 times); the transition dark time's refusal.

What it expects: the drifting clock, jitter and transition dark time against their docstrings'
definitions, the jitter's spread at a stated false-alarm rate
"""

from __future__ import annotations

import numpy as np
import pytest
from dmdbench.bench.effects.timing import ClockOffset, TransitionDarkTime, TriggerJitter
from dmdbench.contracts.timeline import Clock
from scipy import stats

pytestmark = pytest.mark.oracle

ALPHA = 1e-6


def reference_schedule(pattern_count, period_ns, phase_ns, drift_ppm, t0, t1):
    """Tick n starts at phase + round(n·T·(1 + δ·1e-6)); keep the ticks wholly inside [t0, t1)
    from the first one showing pattern 0, in whole passes."""
    period = period_ns * (1.0 + drift_ppm * 1e-6)
    edge = lambda n: phase_ns + int(round(n * period))  # noqa: E731
    n = -((abs(phase_ns) + abs(t0)) // int(period) + 2)
    ticks = []
    while edge(n) < t1:
        if edge(n) >= t0 and edge(n + 1) <= t1:
            ticks.append(n)
        n += 1
    while ticks and ticks[0] % pattern_count:
        ticks.pop(0)
    ticks = ticks[: len(ticks) - len(ticks) % pattern_count]
    return np.array([[edge(k), edge(k + 1), k % pattern_count] for k in ticks],
                    dtype=np.int64).reshape(-1, 3)


@pytest.mark.parametrize("phase_ns", [0, 7_000, -7_000, 100_000, -100_000, 45_000 * 7 + 3])
@pytest.mark.parametrize("drift_ppm", [0.0, 250.0, -40.0])
@pytest.mark.parametrize("t0, t1", [(0, 45_000 * 300), (90_000, 45_000 * 300),
                                    (1_000, 45_000 * 299 + 7)])
def test_clock_offset_is_the_defined_schedule(phase_ns, drift_ppm, t0, t1):
    got = ClockOffset(phase_ns, drift_ppm).apply(3, Clock(45_000, 0), t0, t1)
    expected = reference_schedule(3, 45_000, phase_ns, drift_ppm, t0, t1)
    assert got.dtype == np.int64
    np.testing.assert_array_equal(got, expected)


@pytest.mark.parametrize("clock_phase, offset", [(0, 0), (5_000, -12_000), (-30_000, 4_000)])
def test_a_window_ending_exactly_on_a_pass_keeps_that_pass(clock_phase, offset):
    phase = clock_phase + offset
    t1 = phase + 45_000 * 3 * 40  # the end of pass 39 (ticks 117..119)
    got = ClockOffset(offset, 0.0).apply(3, Clock(45_000, clock_phase), phase, t1)
    assert len(got) == 120 and got[-1, 1] == t1 and got[0, 0] == phase


def test_transition_dark_time_refuses_naming_the_first_slot_left_dark():
    sched = np.array([[450_000, 495_000, 0], [495_000, 540_000, 1], [540_000, 543_000, 2],
                      [543_000, 544_000, 0]])
    with pytest.raises(ValueError, match=r"transition_ns = 4000 .* slot 2 \(3000 ns\)"):
        TransitionDarkTime(4000).apply(sched)
    start, end = TransitionDarkTime(2999).apply(sched[:3])
    assert start.tolist() == [452_999, 497_999, 542_999] and end.tolist() == sched[:3, 1].tolist()


def test_timing_stages_give_int64_ns_for_narrower_integer_input():
    sched = np.array([[0, 45_000, 0], [45_000, 90_000, 1], [90_000, 135_000, 2]], np.int32)
    start, end = TransitionDarkTime(4000).apply(sched)
    assert start.dtype == end.dtype == np.int64
    jittered = TriggerJitter(10.0).apply(sched, np.random.default_rng(0))
    assert jittered.dtype == np.int64


def _gapped(n, slot=45_000, gap=5_000):
    start = np.arange(n, dtype=np.int64) * (slot + gap)
    return np.stack([start, start + slot, np.arange(n) % 3], axis=1)


def test_trigger_jitter_of_unshared_edges_is_independent_with_the_stated_spread():
    n, sigma = 20_000, 200.0
    sched = _gapped(n)
    jit = TriggerJitter(sigma).apply(sched, np.random.default_rng(12))
    start_shift = (jit[:, 0] - sched[:, 0]).astype(float)
    end_shift = (jit[:, 1] - sched[:, 1]).astype(float)
    lo, hi = stats.chi2.ppf(ALPHA / 2, n), stats.chi2.isf(ALPHA / 2, n)
    for shift in (start_shift, end_shift):  # rounding adds 1/12 ns², negligible at σ = 200
        assert lo <= (shift**2).sum() / (sigma**2 + 1 / 12) <= hi
    z = stats.norm.isf(ALPHA / 2) / np.sqrt(n)
    for a, b in ((start_shift, end_shift), (end_shift[:-1], end_shift[1:]),
                 (end_shift[:-1], start_shift[1:])):
        assert abs(np.corrcoef(a, b)[0, 1]) < z  # every edge moves on its own


def test_a_single_slot_is_jittered_too():
    sched = np.array([[1_000_000, 1_045_000, 0]])
    moved = [TriggerJitter(500.0).apply(sched, np.random.default_rng(s)) for s in range(20)]
    assert sum(not np.array_equal(m, sched) for m in moved) >= 19
    assert TriggerJitter(500.0).apply(sched[:0], np.random.default_rng(0)).shape == (0, 3)


def test_slots_shorter_than_the_jitter_keep_exactly_one_ns_at_least():
    sched = _gapped(5_000, slot=20, gap=0)
    jit = TriggerJitter(400.0).apply(sched, np.random.default_rng(3))
    lengths = jit[:, 1] - jit[:, 0]
    assert lengths.min() == 1 and (lengths == 1).sum() > 1000  # clamped to start + 1
