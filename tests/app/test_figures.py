"""dmdbench.figures and compare.draw: Figures (never pyplot state, never the backend), drawn
into a given Axes or a new Figure, from plain data, degenerate data included; one colour per
rate across the pictures; legends and labels that name what they show (no nan, no borrowed
panel letters, no "filtered (no filter)")."""

from __future__ import annotations

import io
import json
import re
import subprocess
import sys
import textwrap
from types import SimpleNamespace

import matplotlib
import numpy as np
import pytest
from matplotlib.colors import to_hex
from matplotlib.figure import Figure
from matplotlib.text import Text

from dmdbench import figures
from dmdbench.metrics import midtime_differences
from dmdbench.workflows import compare

FRAME_NS = 45_000
FRAMES = 400  # 18 ms


def truth_xy(frames: int = FRAMES) -> np.ndarray:
    """A circle of 20 px around the field centre, one turn per 10 ms."""
    t_ms = (np.arange(frames) + 0.5) * FRAME_NS / 1e6
    phase = 2 * np.pi * t_ms / 10.0
    return np.column_stack([128.5 + 20 * np.cos(phase), 128.5 + 20 * np.sin(phase)])


def truth_t_ms(frames: int = FRAMES) -> np.ndarray:
    return (np.arange(frames) + 0.5) * FRAME_NS / 1e6


def fake_run(pattern_time_us: float, *, median: int = 3, valid_until: int | None = None,
             noise_px: float = 0.5, seed: int = 0, frames: int = FRAMES):
    """What compare.draw and figures.run_track read of a RunResult: the slot schedule, the
    streams near the truth, the filter and the error figures."""
    slot_ns = int(pattern_time_us * 1000)
    m = frames * FRAME_NS // (3 * slot_ns)
    starts = np.arange(3 * m, dtype=np.int64) * slot_ns
    schedule = np.column_stack([starts, starts + slot_ns, np.zeros_like(starts)])
    mid_ns = (schedule[0::3, 0] + schedule[2::3, 1]) / 2
    truth = truth_xy(frames)
    t_frames = (np.arange(frames) + 0.5) * FRAME_NS
    at_mid = np.column_stack([np.interp(mid_ns, t_frames, truth[:, j]) for j in range(2)])
    raw = at_mid + np.random.default_rng(seed).normal(0, noise_px, (m, 2))
    valid = np.ones(m, bool)
    if valid_until is not None:
        valid[valid_until:] = False
    rmse = {"x": 0.4, "y": 0.4, "r": 0.57} if valid.sum() >= 2 else \
        {"x": float("nan"), "y": float("nan"), "r": float("nan"),
         "reason": "1 valid centroid: a tracking error needs two"}
    f = ({"name": "median", "centroids": median, "span_us": median * 3 * pattern_time_us}
         if median > 1 else {"name": "none", "centroids": 1, "span_us": 3 * pattern_time_us})
    return SimpleNamespace(schedule=schedule, valid=valid, centroid=raw, filtered=raw * 1.0,
                           filter=f, errors={"rmse_px": rmse, "rmse_raw_px": rmse},
                           pattern_time_us=float(pattern_time_us),
                           frame_rate_hz=1e9 / (3 * slot_ns), second_order=None)


class FakeSequence:
    source = "circle"
    frame_period_ns = FRAME_NS
    truth_second_moments = None

    def __init__(self, frames: int = FRAMES):
        self.truth_centroid_grid = truth_xy(frames)

    def __len__(self):
        return len(self.truth_centroid_grid)


def two_tracks():
    return figures.run_track(fake_run(45.0)), figures.run_track(fake_run(166.0, median=1))


def point(t_us, enc="dithered", photons=1e3, r=2.0, failed=False):
    """One tradeoff row; ``failed``: the row another module keeps with its reason and no
    figures."""
    row = {"encoding": enc, "photons": photons, "plane_time_us": t_us,
           "pattern_time_us": t_us * (3 if enc == "bitplanes:2" else 1), "gate_delay_us": 0.0,
           "frame_rate_hz": 1e6 / (3 * t_us), "rmse_px": {"x": r, "y": r, "r": r},
           "rmse_raw_px": {"x": r, "y": r, "r": 1.2 * r}, "seeds": 1}
    if failed:
        row.update(rmse_px={"x": None, "y": None, "r": None},
                   rmse_raw_px={"x": None, "y": None, "r": None}, frame_rate_hz=None,
                   reason="one pass of the patterns is longer than the sequence")
    return row


