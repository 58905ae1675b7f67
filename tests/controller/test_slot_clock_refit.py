"""The slot clock's refit (SlotClock._refit) at its bounds: when it fits, when it refuses the
clock, how long the next chunk is and what it reports.

The expectations are written from the rule in schedule.py's docstrings, with numpy's own
least squares (np.polyfit) and the textbook posterior of a slope under a Gaussian prior, not
from the clock's code:

- a line is fitted when the history holds three slots or more at two indices or more;
- the fit refuses a clock more than max_ppm off once it has CHECK_SLOTS slots, naming them;
- the slope's posterior variance is 1 / (1 / prior + 1 / fit variance), and the next chunk
  reaches as far past the history's centroid as the line predicts a start to within
  PREDICTION of a period: res_var / count + d² · posterior <= (PREDICTION · P)²;
- ppm = (period − P) / P · 10⁶.

What it expects: the refit against np.polyfit and the posterior of a slope under its prior:
when it fits (three slots, two indices), when it refuses the clock (from CHECK_SLOTS on, naming
them), the next chunk's length, the ppm.
"""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest
from dmdbench.controller.firmware.schedule import ClockMismatch, SlotClock

P = 1000


def _refit(n, t, max_ppm=None):
    clock = SlotClock(P) if max_ppm is None else SlotClock(P, max_ppm=max_ppm)
    clock._new = [(np.asarray(n, np.int64), np.asarray(t, np.int64))]
    clock._refit()
    return clock


def _fit(n, t):
    """Slope (ns per slot off P), residual variance and slope variance, by np.polyfit."""
    n, t = np.asarray(n), np.asarray(t)
    x = (n - n[-1]).astype(np.float64)
    y = ((t - t[-1]) - P * (n - n[-1])).astype(np.float64)
    (slope, _), (res_ss,), *_ = np.polyfit(x, y, 1, full=True)
    res_var = res_ss / (len(n) - 2)
    return slope, res_var, res_var / float((x - x.mean()) @ (x - x.mean())), x.mean()


def test_three_slots_are_fitted():
    n, t = [0, 1, 2], [5, 1025, 2045]  # 20 ns a slot slow, no residual
    clock = _refit(n, t)
    assert clock.period_ns == pytest.approx(1020.0, abs=1e-9)  # no residual: nothing shrunk
    assert clock.fit_slots == 3


def test_three_slots_at_two_indices_are_fitted():
    # a collision left in the history: indices 0, 0, 1 (their spread, 2/3, is below one)
    clock = _refit([0, 0, 1], [5, 5, 1030])
    assert clock.period_ns == pytest.approx(1025.0, abs=1e-9)


def test_slots_all_at_one_index_give_no_fit_and_no_error():
    # three starts numbered alike (a repeated time stamp): no slope can be measured
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        clock = _refit([5, 5, 5], [5005, 5005, 5006])
    assert clock.period_ns == 1000.0 and clock.fit_slots == 3


@pytest.mark.parametrize("count", [SlotClock.CHECK_SLOTS, SlotClock.CHECK_SLOTS + 10])
def test_a_clock_two_percent_slow_is_refused_from_check_slots_on(count):
    n = np.arange(count)
    with pytest.raises(ClockMismatch, match=rf"\+20000 ppm .* over {count} slots"):
        _refit(n, 5 + n * 1020)


def test_a_clock_two_percent_slow_is_followed_below_check_slots():
    n = np.arange(SlotClock.CHECK_SLOTS - 1)
    clock = _refit(n, 5 + n * 1020)
    assert clock.period_ns == pytest.approx(1020.0, abs=1e-9)


def _chunk(n, t, max_ppm):
    """The next chunk's length, from the rule: the reach past the centroid within PREDICTION."""
    _, res_var, fit_var, xm = _fit(n, t)
    prior = (max_ppm * 1e-6 * P) ** 2
    posterior = 1 / (1 / prior + 1 / fit_var)
    budget = (SlotClock.PREDICTION * P) ** 2 - res_var / len(n)
    return int(math.sqrt(budget / posterior) + xm), budget  # xm: the centroid, behind the last


@pytest.mark.parametrize("max_ppm, sigma", [(2000, 100.0), (10_000, 100.0), (2000, 60.0)])
def test_the_next_chunk_reaches_as_far_as_the_line_predicts(max_ppm, sigma):
    rng = np.random.default_rng(11)
    n = np.arange(32)
    t = np.round(5 + n * 1000.5 + rng.normal(0, sigma, 32)).astype(np.int64)
    clock = _refit(n, t, max_ppm=max_ppm)
    chunk = _chunk(n, t, max_ppm)[0]
    assert SlotClock.MIN_CHUNK + 2 < chunk < SlotClock.MAX_CHUNK  # the bound is what sets it
    assert clock._left == chunk
    slope, res_var, fit_var, _ = _fit(n, t)
    prior = (max_ppm * 1e-6 * P) ** 2
    assert clock.period_ns == pytest.approx(P + slope * prior / (prior + fit_var), abs=1e-9)
    assert clock.jitter_ns == pytest.approx(math.sqrt(res_var), rel=1e-9)


def test_a_budget_under_one_ns2_still_reaches_as_far_as_the_line_predicts():
    # 8 slots whose residuals (orthogonal to the line) leave under 1 ns² of the prediction
    # budget; a tight prior (50 ppm) keeps the slope's variance small, so the reach is long
    n = np.arange(8)
    t = 5 + n * 1000 + np.array([36, -16, -129, 108, 109, -218, 166, -56])
    chunk, budget = _chunk(n, t, 50)
    assert 0.5 < budget <= 1 and SlotClock.MIN_CHUNK + 2 < chunk
    assert _refit(n, t, max_ppm=50)._left == chunk


def test_jitter_beyond_the_prediction_budget_takes_the_shortest_chunk():
    # res_var / count above (PREDICTION · P)²: no distance is predicted well enough
    rng = np.random.default_rng(3)
    n = np.arange(32)
    t = np.round(5 + n * 1000 + rng.normal(0, 400, 32)).astype(np.int64)
    _, res_var, _, _ = _fit(n, t)
    assert res_var / 32 > (SlotClock.PREDICTION * P) ** 2
    assert _refit(n, t)._left == SlotClock.MIN_CHUNK


def test_the_ppm_reported_is_the_periods_offset_in_parts_per_million():
    rng = np.random.default_rng(5)
    n = np.arange(200)
    t = np.round(5 + n * 1000.25 + rng.normal(0, 5, 200)).astype(np.int64)
    clock = _refit(n, t)
    assert clock.ppm == pytest.approx((clock.period_ns - P) / P * 1e6, rel=1e-12)
    assert clock.ppm == pytest.approx(250, abs=30)  # 6 ppm rms
