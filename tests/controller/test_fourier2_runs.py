"""fourier2 through the controller: issue 27's orientation must-show off the field's centre
(docs/strategies.md, "fourier2").

What it expects: the held-out bar 15 px off the centre (tests/orientation_off_centre_bar.toml)
<= 1.0° RMS at >= 3000 passes/s with dithered binary patterns, and two other placements (15 px
up, 40 px off in both axes) as well; fig5's fast round disk and the static disk no pass
oriented; the run through the command line as through the API; compare's row the single run's.
"""

from __future__ import annotations

import numpy as np
import pytest
from dmdbench.controller.settings import RunSettings
from dmdbench.sequences.renderer import render
from dmdbench.sequences.sequence_file import PRESETS_DIR

from dmdbench.cli import build_parser
from dmdbench.results import read_run
from dmdbench.workflows import compare
from dmdbench.workflows.run import run_with_controller
from tests.paths import TESTS

HELD_OUT = ("orientation_off_centre_bar", 0.598)  # scene, its RMS as measured (degrees)
PLACEMENTS = (("orientation_off_centre_bar_up", 0.508), ("orientation_off_centre_bar_far", 0.482))


def _run(scene, encoding="dithered"):
    path = PRESETS_DIR / f"{scene}.toml" if (PRESETS_DIR / f"{scene}.toml").exists() \
        else TESTS / f"{scene}.toml"
    return run_with_controller(render(path), 45, None, settings=RunSettings(
        strategy="fourier2", encoding=encoding, median=1))


@pytest.mark.parametrize(("scene", "measured"), [HELD_OUT, *PLACEMENTS])
def test_the_off_centre_bar_within_one_degree_at_3000_passes(scene, measured):
    """57 passes of 7 slots (3175 Hz); one pass has no angle: its S1 slot saw a frame whose
    rasterised area is 1 % larger, which the light bound catches (within motion)."""
    r = _run(scene)
    assert r.frame_rate_hz == pytest.approx(1e9 / (7 * 45_000)) and r.frame_rate_hz >= 3000
    assert len(r.valid) == 57 and r.valid.all()
    assert r.errors["orientation_valid_frames"] >= 55
    assert r.errors["orientation_rmse_deg"] <= 1.0
    assert r.errors["orientation_rmse_deg"] == pytest.approx(measured, abs=0.01)  # pinned
    assert r.summary()["rmse_raw_px"]["r"] < 0.2  # the centroid from the phases too


@pytest.mark.parametrize("encoding", ["dithered", "grey"])
def test_fig5_under_fourier2_flags_no_pass_oriented(encoding):
    r = _run("fig5", encoding)
    assert len(r.valid) == 229 and r.valid.all()
    assert not r.second_order["orientation_valid"].any()
    assert np.isnan(r.second_order["orientation_deg"]).all()


def test_a_round_static_disk_gets_no_angle_but_its_size():
    r = _run("static-disk")
    assert r.valid.all() and not r.second_order["orientation_valid"].any()
    axes = r.second_order["axes_px"]
    assert np.isfinite(axes).all()


def test_the_command_line_run_is_the_api_run(tmp_path):
    out = tmp_path / "f2.h5"
    args = build_parser().parse_args(["run", "--sequence",
                                      str(TESTS / "orientation_off_centre_bar.toml"),
                                      "--patterns", "fourier2", "--pattern-time-us", "45",
                                      "--median", "1", "-o", str(out)])
    assert args.func(args) in (0, None)
    run = read_run(out)
    assert run.strategy == "fourier2"
    assert run.errors["orientation_rmse_deg"] == pytest.approx(HELD_OUT[1], abs=0.01)


def test_compare_gives_fourier2_its_orientation(tmp_path):
    seq = render(TESTS / "orientation_off_centre_bar.toml")
    methods = [RunSettings(strategy=s, median=1) for s in ("moments2", "fourier2")]
    report = compare.compare_methods(seq, methods, (45.0,), tmp_path / "out")
    rows = {r["strategy"]: r for r in report["methods"]}
    assert rows["fourier2"]["patterns_per_position"] == 7
    assert rows["fourier2"]["orientation_rmse_deg"] == pytest.approx(HELD_OUT[1], abs=0.01)
    assert rows["moments2"]["orientation_rmse_deg"] == pytest.approx(2.339, abs=0.01)