def budget(photons, times, means, seeds=1):
    means = [None if m is None else float(m) for m in means]
    fast_slow = (means[0] / means[-1] if means[0] and means[-1] and len(times) > 1 else None)
    kind = {"rmse_r_mean": means, "rmse_r_std": [0.1 for _ in means]}
    if fast_slow:
        kind["fast_over_slow"] = fast_slow
        kind["winner_plane_time_us"] = times[int(np.nanargmin(_nan(means)))]
    return {"photons": photons, "plane_times_us": list(times), "seeds": seeds,
            "filtered": dict(kind), "raw": dict(kind)}


def _nan(values):
    return np.array([np.nan if v is None else v for v in values], dtype=float)


def report(budgets=(1e3,), times=(44.0, 90.0, 400.0), bench="ideal", failed=()):
    points = [point(t, photons=b, r=1 + i) for b in budgets for i, t in enumerate(times)]
    points += [point(t, failed=True) for t in failed]
    col = {"encoding": "dithered", "gate_delay_us": 0.0, "crossings": {"filtered": [1e4],
                                                                       "raw": []},
           "budgets": [budget(b, times, [1.0 + i for i in range(len(times))])
                       for b in budgets]}
    best = [{**point(times[0], photons=b, r=1.0), "interior": False, "points": len(times)}
            for b in budgets]
    return {"sequence": "circle", "bench_config": bench, "photon_reference_us": 45,
            "config_photons": None, "points": points, "best": {"curves": best},
            "crossover": [col]}


def texts(fig: Figure) -> list[str]:
    """Every string a reader sees: titles, labels, legends, annotations, tick labels."""
    return [t.get_text() for t in fig.findobj(Text) if t.get_text()]


def render(fig: Figure) -> bytes:
    """The PNG bytes: draws every artist, so draw-time errors (log scale of nothing) raise."""
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=40)
    return buf.getvalue()


def sweep_summary(failed: bool = False):
    rows = []
    for t in (45.0, 90.0):
        rows.append({"sequence": "circle", "config": "ideal", "encoding": "dithered",
                     "photons": None, "median": 3, "frame_rate_hz": 1e6 / (3 * t),
                     "rmse_r_mean": None if failed else t / 40, "rmse_r_std": 0.1})
    return rows


# (name, builder(ax) -> Figure, Axes count)
def _builders():
    tracks = list(two_tracks())
    t, xy = truth_t_ms(), truth_xy()
    runs = [("45 µs", tracks[0].t_ms, np.zeros(len(tracks[0].t_ms)), 45.0)]
    two = report(budgets=(1e3, 1e4))
    return [
        ("trajectory", lambda ax: figures.trajectory_figure(xy, tracks, ax), 2),
        ("xy", lambda ax: figures.xy_figure(t, xy, tracks, ax), 5),
        ("error", lambda ax: figures.error_figure(t, xy, tracks, ax), 1),
        ("orientation", lambda ax: figures.orientation_figure(t, None, runs, ax), 1),
        ("tradeoff", lambda ax: figures.tradeoff_figure(report(), ax), 1),
        ("crossover one budget", lambda ax: figures.crossover_figure(report(), ax), 1),
        ("crossover two budgets", lambda ax: figures.crossover_figure(two, ax), 2),
        ("sweep", lambda ax: figures.sweep_figure(sweep_summary(), ax), 1),
    ]


BUILDERS = _builders()


