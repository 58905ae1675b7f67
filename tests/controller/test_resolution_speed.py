"""The dithering's resolution measured fast (controller.plausibility.PlacedErrors and the
coarse screen of dither_resolution): the by-width column lattices give placed_error_px's
values to the bit, on both of their paths; the coarse screen keeps only shapes that are
resolved on the full lattice too, over a generated family of shapes.

What it expects: the resolution's by-width column lattices = the one-placement-at-a-time
gather, to the bit; the batched coarse estimate = px crop by crop; every generated shape
(disks, rectangles, lines of four directions and five thicknesses, blobs) the coarse screen
keeps is resolved on the full lattice.
"""

from __future__ import annotations

import numpy as np
import pytest
from dmdbench.contracts.geometry import GRID_N
from dmdbench.contracts.patterns.strategies import centroid_dither_errors
from dmdbench.controller import plausibility
from dmdbench.controller.plausibility import (
    PLACEMENTS,
    RESOLUTION_PX,
    SCREEN_PLACEMENTS,
    SCREEN_PX,
    PlacedErrors,
    error_prefix,
)


@pytest.fixture(scope="module")
def prefix():
    return error_prefix(centroid_dither_errors("dithered"))


def disk(radius: float, dr: float, dc: float) -> np.ndarray:
    r = int(np.ceil(radius)) + 1
    rr, cc = np.mgrid[-r:r + 1, -r:r + 1]
    return ((rr - dr) ** 2 + (cc - dc) ** 2 <= radius * radius).astype(float)


def line(length: int, thickness: int, direction: str) -> np.ndarray:
    if direction == "horizontal":
        return np.ones((thickness, length))
    if direction == "vertical":
        return np.ones((length, thickness))
    out = np.zeros((length + thickness, length + thickness))
    k = np.arange(length)
    for t in range(thickness):
        cols = k + t if direction == "diagonal" else length + thickness - 1 - k - t
        out[k, cols] = 1
    return out


def family(rng) -> list[tuple[str, np.ndarray]]:
    """Disks at sub-mirror offsets, rectangles, lines of every direction and thickness 1-5,
    grey blobs and random binary blobs."""
    out = [(f"disk {r}", disk(r, *rng.random(2))) for r in (1, 2, 3, 5, 8, 12, 15, 20, 30, 45)
           for _ in range(2)]
    out += [(f"rect {h}x{w}", np.ones((h, w))) for h in (1, 2, 5, 17, 51) for w in (1, 3, 40, 141)]
    out += [(f"line {n} {t} {d}", line(n, t, d)) for n in (20, 150, 400)
            for t in (1, 2, 3, 5) for d in ("horizontal", "vertical", "diagonal", "anti")]
    for _ in range(4):
        blob = rng.random((30, 40))
        out.append(("grey", np.where(blob > 0.4, np.floor(blob * 255), 0)))
        out.append(("binary", (rng.random((25, 35)) < 0.7).astype(float)))
    return out


def test_the_column_lattice_gives_the_gathered_values_to_the_bit(prefix, monkeypatch):
    rng = np.random.default_rng(11)
    shapes = family(rng) + [("wide", np.ones((4, 200))), ("one", np.ones((1, 1)))]
    fast = PlacedErrors(prefix)
    monkeypatch.setattr(plausibility, "LATTICE_BYTES", 0)  # every width gathered
    gathered = PlacedErrors(prefix)
    for name, crop in shapes:
        for placements in (PLACEMENTS, SCREEN_PLACEMENTS):
            monkeypatch.setattr(plausibility, "LATTICE_BYTES", 64 << 20)
            a = fast.px(crop, placements)
            monkeypatch.setattr(plausibility, "LATTICE_BYTES", 0)
            b = gathered.px(crop, placements)
            assert np.array_equal(a, b), (name, placements, a, b)


