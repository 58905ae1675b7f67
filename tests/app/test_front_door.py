"""The Python front door (``import dmdbench as db``): the same runs as the command line,
results a notebook holds, scenes in code checked like TOML."""

from __future__ import annotations

import pydoc

import h5py
import matplotlib
import numpy as np
import pytest

import dmdbench as db
from dmdbench.cli import main as cli
from tests.paths import REPO_ROOT


@pytest.fixture(scope="module")
def fig5():
    return db.load_sequence("fig5")


@pytest.fixture(scope="module")
def fig5_run(fig5, tmp_path_factory):
    out = tmp_path_factory.mktemp("front") / "run.h5"
    return db.run(fig5, pattern_time_us=45, out=out)


def test_the_exports_are_there_and_listed():
    for name in ("load_sequence", "write_sequence", "run", "compare", "tradeoff", "sweep",
                 "read_run", "open_hardware", "selftest", "plan", "RunSettings", "RunResult",
                 "Run", "Comparison", "Tradeoff", "SweepResult", "TrackingError", "Scene",
                 "Disk", "Circle", "SceneError"):
        assert name in dir(db)
        assert getattr(db, name) is not None
    assert callable(db.run) and callable(db.compare) and callable(db.tradeoff)
    assert isinstance(db.__version__, str) and db.__version__
    with pytest.raises(AttributeError):
        db.no_such_name  # noqa: B018


def test_run_gives_the_cli_run_to_the_bit(fig5_run, tmp_path):
    path = tmp_path / "cli.h5"
    assert cli(["run", "--sequence", "fig5", "--pattern-time-us", "45", "-o", str(path)]) == 0
    from_cli = db.read_run(path)
    assert fig5_run.rmse_px.r == from_cli.rmse_px.r
    assert fig5_run.rmse_raw_px == from_cli.rmse_raw_px
    assert round(fig5_run.rmse_px.r, 3) == 1.260  # the README's filtered r at 45 µs
    with h5py.File(path, "r") as f:
        t_ns = f["centroid_time_ns"][()]
    t = fig5_run.to_xarray()["time"].values
    assert np.all(np.diff(t) > 0)
    np.testing.assert_array_equal(t, t_ns * 1e-9)


def test_a_run_file_reads_back_with_the_same_figures(fig5_run):
    back = db.read_run(fig5_run.path)
    assert back.rmse_px == fig5_run.rmse_px and back.rmse_raw_px == fig5_run.rmse_raw_px
    np.testing.assert_array_equal(back.centroid, fig5_run.centroid)
    np.testing.assert_array_equal(back.t_s, fig5_run.t_s)
    assert back.status == "complete"


