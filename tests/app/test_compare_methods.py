"""dmdbench compare --strategy a,b,...: the methods on one bench (issue 27, step 5)."""

from __future__ import annotations

import json

import numpy as np
import pytest
from dmdbench.controller.settings import RunSettings
from dmdbench.sequences.sequence_file import load_sequence
from matplotlib.figure import Figure

from dmdbench.cli import build_parser
from dmdbench.figures import methods_figure
from dmdbench.workflows import compare
from dmdbench.workflows.run import run_with_controller

STRATEGIES = ("moments1", "complementary", "fourier", "moments2")
SLOTS = {"moments1": 3, "complementary": 6, "fourier": 6, "moments2": 9}


def cli(argv):
    args = build_parser().parse_args(["compare", *argv])
    return args.func(args)


@pytest.fixture(scope="module")
def methods(tmp_path_factory):
    out = tmp_path_factory.mktemp("methods") / "out"
    seq = load_sequence("linear-slow")
    methods = [RunSettings(strategy=s) for s in STRATEGIES]
    report = compare.compare_methods(seq, methods, (45.0,), out)
    return seq, out, report


def test_one_row_per_strategy_with_its_slots_and_rate(methods):
    _, _, report = methods
    rows = report["methods"]
    assert [r["strategy"] for r in rows] == list(STRATEGIES)
    for r in rows:
        assert r["patterns_per_position"] == SLOTS[r["strategy"]]
        assert r["centroid_rate_hz"] == pytest.approx(1e6 / (45 * SLOTS[r["strategy"]]))
    assert all(r["orientation_rmse_deg"] is None for r in rows[:-1])


def test_the_table_matches_the_single_runs(methods):
    """Each row is what a run of that strategy alone gives (same seed, bench, settings)."""
    seq, _, report = methods
    for row in report["methods"]:
        settings = RunSettings(strategy=row["strategy"])
        alone = run_with_controller(seq, 45.0, None, seed=0, settings=settings)
        s = alone.summary()
        assert row["valid_centroids"] == s["valid_centroids"]
        assert row["rmse_raw_px"] == s["rmse_raw_px"]["r"]
        assert row["rmse_px"] == s["rmse_px"]["r"]
        assert row["background_bias_px"] == compare.background_bias_px(alone)
        if row["strategy"] == "moments2":  # a round disk: None, as the single run's figure
            own = alone.errors.get("orientation_rmse_deg")
            assert row["orientation_rmse_deg"] == (own if np.isfinite(own or np.nan) else None)


def test_background_bias_is_the_mean_error_of_the_valid_passes():
    class Result:
        centroid = np.array([[10.0, 20.0], [11.0, 19.0], [99.0, 99.0], [5.0, 5.0]])
        truth = np.array([[9.0, 20.0], [10.0, 20.0], [50.0, 50.0], [np.nan, np.nan]])
        valid = np.array([True, True, False, True])

    assert compare.background_bias_px(Result()) == [1.0, -0.5]
    Result.valid = np.zeros(4, bool)
    assert compare.background_bias_px(Result()) == [None, None]


def test_files_and_summary(methods):
    _, out, report = methods
    for path in compare.methods_output_paths(out, STRATEGIES, (45.0,)):
        assert path.stat().st_size > 0, path
    assert json.loads((out / "summary.json").read_text()) == report
    assert len(report["runs"]) == len(STRATEGIES)


def test_cli_prints_the_table_and_refuses_repeats(tmp_path, capsys):
    out = tmp_path / "m"
    assert cli(["--sequence", "static-disk", "--strategy", "moments1,fourier",
                "--pattern-time-us", "45", "-o", str(out)]) == 0
    text = capsys.readouterr().out
    assert "fourier" in text and "moments1" in text and "methods.png" in text
    assert (out / "run_fourier_45us.h5").exists() and not (out / "run_45us.h5").exists()
    with pytest.raises(ValueError, match="repeated strategies"):
        compare.methods_preflight(tmp_path / "x", ("fourier", "fourier"), (45.0,))
    with pytest.raises(FileExistsError):
        compare.methods_preflight(out, ("moments1", "fourier"), (45.0,))


def test_one_strategy_is_the_plain_compare(tmp_path, capsys):
    out = tmp_path / "one"
    assert cli(["--sequence", "static-disk", "--strategy", "fourier", "--pattern-time-us",
                "45", "-o", str(out)]) == 0
    assert (out / "run_45us.h5").exists() and not (out / "methods.png").exists()


def test_methods_figure_draws_one_mark_per_method_and_says_when_empty():
    rows = [{"strategy": s, "pattern_time_us": 45.0, "centroid_rate_hz": 1e6 / (45 * n),
             "rmse_raw_px": 0.1 * n, "rmse_px": 0.1 * n} for s, n in SLOTS.items()]
    fig = methods_figure(rows)
    assert isinstance(fig, Figure)
    ax = fig.axes[0]
    dots = [ln for ln in ax.lines if ln.get_marker() == "o" and ln.get_markersize() == 6]
    assert len(dots) == len(rows)
    empty = methods_figure([{**rows[0], "rmse_raw_px": None, "rmse_px": None}])
    assert "no method" in empty.axes[0].texts[0].get_text()
