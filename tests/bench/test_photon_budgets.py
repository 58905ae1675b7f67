"""Extreme photon budgets (10^-2 … 10^12 photoelectrons per S1 slot) and strong background: the
centroid estimator stays finite, its error is what shot and gain noise predict, seeded runs
repeat bit for bit; a flux that overflows float64 is refused before anything is written.

The scene is a static r = 10 px disk at (100.25, 150.75), dithered patterns, 45 µs slots on
45 µs frames, 300 triples. With λ_p the mean photoelectrons of slot p and F the PMT's excess
noise factor (Poisson counts, then gamma gain: Var I_p = F·λ_p), the delta method gives per
axis, for x = a2·I2 / (a1·I1) (and y with I3):

    σ_x / x = sqrt(F · (1/λ1 + 1/λ2))                               (no background)
    σ_x / x = sqrt(F · ((λ1 + B)/λ1² + (λ2 + B)/λ2²))               (background B per slot,
                                                                     subtracted as known)

The dithering error (noiseless dithered centroid − true centroid) does not depend on the
budget; at 10^12 pe the shot-noise error is far below it, at 10^-2 almost no triple has a
photon in its S1 slot, so almost every triple is invalid.
"""

from __future__ import annotations

import functools

import numpy as np
import pytest
from dmdbench.bench.config import load_config
from dmdbench.bench.emulator import EmulatedBench
from dmdbench.bench.pmt import IdealPMT
from dmdbench.contracts.patterns import moment_patterns
from dmdbench.contracts.timeline import Clock
from dmdbench.controller.dsp import triple_centroids
from dmdbench.controller.run_file import read_run
from dmdbench.sequences import Sequence

import tests.oracle as oracle_module
from tests.oracle import direct_run

pytestmark = pytest.mark.hard

BUDGETS = (1e-2, 1.0, 1e2, 1e4, 1e6, 1e8, 1e10, 1e12)
EXCESS_NOISE = 1.2
FRAMES = 900  # 300 triples
POSITION = (100.25, 150.75)


@pytest.fixture(scope="module")
def disk(hc):
    """The static disk, 900 frames sharing one frame's memory."""
    one = hc.render_text(hc.disk_scene([POSITION], 10.0, "binary"))
    frames = np.broadcast_to(one.frames[:1], (FRAMES,) + one.frames.shape[1:])
    return Sequence(frames, one.packing, 45_000, np.repeat(one.truth_centroid_grid[:1], FRAMES, 0),
                    np.repeat(one.bbox[:1], FRAMES, 0), None, "static disk r = 10 px")


@pytest.fixture(scope="module")
def noiseless(disk):
    """(S, xy0): the light sums of one triple (lit-mirror-ns) and its noiseless centroid."""
    weights, scale = moment_patterns().weights("dithered")
    acq = EmulatedBench(disk, weights, backend="numpy", config="ideal").acquire(Clock(45_000))
    sums = acq.intensities.reshape(-1, 3)
    assert (sums == sums[0]).all()  # static: every triple alike
    return sums[0], triple_centroids(sums[:1], scale).xy[0]


def photon_config(sums, budget: float, background_per_slot: float = 0.0):
    """ideal + photons (λ1 = ``budget``), shot and gain noise, optional ambient background."""
    flux_per_us = budget / sums[0] * 1000.0  # S1 is in lit-mirror-ns
    return load_config("ideal").with_changes(
        light={"flux_pe_per_mirror_us": flux_per_us,
               "ambient_background_pe_per_us": background_per_slot / 45.0},
        pmt={"excess_noise_factor": EXCESS_NOISE})


def acquire(disk, config, seed):
    weights, scale = moment_patterns().weights("dithered")
    acq = EmulatedBench(disk, weights, backend="numpy", config=config).acquire(
        Clock(45_000), np.random.default_rng(seed))
    return acq, scale


def predicted_sigma(xy0, lam, background=0.0) -> np.ndarray:
    """(σ_x, σ_y) of the delta method (module docstring); lam = (λ1, λ2, λ3)."""
    lam = np.asarray(lam, dtype=np.float64)
    rel = EXCESS_NOISE * ((lam[0] + background) / lam[0] ** 2
                          + (lam[1:] + background) / lam[1:] ** 2)
    return np.abs(xy0) * np.sqrt(rel)


