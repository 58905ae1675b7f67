"""What hand-made mutants of the controller outside mutmut's list (issue 30) showed untested:
controller/firmware/background.py's spread of the dark triples (the sample standard deviation,
ddof = 1, from two triples on) against a brute-force loop, and controller/plausibility.py's
light step ΔL against its definition (only pairs of frames that both have light)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pytest
from dmdbench.controller.firmware import background

pytestmark = pytest.mark.mutation  # found by hand-made mutants (issue 30)


@dataclass
class Block:
    """What dark_triples reads of a processed block: corrected values and saturation flags."""

    corrected: np.ndarray
    saturated: np.ndarray

    def __len__(self) -> int:
        return len(self.corrected)


def brute_std(rows: list[list[float]]) -> list[float]:
    """Sample standard deviation of each column, by a loop (0 for a single row)."""
    n = len(rows)
    out = []
    for j in range(len(rows[0])):
        col = [r[j] for r in rows]
        mean = sum(col) / n
        out.append(math.sqrt(sum((v - mean) ** 2 for v in col) / (n - 1)) if n > 1 else 0.0)
    return out


@pytest.mark.parametrize("n", [1, 2, 3, 4, 7])
def test_the_dark_spread_is_the_sample_std_from_two_triples_on(n):
    rng = np.random.default_rng(n)
    values = rng.normal(100.0, 5.0, (n, 3))
    blocks = [Block(values[:1], np.zeros((1, 3), bool)), Block(values[1:], np.zeros((n - 1, 3),
                                                                                    bool))]
    got = background.std_per_pattern(blocks, 3)
    assert got == pytest.approx(brute_std(values.tolist()), rel=1e-12, abs=0.0)
    if n == 2:  # two triples: |a - b| / sqrt(2), by hand
        assert got == pytest.approx(list(np.abs(values[0] - values[1]) / math.sqrt(2)))
    assert background.mean_per_pattern(blocks, 3) == pytest.approx(values.mean(axis=0).tolist())


def test_the_dark_spread_leaves_out_a_saturated_triple():
    values = np.array([[1.0, 2.0, 3.0], [5.0, 1.0, 0.0], [9.0, 9.0, 9.0], [2.0, 2.0, 4.0]])
    saturated = np.zeros((4, 3), bool)
    saturated[2, 1] = True  # one slot of the third triple
    got = background.std_per_pattern([Block(values, saturated)], 3)
    assert got == pytest.approx(brute_std(values[[0, 1, 3]].tolist()))


def brute_step(light: list[float]) -> float:
    """ΔL: the largest |L_{k+1} − L_k| over neighbouring frames that both have light."""
    steps = [abs(b - a) for a, b in zip(light, light[1:], strict=False) if a > 0 and b > 0]
    return max(steps, default=0.0)


@pytest.mark.parametrize("light", [
    [0.0, 10.0, 10.0, 0.0],            # lit between dark frames: no step at all
    [0.0, 50.0, 52.0, 0.0, 7.0, 9.5],  # an object that leaves and comes back
    [5.0, 0.0, 5.0, 0.0, 5.0],         # blinking: every pair has a dark frame
    [3.0, 4.0, 6.0, 10.0],             # lit throughout
    [0.0, 0.0, 0.0],
])
def test_the_light_step_is_taken_over_lit_pairs_only(light):
    """A frame without light (the object out of the field) is not a light step of the scene:
    counting the jump to or from it would let an object vanish inside a pass unflagged."""
    from dmdbench.controller.plausibility import SceneLight

    assert SceneLight.of(light, 1000).step == brute_step(light)
