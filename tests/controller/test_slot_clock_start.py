"""The slot clock's first line (SlotClock._start) and the configured schedule's checks.

The first START_SLOTS slot starts give the first line: its period is their first-to-last span
over the whole number K of periods it covers, K the sum of the rounded steps or the span
rounded (± 1), or their median step over the whole periods in it, whichever puts the starts
most in phase (circular mean resultant); the phase is that circular mean. Only slots flagged
ok take part, unless fewer than two are. Each case below is built so that the rule gives one
answer, written here from the slot times, not from the clock's code.

What it expects: the slot clock's first line case by case (span over whole periods, the median
step, ok slots, one or two slots).
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from dmdbench.controller.firmware.schedule import SlotClock, SlotSchedule

NOMINAL = 1000
N = np.arange(32)


def _start(t, ok=None):
    clock = SlotClock(NOMINAL)
    t = np.asarray(t, np.int64)
    clock._start(t, np.ones(len(t), bool) if ok is None else np.asarray(ok, bool))
    return clock


def _phase_error(clock, t0, period):
    """How far (periods) the line's starts are from t0 + k·period."""
    d = (clock._t_ref - t0) / period
    return abs(d - round(d))


def test_a_steady_clock_off_the_configured_period_is_found_at_once():
    t = np.round(N * 1000.1).astype(np.int64)  # 100 ppm slow
    clock = _start(t)
    assert clock.period_ns == (t[-1] - t[0]) / 31
    assert _phase_error(clock, t[0], clock.period_ns) < 1e-3


def test_the_period_is_the_first_to_last_span_over_whole_periods():
    # steps of 1003 and 1004 ns (a clock 3.3 ns slow, on whole ns): the span over 31 periods
    # keeps the fraction, the median step (1003) does not
    t = np.rint(N * 1003.3).astype(np.int64)
    assert _start(t).period_ns == (t[-1] - t[0]) / 31 != 1003.0


@pytest.mark.parametrize("offset", [600, -600, 300])
def test_a_last_slot_far_off_gives_way_to_the_median_step(offset):
    # the span ends on the last slot and tilts by its offset / 31 whatever K is; the median
    # step (1000) puts the 31 others in phase
    t = N * 1000
    t[1] -= 100
    t[-1] += offset
    assert _start(t).period_ns == 1000.0


def test_a_median_step_of_zero_is_no_candidate():
    # every start sent twice (a repeated time stamp): half the steps are 0, so is the median
    t = np.repeat(N * 1000, 2)[:32]
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert _start(t).period_ns == 1000.0


def test_a_median_step_of_whole_periods():
    # every other slot missed: the median step is two periods
    t = N * 2000 + 40
    t[-1] += 1200
    assert _start(t).period_ns == 1000.0


def test_slots_not_ok_take_no_part_when_two_or_more_are():
    t = N * 1000 + 7
    t[0] += 300  # a start 0.3 periods late, flagged
    ok = np.ones(32, bool)
    ok[0] = False
    clock = _start(t, ok)
    assert clock.period_ns == 1000.0
    assert _phase_error(clock, 7, 1000.0) < 1e-9


def test_two_ok_slots_are_enough():
    t = N * 1000
    t[1:-1] += 200  # every start between them 0.2 periods late, and not ok
    ok = np.zeros(32, bool)
    ok[[0, -1]] = True
    clock = _start(t, ok)
    assert clock.period_ns == 1000.0 and _phase_error(clock, 0, 1000.0) < 1e-9


def test_with_fewer_than_two_ok_slots_every_slot_takes_part():
    t = np.round(N * 1000.1).astype(np.int64)
    for ok in (np.zeros(32, bool), np.eye(1, 32, 5, dtype=bool)[0]):
        assert _start(t, ok).period_ns == (t[-1] - t[0]) / 31


def test_a_clock_30_percent_slow_with_a_repeated_start_is_numbered_by_its_steps():
    # the span rounded (40 periods of the configured clock) is far off; the steps are right,
    # a repeated start (a step of 0) adding no period
    t = np.insert(N * 1300, 11, 10 * 1300)
    assert _start(t).period_ns == 1300.0


