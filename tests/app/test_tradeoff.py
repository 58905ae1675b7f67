"""dmdbench tradeoff: the sweep's numbers, its photon budget, its CLI and the fidelity report."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest
from dmdbench.bench.config import load_config
from dmdbench.contracts.patterns.bitplanes import encoding_for
from dmdbench.controller.settings import RunSettings
from dmdbench.sequences.sequence_file import load_sequence

from dmdbench.cli import build_parser
from dmdbench.workflows import tradeoff
from dmdbench.workflows.fidelity import effects_report, fidelity_report
from tests import oracle
from tests.oracle import direct_run

# The documented budget: 1000 pe per 45-µs S1 slot. Noise favours long patterns, fig5's motion
# short ones, so the dithered curve's best plane time lies strictly inside the default sweep.
BUDGET_PE = 1e3


def cli(argv):
    args = build_parser().parse_args(["tradeoff", *argv])
    return args.func(args)


def test_dithered_point_equals_the_oracle_bit_for_bit(fig5):
    enc = encoding_for("dithered")
    inner = tradeoff.inner_for(fig5, enc)
    acq = oracle.acquire_encoded(fig5, enc, 45_000, inner, oracle.detector_for(None, inner))
    ref = direct_run(fig5, 45.0)
    np.testing.assert_array_equal(acq.intensities, ref.intensities)
    np.testing.assert_array_equal(acq.schedule, ref.schedule)
    point = tradeoff.run_point(fig5, enc, tradeoff.Point("dithered", 45.0, None), inner,
                               settings=RunSettings(median=5))  # the oracle's filter
    assert point["rmse_px"] == ref.errors["rmse_px"]


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_best_pattern_time_is_interior_on_fig5_with_a_photon_budget(fig5, seed):
    grid = tradeoff.Grid(encodings=("dithered",), photons=(BUDGET_PE,), seeds=(seed,))
    report = tradeoff.sweep(fig5, grid, RunSettings(median=5))  # five centroids at every time
    (best,) = report["best"]["curves"]
    rmse = {p["plane_time_us"]: p["rmse_px"]["r"] for p in report["points"]}
    shortest, longest = min(rmse), max(rmse)
    assert best["interior"] and shortest < best["plane_time_us"] < longest
    assert best["rmse_px"]["r"] < 0.85 * rmse[shortest]
    assert best["rmse_px"]["r"] < 0.5 * rmse[longest]


def test_without_noise_the_fastest_patterns_track_best(fig5):
    report = tradeoff.sweep(fig5, tradeoff.Grid(encodings=("dithered",), photons=(None,)))
    (best,) = report["best"]["curves"]
    assert best["plane_time_us"] == min(tradeoff.DEFAULT_PLANE_TIMES_US)
    assert not best["interior"]


def test_photon_budget_is_pe_per_45us_s1_slot(fig5):
    enc = encoding_for("dithered")
    inner = tradeoff.inner_for(fig5, enc)
    pmt = replace(oracle.detector_for(BUDGET_PE, inner), stages=[])  # the mean, no noise
    acq = oracle.acquire_encoded(fig5, enc, 45_000, inner, pmt)
    s1 = acq.intensities[acq.schedule[:, 2] == 0]
    assert s1.mean() == pytest.approx(BUDGET_PE, rel=0.01)


def test_noise_is_seeded_and_costs_accuracy(fig5):
    enc = encoding_for("dithered")
    inner = tradeoff.inner_for(fig5, enc)
    point = tradeoff.Point("dithered", 44.0, BUDGET_PE)
    a, b = (tradeoff.run_point(fig5, enc, replace(point, seed=7), inner) for _ in range(2))
    c = tradeoff.run_point(fig5, enc, replace(point, seed=8), inner)
    ideal = tradeoff.run_point(fig5, enc, replace(point, photons=None), inner)
    assert a["rmse_px"] == b["rmse_px"] != c["rmse_px"]
    assert a["rmse_px"]["r"] > 2 * ideal["rmse_px"]["r"]


def test_g_is_computed_once_per_encoding(g_builds):
    seq = load_sequence("static-disk")
    fresh = replace(seq)  # a new object: its own G cache
    report = tradeoff.sweep(fresh, tradeoff.Grid((44.0, 90.0, 166.0), ("dithered", "bitplanes:2"),
                                                 (None, 1e4)))
    assert [shape[0] for shape in g_builds] == [3, 5]  # dithered S1–S3, then S1 + 2 × 2 planes
    assert len(report["points"]) == 12


def test_bitplane_pattern_time_and_rate():
    seq = load_sequence("static-disk")
    enc = encoding_for("bitplanes:2")
    inner = tradeoff.inner_for(seq, enc)
    p = tradeoff.run_point(seq, enc, tradeoff.Point(enc.name, 50.0, None), inner)
    assert p["pattern_time_us"] == 150.0 and p["plane_time_us"] == 50.0
    assert p["frame_rate_hz"] == pytest.approx(1e6 / 450)
    assert p["centroids"] == 13500 // 450


def test_sweep_refuses_times_below_the_dlp7000_minimum(fig5):
    with pytest.raises(ValueError, match="DLP7000"):
        tradeoff.sweep(fig5, tradeoff.Grid((40.0, 45.0), ("dithered",), (None,)))


def test_cli_json_schema_files_and_progress(tmp_path, capsys):
    out = tmp_path / "t"
    argv = ["--sequence", "static-disk", "--plane-times-us", "45", "90", "--encodings",
            "dithered,bitplanes:2", "--photons", "ideal", "1e3",
            "-o", str(out), "--json"]
    assert cli(argv) == 0
    captured = capsys.readouterr()
    report = json.loads(captured.out)
    assert len(report["points"]) == 8
    keys = {"pattern_time_us", "encoding", "photons", "frame_rate_hz", "rmse_px", "wall_s"}
    for p in report["points"]:
        assert keys <= set(p) and set(p["rmse_px"]) == {"x", "y", "r"}
    assert {p["photons"] for p in report["points"]} == {None, 1000.0}
    best = report["best"]["overall"]
    assert best["rmse_px"]["r"] == min(p["rmse_px"]["r"] for p in report["points"])
    assert "[8/8]" in captured.err and "µs" in captured.err
    assert (out / "tradeoff.png").stat().st_size > 10_000
    assert json.loads((out / "tradeoff.json").read_text())["points"] == report["points"]
    with pytest.raises(FileExistsError, match="tradeoff.json.*--force"):
        cli(argv)


def test_cli_refuses_below_44us_before_any_work(tmp_path):
    with pytest.raises(ValueError, match="DLP7000"):
        cli(["--plane-times-us", "30", "-o", str(tmp_path / "x")])
    assert not (tmp_path / "x").exists()


def test_cli_rejects_bad_encodings_and_budgets(capsys):
    for argv in (["--encodings", "dithered,bitplanes:12"], ["--photons", "-5"]):
        with pytest.raises(SystemExit):
            cli(argv)
    assert "bitplanes:k" in capsys.readouterr().err


def test_fidelity_float32_of_binary_data_is_exact_and_grey_removes_dither():
    seq = load_sequence("static-disk")
    report = fidelity_report(seq, (45.0,), config=None)
    assert "effects" not in report
    rows = {v["name"]: v["runs"][0] for v in report["variants"]}
    # the default backend is OpenCL, whose report always has the float32 variants
    assert {"float32 compute", "grey patterns, float32"} <= set(rows)
    assert rows["float32 compute"]["centroid_change_px"] == 0.0
    assert rows["grey patterns, float32"]["centroid_change_vs_twin_px"] < 1e-4
    assert rows["grey patterns"]["delta_rmse_px"] < 0
    assert rows["grey patterns"]["centroid_change_px"] > 0.05


def test_effects_fidelity_turns_each_planned_effect_off_once():
    from dmdbench.bench.effects import plan

    seq = load_sequence("static-disk")
    report = effects_report(seq, load_config("paper"), (45.0,))
    names = [v["name"] for v in report["variants"]]
    assert names[0] == "all effects" and names[-1] == "no effects"
    planned = plan(seq, "paper")
    for name in names[1:-1]:
        assert planned.runs(name.removeprefix("no "))
    assert "no detector_bandwidth" in names and "no digitizer" in names
    rows = {v["name"]: v["runs"][0] for v in report["variants"]}
    plain = direct_run(seq, 45.0, median=5).errors["rmse_px"]["r"]
    assert rows["no effects"]["rmse_px"]["r"] == pytest.approx(plain)
    assert abs(rows["no digitizer"]["delta_rmse_px"]) < 0.1  # 8 bits × 40 samples: fine


# -- a point that cannot give an error figure is a row with its reason (issue 25, item 2) ------


def _assert_no_nan_text(text: str) -> None:
    import re

    assert not re.search(r"\b(nan|inf)\b", text, re.IGNORECASE), text


def test_impossible_points_are_rows_with_their_reason_and_the_sweep_goes_on(fig5):
    """A pass longer than the sequence (bitplanes:8 from 135 µs), one centroid (bitplanes:4 at
    1000 µs), a gate as long as the slot (50 µs at 44 µs): each a row with its reason, left
    out of the best points and the crossover; every other point still runs."""
    grid = tradeoff.Grid((44.0, 135.0, 166.0, 1000.0), ("dithered", "bitplanes:4", "bitplanes:8"),
                         (None, 1e3), gate_delays_us=(0.0, 50.0))
    report = tradeoff.sweep(fig5, grid)
    assert len(report["points"]) == 3 * 4 * 2 * 2
    reasons = {(p["encoding"], p["plane_time_us"], p["gate_delay_us"]): p.get("reason")
               for p in report["points"] if p["photons"] is None}
    assert "longer than the sequence" in reasons[("bitplanes:8", 135.0, 0.0)]
    assert "1 valid centroid" in reasons[("bitplanes:4", 1000.0, 0.0)]
    assert "shorter than the pattern period (44 µs)" in reasons[("dithered", 44.0, 50.0)]
    assert reasons[("dithered", 166.0, 50.0)] is None  # 50 µs inside a 166 µs slot runs
    assert reasons[("dithered", 44.0, 0.0)] is None
    for p in report["points"]:
        if "reason" in p:
            assert p["rmse_px"]["reason"] and not np.isfinite(p["rmse_px"]["r"])
    best = {(b["encoding"], b["gate_delay_us"]) for b in report["best"]["curves"]}
    assert ("bitplanes:8", 0.0) in best  # its 44 µs point has a figure
    for c in report["crossover"]:
        for b in c["budgets"]:
            for i, why in enumerate(b["reasons"]):
                assert (why is None) == np.isfinite(b["filtered"]["rmse_r_mean"][i])
    text = tradeoff.format_report(report, tradeoff.Path("out"))
    assert "— " in text and "longer than the sequence" in text
    _assert_no_nan_text(text)
    strict = json.loads(tradeoff.to_json(report))  # strict JSON: a missing figure is null
    row = next(p for p in strict["points"] if p.get("reason"))
    assert row["rmse_px"]["r"] is None and row["rmse_px"]["reason"] == row["reason"]


def test_the_default_grid_adapts_to_the_sequence(fig5):
    """Each encoding keeps the default plane times at which two passes fit: on fig5
    (72.4 ms) bitplanes:8 (765 plane times a pass) only 44 µs, bitplanes:4 up to 650 µs."""
    grid = tradeoff.sweep_grid(fig5, None, ["dithered", "bitplanes:4", "bitplanes:8"])
    assert grid["dithered"]["plane_times_us"] == list(tradeoff.DEFAULT_PLANE_TIMES_US)
    assert grid["bitplanes:4"]["left_out_us"] == [1000.0]
    assert grid["bitplanes:8"]["plane_times_us"] == [44.0]
    for name, g in grid.items():
        enc = encoding_for(name)
        assert all(tradeoff.passes_in(fig5, enc, t) >= 2 for t in g["plane_times_us"])
        assert all(tradeoff.passes_in(fig5, enc, t) < 2 for t in g["left_out_us"])
    given = tradeoff.sweep_grid(fig5, (1000.0, 44.0), ["bitplanes:8"])
    assert given["bitplanes:8"] == {"plane_times_us": [44.0, 1000.0], "left_out_us": []}
    assert tradeoff.Grid(None, tradeoff.DEFAULT_ENCODINGS, (None,)).size(fig5) == 9 + 9 + 8 + 1


@pytest.mark.parametrize("argv", [
    ["--photons", "1000"],
    ["--config", "paper", "--photons", "1e12"],  # everything saturated
    ["--config", "paper", "--photons", "1e9"],  # more light than a bench allows
    ["--config", "paper", "--gate-delays-us", "0", "2", "5", "50"],
])
def test_documented_sweeps_exit_0_and_write_everything(tmp_path, capsys, argv):
    out = tmp_path / "t"
    assert cli([*argv, "--plane-times-us", "44", "166", "-o", str(out)]) == 0
    captured = capsys.readouterr()
    for name in tradeoff.OUTPUT_NAMES:
        assert (out / name).stat().st_size > 1000
    report = json.loads((out / "tradeoff.json").read_text())
    assert all(("reason" in p) != (p["rmse_px"]["r"] is not None) for p in report["points"])
    _assert_no_nan_text(captured.out + captured.err)
