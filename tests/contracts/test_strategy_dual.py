"""Strategy dual (Zha et al., Opt. Lett. 47(4) 870, 2022): a second detector on DMD 2's
off-state path ([pmt_off]) and two patterns a position (issue 27, step 4)."""

from __future__ import annotations

import numpy as np
import pytest
from dmdbench.bench.config import ConfigError, load_config, parse_config
from dmdbench.bench.emulator import EmulatedBench
from dmdbench.contracts.patterns.strategies import readings_per_pass, strategy_encoding
from dmdbench.contracts.timeline import Clock
from dmdbench.controller.dsp import DualGain, dual_centroids
from dmdbench.controller.settings import RunSettings
from dmdbench.sequences.sequence_file import load_sequence

from dmdbench.workflows.run import run_with_controller
from tests.paths import REPO_ROOT

DOCS = REPO_ROOT / "docs" / "dual"


def ideal_dual():
    return load_config(DOCS / "ideal-dual.toml")


def run(seq, strategy, config=None, t_us=45.0):
    settings = RunSettings(strategy=strategy)
    return run_with_controller(seq, t_us, None, config=config, seed=0, settings=settings)


def test_pmt_off_table_is_optional_round_trips_and_is_checked():
    assert load_config("paper").pmt_off is None and load_config("ideal").pmt_off is None
    cfg = ideal_dual()
    assert cfg.pmt_off is not None and not cfg.is_ideal
    assert parse_config(cfg.to_toml(), "again.toml") == cfg
    text = (DOCS / "ideal-dual.toml").read_text()
    for bad, field in (("collection_efficiency = 1.0\n\n[digitizer]",
                        "pmt_off.collection_efficiency"),):
        with pytest.raises(ConfigError, match=field):
            parse_config(text.replace(bad, bad.replace("1.0", "1.5")), "bad.toml")
    with pytest.raises(ConfigError, match="pmt_off.dark_count_rate_hz"):  # no photon budget
        parse_config(text.replace("dark_count_rate_hz = 0.0\nbandwidth_hz = \"none\"\n"
                                  "transimpedance_v_per_a = 1.0e5\ncollection",
                                  "dark_count_rate_hz = 5.0\nbandwidth_hz = \"none\"\n"
                                  "transimpedance_v_per_a = 1.0e5\ncollection"), "dark.toml")


@pytest.mark.parametrize("preset", ["static-disk", "linear-slow"])
@pytest.mark.parametrize("strategy", ["moments1", "dual"])
def test_off_state_light_is_the_field_light_less_the_on_light_exactly(preset, strategy):
    """On the ideal bench with an ideal off detector: channel 0 is the plain bench's reading
    bit for bit, and on + off = top·S1 of the same slot (exact integers)."""
    seq = load_sequence(preset)
    plan = strategy_encoding(strategy)
    clock = Clock(45_000, 0)
    two = EmulatedBench(seq, plan.planes, backend="numpy", config=ideal_dual()).acquire(
        clock, np.random.default_rng(0))
    one = EmulatedBench(seq, plan.planes, backend="numpy").acquire(clock)
    assert np.array_equal(two.intensities, one.intensities)
    field = EmulatedBench(seq, np.ones((1, 768, 1024), np.uint8) * _field_mask(),
                          backend="numpy", program=((0, 1),) * len(plan.program)).acquire(clock)
    total = two.intensities + two.intensities_off
    assert np.array_equal(total, field.intensities)  # top = 1: binary planes
    assert np.all(two.intensities_off == np.rint(two.intensities_off))


def _field_mask():
    from dmdbench.contracts import geometry as geo

    mask = np.zeros((768, 1024), np.uint8)
    mask[geo.FIELD] = 1
    return mask


def test_dual_on_the_ideal_bench_beats_moments1_at_45us_on_fig5():
    """Issue 27's must-show: >= 11 000 centroids/s and a lower RMSE than moments1 at 45 µs."""
    seq = load_sequence("fig5")
    dual = run(seq, "dual", ideal_dual())
    base = run(seq, "moments1")
    assert dual.frame_rate_hz >= 11_000
    assert dual.valid.all()
    assert dual.errors["rmse_raw_px"]["r"] < base.errors["rmse_raw_px"]["r"]
    assert dual.errors["rmse_px"]["r"] < base.errors["rmse_px"]["r"]
    assert dual.corrections["background"] == "measured"  # dual calibrates it, unasked


def test_dual_refuses_a_detector_of_one_channel_and_a_deconvolution():
    seq = load_sequence("static-disk")
    with pytest.raises(ValueError, match=r"\[pmt_off\]"):
        run(seq, "dual")
    settings = RunSettings(strategy="dual", deconvolve_tau_us=5.0)
    with pytest.raises(ValueError, match="deconvolution"):
        run_with_controller(seq, 45.0, None, config=ideal_dual(), settings=settings)


def test_dual_encoding_has_two_slots_and_four_readings():
    for base in ("dithered", "grey"):
        plan = strategy_encoding("dual", base)
        assert len(plan.program) == 2 and readings_per_pass(plan) == 4
        assert plan.combine.shape == (3, 4)


@pytest.mark.parametrize("gain", [0.7, 1.0, 1.45])
def test_dual_gain_is_not_pulled_towards_zero_by_the_readings_noise(gain):
    """A moving object's passes with noisy readings: the instrumental-variable slope finds g
    (a least-squares slope of ΔB on ΔA would be attenuated by var(s)/(var(s) + var(noise)))."""
    rng = np.random.default_rng(3)
    k = 20_000
    x = 128 + 60 * np.sin(np.arange(k) / 40.0)
    y = 128 + 60 * np.cos(np.arange(k) / 55.0)
    m = 400.0
    on = np.stack([m * x / 256, m * y / 256], axis=1)
    off = gain * (m - on)
    noisy_on = on + rng.normal(0, 20, on.shape)
    noisy_off = off + rng.normal(0, 20, off.shape) + 7.0  # a background: cancels
    estimate = DualGain()
    for s in range(0, k, 777):  # block by block, as the controller feeds it
        estimate.update(noisy_on[s:s + 777], noisy_off[s:s + 777])
    assert estimate.gain == pytest.approx(gain, rel=0.01)
    da, db = np.diff(noisy_on[:, ::-1], axis=1)[:, 0], np.diff(noisy_off[:, ::-1], axis=1)[:, 0]
    ols = -(da @ db) / (da @ da)
    assert abs(ols - gain) > 5 * abs(estimate.gain - gain)


@pytest.mark.parametrize("gain", [0.5, 1.0, 2.0])
def test_dual_centroids_use_each_slots_own_s1(gain):
    x, y, m = np.array([10.5, 128.0, 250.0]), np.array([200.0, 3.0, 128.5]), 1000.0
    on = np.stack([m * x / 256, 2 * m * y / 256], axis=1)  # the light doubles in slot 2
    off = gain * np.stack([m - on[:, 0], 2 * m - on[:, 1]], axis=1)
    c = dual_centroids(on, off, np.array([1.0, 256.0, 256.0]), np.ones(2), gain)
    assert c.valid.all()
    np.testing.assert_allclose(c.xy, np.stack([x, y], axis=1), rtol=1e-12)
    np.testing.assert_allclose(c.m00, 1.5 * m)
    dark = dual_centroids(np.zeros((1, 2)), np.zeros((1, 2)), np.ones(3), np.ones(2), 1.0)
    assert not dark.valid.any() and np.array_equal(dark.xy, np.zeros((1, 2)))