def test_an_old_run_file_gets_its_centroid_times_computed(fig5_run, tmp_path):
    import shutil

    old = tmp_path / "old.h5"
    shutil.copy(fig5_run.path, old)
    with h5py.File(old, "r+") as f:
        del f["centroid_time_ns"]
    back = db.read_run(old)
    np.testing.assert_array_equal(back.t_s, fig5_run.t_s)
    w = fig5_run.schedule.reshape(-1, 3, 3)
    np.testing.assert_array_equal(back.centroid_time_ns, (w[:, 0, 0] + w[:, -1, 1]) // 2)


def test_the_xarray_and_pandas_views(fig5_run):
    ds = fig5_run.to_xarray()
    assert set(ds.data_vars) >= {"x", "y", "x_filtered", "y_filtered", "x_true", "y_true",
                                 "valid", "reason"}
    assert ds.sizes["centroid"] == len(fig5_run.valid) == 536
    assert ds.attrs["strategy"] == "moments1" and ds.attrs["encoding"] == "dithered"
    assert ds.attrs["plane_time_us"] == 45.0 and ds.attrs["bench_config"] == "ideal"
    np.testing.assert_array_equal(ds["x_filtered"].values, fig5_run.centroid_filtered[:, 0])
    df = fig5_run.to_dataframe()
    assert df.index.name == "time" and len(df) == 536
    assert all(isinstance(v, str | int | float) for v in ds.attrs.values())


def test_the_repr_is_one_short_line(fig5_run):
    text = repr(fig5_run)
    assert "\n" not in text and len(text) < 300
    assert "536/536 valid" in text and "1.260" in text


def test_a_plot_is_a_figure_and_leaves_the_backend_alone(fig5_run):
    from matplotlib.figure import Figure

    backend = matplotlib.get_backend()
    fig = fig5_run.plot()
    assert isinstance(fig, Figure) and fig.axes
    ax = Figure().subplots()
    assert fig5_run.plot(ax=ax) is ax.figure
    assert matplotlib.get_backend() == backend


def test_the_live_hook_sees_every_centroid(fig5):
    blocks = []
    r = db.run(fig5, 45, on_block=blocks.append)
    assert blocks and all(isinstance(b, db.Block) for b in blocks)
    np.testing.assert_array_equal(np.concatenate([b.centroid for b in blocks]), r.centroid)
    np.testing.assert_array_equal(np.concatenate([b.t_s for b in blocks]), r.t_s)
    np.testing.assert_array_equal(np.concatenate([b.centroid_filtered for b in blocks]),
                                  r.centroid_filtered)


def test_settings_are_one_validated_object(fig5):
    s = db.RunSettings(median=1)
    r = db.run(fig5, 45, settings=s)
    assert r.settings is s and r.filter["name"] == "none"
    assert r.rmse_px == r.rmse_raw_px  # no filter: the filtered stream is the raw one
    for bad in ({"median": 0}, {"median": 3, "median_us": 100}, {"strategy": "moments3"},
                {"encoding": "bitplanes:9"}, {"gate_delay_us": -1.0},
                {"deconvolve_tau_us": 0.0}, {"deconvolve_tau_us": float("inf")},
                {"background": "nonsense"},
                {"strategy": "moments2", "encoding": "bitplanes:2"}):
        with pytest.raises(ValueError):
            db.RunSettings(**bad)
    assert db.RunSettings().median_filter() == {"median_us": 400.0}


@pytest.mark.parametrize("seed", [True, False, 1.0, 2.5, -1, "3", None])
def test_a_seed_is_an_integer_at_least_zero_as_the_cli_takes_it(fig5, seed):
    """The front door's seed is --seed's: an integer >= 0; a bool, a float, a negative number
    or a text is refused (before, int(seed) ran True as seed 1 and 2.5 as 2)."""
    with pytest.raises(ValueError, match="seed must be an integer >= 0"):
        db.run(fig5, 45, seed=seed)
    with pytest.raises(ValueError, match="seed must be an integer >= 0"):
        db.open_hardware("emulated://", seed=seed)


def test_a_numpy_integer_seed_is_taken(fig5):
    assert db.run(fig5, 45, seed=np.int64(0)).rmse_px == db.run(fig5, 45, seed=0).rmse_px


def test_docstrings_have_numpydoc_sections():
    for fn in (db.run, db.compare, db.tradeoff, db.read_run, db.load_sequence,
               db.open_hardware):
        text = pydoc.render_doc(fn, renderer=pydoc.plaintext)
        assert "Parameters" in text and "Returns" in text, fn.__name__
    assert "Examples" in pydoc.render_doc(db.run, renderer=pydoc.plaintext)


@pytest.mark.parametrize("make, field", [
    (lambda: db.Disk(radius_px=-5), "radius_px"),
    (lambda: db.Disk(radius_px=float("nan")), "radius_px"),
    (lambda: db.Rectangle(width_px=3, height_px=0), "height_px"),
    (lambda: db.Ellipse(a_px=2, b_px=1e9), "b_px"),
    (lambda: db.Circle(center_px=(128, 128), radius_px=10, period_us=-1), "period_us"),
    (lambda: db.Circle(center_px=(128, 128), radius_px=10, period_us=1000,
                       direction="clockwise"), "direction"),
    (lambda: db.Linear(start_px=(1,), velocity_px_per_ms=(0, 0)), "start_px"),
    (lambda: db.Vibration(amplitude_px=-1, period_us=100), "amplitude_px"),
    (lambda: db.SceneObject(db.Disk(3), db.Static((128, 128)), brightness=2), "brightness"),
    (lambda: db.SceneObject("disk", db.Static((128, 128))), "shape"),
    (lambda: db.Scene(frames=0, frame_period_ns=45_000,
                      objects=(db.SceneObject(db.Disk(3), db.Static((128, 128))),)), "frames"),
    (lambda: db.Scene(frames=10, frame_period_ns=45_000, objects=()), "objects"),
    (lambda: db.Scene(frames=10, frame_period_ns=45_000, supersample=17,
                      objects=(db.SceneObject(db.Disk(3), db.Static((128, 128))),)),
     "supersample"),
    (lambda: db.Scene(frames=10, frame_period_ns=45_000,
                      objects=(db.SceneObject(db.Disk(3), db.Static((128, 128)),
                                              brightness=0.2),)), "brightness"),
])
def test_scenes_in_code_are_checked_like_toml(make, field):
    with pytest.raises(db.SceneError) as err:
        make()
    assert field in err.value.field
    assert isinstance(err.value, ValueError)


def test_the_same_error_from_toml_and_from_python(tmp_path):
    toml = tmp_path / "bad.toml"
    toml.write_text('[sequence]\nframes = 5\n[[objects]]\nshape = "disk"\nradius_px = -5\n'
                    '[objects.trajectory]\nkind = "static"\nposition_px = [128, 128]\n')
    with pytest.raises(db.SceneError) as from_toml:
        db.load_sequence(toml)
    with pytest.raises(db.SceneError) as from_python:
        db.Disk(radius_px=-5)
    assert from_toml.value.message == from_python.value.message
    assert from_toml.value.field == "objects[0].radius_px"


def test_a_scene_in_toml_and_in_python_render_alike(tmp_path):
    toml = tmp_path / "scene.toml"
    toml.write_text('[sequence]\nframes = 40\nframe_period_us = 45\n'
                    '[[objects]]\nshape = "ellipse"\na_px = 7\nb_px = 3\nrotation_deg = 20\n'
                    'spin_deg_per_ms = 30\n'
                    '[objects.trajectory]\nkind = "circle"\ncenter_px = [120, 130]\n'
                    'radius_px = 40\nperiod_us = 1800\ndirection = "cw"\n'
                    '[objects.vibration]\namplitude_px = 2\nperiod_us = 300\n')
    scene = db.Scene(frames=40, frame_period_ns=45_000, objects=(db.SceneObject(
        db.Ellipse(a_px=7, b_px=3), db.Circle(center_px=(120, 130), radius_px=40,
                                              period_us=1800, direction="cw"),
        rotation_deg=20, spin_deg_per_ms=30,
        vibration=db.Vibration(amplitude_px=2, period_us=300)),))
    a, b = db.load_sequence(toml), db.load_sequence(scene)
    np.testing.assert_array_equal(a.truth_centroid_grid, b.truth_centroid_grid)
    np.testing.assert_array_equal(a.bbox, b.bbox)
    for k in (0, 17, 39):
        np.testing.assert_array_equal(a.frame(k), b.frame(k))
    assert np.ptp(a.truth_centroid_grid[:, 0]) > 10  # it moves


def test_compare_and_tradeoff_give_results_with_tables(fig5):
    c = db.compare(fig5, (45, 166))
    assert [r.pattern_time_us for r in c.runs] == [45.0, 166.0]
    df = c.to_dataframe()
    assert list(df.index) == [45.0, 166.0] and df.loc[45.0, "rmse_px_r"] == c.runs[0].rmse_px.r
    assert "—" not in c.table() and "nan" not in c.table()
    t = db.tradeoff(fig5, plane_times_us=(45, 90), encodings=("dithered",), photons=(None,))
    assert len(t.points) == 2 and len(t.to_dataframe()) == 2
    assert "nan" not in t.table()


def test_the_python_tutorial_runs_as_written(tmp_path, monkeypatch):
    """docs/python.md's ```python blocks, in order, in one namespace."""
    import re

    text = (REPO_ROOT / "docs" / "python.md").read_text("utf-8")
    blocks = re.findall(r"```python\n(.*?)```", text, flags=re.S)
    assert len(blocks) >= 6
    monkeypatch.chdir(tmp_path)
    namespace: dict = {}
    for block in blocks:
        exec(compile(block, "docs/python.md", "exec"), namespace)  # noqa: S102
