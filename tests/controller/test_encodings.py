"""Every encoding goes through the one chain: the controller on emulated instruments equals the
independent oracle (tests/oracle.py) bit for bit on the ideal bench, bit-planes included."""

from __future__ import annotations

import numpy as np
import pytest
from dmdbench.controller.settings import RunSettings
from dmdbench.sequences.sequence_file import load_sequence

from dmdbench.workflows.run import run_with_controller
from tests.oracle import direct_run


@pytest.fixture(scope="module")
def fig5_400():
    """The first 400 frames of fig5 (18 ms: every encoding fits two passes or more)."""
    from dataclasses import replace

    seq = load_sequence("fig5")
    return replace(seq, frames=seq.frames[:400], truth_centroid_grid=seq.truth_centroid_grid[:400],
                   bbox=seq.bbox[:400])


@pytest.mark.parametrize("encoding, median", [
    ("dithered", 3), ("grey", 3), ("bitplanes:2", 3), ("bitplanes:4", 3),
    ("bitplanes-equal:3", 3), ("bitplanes:6", 1)])  # bitplanes:6: 2 passes, a filter of at most 2
def test_the_controller_equals_the_oracle_for_every_encoding(fig5_400, encoding, median):
    ctrl = run_with_controller(fig5_400, 44, settings=RunSettings(encoding=encoding, median=median),
                               hardware="emulated://")
    ref = direct_run(fig5_400, 44, encoding=encoding, median=median)
    assert len(ctrl.valid) == len(ref.valid) > 0
    np.testing.assert_array_equal(ctrl.schedule, ref.schedule)
    np.testing.assert_array_equal(ctrl.intensities, ref.intensities)
    np.testing.assert_array_equal(ctrl.valid, ref.valid)
    np.testing.assert_allclose(ctrl.centroid, ref.centroid, rtol=0, atol=1e-9)
    np.testing.assert_allclose(ctrl.truth, ref.truth, rtol=0, atol=1e-9)
    assert ctrl.controller["broken_slots"] == ctrl.controller["leading_slots"] == 0
    assert ctrl.frame_rate_hz == pytest.approx(ref.frame_rate_hz)


def test_a_bitplane_run_records_its_display_program(fig5_400, tmp_path):
    from dmdbench.controller.run_file import read_run

    out = tmp_path / "run.h5"
    result = run_with_controller(fig5_400, 44, out,
                                 settings=RunSettings(median=5, encoding="bitplanes:2"),
                                 hardware="emulated://")
    run = read_run(out)
    # S1 held 3 ticks, S2 and S3 as 2 planes of 1 and 2 ticks: 5 slots a pass of 9 ticks
    assert "display_program = [[0, 3], [1, 1], [2, 2], [3, 1], [4, 2]]" in run.config
    assert len(run.intensities) == 5 * len(run.valid)
    assert result.frame_rate_hz == pytest.approx(1e9 / (9 * 44_000))
    lengths = np.diff(run.schedule[:, :2], axis=1).ravel()
    assert lengths[:5].tolist() == [132_000, 44_000, 88_000, 44_000, 88_000]


@pytest.mark.parametrize("config", [None, "paper", "harsh"])
def test_tradeoff_and_compare_agree_on_the_same_point(fig5_400, config):
    """One chain: a tradeoff point (dithered, 45 µs, the config's own flux) is the run that
    compare makes at 45 µs on the same bench config with the point's seed (its row's
    point_seed: one seeding rule), figure for figure."""
    from dmdbench.bench.config import load_config
    from dmdbench.contracts.patterns.bitplanes import encoding_for
    from dmdbench.controller.settings import RunSettings

    from dmdbench.workflows import tradeoff
    from dmdbench.workflows.compare import run_rates

    cfg = None if config is None else load_config(config)
    enc = encoding_for("dithered")
    point = tradeoff.run_point(fig5_400, enc, tradeoff.Point("dithered", 45.0, None, seed=3),
                               tradeoff.inner_for(fig5_400, enc), settings=RunSettings(median=5),
                               config=cfg)
    # the row's point_seed is what `dmdbench run --seed` takes to repeat it (one seeding rule)
    (ran,) = run_rates(fig5_400, [45.0], config=cfg, seed=point["point_seed"],
                       settings=RunSettings(median=5))
    assert point["centroids"] == len(ran.valid) and point["valid_centroids"] == ran.valid.sum()
    assert point["rmse_px"] == ran.errors["rmse_px"]
    assert point["max_error_px"] == ran.errors["max_error_px"]