def test_the_kept_lattices_stay_within_their_bound(prefix):
    placed = PlacedErrors(prefix)
    for w in range(20, 160, 7):
        placed.px(np.ones((3, w)))
        assert sum(a.nbytes for a in placed._columns.values()) <= plausibility.LATTICE_BYTES


def test_the_screen_keeps_only_shapes_resolved_on_the_full_lattice(prefix):
    """Every shape whose coarse estimate passes SCREEN_PX is within RESOLUTION_PX on the full
    lattice, and the family has both outcomes (the screen is not vacuous either way)."""
    rng = np.random.default_rng(3)
    placed = PlacedErrors(prefix)
    screened = kept = 0
    for name, crop in family(rng):
        coarse, full = placed.px(crop, SCREEN_PLACEMENTS), placed.px(crop)
        if np.all(coarse <= SCREEN_PX):
            screened += 1
            assert np.all(full <= RESOLUTION_PX), (name, coarse, full)
        elif np.all(full <= RESOLUTION_PX):
            kept += 1
    assert screened >= 5 and kept >= 1, (screened, kept)


def test_a_screened_frame_carries_its_coarse_estimate(prefix):
    frames = np.zeros((2, 768, 1024), np.uint8)
    frames[0, 300:360, 400:460] = disk(29.5, 0.2, 0.4)[:60, :60] * 255  # a large disk
    frames[1, 300:301, 400:401] = 255  # one mirror
    from dmdbench.sequences import measure

    bbox = measure.lit_bbox(frames, "uint8")
    got = plausibility.dither_resolution(frames, "uint8", bbox, centroid_dither_errors("dithered"))
    placed = PlacedErrors(prefix)
    r0, r1, c0, c1 = bbox[0]
    crop0 = frames[0, r0:r1, c0:c1].astype(float)
    want0 = placed.px(crop0, SCREEN_PLACEMENTS)
    assert np.all(want0 <= SCREEN_PX)
    np.testing.assert_allclose(got[0], want0, rtol=1e-12)  # the same estimate, not its bits
    assert np.array_equal(got[1], placed.px(np.ones((1, 1)))) and np.all(got[1] > 50)


def test_the_batched_coarse_estimate_is_rms_on_each_crop(prefix):
    """PlacedErrors.coarse_rms (one product for crops of one shape) against rms crop by
    crop."""
    rng = np.random.default_rng(4)
    placed = PlacedErrors(prefix)
    for h, w in [(1, 1), (3, 40), (31, 30), (60, 61)]:
        crops = (rng.random((9, h, w)) < 0.6) * rng.integers(1, 256, (9, h, w))
        crops[:, 0, 0] = 7  # lit, as every lit box is
        crops[0] = 1  # a full box: one run a row
        got = placed.coarse_rms(crops.astype(float))
        want = np.array([placed.rms(c.astype(float), SCREEN_PLACEMENTS) for c in crops])
        np.testing.assert_allclose(got, want, rtol=1e-10)


def test_many_frames_of_one_shape_take_the_batched_path(prefix, monkeypatch):
    """A sequence of many same-shape frames (a large disk moving by whole mirrors and at
    sub-mirror phases) gives the crop-by-crop values whichever path measures them."""
    frames = np.zeros((40, 768, 1024), np.uint8)
    rng = np.random.default_rng(9)
    for k, f in enumerate(frames):
        crop = disk(29.5, *rng.random(2))
        f[250 + k:250 + k + crop.shape[0], 350 + 2 * k:350 + 2 * k + crop.shape[1]] = crop * 255
    from dmdbench.sequences import measure

    bbox = measure.lit_bbox(frames, "uint8")
    errors = centroid_dither_errors("dithered")
    batched = plausibility.dither_resolution(frames, "uint8", bbox, errors)
    monkeypatch.setattr(plausibility, "BATCH_CROPS", 1)  # one crop a batch: crop by crop
    single = plausibility.dither_resolution(frames, "uint8", bbox, errors)
    np.testing.assert_allclose(batched, single, rtol=1e-10)
    assert np.all(batched > 0) and np.all(batched <= SCREEN_PX)


