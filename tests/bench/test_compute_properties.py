"""Properties of the grey-pattern centroid and the compute engines (hypothesis, few examples).

- an integer shift of a binary scene shifts the moments exactly: G2' = G2 + dc·G1 and
  G3' = G3 − dr·G1 (dc, dr in mirrors; the weights are 3x and 3y), G1' = G1;
- a sub-pixel shift of a uint8 disk moves the centroid by the shift within twice the derived
  rendering bound (conftest.rendering_bound_px);
- scaling the brightness: an integer factor on a uint8 frame scales G exactly and leaves the
  centroid unchanged; a scene brightness b changes it only through the 1/255 rounding;
- OpenCL equals numpy bit for bit on random full-size frames and patterns.
"""

from __future__ import annotations

import numpy as np
import pytest
from dmdbench.bench.compute import InnerProducts
from dmdbench.contracts import geometry as geo
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

pytestmark = pytest.mark.hard

SETTINGS = settings(max_examples=25, deadline=None, derandomize=True,
                    suppress_health_check=[HealthCheck.too_slow,
                                           HealthCheck.function_scoped_fixture])
ULP_PX = 256 * 4 * np.finfo(np.float64).eps  # a few ulps of a coordinate <= 257


def blob_frame(rng, row0, col0, h, w) -> np.ndarray:
    """A (768, 1024) 0/1 frame with a random blob of h x w mirrors at (row0, col0)."""
    frame = np.zeros((768, 1024), np.uint8)
    blob = rng.random((h, w)) < 0.6
    blob[h // 2, w // 2] = True  # never empty
    frame[row0:row0 + h, col0:col0 + w] = blob
    return frame


@SETTINGS
@given(seed=st.integers(0, 2**32 - 1), h=st.integers(1, 40), w=st.integers(1, 40),
       dr=st.integers(-200, 200), dc=st.integers(-200, 200), pixels=st.booleans())
def test_integer_shift_of_a_binary_scene_shifts_the_moments_exactly(patterns, hc, seed, h, w,
                                                                    dr, dc, pixels):
    if pixels:  # whole moment pixels: 3 mirrors each
        dr, dc = 3 * (dr // 3), 3 * (dc // 3)
    rng = np.random.default_rng(seed)
    row0 = int(rng.integers(max(0, -dr), min(768, 768 - dr) - h + 1))
    col0 = int(rng.integers(geo.COL0 + max(0, -dc), geo.COL0 + 768 - max(0, dc) - w + 1))
    a = blob_frame(rng, row0, col0, h, w)
    b = np.zeros_like(a)
    b[row0 + dr:row0 + dr + h, col0 + dc:col0 + dc + w] = a[row0:row0 + h, col0:col0 + w]
    frames = geo.pack_binary(np.stack([a, b]))
    g = hc.inner(frames, "alp_binary_topdown", patterns.grey_weights)
    assert g[1, 0] == g[0, 0]
    assert g[1, 1] - g[0, 1] == dc * g[0, 0]
    assert g[1, 2] - g[0, 2] == -dr * g[0, 0]
    xy, valid = hc.centroids(frames, "alp_binary_topdown", "grey")
    assert valid.all()
    shift = np.array([dc, -dr]) / geo.SUPER
    assert np.abs(xy[1] - xy[0] - shift).max() <= ULP_PX


@SETTINGS
@given(x=st.floats(30, 226), y=st.floats(30, 226), dx=st.floats(-3, 3), dy=st.floats(-3, 3),
       radius=st.floats(4, 15))
def test_sub_pixel_shift_of_a_uint8_disk_moves_the_centroid_by_the_shift(patterns, hc, x, y, dx,
                                                                       dy, radius):
    ss = 8
    seq = hc.render_text(hc.disk_scene([(x, y), (x + dx, y + dy)], radius, "uint8", ss))
    g1 = hc.inner(seq.frames, "uint8", patterns.grey_weights)[:, 0]
    xy, valid = hc.centroids(seq.frames, "uint8", "grey")
    assert valid.all()
    tol = sum(hc.rendering_bound_px(g, radius, ss) for g in g1)
    assert np.abs(xy[1] - xy[0] - (dx, dy)).max() <= tol


@SETTINGS
@given(seed=st.integers(0, 2**32 - 1), k=st.integers(2, 255), lit=st.floats(0.001, 1.0))
def test_an_integer_brightness_factor_scales_g_exactly_and_keeps_the_centroid(patterns, hc, seed,
                                                                           k, lit):
    rng = np.random.default_rng(seed)
    frame = rng.integers(0, 255 // k + 1, (768, 1024)).astype(np.uint8)
    frame[rng.random((768, 1024)) > lit] = 0
    frame[400, 500] = max(1, 255 // k)
    frames = np.stack([frame, frame * np.uint8(k)])
    g = hc.inner(frames, "uint8", patterns.grey_weights)
    assert np.array_equal(g[1], k * g[0])
    xy, valid = hc.centroids(frames, "uint8", "grey")
    assert valid.all() and np.abs(xy[1] - xy[0]).max() <= ULP_PX


@SETTINGS
@given(x=st.floats(30, 226), y=st.floats(30, 226), radius=st.floats(3, 20),
       brightness=st.floats(0.05, 1.0))
def test_scene_brightness_changes_the_centroid_only_by_rounding(patterns, hc, x, y, radius,
                                                               brightness):
    seqs = [hc.render_text(hc.disk_scene([(x, y)], radius, "uint8", brightness=b))
            for b in (brightness, 1.0)]
    xy = [hc.centroids(s.frames, "uint8", "grey")[0][0] for s in seqs]
    g1 = [hc.inner(s.frames, "uint8", patterns.grey_weights)[0, 0] for s in seqs]
    # same coverage in both, so only term C of the rendering bound (the 1/255 rounding) differs
    r_m = geo.SUPER * radius
    n_partial = 8 * np.ceil(r_m) + 4
    tol = sum(n_partial * (r_m + 1) / (3 * 510 * b) / (g / (255 * b))
              for b, g in zip((brightness, 1.0), g1, strict=True)) + 1e-9
    assert np.abs(xy[0] - xy[1]).max() <= tol


def test_scene_brightness_leaves_a_mirror_aligned_object_unchanged(hc):
    # a rectangle on whole super-pixels (edges at half-integer x, y) covers whole mirrors only:
    # every value is round(255 b)
    shape = 'shape = "rectangle"\nwidth_px = 7.0\nheight_px = 4.0'
    ref = None
    for b in (1.0, 0.5, 0.01, 0.002):
        seq = hc.render_text(hc.disk_scene([(60.0, 201.5)], 0, "uint8", brightness=b,
                                           shape=shape))
        assert set(np.unique(seq.frames).tolist()) == {0, round(255 * b)}
        xy, valid = hc.centroids(seq.frames, "uint8", "grey")
        assert valid.all()
        ref = xy[0] if ref is None else ref
        assert np.abs(xy[0] - ref).max() <= ULP_PX
    np.testing.assert_allclose(ref, (60.0, 201.5), rtol=0, atol=1e-12)


@settings(max_examples=10, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
@given(seed=st.integers(0, 2**32 - 1), packing=st.sampled_from(["alp_binary_topdown", "uint8"]),
       kind=st.sampled_from(["moment-grey", "moment-binary", "random-binary", "random-int"]),
       density=st.floats(0.0, 1.0))
def test_opencl_equals_numpy_on_random_full_frames(patterns, seed, packing, kind, density):
    rng = np.random.default_rng(seed)
    n = 2
    if packing == "uint8":
        frames = rng.integers(0, 256, (n, 768, 1024), dtype=np.uint8)
        frames[rng.random(frames.shape) > density] = 0
    else:
        frames = geo.pack_binary(rng.random((n, 768, 1024)) < density)
    weights = {"moment-grey": patterns.grey_weights, "moment-binary": patterns.binary,
               "random-binary": rng.integers(0, 2, (4, 768, 1024), dtype=np.uint8),
               "random-int": rng.integers(-2**31 + 1, 2**31, (2, 768, 1024)).astype(np.int32),
               }[kind]
    g_cl = InnerProducts(weights)(frames, packing)
    g_np = InnerProducts(weights, backend="numpy")(frames, packing)
    assert g_cl.dtype == g_np.dtype == np.int64
    assert np.array_equal(g_cl, g_np)