def assert_finite(acq, cents):
    assert np.isfinite(acq.intensities).all() and (acq.intensities >= 0).all()
    assert np.isfinite(cents.xy).all() and np.isfinite(cents.m00).all()


@pytest.fixture(scope="module")
def sweep(disk, noiseless):
    """{budget: (valid fraction, rms error (x, y) of the valid triples, predicted σ)}."""
    sums, xy0 = noiseless
    rows = {}
    for budget in BUDGETS:
        acq, scale = acquire(disk, photon_config(sums, budget), seed=1)
        cents = triple_centroids(acq.intensities.reshape(-1, 3), scale)
        assert_finite(acq, cents)
        err = cents.xy[cents.valid] - xy0
        rms = np.sqrt((err ** 2).mean(axis=0)) if cents.valid.any() else np.full(2, np.nan)
        rows[budget] = (cents.valid.mean(), rms, predicted_sigma(xy0, sums / sums[0] * budget))
    return rows


def test_the_error_follows_shot_and_gain_noise_over_fourteen_decades(sweep, disk, noiseless):
    _, xy0 = noiseless
    dither = xy0 - disk.truth_centroid_grid[0]
    print(f"\ndithering error (noiseless dithered − true centroid): x {dither[0]:+.4f} px, "
          f"y {dither[1]:+.4f} px")
    print(f"{'pe per S1 slot':>15} {'valid':>6} {'rms x px':>10} {'rms y px':>10} "
          f"{'pred x':>10} {'pred y':>10}")
    for budget, (valid, rms, pred) in sweep.items():
        print(f"{budget:>15.0e} {valid:>6.3f} {rms[0]:>10.3g} {rms[1]:>10.3g} "
              f"{pred[0]:>10.3g} {pred[1]:>10.3g}")
        if budget >= 1e2:  # where the delta method holds; 300 triples: rms to about ±5 %
            assert valid == 1.0
            assert np.all((0.75 < rms / pred) & (rms / pred < 1.3)), (budget, rms / pred)
    # 10^12 pe: the shot-noise error is a thousandth of the dithering error
    assert np.hypot(*sweep[1e12][1]) < 0.01 * np.hypot(*dither)
    assert np.hypot(*dither) > 0.1  # the dithered S3 costs ~0.3 px in y at this position


def test_at_a_hundredth_of_a_photon_almost_every_triple_is_invalid(sweep, disk, noiseless):
    # P(S1 slot counts >= 1 photoelectron) = 1 − e^(−0.01) ≈ 1 %; the gain cannot make one
    valid, _, _ = sweep[1e-2]
    assert valid < 0.04
    assert 0.5 < sweep[1.0][0] < 0.75  # 1 − e^(−1) = 63 %


def test_seeded_runs_repeat_bit_for_bit(disk, noiseless):
    sums, _ = noiseless
    for budget in (1e-2, 1e6, 1e12):
        config = photon_config(sums, budget, background_per_slot=1e3)
        a, _ = acquire(disk, config, seed=7)
        b, _ = acquire(disk, config, seed=7)
        c, _ = acquire(disk, config, seed=8)
        assert a.intensities.tobytes() == b.intensities.tobytes()
        assert a.intensities.tobytes() != c.intensities.tobytes()


def test_a_background_a_hundred_times_the_signal(disk, noiseless):
    sums, xy0 = noiseless
    budget, background = 1e4, 1e6
    acq, scale = acquire(disk, photon_config(sums, budget, background), seed=3)
    lam = sums / sums[0] * budget
    raw = triple_centroids(acq.intensities.reshape(-1, 3), scale)
    fixed = triple_centroids(acq.intensities.reshape(-1, 3), scale,
                             background=np.full(3, background))
    assert_finite(acq, raw)
    assert_finite(acq, fixed)
    # left in, the background pulls the centroid to (a2/a1)·(λ2 + B)/(λ1 + B) ≈ the corner
    pulled = scale[1:] / scale[0] * (lam[1:] + background) / (lam[0] + background)
    np.testing.assert_allclose(raw.xy.mean(axis=0), pulled, atol=0.1)
    # subtracted, the centroid is unbiased with the noise of λ + B
    pred = predicted_sigma(xy0, lam, background)
    rms = np.sqrt(((fixed.xy[fixed.valid] - xy0) ** 2).mean(axis=0))
    print(f"\nbackground {background:.0e} pe per slot on {budget:.0e}: pulled to {pulled}; "
          f"subtracted: rms {rms} px, predicted {pred} px")
    assert fixed.valid.all() and np.all((0.75 < rms / pred) & (rms / pred < 1.3))