@pytest.mark.parametrize("grey", [False, True])
def test_the_integer_edge_sums_are_the_float_ones_to_the_bit(grey):
    """uint8 crops take edge_sums' int16 path (16·g, Floyd–Steinberg's sixteenths): the same
    sums as the float64 path, on shapes from one mirror to wide bands, binary and grey."""
    rng = np.random.default_rng(7)
    for shape in [(3, 1, 1), (4, 7, 3), (5, 61, 61), (2, 30, 200), (1, 2, 768)]:
        top = 256 if grey else 2
        f = rng.integers(0, top, shape).astype(np.uint8)
        f[0] = top - 1  # a crop all at the top level: the largest |g| at its edge
        assert np.array_equal(plausibility.edge_sums(f),
                              plausibility.edge_sums(f.astype(np.float64)))


def test_a_kernel_of_larger_sixteenths_is_summed_in_float_not_in_int16():
    """The int16 path holds 16·g while the kernel's sixteenths add up to 16 at most; a
    kernel whose weights add up to more (16: 16·g up to 255·512) is summed in float64,
    not wrapped around in int16: a crop of top levels gives its exact edge sum."""
    f = np.full((2, 3, 4), 255, np.uint8)
    f[1, 1, 2] = 0
    for kernel in [((0, 1, 16.0),), ((0, 1, 8.0), (1, 0, 8.0)), ((1, -1, -16.0),)]:
        got = plausibility.edge_sums(f, kernel)
        assert np.array_equal(got, plausibility.edge_sums(f.astype(np.float64), kernel))
        for crop, value in zip(f, got, strict=True):  # Σ_i |Σ_j c_ij·(f_j − f_i)|, i by i
            light = np.pad(crop.astype(float), 2)
            g = [sum(w * (light[r + dr, c + dc] - light[r, c]) for dr, dc, w in kernel)
                 for r in range(1, light.shape[0] - 1) for c in range(1, light.shape[1] - 1)]
            assert value == sum(abs(v) for v in g) > 0


def test_rows_as_csr_is_scipys_csr_of_the_dense_rows():
    """The coarse screen's sparse steps (_rows_as_csr): the entries, columns and row
    pointers of scipy's csr_matrix of the same rows, with empty rows first, inside and last,
    a single row, and none lit."""
    from scipy import sparse

    rng = np.random.default_rng(3)
    cases = [rng.integers(-2, 3, (6, 11)) * (rng.random((6, 11)) < 0.2),
             np.zeros((4, 5), np.int16), np.eye(1, 7, 6, dtype=np.int16)]
    dense = np.zeros((5, 9), np.int16)
    dense[[1, 3], [0, 8]] = [4, -7]  # rows 0, 2 and 4 empty
    cases.append(dense)
    for case in cases:
        case = case.astype(np.int16)
        got, want = plausibility._rows_as_csr(case), sparse.csr_matrix(case)
        assert got.shape == want.shape and got.dtype == want.dtype
        assert np.array_equal(got.indptr, want.indptr)
        assert np.array_equal(got.indices, want.indices)
        assert np.array_equal(got.data, want.data)
        assert np.array_equal(got.toarray(), case)


def _rms_cases(rng) -> list[np.ndarray]:
    """Crops of many shapes at once: the family's, one mirror, full-width and nearly
    full-field boxes (lattices of fewer than 8 placements), binary uint8 and grey levels."""
    crops = [crop for _, crop in family(rng)]
    crops += [np.ones((1, 1)), np.ones((3, 768)), np.ones((766, 2)), np.ones((768, 768))]
    crops += [(rng.random((h, w)) < 0.5).astype(np.uint8) for h, w in [(5, 7), (40, 3), (2, 90)]]
    crops += [rng.integers(0, 256, (9, 13)).astype(np.uint8)]
    for crop in crops:
        crop.flat[0] = max(crop.flat[0], 1)  # lit, as every lit box is
    return crops


