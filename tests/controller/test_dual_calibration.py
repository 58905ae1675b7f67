"""dual's gain calibration (controller.firmware.calibration): the off detector's gain against
the on one from two runs over the scene, DMD 2's field all on and all off (issue 27).

What it expects: dual's gain from the two calibration runs within its own standard errors of
the bench's true gain (two gains, two stray levels), its slots-needed formula, the bias over
seeds.
"""

from __future__ import annotations

import numpy as np
import pytest
from dmdbench.bench.config import load_config, parse_config
from dmdbench.contracts import geometry as geo
from dmdbench.contracts.patterns.strategies import strategy_encoding
from dmdbench.contracts.ports import HardwareError
from dmdbench.controller.firmware.calibration import (
    OFF_MARK,
    calibration_planes,
    calibration_slots_needed,
    dual_calibration,
)
from dmdbench.controller.firmware.controller import Controller
from dmdbench.controller.settings import RunSettings
from dmdbench.sequences.sequence_file import load_sequence

from dmdbench.hardware import open_hardware
from dmdbench.workflows.run import run_with_controller
from tests.paths import REPO_ROOT

DOCS = REPO_ROOT / "docs" / "dual"
PERIOD_NS = 45_000


def _runs(rng, gain, stray, k=4000, light=140.0, leak=1 / 2000, noise=True):
    """(all on, all off) readings (k, 4) of a scene whose light changes slot by slot (the same
    frames in both runs), with backgrounds b = stray + 3, b' = stray + 11 and DMD 2's leakage."""
    f = light * (1 + 0.3 * np.sin(np.arange(2 * k) / 50.0)).reshape(k, 2)
    b_on, b_off = stray + 3.0, stray + 11.0

    def draw(mean):
        if not noise:
            return mean
        return mean + rng.normal(0.0, 1.0, mean.shape) * np.sqrt(1.2 * mean)

    all_on = np.concatenate([draw(f + b_on), draw(np.zeros_like(f) + b_off)], axis=1)
    all_off = np.concatenate([draw(leak * f + b_on), draw(gain * (1 - leak) * f + b_off)],
                             axis=1)
    return all_on, all_off


@pytest.mark.parametrize("gain", [0.6, 1.7])
@pytest.mark.parametrize("stray", [0.0, 180.0])
def test_calibration_finds_the_gain_with_its_standard_error(gain, stray):
    """Two gains, two stray levels: exact without noise (leakage and backgrounds cancel);
    with noise the estimate's spread over repeats is the standard error it reports, and the
    mean of the repeats is the gain (no bias)."""
    exact = dual_calibration(*_runs(None, gain, stray, noise=False))
    assert exact.gain == pytest.approx(gain, rel=1e-12)
    assert exact.on_background == pytest.approx(stray + 3.0 + 140 / 2000, rel=0.01)
    assert exact.off_background == pytest.approx(stray + 11.0, rel=1e-12)
    rng = np.random.default_rng(7)
    cals = [dual_calibration(*_runs(rng, gain, stray, k=1000)) for _ in range(300)]
    g = np.array([c.gain for c in cals])
    reported = np.mean([c.gain_std for c in cals])
    assert g.std(ddof=1) == pytest.approx(reported, rel=0.2)  # the scene's changes: shared
    assert abs(g.mean() - gain) < 4 * g.std(ddof=1) / np.sqrt(len(g))
    assert cals[0].slots == 2000


@pytest.mark.parametrize("channel", ["on", "off"])
def test_a_channel_with_no_light_is_refused_naming_it(channel):
    rng = np.random.default_rng(1)
    all_on, all_off = _runs(rng, 1.0, 180.0)
    if channel == "on":  # the on detector reads its background only, in both runs
        all_on[:, :2] = all_off[:, :2]
    else:
        all_off[:, 2:] = all_on[:, 2:]
    with pytest.raises(ValueError, match=f"the {channel}-state detector saw no light"):
        dual_calibration(all_on, all_off)
    with pytest.raises(ValueError, match="two passes or more"):
        dual_calibration(all_on[:1], all_off)


def test_calibration_planes_light_the_field_or_nothing_of_it():
    for base in ("dithered", "grey"):
        plan = strategy_encoding("dual", base)
        on, off = calibration_planes(plan.planes)
        assert on.shape == off.shape == plan.planes.shape
        assert on.dtype == off.dtype == plan.planes.dtype
        for q in range(len(plan.planes)):
            top = int(plan.planes[q].max())
            assert np.all(on[q][geo.FIELD] == top)
            assert on[q].sum(dtype=np.int64) == top * geo.FIELD_ROWS ** 2
            assert off[q][OFF_MARK] == top  # one mirror, outside the field
            assert off[q].sum(dtype=np.int64) == top
    # fig5, paper light, 4 pe/µs stray: ~205 pe a slot through DMD 2 (the disk and DMD 1's
    # leakage), ~210 pe of background; v = 1.2·(205 + 210), 1.2·210 pe² (measured: ~12 000)
    assert calibration_slots_needed(0.0016, 205.0, 498.0, 252.0) == pytest.approx(13_940, rel=0.01)


