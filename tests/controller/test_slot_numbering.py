"""Slot numbering (SlotClock.index) at chunk and run edges, against the rule written out.

The rule (controller/firmware/schedule.py, SlotClock._number): on a line of period P through
the slot starts, slot i gets k_i, the index of the nearest tracked start, except where that
index collides with a neighbour's while the index on its other side is free and the slot
starts within RESCUE (0.75 periods) of it: a late slot (colliding with the next) takes
k_i − 1, an early one (colliding with the one before) k_i + 1. The conditions read the
neighbours' own nearest indices. At the run's first and last slot the index beyond is not
known, and counts as taken: no slot there is moved. Indices count from the first slot's own
nearest index, 0.

The clock's chunks (32 start slots, then as long as the line predicts, here 8 slots, the
shortest it may take, so that chunk edges fall at slots 32, 40, 48, ...) and the caller's
blocks must not matter: each case is numbered in one call, in blocks of 7, and slot by slot.

What it expects: slot numbering against the rule written out, at chunk and run edges, however
the run is cut into blocks, a rescued slot kept out of the fit.
"""

from __future__ import annotations

import numpy as np
import pytest
from dmdbench.controller.firmware.schedule import SlotClock

P = 1000
RESCUE = 0.75


def expected(t, period=P) -> np.ndarray:
    u = np.asarray(t, np.float64) / period
    k = np.rint(u).astype(np.int64)
    off = u - k
    before = np.concatenate([[k[0] - 1], k[:-1]])  # the run's edges: the index beyond is taken
    after = np.concatenate([k[1:], [k[-1] + 1]])
    into, out = k - before, after - k
    n = k.copy()
    n[(out == 0) & (into == 2) & (off < RESCUE - 1)] -= 1
    n[(into == 0) & (out == 2) & (off > 1 - RESCUE)] += 1
    return n - k[0]


@pytest.fixture(autouse=True)
def _short_chunks(monkeypatch):
    monkeypatch.setattr(SlotClock, "MAX_CHUNK", SlotClock.MIN_CHUNK)


def numbered(t, ok=None, block=None):
    """Every slot's index, the run given to the clock in blocks of ``block`` slots (per-slot
    markers: a slot's end is the next one's start)."""
    t = np.asarray(t, np.int64)
    ok = np.ones(len(t), bool) if ok is None else np.asarray(ok, bool)
    clock = SlotClock(P)
    block = block or len(t)
    out = []
    for a in range(0, len(t), block):
        b = min(len(t), a + block)
        got = clock.index({"t_ns": t[a:b], "end_ns": np.full(b - a, -1, np.int64),
                           "ok": ok[a:b]}, final=b == len(t))
        out.append(got["n"])
    return np.concatenate(out), clock


def _run(offsets: dict, count=100):
    t = np.arange(count, dtype=np.int64) * P + 5
    for i, d in offsets.items():
        t[i] += d
    return t


CASES = {
    # chunks end at slots 31, 39, 47, ...: a chunk's last slot late, colliding with the next
    # chunk's first, and the mirror cases
    "late at a chunk's end": {39: 600},
    "early at a chunk's start": {40: -600},
    "early at the first chunk's start": {32: -600},
    "late before a chunk's end": {46: 650},
    "early after a chunk's start": {49: -650},
    "late, one period later a repeat": {60: 600, 75: 1000},
    "too late to rescue": {40: 800},
    "too early to rescue": {41: -800},
    "the run's first slot late": {0: 600},
    "the run's second slot early": {1: -600},
    "the run's last slot early": {99: -600},
    "the run's last but one late": {98: 600},
    "late and early side by side": {50: 600, 52: -600},
}


@pytest.mark.parametrize("block", [None, 7, 1])
@pytest.mark.parametrize("case", CASES)
def test_slots_are_numbered_by_the_rule_however_the_run_is_cut(case, block):
    t = _run(CASES[case])
    n, _ = numbered(t, block=block)
    assert n.dtype == np.int64
    np.testing.assert_array_equal(n, expected(t))


def test_the_rule_moves_the_slots_it_should():
    # the written-out rule itself, on the cases that show it
    assert expected(_run({39: 600}))[38:41].tolist() == [38, 39, 40]  # rescued
    assert expected(_run({40: 800}))[39:42].tolist() == [39, 41, 41]  # a collision left
    assert expected(_run({0: 600}))[:3].tolist() == [0, 0, 1]  # the run's edge: not moved
    assert expected(_run({99: -600}))[-3:].tolist() == [97, 98, 98]


def test_a_slot_far_off_the_line_or_not_ok_does_not_feed_the_fit():
    # 0.4 periods late (its own index, no collision) and ok, or on the line but not ok: a fit
    # through either would tilt the line, and the exact starts around them give no residual
    t = _run({45: 400, 70: 300})
    ok = np.ones(len(t), bool)
    ok[70] = False
    n, clock = numbered(t, ok)
    np.testing.assert_array_equal(n, np.arange(100))
    assert clock.jitter_ns < 1e-6 and abs(clock.period_ns - P) < 1e-9


@pytest.mark.parametrize("period", [P, P + 5, P - 5])  # the clock on time, 0.5 % slow, fast
@pytest.mark.parametrize("offset", [600, 700, -600])
def test_the_first_lines_last_slot_far_off_is_numbered_by_the_rule(offset, period):
    # every span of the first slots ends on it, so a line through the span would be tilted
    # by 1/31 of its offset and number it as on time; the median step is not moved by it
    t = np.arange(100, dtype=np.int64) * period + 5
    t[31] += offset
    n, clock = numbered(t)
    np.testing.assert_array_equal(n, expected(t, period))
    assert abs(clock.period_ns - period) < 0.5


@pytest.mark.parametrize("offset", [700, 650, 740, -700, -650, -740])
def test_a_rescued_slot_does_not_feed_the_fit(offset):
    # rescued into the free index it is 0.65-0.75 periods off: fitted there, it would tilt the
    # line and show as jitter; on time, every other slot puts the line exactly through them
    t = _run({50: offset}, count=200)
    n, clock = numbered(t)
    np.testing.assert_array_equal(n, expected(t))
    assert expected(t)[50] == 50  # the rule rescues it
    assert clock.fit_slots == 199
    assert clock.jitter_ns == 0.0 and clock.period_ns == P


def test_a_slot_exactly_fit_window_off_feeds_the_fit():
    # a second trigger 0.35 periods after slot 39, the last of a chunk: on an exact clock the
    # refitted line passes through slot 39 (t_ref = its start), so its offset is 350 / 1000,
    # the double nearest 0.35, which is FIT_WINDOW itself; it collides with slot 39, with no
    # free index beside it, so it keeps index 39 and feeds the fit (|offset| <= FIT_WINDOW)
    assert SlotClock.FIT_WINDOW == 350 / P
    t = _run({}, count=60)
    t = np.insert(t, 40, t[39] + 350)
    n, clock = numbered(t)
    np.testing.assert_array_equal(n, expected(t))
    assert n[39] == n[40] == 39
    assert clock.fit_slots == len(t) and clock.jitter_ns > 0
