"""dmdbench compare: fig5 at 45 and 166 µs against one truth (the paper's Fig. 5)."""

from __future__ import annotations

import json
from dataclasses import replace

import h5py
import pytest
from dmdbench.sequences.sequence_file import load_sequence

from dmdbench.cli import build_parser
from dmdbench.workflows import compare
from tests.scenes import count_g_builds

RUN_KEYS = {"pattern_time_us", "frame_rate_hz", "centroids", "valid_centroids", "rmse_px",
            "rmse_mid_px", "rmse_window_px", "max_error_px", "wall_s", "run_file",
                "rmse_raw_px", "rmse_mid_raw_px", "rmse_window_raw_px", "max_error_raw_px",
                "filter", "gate_delay_us"}


def cli(argv):
    args = build_parser().parse_args(["compare", *argv])
    return args.func(args)


@pytest.fixture(scope="module")
def fig5_compare(tmp_path_factory):
    """compare() on a fresh fig5 object (its own G cache), counting InnerProducts builds."""
    out = tmp_path_factory.mktemp("cmp") / "out"
    fresh = replace(load_sequence("fig5"))
    with pytest.MonkeyPatch.context() as mp:
        built = count_g_builds(mp)
        report = compare.compare(fresh, (45.0, 166.0), out)
    return out, report, built


def test_g_is_computed_once_for_both_rates(fig5_compare):
    _, report, built = fig5_compare
    assert len(report["runs"]) == 2
    assert built == [(3, 768, 1024)]


def test_faster_patterns_track_fig5_closer(fig5_compare):
    _, report, _ = fig5_compare
    fast, slow = report["runs"]
    assert (fast["pattern_time_us"], slow["pattern_time_us"]) == (45.0, 166.0)
    assert fast["centroids"] == 536 and slow["centroids"] == 145
    assert fast["valid_centroids"] == 536 and slow["valid_centroids"] == 145
    assert fast["frame_rate_hz"] == pytest.approx(7407.4, abs=0.1)
    assert slow["frame_rate_hz"] == pytest.approx(2008.0, abs=0.1)
    assert fast["rmse_px"]["r"] < 0.8 * slow["rmse_px"]["r"]
    assert fast["max_error_px"] < slow["max_error_px"]


def test_files_written(fig5_compare):
    out, report, _ = fig5_compare
    for path in compare.output_paths(out, (45.0, 166.0)):
        assert path.stat().st_size > 0, path
    assert json.loads((out / "summary.json").read_text()) == report
    assert report["sequence"] == "fig5"
    with h5py.File(out / "run_45us.h5", "r") as f:
        assert f.attrs["status"] == "complete" and f["centroid"].shape == (536, 2)
    for name in compare.FIGURES:
        assert (out / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        assert (out / name).stat().st_size > 20_000


def test_cli_json_refusal_and_force(tmp_path, capsys):
    out = tmp_path / "c"
    argv = ["--sequence", "static-disk", "-o", str(out), "--json"]
    assert cli(argv) == 0
    report = json.loads(capsys.readouterr().out)
    assert set(report) == {"sequence", "runs", "setup_s", "rmse"}
    assert [r["pattern_time_us"] for r in report["runs"]] == [45.0, 166.0]
    for run in report["runs"]:
        assert set(run) >= RUN_KEYS
        for key in ("rmse_px", "rmse_mid_px", "rmse_window_px"):
            assert set(run[key]) == {"x", "y", "r"}
        assert run["run_file"].endswith(f"run_{run['pattern_time_us']:g}us.h5")
    before = (out / "run_45us.h5").stat().st_mtime_ns
    with pytest.raises(FileExistsError, match=r"run_45us\.h5 exists; pass --force"):
        cli(argv)
    assert (out / "run_45us.h5").stat().st_mtime_ns == before
    assert cli([*argv, "--force"]) == 0
    again = json.loads(capsys.readouterr().out)
    assert again["runs"][0]["centroids"] == report["runs"][0]["centroids"]


def test_table_has_every_error_figure(fig5_compare):
    _, report, _ = fig5_compare
    table = compare.format_table(report)
    assert "(a) tracking, raw" in table and "(a) tracking, filtered" in table
    assert "(b) mid" in table and "(c) win" in table
    lines = table.splitlines()
    assert len(lines) == 6  # two header lines, a row per rate, the filter, the one-time costs
    assert lines[4].startswith("filter: running median, 45 µs: 3 centroid(s) = 405 µs")
    assert lines[5].startswith("one-time costs before the first rate: patterns ")


def test_refuses_pattern_times_below_the_dlp7000_minimum(tmp_path):
    with pytest.raises(ValueError, match="DLP7000"):
        cli(["--pattern-time-us", "30", "166", "-o", str(tmp_path / "x")])
    assert not (tmp_path / "x").exists()


def test_bench_config_is_passed_to_the_runner(tmp_path, capsys):
    base = ["--sequence", "static-disk", "--pattern-time-us", "45", "--json"]
    runs = {}
    for name in ("none", "ideal", "paper"):
        extra = [] if name == "none" else ["--config", name]
        assert cli([*base, *extra, "-o", str(tmp_path / name)]) == 0
        runs[name] = json.loads(capsys.readouterr().out)["runs"][0]
    assert runs["none"]["bench_config"] == "ideal"  # the default is the exact bench
    assert runs["paper"]["bench_config"] == "paper"
    assert runs["ideal"]["rmse_px"] == runs["none"]["rmse_px"]
    assert runs["paper"]["rmse_px"]["r"] > runs["none"]["rmse_px"]["r"]


def test_a_round_object_under_moments2_says_no_orientation(tmp_path, capsys):
    """static-disk has no long axis: the orientation is missing with its reason, in the
    table, the JSON (null beside the reason) and the run's line, never nan or a TypeError."""
    from dmdbench.cli import main

    out = tmp_path / "c"
    assert cli(["--sequence", "static-disk", "--patterns", "moments2", "-o", str(out)]) == 0
    text = capsys.readouterr().out
    assert text.count("orientation RMSE — (no orientation (round))") == 2
    assert "nan" not in text
    summary = json.loads((out / "summary.json").read_text())
    for run in summary["runs"]:
        assert run["orientation_rmse_deg"] is None
        assert run["orientation_reason"] == "no orientation (round)"
    assert main(["run", "--sequence", "static-disk", "--patterns", "moments2",
                 "-o", str(tmp_path / "r.h5")]) == 0
    line = capsys.readouterr().out
    assert "orientation RMSE — (no orientation (round))" in line and "nan" not in line


def test_format_table_shows_a_missing_figure_as_a_dash_with_its_reason():
    figure = {"x": None, "y": None, "r": None, "reason": "1 valid centroid: a tracking error "
                                                         "needs two"}
    run = {"pattern_time_us": 1000.0, "frame_rate_hz": 333.3, "centroids": 1,
           "valid_centroids": 1, "rmse_px": figure, "rmse_raw_px": figure,
           "rmse_mid_px": {"x": 1.0, "y": 1.0, "r": 1.5}, "rmse_window_px": figure,
           "filter": {"name": "none", "centroids": 1}, "wall_s": 0.1,
           "orientation_rmse_deg": float("nan"), "orientation_valid_frames": 0}
    text = compare.format_table({"runs": [run]})
    assert "nan" not in text.lower() and "None" not in text
    row = text.splitlines()[2]
    assert row.count("—") == 7 and "1.500" in row
    assert "(a) filtered — (1 valid centroid: a tracking error needs two)" in text
    assert "orientation RMSE — (no pass with an orientation)" in text
