"""sequences.raster._reach: the box rows the device scans for each frame hold every row the
numpy runs light, with the two mirrors to spare on either side that its docstring promises
(where the box does not end first). No OpenCL device is needed: the reach is host arithmetic.

Why two spare mirrors are enough, from the geometry: mirror row r's subsample rows sit at
r ± (1/2 − 1/(2·ss)), and a convex object lights only subsample rows within its half height
h (mirrors) of its centre row c, so every lit row lies in [c − h − 1/2, c + h + 1/2]. The
reach is [floor(c − h − 2.5), ceil(c + h + 2.5) + 1): two more rows on each side than any
object can light, so that rounding between the host's and the device's span arithmetic
never cuts a lit row. A reach that is wider only costs time (the extra rows are dark).

What it expects: the box rows the raster scans hold every row the numpy runs light, with the
two mirrors to spare its docstring promises (every lit row lies within c ± (h + 1/2): derived
in the file), and the spare is exercised (a spinning object's reach ends inside its box)
"""

from __future__ import annotations

import numpy as np
import pytest
from dmdbench.sequences import raster
from dmdbench.sequences import renderer as R

from tests.scenes import CONVEX_SHAPES, PATHS, convex_scene

SPARE = 2


def _lit_rows(plan, ss: int) -> np.ndarray:
    """(n, n_rows) bool: the box rows the numpy runs light in each frame."""
    runs = R._row_runs(plan, 0, len(plan.rows0), ss)
    lit = runs.core_lit.copy()
    lit.reshape(-1)[runs.edge_fr] = True
    return lit


def _first_end(lit: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    rows = np.arange(lit.shape[1])
    first = np.where(lit, rows, lit.shape[1]).min(axis=1)
    end = np.where(lit, rows + 1, 0).max(axis=1)
    return first, end


@pytest.mark.parametrize("shape", CONVEX_SHAPES)
@pytest.mark.parametrize("path", PATHS)
@pytest.mark.parametrize("ss", [1, 4, 5])
def test_the_reach_holds_every_lit_row_with_two_mirrors_to_spare(shape, path, ss):
    scene = convex_scene(shape, path, frames=200, supersample=ss)
    plan = R._plan_object(scene.objects[0], scene.frame_times_us(), ss, True)
    n_rows = plan.size_rc[0]
    lit = _lit_rows(plan, ss)
    some = lit.any(axis=1)
    assert some.sum() >= 20  # the linear path leaves the DMD after ~25 frames
    first, end = _first_end(lit[some])
    reach = raster._reach(plan, np.flatnonzero(some))
    assert reach.dtype == np.int32 and reach.shape == (some.sum(), 2)
    assert (reach[:, 0] <= np.maximum(first - SPARE, 0)).all()
    assert (reach[:, 1] >= np.minimum(end + SPARE, n_rows)).all()
    assert ((0 <= reach) & (reach <= n_rows)).all()


def test_the_reach_ends_inside_the_box_when_a_spinning_object_is_short():
    """The spare is exercised, not hidden by the box: the box is as tall as the object's
    largest extent, so a spinning rectangle at a shorter angle leaves box rows outside the
    reach, and there the two spare rows hold on both sides."""
    scene = convex_scene(CONVEX_SHAPES[2], PATHS[0], frames=400, supersample=4)
    plan = R._plan_object(scene.objects[0], scene.frame_times_us(), 4, True)
    n_rows = plan.size_rc[0]
    lit = _lit_rows(plan, 4)
    first, end = _first_end(lit)
    reach = raster._reach(plan, np.arange(len(plan.rows0)))
    inside = (reach[:, 0] > 0) & (reach[:, 1] < n_rows)
    assert lit.any(axis=1).all() and inside.sum() >= 100
    assert (first[inside] - reach[inside, 0] >= SPARE).all()
    assert (reach[inside, 1] - end[inside] >= SPARE).all()
    # the half height at the frame's angle, as the reach takes it, is below the box's
    _, hy_px = plan.obj.shape.half_extent_px(plan.theta)
    assert (hy_px[inside] < hy_px.max()).all()
