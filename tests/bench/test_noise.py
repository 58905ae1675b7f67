"""Shot and gain noise through the whole emulated bench, tested with a stated false-alarm rate
and a stated power (the centroid checks elsewhere accept rms/predicted in 0.75–1.3, which a
detector with 25 % too much variance passes).

The scene is a static binary disk, so every pass has the same mean photoelectrons λ_p in slot
p. Seeded Generators make every test deterministic; the thresholds are what a test of level
ALPHA (two-sided) would use, and each test asserts its own power against a variance 1.25× the
right one before it looks at the data:

- Poisson dispersion test: with n passes and counts x_pi, D = Σ_p Σ_i (x_pi − x̄_p)²/x̄_p is
  χ² with 3(n − 1) degrees of freedom for Poisson counts (variance = mean); a variance c·λ
  makes D ≈ c·χ². Used for the shot noise of the light and of a background alone.
- Sample-variance test of the centroid: the centroid x = a2·I2/(a1·I1) of independent slots
  has, to first order, Var(x)/x² = F·(1/λ1 + 1/λ2) (F the PMT's excess noise factor;
  O(1/λ) corrections, < 1e-3 here); (n − 1)·s²/σ² is χ²_{n−1} for normal errors.

What it expects: shot noise by a Poisson dispersion (χ²) test, background counts likewise,
centroid variance F·x²(1/λ1 + 1/λ2) by a sample-variance test: level 1e-6 each, power ≥ 1 −
1e-6 against 1.25× the variance, asserted in the test; the paper bench's spread from its own
photon budget at any flux
"""

from __future__ import annotations

import numpy as np
import pytest
from dmdbench.bench.config import load_config
from dmdbench.bench.emulator import EmulatedBench
from dmdbench.contracts import geometry as geo
from dmdbench.contracts.patterns import moment_patterns
from dmdbench.contracts.timeline import Clock
from dmdbench.controller.dsp import triple_centroids
from dmdbench.sequences import Sequence, measure
from scipy import stats

pytestmark = pytest.mark.oracle

ALPHA = 1e-6  # false-alarm rate of every test below (two-sided)
WRONG_VARIANCE = 1.25  # the alternative each test must detect
MIN_POWER = 1 - 1e-6
PASSES = 6000
SLOT_NS = 45_000


def _static_disk(passes: int, centre=(120.3, 140.6), radius_px=12.0, lit=True) -> Sequence:
    rows, cols = np.indices((geo.DMD_ROWS, geo.DMD_COLS))
    x, y = geo.mirror_to_moment(rows, cols)
    frame = ((x - centre[0]) ** 2 + (y - centre[1]) ** 2 <= radius_px**2) & lit
    packed = geo.pack_binary(frame.astype(np.uint8))[None]
    frames = np.broadcast_to(packed, (3 * passes,) + packed.shape[1:])
    if lit:
        bbox = measure.lit_bbox(packed, "alp_binary_topdown")
        truth = measure.truth_centroids(packed, "alp_binary_topdown", bbox)
    else:
        bbox, truth = np.zeros((1, 4), np.int64), np.full((1, 2), np.nan)
    return Sequence(frames, "alp_binary_topdown", SLOT_NS, np.repeat(truth, 3 * passes, 0),
                    np.repeat(bbox, 3 * passes, 0), None, "static disk")


def _acquire(seq, config, seed):
    weights, scale = moment_patterns().weights("dithered")
    acq = EmulatedBench(seq, weights, backend="numpy", config=config).acquire(
        Clock(SLOT_NS), np.random.default_rng(seed))
    return acq.intensities.reshape(-1, 3), scale


def _light_sums(seq) -> np.ndarray:
    """Lit-mirror-ns of each pattern's slot, noiseless (the ideal bench)."""
    sums, _ = _acquire(seq, "ideal", 0)
    assert (sums == sums[0]).all()
    return sums[0]


def _chi2_bounds(dof: int) -> tuple[float, float]:
    return stats.chi2.ppf(ALPHA / 2, dof), stats.chi2.isf(ALPHA / 2, dof)


def _power(dof: int, hi: float, c: float = WRONG_VARIANCE) -> float:
    """P(the test rejects | variance c times the right one): D/c is then χ²_dof."""
    return float(stats.chi2.sf(hi / c, dof))


def _config(flux_pe_per_us, ambient_pe_per_us=0.0, excess=1.0):
    return load_config("ideal").with_changes(
        light={"flux_pe_per_mirror_us": flux_pe_per_us,
               "ambient_background_pe_per_us": ambient_pe_per_us},
        pmt={"excess_noise_factor": excess})


@pytest.fixture(scope="module")
def disk():
    return _static_disk(PASSES)


def test_the_tests_have_the_stated_power():
    dof = 3 * (PASSES - 1)
    _, hi = _chi2_bounds(dof)
    assert _power(dof, hi) >= MIN_POWER
    _, hi = _chi2_bounds(PASSES - 1)
    assert _power(PASSES - 1, hi) >= MIN_POWER


