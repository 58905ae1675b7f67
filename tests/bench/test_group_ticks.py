"""bench.pattern_dmd.dmd.group_ticks against its docstring written out as a loop: the ticks
come in whole passes of U = Σ units; step j of a pass starts with its first tick and ends
with its last, and shows plane q_j. The result is integer ns (int64), whatever the steps.

What it expects: group_ticks against its docstring as a loop over whole passes (steps of two
ticks, mixed, one step, the identity), int64 out, no ticks
"""

from __future__ import annotations

import numpy as np
import pytest
from dmdbench.bench.pattern_dmd.dmd import group_ticks


def _ticks(passes: int, u_pass: int, period_ns: int = 45_000, t0_ns: int = 7) -> np.ndarray:
    """(passes·U, 3) [start, end, tick mod U] of a clock with a few ns of jitter."""
    n = np.arange(passes * u_pass, dtype=np.int64)
    start = t0_ns + n * period_ns + (n * 7919) % 5  # jitter: 0..4 ns
    return np.stack([start, start + period_ns, n % u_pass], axis=1)


def _grouped(ticks: np.ndarray, steps) -> list[list[int]]:
    u_pass = sum(u for _, u in steps)
    out = []
    for p in range(len(ticks) // u_pass):
        k = p * u_pass
        for q, u in steps:
            out.append([int(ticks[k, 0]), int(ticks[k + u - 1, 1]), q])
            k += u
    return out


@pytest.mark.parametrize("steps", [
    [(0, 2), (1, 2), (2, 2)],  # every step two ticks
    [(2, 1), (0, 4), (1, 2)],  # mixed, planes out of order
    [(0, 3)],
    [(1, 1), (0, 1), (2, 1)],  # one tick each: the identity, planes reordered
])
def test_steps_are_the_loop_over_whole_passes(steps):
    ticks = _ticks(5, sum(u for _, u in steps))
    got = group_ticks(ticks, steps)
    assert got.dtype == np.int64 and got.shape == (5 * len(steps), 3)
    assert got.tolist() == _grouped(ticks, steps)


@pytest.mark.parametrize("steps", [[(0, 1), (1, 1)], [(0, 2), (1, 1)]])
def test_no_ticks_give_no_steps(steps):
    got = group_ticks(np.zeros((0, 3), np.int64), steps)
    assert got.shape == (0, 3) and got.dtype == np.int64