@pytest.mark.parametrize("placements", [SCREEN_PLACEMENTS, 3, PLACEMENTS])
def test_many_crops_of_any_shapes_give_rms_crop_by_crop(prefix, placements):
    """PlacedErrors.rms_many (the runs of all the crops at once) = rms crop by crop."""
    crops = _rms_cases(np.random.default_rng(21))
    placed = PlacedErrors(prefix)
    got = placed.rms_many(crops, placements)
    want = np.array([placed.rms(c.astype(float), placements) for c in crops])
    np.testing.assert_allclose(got, want, rtol=1e-10, atol=1e-12)


def test_rms_many_in_small_pieces_is_rms_many_in_one(prefix, monkeypatch):
    """The bounds on mirrors and look-ups held at once cut between crops and inside a crop's
    runs; the values are the same."""
    crops = _rms_cases(np.random.default_rng(22))
    whole = PlacedErrors(prefix).rms_many(crops)
    monkeypatch.setattr(plausibility, "RUN_MIRRORS", 500)  # a crop or a few at a time
    monkeypatch.setattr(plausibility, "RUN_LOOKUPS", 7 * SCREEN_PLACEMENTS**2)  # 7 runs
    np.testing.assert_allclose(PlacedErrors(prefix).rms_many(crops), whole, rtol=1e-10)


@pytest.mark.parametrize("arrays", [1, 3, 4])
def test_rms_many_reads_every_error_array(arrays):
    """An odd or even count of error arrays (a fringe encoding's readings): each one's rms."""
    rng = np.random.default_rng(23)
    prefix = error_prefix(rng.normal(size=(arrays, 60, 70)))
    crops = [rng.integers(0, 3, (h, w)).astype(np.uint8) for h, w in [(4, 5), (30, 2), (1, 70)]]
    placed = PlacedErrors(prefix)
    want = np.array([placed.rms(c.astype(float), SCREEN_PLACEMENTS) for c in crops])
    assert want.shape == (3, arrays) and np.all(want > 0)
    np.testing.assert_allclose(placed.rms_many(crops), want, rtol=1e-10)


def test_crops_of_few_to_a_shape_are_measured_together(prefix):
    """dither_resolution's pooled path (shapes with too few crops for the lattice's product)
    gives each crop's own three steps: hard bound, coarse estimate, full lattice."""
    rng = np.random.default_rng(24)
    crops = [crop.astype(np.uint8) for _, crop in family(rng)]
    crops += [disk(r, *rng.random(2)).astype(np.uint8) for r in (60, 250)]  # 250: within the bound
    placed = PlacedErrors(prefix)
    got = plausibility._crop_resolutions(crops, placed)
    for crop, value in zip(crops, got, strict=True):
        f = crop.astype(float)
        if GRID_N * 0.5 * plausibility.edge_sum(f) / f.sum() <= RESOLUTION_PX:
            assert np.all(value == 0)
            continue
        coarse = placed.px(f, SCREEN_PLACEMENTS)
        want = coarse if np.all(coarse <= SCREEN_PX) else placed.px(f)
        np.testing.assert_allclose(value, want, rtol=1e-10)
    assert np.any(got == 0) and np.any(got > SCREEN_PX) and np.any((got > 0) & (got <= SCREEN_PX))


def test_a_shape_s_batches_hold_their_bytes_bound(prefix, monkeypatch):
    """Many crops of one shape go to the lattice's product in batches whose coefficients stay
    within BATCH_BYTES (the values those of one batch)."""
    rng = np.random.default_rng(25)
    crops = [disk(20, *rng.random(2))[:41, :41].astype(np.uint8) for _ in range(300)]
    whole = plausibility._crop_resolutions(crops, PlacedErrors(prefix))
    seen = []
    coarse_rms = PlacedErrors.coarse_rms
    monkeypatch.setattr(PlacedErrors, "coarse_rms",
                        lambda self, f, *a: seen.append(f.shape) or coarse_rms(self, f, *a))
    monkeypatch.setattr(plausibility, "BATCH_BYTES", 50 * 41 * 42 * 8)  # 50 crops a batch
    np.testing.assert_allclose(plausibility._crop_resolutions(crops, PlacedErrors(prefix)),
                               whole, rtol=1e-12)
    assert len(seen) == 6 and all(m <= 50 for m, _, _ in seen)