def _counts(t):
    """(the steps rounded, each one slot at least; the span rounded), in periods."""
    return (sum(max(round(g / NOMINAL), 1) for g in np.diff(t)), round((t[-1] - t[0]) / NOMINAL))


def _jittered(period, seed):
    """32 starts of a clock at ``period`` with 20 ns rms jitter, so that the median step is a
    few ns off while the span over 31 periods is within about 1 ns."""
    return np.round(N * period + np.random.default_rng(seed).normal(0, 20, 32)).astype(np.int64)


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("period, counts", [(1020.0, (32, 32)), (980.0, (32, 30))],
                         ids=["2 % slow: the span rounded less one", "2 % fast: plus one"])
def test_a_clock_whose_steps_mislead_takes_the_span_over_the_periods_in_phase(period, counts,
                                                                              seed):
    # slot 10 0.53 periods late: its step in rounds to 2 and the one out to 1, so the steps
    # say 32 periods; the span rounded says 32 (2 % slow) or 30 (2 % fast); the starts are in
    # phase with 31
    t = _jittered(period, seed)
    t[10] += 540
    assert _counts(t) == counts
    assert _start(t).period_ns == (t[-1] - t[0]) / 31


def test_two_slots_a_period_apart_fit_any_whole_number_of_periods_and_take_the_nearest():
    # every candidate puts two starts in phase: the one nearest the configured period wins,
    # and no candidate of zero periods is tried
    for gap in (1000, 1004, 996):
        assert _start([0, gap]).period_ns == float(gap)


def test_one_slot_starts_the_configured_clock_through_it():
    clock = _start([5000])
    assert clock.period_ns == 1000.0 and clock._t_ref == 5000.0


@pytest.mark.parametrize("kw", [{"period_ns": 0}, {"period_ns": -1000},
                                {"period_ns": 1000, "pattern_count": 0},
                                {"period_ns": 1000, "pattern_count": -3}])
def test_a_schedule_needs_a_positive_period_and_pattern_count(kw):
    with pytest.raises(ValueError, match="period_ns > 0 and pattern_count > 0"):
        SlotSchedule(**kw)


def test_the_smallest_schedule_is_one_ns_and_one_pattern():
    assert SlotSchedule(1, pattern_count=1).rate_hz == 1e9


@pytest.mark.parametrize("kw", [{"period_ns": 1000.0}, {"period_ns": True},
                                {"period_ns": 1000, "phase_ns": 0.5},
                                {"period_ns": 1000, "pattern_count": np.float64(3)}])
def test_a_schedule_is_made_of_integers(kw):
    with pytest.raises(TypeError, match="must be an integer"):
        SlotSchedule(**kw)
    SlotSchedule(np.int64(1000), np.int32(-5), np.uint8(3))  # numpy integers are integers


def test_the_phase_is_the_circular_mean_of_the_starts_not_the_first_one():
    t = N * 1000 + 5
    t[10] += 100  # one start 0.1 periods late (the span, first to last, is whole)
    clock = _start(t)
    angle = 2 * np.pi * (t - t[0]) / 1000.0
    mean = np.arctan2(np.sin(angle).mean(), np.cos(angle).mean())  # ~0.018 rad: ~2.9 ns
    assert clock._t_ref == pytest.approx(t[0] + mean / (2 * np.pi) * 1000.0, abs=1e-9)
    assert 2.5 < clock._t_ref - t[0] < 3.5


def test_the_first_slot_is_numbered_0_even_when_it_is_not_ok():
    t = N * 1000 + 7
    t[0] += 300
    ok = np.ones(32, bool)
    ok[0] = False
    clock = SlotClock(NOMINAL)
    got = clock.index({"t_ns": t, "end_ns": np.full(32, -1, np.int64), "ok": ok}, final=True)
    np.testing.assert_array_equal(got["n"], N)