def test_shot_noise_of_the_light_passes_a_poisson_dispersion_test(disk):
    sums = _light_sums(disk)
    budget = 2000.0  # mean photoelectrons of the S1 slot
    counts, _ = _acquire(disk, _config(budget / sums[0] * 1000.0), seed=7)
    assert counts.shape == (PASSES, 3) and (counts == np.rint(counts)).all()
    lam = sums / sums[0] * budget
    mean = counts.mean(axis=0)
    z = stats.norm.isf(ALPHA / 2)
    assert np.all(np.abs(mean - lam) <= z * np.sqrt(lam / PASSES)), (mean, lam)
    d = float((((counts - mean) ** 2) / mean).sum())
    dof = 3 * (PASSES - 1)
    lo, hi = _chi2_bounds(dof)
    print(f"\nshot noise: D / dof = {d / dof:.4f} (accepted {lo / dof:.4f} .. {hi / dof:.4f})")
    assert lo <= d <= hi


def test_background_counts_alone_pass_a_poisson_dispersion_test():
    dark = _static_disk(PASSES, lit=False)
    rate = 300.0 / 45.0  # pe per µs: 300 pe per slot, no light from the scene at all
    counts, _ = _acquire(dark, _config(0.005, ambient_pe_per_us=rate), seed=8)
    lam = rate * SLOT_NS / 1000.0
    mean = counts.mean(axis=0)
    z = stats.norm.isf(ALPHA / 2)
    assert np.all(np.abs(mean - lam) <= z * np.sqrt(lam / PASSES)), mean
    d = float((((counts - mean) ** 2) / mean).sum())
    lo, hi = _chi2_bounds(3 * (PASSES - 1))
    assert lo <= d <= hi, d / (3 * (PASSES - 1))


@pytest.mark.parametrize("excess", [1.0, 1.2])
def test_centroid_variance_is_that_of_shot_and_gain_noise(disk, excess):
    sums = _light_sums(disk)
    budget = 20_000.0
    weights, scale = moment_patterns().weights("dithered")
    xy0 = triple_centroids(sums[None], scale).xy[0]
    counts, _ = _acquire(disk, _config(budget / sums[0] * 1000.0, excess=excess), seed=9)
    cents = triple_centroids(counts, scale)
    assert cents.valid.all()
    lam = sums / sums[0] * budget
    sigma2 = xy0**2 * excess * (1 / lam[0] + 1 / lam[1:])
    s2 = cents.xy.var(axis=0, ddof=1)
    lo, hi = _chi2_bounds(PASSES - 1)
    ratio = s2 / sigma2
    print(f"\nF = {excess}: s²/σ² = {ratio} (accepted {lo / (PASSES - 1):.4f} .. "
          f"{hi / (PASSES - 1):.4f})")
    assert np.all((lo <= (PASSES - 1) * ratio) & ((PASSES - 1) * ratio <= hi)), ratio


def _static_preset(frames: int) -> Sequence:
    from dmdbench.sequences import load_sequence

    s = load_sequence("static-disk")
    shape = (frames,) + s.frames.shape[1:]
    return Sequence(np.broadcast_to(s.frames[0], shape), s.packing, s.frame_period_ns,
                    np.broadcast_to(s.truth_centroid_grid[0], (frames, 2)),
                    np.broadcast_to(s.bbox[0], (frames, 4)), s.scene, "static-long")


@pytest.mark.parametrize("flux_factor", [0.5, 1.0, 8.0])
def test_paper_spread_is_the_noise_of_its_own_photon_budget(flux_factor):
    # The paper bench at any flux (not only the tuned one), its detector bandwidth and
    # digitizer off (they filter and quantise the counts): every slot count is Poisson photons
    # (light, leakage, background) times the PMT's gamma gain, Var I_p = F·E[I_p], so the
    # centroid's variance is F·x²·(1/E I1 + 1/E I2) (module docstring), from the run's own
    # mean counts; tested at level ALPHA with power MIN_POWER against 1.25× that variance.
    paper = load_config("paper")
    cfg = paper.with_changes(
        light={"flux_pe_per_mirror_us": paper.light.flux_pe_per_mirror_us * flux_factor},
        pmt={"bandwidth_hz": None}, digitizer={"bits": None})
    seq = _static_preset(3 * PASSES * 185 // 45 + 10)
    weights, scale = moment_patterns().weights("dithered")
    acq = EmulatedBench(seq, weights, backend="numpy", config=cfg).acquire(
        Clock(185_000), np.random.default_rng(31))
    counts = acq.intensities.reshape(-1, 3)[:PASSES]
    assert len(counts) == PASSES
    cents = triple_centroids(counts, scale)
    assert cents.valid.all()
    mean = counts.mean(axis=0)
    xy = scale[1:] * mean[1:] / (scale[0] * mean[0])
    f = paper.pmt.excess_noise_factor
    sigma2 = f * xy**2 * (1 / mean[0] + 1 / mean[1:])
    ratio = cents.xy.var(axis=0, ddof=1) / sigma2
    lo, hi = _chi2_bounds(PASSES - 1)
    print(f"\npaper x {flux_factor}: mean counts {mean.round(0)}, std {np.sqrt(sigma2)} px, "
          f"s²/σ² = {ratio}")
    assert np.all((lo <= (PASSES - 1) * ratio) & ((PASSES - 1) * ratio <= hi)), ratio
