"""A display program that shows each plane once for one tick in another order than the planes'
(moments2's symmetric pass) runs on a bench config too: the effect pipeline is given the planes
in the program's order, and the schedule names each slot's plane as the program does. The same
run as the planes stored in that order under the plain program, draw for draw; on an effect-free
config, the ideal bench's reading bit for bit; a program that holds a plane is still refused.

What it expects: a program showing each plane once in its own order = the planes stored in that
order under the plain program, draw for draw, on configs with random stages.
"""

from __future__ import annotations

import numpy as np
import pytest
from dmdbench.bench.config import load_config
from dmdbench.bench.emulator import EmulatedBench
from dmdbench.contracts.patterns.strategies import strategy_encoding
from dmdbench.contracts.timeline import Clock
from dmdbench.sequences.sequence_file import load_sequence

from tests.paths import REPO_ROOT

DOCS = REPO_ROOT / "docs" / "dual"

CLOCK = Clock(45_000, 0)


def _program(plan):
    return tuple(plan.program)


@pytest.mark.parametrize("config", ["paper", "harsh"])
def test_a_reordered_program_is_the_reordered_planes_under_the_plain_one(config):
    seq = load_sequence("turning-bar")
    plan = strategy_encoding("moments2")
    program = _program(plan)
    order = [q for q, _ in program]
    assert order != sorted(order)  # the case: each plane once, in another order
    shown = EmulatedBench(seq, plan.planes, backend="numpy", config=config,
                          program=program).acquire(CLOCK, np.random.default_rng(3))
    stored = EmulatedBench(seq, plan.planes[order], backend="numpy", config=config
                           ).acquire(CLOCK, np.random.default_rng(3))
    assert np.array_equal(shown.intensities, stored.intensities)
    assert np.array_equal(shown.saturated, stored.saturated)
    assert np.array_equal(shown.schedule[:, :2], stored.schedule[:, :2])
    assert np.array_equal(shown.schedule[:, 2], np.asarray(order)[stored.schedule[:, 2]])


def test_on_an_effect_free_config_it_is_the_ideal_bench():
    seq = load_sequence("fig5")
    plan = strategy_encoding("moments2")
    ideal = EmulatedBench(seq, plan.planes, backend="numpy", program=_program(plan))
    dual = EmulatedBench(seq, plan.planes, backend="numpy", program=_program(plan),
                         config=load_config(DOCS / "ideal-dual.toml"))
    a, b = ideal.acquire(CLOCK), dual.acquire(CLOCK, np.random.default_rng(0))
    assert np.array_equal(a.intensities, b.intensities)
    assert np.array_equal(a.schedule, b.schedule)


def test_a_program_that_holds_a_plane_is_refused_on_a_config():
    seq = load_sequence("static-disk")
    plan = strategy_encoding("moments1")
    held = ((0, 1), (1, 2), (2, 1))
    with pytest.raises(ValueError, match="hold a plane for several ticks"):
        EmulatedBench(seq, plan.planes, backend="numpy", config="paper",
                      program=held).acquire(CLOCK, np.random.default_rng(0))
    twice = ((0, 1), (1, 1), (1, 1), (2, 1))
    with pytest.raises(ValueError, match="hold a plane for several ticks"):
        EmulatedBench(seq, plan.planes, backend="numpy", config="paper",
                      program=twice).acquire(CLOCK, np.random.default_rng(0))