def test_the_refit_is_the_least_squares_slope_shrunk_towards_the_configured_period():
    # "least-squares line over the history, the slope shrunk towards the configured period by
    # its prior (± max_ppm)": the slope and its variance from np.polyfit, the prior's variance
    # (max_ppm · 1e-6 · P)², shrink = prior / (prior + variance)
    rng = np.random.default_rng(4)
    n = np.arange(200, dtype=np.int64)
    t = np.round(5 + n * 1000.03 + rng.normal(0, 20, 200)).astype(np.int64)
    clock = SlotClock(NOMINAL, max_ppm=50)
    clock._new = [(n, t)]
    clock._refit()
    x = (n - n[-1]).astype(np.float64)
    y = ((t - t[-1]) - NOMINAL * (n - n[-1])).astype(np.float64)
    (slope, intercept), (res_ss,), *_ = np.polyfit(x, y, 1, full=True)
    res_var = res_ss / (len(n) - 2)
    variance = res_var / float((x - x.mean()) @ (x - x.mean()))
    prior = (50e-6 * NOMINAL) ** 2
    shrunk = slope * prior / (prior + variance)
    assert 0.5 < prior / (prior + variance) < 0.9999  # the shrink matters here
    assert clock.period_ns == pytest.approx(NOMINAL + shrunk, abs=1e-9)
    assert clock.jitter_ns == pytest.approx(np.sqrt(res_var), rel=1e-9)
    assert clock.fit_slots == 200


def test_a_refit_of_fewer_than_three_slots_keeps_the_jitter_it_had():
    clock = SlotClock(NOMINAL)
    clock.jitter_ns = 30.0
    clock._new = [(np.array([0, 1], np.int64), np.array([5, 1005], np.int64))]
    clock._refit()
    assert clock.jitter_ns == 30.0 and clock.fit_slots == 2 and clock.period_ns == 1000.0


def test_starts_with_no_span_give_the_configured_clock_without_a_warning():
    # repeated time stamps only (a stuck trigger): no period can be measured
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        clock = _start([5000, 5000, 5000])
    assert clock.period_ns == 1000.0 and clock._t_ref == 5000.0


def test_a_refit_with_no_slot_in_the_history_keeps_the_line_and_takes_the_shortest_chunk():
    # every slot of the chunk was off the line or not ok: nothing to fit
    clock = _start(N * 1000 + 5)
    before = (clock.period_ns, clock._t_ref, clock._n_ref)
    clock._new = [(np.zeros(0, np.int64), np.zeros(0, np.int64))]
    clock._refit()
    assert (clock.period_ns, clock._t_ref, clock._n_ref) == before
    assert clock._left == SlotClock.MIN_CHUNK and clock.fit_slots == 0


def test_a_refit_of_one_slot_puts_the_line_through_it():
    clock = SlotClock(NOMINAL)
    clock._new = [(np.array([40], np.int64), np.array([40_007], np.int64))]
    clock._refit()
    assert (clock._n_ref, clock._t_ref, clock.period_ns) == (40, 40_007.0, 1000.0)
    assert clock.fit_slots == 1 and SlotClock.MIN_CHUNK <= clock._left <= SlotClock.MAX_CHUNK


def test_a_repeated_stamp_then_one_period_is_one_period():
    # starts at 0, 0 and 1000 ns: one period (K = 1) and half of one (K = 2, the median step's
    # 500 ns) put all three in phase; the one nearest the configured period wins
    assert _start([0, 0, 1000]).period_ns == 1000.0


def test_one_slot_takes_no_median_of_no_step():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        clock = _start([5000])
    assert clock.period_ns == 1000.0


@pytest.mark.parametrize("period", [1000, 1030, 970])
def test_the_candidates_are_ranked_by_the_resultant_whatever_the_phase(period):
    # the first start 0.25 periods early: the others sit a quarter turn from it, so the
    # resultant of the right period is all sine (its cosine mean is 1/32 + 31/32 · cos 90°);
    # 3 % off, the right period (the median step) is not the first candidate tried
    t = N * period + 5
    t[0] -= period // 4
    clock = _start(t)
    assert clock.period_ns == period
    assert _phase_error(clock, 5, period) < 0.01
