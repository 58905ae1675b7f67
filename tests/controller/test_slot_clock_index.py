"""SlotClock.index: which slots it numbers now and which it holds, from its docstring.

"A slot is numbered once the next slot's start is known: sampled, its end_ns (the next
marker); per slot (end_ns −1) the next slot's own start, so the last one is held until the
next block (or the end of the run), as are the first START_SLOTS." Only slots flagged ok
give the first line.

What it expects: which slots `index` numbers at once and which it holds (the first START_SLOTS,
a run of one slot), and not-ok slots kept out of the first line.
"""

from __future__ import annotations

import numpy as np
import pytest
from dmdbench.controller.firmware.schedule import SlotClock

P = 1000
START = SlotClock.START_SLOTS


def _slots(t, end=None, ok=None):
    t = np.asarray(t, np.int64)
    return {"t_ns": t, "end_ns": np.full(len(t), -1, np.int64) if end is None else
            np.asarray(end, np.int64), "ok": np.ones(len(t), bool) if ok is None else ok}


def test_the_first_start_slots_sampled_are_numbered_as_soon_as_they_are_in():
    # every end known (the next marker): the START_SLOTS slots wait for nothing more
    t = 5 + np.arange(START) * P
    got = SlotClock(P).index(_slots(t, end=t + P), final=False)
    np.testing.assert_array_equal(got["n"], np.arange(START))


def test_one_slot_short_of_start_slots_is_held():
    t = 5 + np.arange(START - 1) * P
    clock = SlotClock(P)
    assert len(clock.index(_slots(t, end=t + P), final=False)["n"]) == 0
    got = clock.index(_slots([t[-1] + P], end=[t[-1] + 2 * P]), final=False)
    np.testing.assert_array_equal(got["n"], np.arange(START))


@pytest.mark.parametrize("sampled", [False, True])
def test_a_run_of_one_slot_is_numbered_at_its_end(sampled):
    got = SlotClock(P).index(_slots([5], end=[1005] if sampled else None), final=True)
    assert got["n"].tolist() == [0]


def test_a_run_of_no_slot_gives_no_index():
    got = SlotClock(P).index(_slots([]), final=True)
    assert got["n"].dtype == np.int64 and len(got["n"]) == 0


def test_slots_not_ok_do_not_steer_the_first_line():
    # 14 of the first 32 slots flagged, 0.4 periods late: a line through them would sit
    # 0.15 periods late, and put the ok slot that starts 0.3 periods early out of the fit
    t = 5 + np.arange(2 * START) * P
    ok = np.ones(2 * START, bool)
    late = np.arange(1, 29, 2)
    t[late] += 400
    ok[late] = False
    t[20] -= 300
    clock = SlotClock(P)
    got = clock.index(_slots(t, ok=ok), final=True)
    np.testing.assert_array_equal(got["n"], np.arange(2 * START))
    assert clock.fit_slots == 2 * START - len(late)  # every ok slot, the early one too


@pytest.mark.parametrize("late", [41, 40])  # a block's last slot (blocks of 7), one before
def test_a_sampled_slot_late_at_a_blocks_end_is_rescued_by_the_next_marker(late):
    # sampled slots end at the next marker, so the last slot of a block is numbered at once:
    # its end (the next slot's start) shows the collision a slot 0.6 periods late makes
    t = 5 + np.arange(100) * P
    t[late] += 600
    end = np.append(t[1:], t[-1] + P)
    clock = SlotClock(P)
    n = [clock.index(_slots(t[a:a + 7], end=end[a:a + 7]), final=a + 7 >= 100)["n"]
         for a in range(0, 100, 7)]
    np.testing.assert_array_equal(np.concatenate(n), np.arange(100))


def test_the_runs_last_sampled_slot_not_ok_stays_not_ok():
    # it spans exactly one slot, which clears nothing and sets nothing
    t = 5 + np.arange(40) * P
    ok = np.ones(40, bool)
    ok[-1] = False
    got = SlotClock(P).index(_slots(t, end=t + P, ok=ok), final=True)
    assert got["ok"].tolist() == [True] * 39 + [False]


def test_the_runs_last_sampled_slot_spanning_two_slots_is_not_ok():
    t = 5 + np.arange(40) * P
    end = t + P
    end[-1] += P  # a missed trigger at its end
    got = SlotClock(P).index(_slots(t, end=end), final=True)
    assert got["ok"].tolist() == [True] * 39 + [False]


def test_a_clock_that_saw_no_slot_reports_the_configured_clock():
    clock = SlotClock(P)
    clock.index(_slots([]), final=True)
    assert clock.stats() == {"clock_period_ns": 1000.0, "clock_ppm": 0.0,
                             "clock_jitter_ns_rms": 0.0}
    assert clock.fit_slots == 0
