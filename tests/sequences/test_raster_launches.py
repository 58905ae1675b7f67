"""sequences.raster.lit_sums cut into launches of LAUNCH_FRAMES frames: a range that starts
after frame 0 and takes several launches gives each launch its own frames' sums and box rows
(the numpy runs' bit for bit), in ceil(n / LAUNCH_FRAMES) launches, not one per frame.

What it expects: lit_sums over a range from frame 7 in launches of 50: 50, 50, 13 launches
counted, each launch its own frames (= one launch, = the numpy runs)
"""

from __future__ import annotations

import numpy as np
import pytest
from dmdbench.sequences import raster
from dmdbench.sequences import renderer as R

from tests.scenes import CONVEX_SHAPES, PATHS, convex_scene


@pytest.fixture(autouse=True)
def _device():
    if not raster.available():
        pytest.skip("no OpenCL device with fp64")


class _CountingCL:
    """pyopencl as lit_sums sees it, with each kernel launch counted."""

    def __init__(self, cl):
        self._cl, self.launches = cl, []

    def __getattr__(self, name):
        return getattr(self._cl, name)

    def Kernel(self, program, name):  # noqa: N802 (pyopencl's name)
        kernel = self._cl.Kernel(program, name)

        def launch(queue, global_size, local_size, n, *args):
            self.launches.append(int(n))
            return kernel(queue, global_size, local_size, n, *args)
        return launch


@pytest.mark.parametrize("shape", [CONVEX_SHAPES[0], CONVEX_SHAPES[4]])
@pytest.mark.parametrize("truth", [True, False])
def test_a_range_in_several_launches_is_each_launch_its_own_frames(shape, truth, monkeypatch):
    rendering = R._Rendering(convex_scene(shape, PATHS[0], 120, 4, 1.0))
    plan = rendering.plans[0]
    if truth:
        maps = raster.WeightMaps(R._truth_maps())
    else:  # two maps that differ row by row: frame sums that tell the frames apart
        rows = np.arange(768, dtype=np.int64)[:, None]
        cols = np.arange(1024, dtype=np.int64)[None, :]
        maps = raster.WeightMaps(np.stack([rows * 1024 + cols, np.ones((768, 1024), np.int64)
                                           + 0 * rows]))
    offsets = R._subsample_offsets(plan.size_rc[0], 4)
    k0, k1 = 7, 120
    whole = raster.lit_sums(plan, k0, k1, 4, maps, offsets, R._frame_terms, truth=truth)
    cl, ctx, queue = raster._context()
    counting = _CountingCL(cl)
    monkeypatch.setitem(raster._STATE, "ctx", (counting, ctx, queue))
    monkeypatch.setattr(raster, "LAUNCH_FRAMES", 50)
    sums, box = raster.lit_sums(plan, k0, k1, 4, maps, offsets, R._frame_terms, truth=truth)
    assert counting.launches == [50, 50, 13]
    np.testing.assert_array_equal(sums, whole[0])
    np.testing.assert_array_equal(box, whole[1])
    if truth:
        want_sums, want_box = R._runs_frames(R._row_runs(plan, k0, k1, 4), plan, k0)
        np.testing.assert_array_equal(sums, want_sums)
        np.testing.assert_array_equal(box, want_box)
    assert (box[:, 1] >= 0).all() and len(np.unique(sums[:, 1 if truth else 0])) > 100