def test_the_strongest_background_the_config_allows_gives_finite_centroids(disk, noiseless):
    sums, xy0 = noiseless
    config = photon_config(sums, 1e-2, background_per_slot=0.0).with_changes(
        light={"ambient_background_pe_per_us": 1e12})  # the config's upper limit
    acq, scale = acquire(disk, config, seed=5)
    b = 1e12 * 45  # pe per slot
    cents = triple_centroids(acq.intensities.reshape(-1, 3), scale, background=np.full(3, b))
    assert_finite(acq, cents)
    # with B subtracted, m00 is noise of σ = sqrt(F·B): about half the triples pass m00 > 0
    # with a random centroid; a 5σ threshold (what the controller uses, from its dark run)
    # makes them invalid
    assert 0.3 < cents.valid.mean() < 0.7
    sigma = np.sqrt(EXCESS_NOISE * b)
    guarded = triple_centroids(acq.intensities.reshape(-1, 3), scale, background=np.full(3, b),
                               min_m00=5 * sigma)
    assert not guarded.valid.any() and (guarded.xy == 0).all()


@pytest.mark.parametrize("budget, background", [(1e-2, 0.0), (1e12, 0.0), (1e4, 1e6),
                                                (1e-2, 4.5e13)])
def test_run_files_of_extreme_budgets_are_finite(tmp_path, disk, noiseless, budget, background):
    sums, _ = noiseless
    config = photon_config(sums, budget, background)
    out = tmp_path / "run.h5"
    result = direct_run(disk, 45, out, backend="numpy", config=config, seed=2)
    run = read_run(out)
    assert run.status == "complete" and len(run.valid) == 300
    for name, values in run.streams.items():
        if values.dtype.kind == "f":
            assert np.isfinite(values).all(), name
    np.testing.assert_array_equal(run.valid, result.valid)
    assert np.isfinite(result.errors["rmse_window_px"]["r"]) or not result.valid.any()


# -- a flux beyond float64 -----------------------------------------------------------------------


@pytest.mark.parametrize("flux", [True, "1.0", None])
def test_an_ideal_pmt_flux_must_be_a_number(flux):
    with pytest.raises(ValueError, match="flux_pe_per_mirror_ns must be a finite number >= 0"):
        IdealPMT(flux_pe_per_mirror_ns=flux)


def test_a_flux_that_overflows_is_refused_before_the_run_file(monkeypatch, tmp_path, disk):
    disk = Sequence(disk.frames[:30], disk.packing, 45_000, disk.truth_centroid_grid[:30],
                    disk.bbox[:30], None, "10 triples")
    out = tmp_path / "run.h5"
    flux = 1e305  # finite; times ~1.3e8 lit-mirror-ns it is beyond float64 (1.8e308)
    monkeypatch.setattr(oracle_module, "EmulatedBench",
                        functools.partial(EmulatedBench, pmt=IdealPMT(flux)))
    with pytest.raises(ValueError, match=r"flux_pe_per_mirror_ns = 1e\+305 .* overflows float64"):
        direct_run(disk, 45, out, backend="numpy")
    assert not out.exists()
    fine = functools.partial(EmulatedBench, pmt=IdealPMT(1e290))  # fits, moments a2·I2 too
    monkeypatch.setattr(oracle_module, "EmulatedBench", fine)
    result = direct_run(disk, 45, out, backend="numpy")
    run = read_run(out)
    assert np.isfinite(run.intensities).all() and run.valid.all()
    np.testing.assert_allclose(result.centroid, [POSITION] * 10, atol=0.5)