@pytest.mark.parametrize("share", [0.0, 1.0])
def test_the_batched_estimate_is_the_same_sparse_or_dense(prefix, monkeypatch, share):
    """coarse_rms through a sparse product of the level steps (SPARSE_SHARE 1: always) and
    a dense one (0: never) against rms crop by crop, on binary shapes (a few steps a row)
    and grey noise (a step at nearly every mirror), uint8 as distinct_lit_crops gives them
    and float."""
    monkeypatch.setattr(plausibility, "SPARSE_SHARE", share)
    rng = np.random.default_rng(26)
    placed = PlacedErrors(prefix)
    shapes = [np.stack([disk(9, *rng.random(2)) for _ in range(12)]).astype(np.uint8),
              rng.integers(0, 256, (10, 7, 33)).astype(np.uint8),
              np.ones((9, 1, 1), np.uint8)]
    for crops in shapes:
        want = np.array([placed.rms(c.astype(float), SCREEN_PLACEMENTS) for c in crops])
        for given in (crops, crops.astype(float)):
            np.testing.assert_allclose(placed.coarse_rms(given), want, rtol=1e-10)


def test_crops_measured_on_threads_are_those_of_one_thread(prefix, monkeypatch):
    """_crop_resolutions on THREADS threads (batches of one shape, then the pooled crops in
    parts) gives the values of one thread to the bit; every crop is measured once (its
    value is there, the pooled parts cover each crop once, in order)."""
    rng = np.random.default_rng(27)
    crops = [crop.astype(np.uint8) for _, crop in family(rng)]
    crops += [disk(11, *rng.random(2))[:23, :23].astype(np.uint8) for _ in range(40)]
    rng.shuffle(crops)
    monkeypatch.setattr(plausibility, "THREADS", 1)
    one = plausibility._crop_resolutions(crops, PlacedErrors(prefix))
    for threads in (2, 3, 8):
        monkeypatch.setattr(plausibility, "THREADS", threads)
        np.testing.assert_array_equal(plausibility._crop_resolutions(crops, PlacedErrors(prefix)),
                                      one)
    assert np.count_nonzero(np.any(one > 0, axis=1)) > 40


@pytest.mark.parametrize("count", [1, 2, 3, 7])
def test_pooled_crops_split_into_runs_of_about_equal_mirrors(count):
    """_Measured.parts: runs of the pooled crops, in order, each crop in one run, their
    mirrors within one crop's of an equal share, no run empty."""
    rng = np.random.default_rng(28)
    sizes = rng.integers(1, 40, (25, 2))
    crops = [np.ones(tuple(s), np.uint8) for s in sizes]
    pooled = plausibility._Measured(None)
    pooled.ids = np.arange(3, 3 + 20)
    pooled.scale = pooled.ids[:, None] * 10
    parts = pooled.parts(crops, count)
    assert 1 <= len(parts) <= count and all(len(p.ids) for p in parts)
    np.testing.assert_array_equal(np.concatenate([p.ids for p in parts]), pooled.ids)
    np.testing.assert_array_equal(np.concatenate([p.scale for p in parts]), pooled.scale)
    mirrors = [sum(crops[i].size for i in p.ids) for p in parts]
    share, largest = sum(mirrors) / count, max(crops[i].size for i in pooled.ids)
    assert all(m <= share + largest for m in mirrors)
    assert count == 1 or len(parts) > 1
    assert plausibility._Measured(None).parts(crops, count) == []