def _config(stray, off_gain=1.0e6, off_efficiency=1.0):
    text = (DOCS / "paper-dual-stray.toml").read_text()
    text = text.replace("ambient_background_pe_per_us = 4.0", f"ambient_background_pe_per_us "
                        f"= {stray}")
    head, tail = text.split("[pmt_off]\n")
    tail = tail.replace("gain_e_per_pe = 1.0e6", f"gain_e_per_pe = {off_gain}", 1)
    tail = tail.replace("collection_efficiency = 1.0", f"collection_efficiency = "
                        f"{off_efficiency}", 1)
    return parse_config(head + "[pmt_off]\n" + tail, "dual-cal.toml")


def _calibrate(config, sequence, seed=0):
    hw = open_hardware("emulated://", config=config, seed=seed)
    plan = strategy_encoding("dual")
    return Controller(hw).calibrate_dual(sequence, plan, PERIOD_NS,
                                         RunSettings(strategy="dual"))


@pytest.mark.parametrize(("stray", "off_gain", "efficiency"),
                         [(0.2, 0.6e6, 1.0), (4.0, 1.45e6, 0.9)])
def test_the_controller_calibrates_the_emulated_benchs_off_gain(stray, off_gain, efficiency):
    """The paper's bench, its light: the calibrated g within 4 of its own standard errors of
    the off path's true gain, collection and all, and that error as small as derived."""
    seq = load_sequence("static-disk")
    cal = _calibrate(_config(stray, off_gain, efficiency), seq)
    truth = off_gain / 1.0e6 * efficiency
    assert abs(cal.gain - truth) < 4 * cal.gain_std
    assert cal.relative_std < 0.01
    assert cal.off_background > cal.on_background * 0.5  # the stray light and dark counts


def test_the_controller_refuses_an_off_path_that_sees_no_light():
    with pytest.raises(HardwareError, match="off-state detector saw no light"):
        _calibrate(_config(4.0, off_efficiency=1e-5), load_sequence("static-disk"))


def test_dual_under_paper_light_with_stray_light_has_no_bias():
    """Issue 27's must-show, at a test's length: fig5 under the paper's light with 4 pe/µs of
    stray light at each PMT (docs/dual/paper-dual-stray.toml), 45 µs. Its mean bias over 16
    seeds is within 3 standard errors (about 0.25 px a seed's mean; a seed alone scatters
    ~0.9 px, the photon noise of 804 passes); the gain estimated from the passes gave
    (−2.5, −2.1) px at seed 0, its mean over seeds about −3 px. docs/dual/bias.py runs the
    hundreds of seeds the 0.1 px takes."""
    config = load_config(DOCS / "paper-dual-stray.toml")
    seq = load_sequence("fig5")
    means = []
    for seed in range(16):
        r = run_with_controller(seq, 45.0, None, config=config, seed=seed,
                                settings=RunSettings(strategy="dual"))
        xy, truth = np.asarray(r.centroid), np.asarray(r.truth)
        keep = np.asarray(r.valid, bool) & np.isfinite(truth).all(axis=1)
        means.append((xy[keep] - truth[keep]).mean(axis=0))
    means = np.array(means)
    bias, se = means.mean(axis=0), means.std(axis=0, ddof=1) / np.sqrt(len(means))
    assert np.all(np.abs(bias) < 3 * se + 0.1), (bias, se)
    assert np.all(se < 0.4)


def test_the_run_file_records_the_calibrated_gain(tmp_path):
    """The calibration a dual run made is in its /config [corrections] (dual_gain and its
    standard error, the lights and backgrounds measured, the slots), as the run used it."""
    import tomllib

    from dmdbench.results import read_run

    out = tmp_path / "dual.h5"
    run_with_controller(load_sequence("static-disk"), 45.0, out,
                        config=load_config(DOCS / "paper-dual-stray.toml"), seed=0,
                        settings=RunSettings(strategy="dual"))
    table = tomllib.loads(read_run(out).config)["corrections"]
    assert abs(table["dual_gain"] - 1.0) < 5 * table["dual_gain_std"] < 0.05
    assert table["dual_slots"] > 0 and table["dual_on_light"] > 0 and table["dual_off_light"] > 0
    assert {"dual_on_background", "dual_off_background"} <= set(table)


def test_a_run_of_another_strategy_records_no_calibration(tmp_path):
    import tomllib

    from dmdbench.results import read_run

    out = tmp_path / "m1.h5"
    run_with_controller(load_sequence("static-disk"), 45.0, out,
                        config=load_config(DOCS / "paper-dual-stray.toml"), seed=0)
    assert not any(k.startswith("dual_")
                   for k in tomllib.loads(read_run(out).config)["corrections"])