@pytest.mark.parametrize(("name", "build", "n_axes"), BUILDERS, ids=[b[0] for b in BUILDERS])
def test_every_figure_function_returns_a_figure_without_ax(name, build, n_axes):
    fig = build(None)
    assert isinstance(fig, Figure)
    assert len(fig.axes) >= n_axes
    assert render(fig)[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.parametrize(("name", "build", "n_axes"), BUILDERS, ids=[b[0] for b in BUILDERS])
def test_every_figure_function_draws_into_the_axes_it_is_given(name, build, n_axes):
    mine = Figure()
    axes = mine.subplots(1, n_axes, squeeze=False)[0]
    given = axes[0] if n_axes == 1 else list(axes)
    assert build(given) is mine
    assert len(mine.axes) == n_axes  # nothing added beside the caller's Axes
    assert all(a.lines or a.collections or a.texts for a in axes)
    render(mine)


@pytest.mark.parametrize(("name", "build", "n_axes"), BUILDERS, ids=[b[0] for b in BUILDERS])
def test_the_wrong_number_of_axes_is_refused_by_name(name, build, n_axes):
    axes = Figure().subplots(1, n_axes + 1)
    with pytest.raises(ValueError, match=f"must be {n_axes} Axes"):
        build(list(axes))


def test_a_figure_can_sit_in_a_subfigure():
    root = Figure()
    sub = root.subfigures(1, 2)[1]
    assert figures.error_figure(truth_t_ms(), truth_xy(), list(two_tracks()),
                                sub.subplots()) is root


_NO_STATE = textwrap.dedent("""
    import sys, tempfile
    import matplotlib
    matplotlib.use("svg")
    sys.path.insert(0, {tests!r})
    import test_figures as t
    compare = t.compare
    from dmdbench.sequences import load_sequence
    from dmdbench.sequences.preview import write_preview
    out = tempfile.mkdtemp()
    compare.draw(t.FakeSequence(), [t.fake_run(45.0), t.fake_run(166.0, median=1)], out)
    for name, build, n in t.BUILDERS:
        build(None)
    write_preview(load_sequence("static-disk"), out + "/p.png", n_frames=3)
    print(matplotlib.get_backend(), "matplotlib.pyplot" in sys.modules)
""")


def test_no_backend_switch_and_no_pyplot_after_draw_and_every_figure_function(tmp_path):
    """In a fresh interpreter whose backend is svg (an import-time ``matplotlib.use("Agg")``
    or a pyplot import would show here, where the session already imported the library)."""
    from pathlib import Path

    code = _NO_STATE.format(tests=str(Path(__file__).parent))
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=120, cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    assert done.stdout.split()[-2:] == ["svg", "False"]


def test_no_pyplot_figure_is_left_open(tmp_path):
    import matplotlib.pyplot as plt

    before = matplotlib.get_backend()
    compare.draw(FakeSequence(), [fake_run(45.0), fake_run(166.0, median=1)], tmp_path)
    for _, build, _ in BUILDERS:
        build(None)
    assert plt.get_fignums() == []
    assert matplotlib.get_backend() == before


def _line_colors(fig: Figure) -> dict[str, set[str]]:
    """{pattern time "45" / "166": colours of every line that draws that rate's centroids}."""
    out: dict[str, set[str]] = {}
    for ax in fig.axes:
        title = ax.get_title()
        for line in ax.lines:
            label = line.get_label()
            who = re.match(r"(\d+) µs", label) or (re.match(r"(\d+) µs", title)
                                                   if re.match(r"(raw|filtered)", label)
                                                   else None)
            if who:
                out.setdefault(who.group(1), set()).add(to_hex(line.get_color()))
    return out


def test_a_rate_has_one_colour_in_both_fig5_pictures(tmp_path, monkeypatch):
    drawn = {}
    monkeypatch.setattr(figures, "save_png", lambda fig, path: drawn.setdefault(path.name, fig))
    compare.draw(FakeSequence(), [fake_run(45.0), fake_run(166.0, median=1)], tmp_path)
    trajectory = _line_colors(drawn["fig5_trajectory.png"])
    xy = _line_colors(drawn["fig5_xy.png"])
    assert set(trajectory) == set(xy) == {"45", "166"}
    for rate in ("45", "166"):
        assert len(trajectory[rate] | xy[rate]) == 1, rate  # raw, filtered, error: one hue
    assert trajectory["45"] != trajectory["166"]


def test_without_a_mapping_the_figures_agree_on_the_colours_too():
    tracks = list(two_tracks())
    a = _line_colors(figures.trajectory_figure(truth_xy(), tracks))
    b = _line_colors(figures.xy_figure(truth_t_ms(), truth_xy(), tracks))
    assert a == b and len(a["45"]) == 1


@pytest.mark.parametrize("times", [(45.0, 166.0), (166.0, 45.0, 50.0), (45.0,),
                                   (44.0, 60.0, 90.0, 135.0, 166.0, 250.0, 400.0, 650.0,
                                    1000.0, 45.0)])
def test_a_standard_rate_keeps_its_colour_whatever_is_beside_it(times):
    standard = [t for t in times if t in figures._STANDARD_TIMES_US]
    alone = {t: figures.rate_colors([t])[t] for t in standard}
    together = figures.rate_colors(times)
    assert {t: together[t] for t in standard} == alone
    assert len(set(together.values())) == len(times)


@pytest.mark.parametrize("seed", range(4))
def test_the_rates_of_one_picture_never_share_a_colour(seed):
    rng = np.random.default_rng(seed)
    times = list(rng.choice([45.0, 166.0, 44.0, 400.0], 2, replace=False)) + \
        list(np.round(rng.uniform(44, 2000, 14), 1))
    colors = figures.rate_colors(times)
    assert len(set(colors.values())) == len(set(times))


def test_the_default_times_all_have_their_own_colour():
    from dmdbench.workflows.tradeoff import DEFAULT_PLANE_TIMES_US

    standard = set(figures._STANDARD_TIMES_US)
    assert set(compare.DEFAULT_PATTERN_TIMES_US) | set(DEFAULT_PLANE_TIMES_US) <= standard


def test_the_radial_error_is_the_mid_time_error_of_the_metrics():
    r = fake_run(90.0, noise_px=1.0)
    track = figures.run_track(r)
    t, err = figures.radial_error_px(track, truth_t_ms(), truth_xy(), "raw")
    mid_ns = track.t_ms * 1e6
    d = midtime_differences(r.centroid, r.valid, mid_ns, truth_xy(), FRAME_NS)
    np.testing.assert_allclose(err, np.hypot(*d.T), rtol=0, atol=1e-9)
    np.testing.assert_array_equal(t, track.t_ms)


@pytest.mark.parametrize("burst_ms", [2.0, 9.5, 15.0])
def test_the_zoom_goes_where_the_error_is(burst_ms):
    tracks = []
    for t_us in (45.0, 166.0):
        r = fake_run(t_us, noise_px=0.2)
        mid_ms = (r.schedule[0::3, 0] + r.schedule[2::3, 1]) / 2e6
        hit = np.abs(mid_ms - burst_ms) < 0.6
        r.centroid[hit] += 6.0
        r.filtered = r.centroid
        tracks.append(figures.run_track(r))
    lo, hi = figures.error_window_ms(truth_t_ms(), truth_xy(), tracks, zoom_ms=3.0)
    assert hi - lo == pytest.approx(3.0)
    assert lo <= burst_ms <= hi


def test_legends_name_the_stream_and_the_filter():
    with_filter, without = two_tracks()
    assert with_filter.stream_labels() == ("raw, RMSE 0.57 px",
                                           "filtered (median 3 = 405 µs), RMSE 0.57 px")
    assert without.stream_labels() == ("raw (no filter), RMSE 0.57 px", None)
    fig = figures.trajectory_figure(truth_xy(), [with_filter, without])
    legends = [[t.get_text() for t in ax.get_legend().get_texts()] for ax in fig.axes]
    assert legends[0] == ["truth", "raw, RMSE 0.57 px",
                          "filtered (median 3 = 405 µs), RMSE 0.57 px"]
    assert legends[1] == ["truth", "raw (no filter), RMSE 0.57 px"]


def test_compare_pictures_have_no_borrowed_panel_letters_and_no_no_filter(tmp_path,
                                                                          monkeypatch):
    drawn = {}
    monkeypatch.setattr(figures, "save_png", lambda fig, path: drawn.setdefault(path.name, fig))
    compare.draw(FakeSequence(), [fake_run(45.0), fake_run(166.0, median=1)], tmp_path)
    every = [s for fig in drawn.values() for s in texts(fig)]
    assert not [s for s in every if re.search(r"\([a-h]\)", s)]
    assert not [s for s in every if "filtered (no filter)" in s]
    assert any("radial error" in s for s in texts(drawn["fig5_xy.png"]))


def _no_nan(fig: Figure) -> None:
    bad = [s for s in texts(fig) if re.search(r"\b(nan|inf)\b", s, re.IGNORECASE)]
    assert not bad


@pytest.mark.parametrize("valid_until", [0, 1, 2])
def test_one_centroid_or_none_gives_every_compare_picture(tmp_path, valid_until):
    runs = [fake_run(45.0, valid_until=valid_until), fake_run(166.0, median=1)]
    paths = compare.draw(FakeSequence(), runs, tmp_path)
    assert [p.name for p in paths] == list(compare.FIGURES)
    track = figures.run_track(runs[0])
    for fig in (figures.trajectory_figure(truth_xy(), [track]),
                figures.xy_figure(truth_t_ms(), truth_xy(), [track])):
        render(fig)
        _no_nan(fig)


def test_no_run_at_all_still_gives_pictures():
    for fig in (figures.trajectory_figure(truth_xy(), []),
                figures.xy_figure(truth_t_ms(), truth_xy(), [], error_panel=True)):
        render(fig)


@pytest.mark.parametrize("make", [
    lambda: report(failed=(650.0, 1000.0)),
    lambda: {**report(), "points": [point(44.0, failed=True), point(90.0, failed=True)],
             "best": {"curves": []}, "crossover": []},
    lambda: {**report(), "points": [], "best": {"curves": []}, "crossover": []},
    lambda: {**report(), "points": [{**point(44.0), "rmse_px": {"x": 0, "y": 0, "r": 0.0}}]},
], ids=["some rows failed", "all rows failed", "no rows", "all zero (saturated)"])
def test_tradeoff_pictures_of_degenerate_reports(make):
    rep = make()
    for fig in (figures.tradeoff_figure(rep), figures.crossover_figure(rep)):
        render(fig)
        _no_nan(fig)


def test_failed_rows_are_left_out_of_the_tradeoff_picture():
    fig = figures.tradeoff_figure(report(failed=(650.0, 1000.0)))
    xs = np.concatenate([line.get_xdata() for line in fig.axes[0].lines])
    assert np.isfinite(xs).all()
    assert len(fig.axes[0].lines[0].get_xdata()) == 3  # the curve: its three good points


def test_star_labels_give_the_plane_time_and_the_pattern_time_where_it_differs():
    rep = report()
    rep["best"]["curves"].append({**point(90.0, enc="bitplanes:2", r=3.0), "interior": True})
    rep["points"] += [point(t, enc="bitplanes:2", r=3.0) for t in (44.0, 90.0)]
    labels = [t.get_text() for t in figures.tradeoff_figure(rep).axes[0].texts]
    assert "plane 44 µs" in labels
    assert "plane 90 µs (pattern 270 µs)" in labels


def test_crossover_with_one_budget_says_what_it_needs_and_draws_rmse_against_plane_time():
    fig = figures.crossover_figure(report(budgets=(1e3,)))
    assert len(fig.axes) == 1
    ax = fig.axes[0]
    assert "plane time" in ax.get_xlabel()
    assert "fastest / slowest (44 / 400 µs)" in ax.get_xlabel()
    assert "two budgets or more" in fig.get_suptitle()
    assert "shot noise" in ax.get_title() and "ideal bench" in ax.get_title()
    assert len(ax.get_legend().get_texts()) <= 3  # raw, filtered, best


def test_crossover_with_two_budgets_has_a_legend_that_fits():
    times = (44.0, 60.0, 90.0, 135.0, 166.0, 250.0, 400.0, 650.0, 1000.0)
    fig = figures.crossover_figure(report(budgets=(1e3, 1e4), times=times))
    assert len(fig.axes) == 2
    (legend,) = fig.legends
    assert len(legend.get_texts()) == len(times) + 2  # a colour per plane time, two styles
    assert all("ideal" not in ax.get_title() or "shot noise" in ax.get_title()
               for ax in fig.axes)
    render(fig)


def test_crossover_column_whose_ratio_is_missing_says_why():
    rep = report(budgets=(1e3, 1e4))
    for b in rep["crossover"][0]["budgets"]:
        for kind in ("filtered", "raw"):
            b[kind]["rmse_r_mean"][-1] = None
            b[kind].pop("fast_over_slow", None)
    fig = figures.crossover_figure(rep)
    assert any("no fastest / slowest ratio" in t.get_text() for t in fig.axes[1].texts)
    render(fig)


def test_the_cli_files_are_still_written_as_png(tmp_path):
    paths = compare.draw(FakeSequence(), [fake_run(45.0)], tmp_path)
    rep = report(budgets=(1e3, 1e4), failed=(1000.0,))
    paths += [figures.save_png(figures.tradeoff_figure(rep), tmp_path / "tradeoff.png"),
              figures.save_png(figures.crossover_figure(rep), tmp_path / "crossover.png"),
              figures.save_png(figures.sweep_figure(sweep_summary(failed=True)),
                               tmp_path / "summary.png")]
    for p in paths:
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    json.dumps(rep)  # the report is plain data
