"""A pattern clock far off the configured period: measured from the first slots and refused,
naming its own rate, not an alias of it.

Each step between two reported slot starts is one slot at least (a repeated time stamp, a step
of 0 ns, none), so a clock over twice as fast as configured has one slot a step, not zero: it
was aliased (at 0.4 of the period refused as +57618 ppm) or, at 0.3, taken for the configured
clock without a word. A clock slower by a whole multiple and a half or more cannot be told
from a faster one that missed triggers (1.6 periods a step: every other slot of 0.8) and is
refused as that; the rates here are those a step count decides.

What it expects: clocks far off the configured period (0.1× to 1.3×) refused naming their own
rate, not an alias.
"""

from __future__ import annotations

import re

import numpy as np
import pytest
from dmdbench.controller.firmware.schedule import ClockMismatch, SlotClock

P = 1000


def _run(period, count=200):
    t = np.round(5 + np.arange(count) * period).astype(np.int64)
    return {"t_ns": t, "end_ns": np.full(count, -1, np.int64), "ok": np.ones(count, bool)}


@pytest.mark.parametrize("factor", [0.1, 0.3, 0.4, 0.45, 0.55, 0.7, 1.3])
def test_a_clock_far_off_is_refused_naming_its_rate(factor):
    ppm = round((factor - 1) * 1e6)
    with pytest.raises(ClockMismatch, match=re.escape(f"runs {ppm:+d} ppm (± 0)")):
        SlotClock(P).index(_run(factor * P), final=True)


@pytest.mark.parametrize("factor", [0.2, 0.3, 0.45])
def test_the_first_line_of_a_fast_clock_has_its_period(factor):
    t = _run(factor * P, 32)["t_ns"]
    clock = SlotClock(P)
    clock._start(t, np.ones(32, bool))
    assert clock.period_ns == pytest.approx(factor * P, abs=0.05)


def test_a_fast_clock_with_its_stamps_repeated_keeps_its_period():
    # every start reported twice: the repeats are no step, the others one slot each
    t = np.repeat(_run(0.3 * P, 16)["t_ns"], 2)
    clock = SlotClock(P)
    clock._start(t, np.ones(32, bool))
    assert clock.period_ns == pytest.approx(300, abs=0.05)
