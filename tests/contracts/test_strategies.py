"""Pattern strategies moments1 | moments2 | complementary (contracts.patterns.strategies):
their encodings, the guarded second-order DSP, the run-file streams and the cost in rate."""

from __future__ import annotations

import h5py
import numpy as np
import pytest
from dmdbench.contracts import geometry as geo
from dmdbench.contracts.patterns.strategies import (
    CENTRE,
    encoding_name,
    plan_for,
    split_encoding_name,
    strategy_encoding,
)
from dmdbench.controller.dsp import (
    Centroids,
    angle_difference_deg,
    second_moments,
    triple_centroids,
)
from dmdbench.controller.settings import RunSettings
from dmdbench.sequences.measure import lit_bbox, truth_second_moments
from dmdbench.sequences.renderer import render
from dmdbench.sequences.scene import parse_scene

from dmdbench.workflows.run import run_with_controller
from tests.scenes import static_disk

BAR = """
[sequence]
frames = {frames}
frame_period_us = 45
encoding = "binary"

[[objects]]
name = "bar"
shape = "rectangle"
width_px = 47
height_px = 17
rotation_deg = 10
spin_deg_per_ms = 2

[objects.trajectory]
kind = "linear"
start_px = [120, 128.5]
velocity_px_per_ms = [0.3, 0]
"""


def _scene(text):
    return render(parse_scene(text, "test scene"))


@pytest.fixture(scope="module")
def bar():
    return _scene(BAR.format(frames=160))


def _frame(rows, cols):
    f = np.zeros((geo.DMD_ROWS, geo.DMD_COLS))
    f[rows, cols] = 1
    return f


def _readings(plan, frame):
    """One pass's slot readings of a static frame, in display order."""
    return np.array([(frame * plan.planes[plane].astype(np.float64)).sum()
                     for plane, _ in plan.program])


def _moments(plan, frame):
    return (plan.combine @ _readings(plan, frame)) * plan.scale


def test_names_and_choices():
    assert split_encoding_name("dithered") == ("moments1", "dithered")
    assert split_encoding_name("moments2+grey") == ("moments2", "grey")
    assert encoding_name("moments1", "bitplanes:2") == "bitplanes:2"
    with pytest.raises(ValueError, match="moments1, moments2, complementary"):
        encoding_name("moments3")
    with pytest.raises(ValueError, match="dithered or grey"):
        encoding_name("complementary", "bitplanes:2")


@pytest.mark.parametrize("name", ["moments2+grey", "complementary+grey"])
def test_grey_strategies_reconstruct_exact_moments(name):
    frame = _frame(slice(300, 340), slice(400, 500))
    x3, y3 = geo.moment_axes_thirds()
    x, y = (x3 / 3.0)[None, :], (y3 / 3.0)[:, None]
    want = [frame.sum(), (frame * x).sum(), (frame * y).sum(),
            (frame * (x - CENTRE) ** 2).sum(), (frame * (y - CENTRE) ** 2).sum(),
            (frame * (x - CENTRE) * (y - CENTRE)).sum()]
    got = _moments(plan_for(name), frame)
    np.testing.assert_allclose(got, want[:len(got)], rtol=1e-12)


def test_complementary_cancels_a_background_and_scales_out_leakage():
    plan = strategy_encoding("complementary", "dithered")
    assert plan.pattern_count == 3 and len(plan.program) == 6
    np.testing.assert_allclose(plan.combine.sum(axis=1), 0.0, atol=1e-12)
    frame = _frame(slice(200, 260), slice(300, 330))
    readings = _readings(plan, frame)
    leak = 0.01
    leaky = (1 - leak) * readings + leak * frame.sum() + 1234.5  # off mirrors and background
    a = triple_centroids(plan.combine @ readings, plan.scale).xy
    b = triple_centroids(plan.combine @ leaky, plan.scale).xy
    np.testing.assert_allclose(a, b, rtol=1e-12)


def _sm(cov, m00=1000.0, xy=(100.0, 90.0)):
    """second_moments of one pass with the given central (var_x, var_y, cov)."""
    dx, dy = xy[0] - CENTRE, xy[1] - CENTRE
    about = np.array([cov[0] + dx * dx, cov[1] + dy * dy, cov[2] + dx * dy]) * m00
    moments = np.concatenate([[m00, xy[0] * m00, xy[1] * m00], about])[None]
    cents = Centroids(np.array([xy]), np.array([True]), np.array([m00]))
    return second_moments(moments, cents, CENTRE)


def test_orientation_axes_and_the_guards():
    ok = _sm((100.0, 25.0, 0.0))
    assert ok.orientation_deg[0] == 0.0 and ok.orientation_valid[0]
    np.testing.assert_allclose(ok.axes_px[0], [20.0, 10.0])
    vertical = _sm((25.0, 100.0, 0.0))
    assert vertical.orientation_deg[0] == 90.0  # (−90, 90]
    diag = _sm((50.0, 50.0, -30.0))
    np.testing.assert_allclose(diag.orientation_deg[0], -45.0)
    round_ = _sm((50.0, 50.0, 0.0))  # a disk: orientation undefined, axes known
    assert np.isnan(round_.orientation_deg[0]) and not round_.orientation_valid[0]
    assert round_.axes_valid[0] and np.all(np.isfinite(round_.axes_px[0]))
    point = _sm((0.0, 0.0, 0.0))  # one mirror: no extent
    assert not point.axes_valid[0] and np.all(np.isnan(point.axes_px[0]))
    not_pd = _sm((10.0, 10.0, 20.0))  # noise: |cov| > sqrt(var_x var_y)
    assert not not_pd.axes_valid[0] and np.isnan(not_pd.orientation_deg[0])


def test_hard_cases_through_the_grey_patterns():
    plan = plan_for("moments2+grey")
    one_mirror = _frame(slice(400, 401), slice(500, 501))
    disk_rows, disk_cols = np.mgrid[0:geo.DMD_ROWS, 0:geo.DMD_COLS]
    disk = ((disk_rows - 384.5) ** 2 + (disk_cols - 511.5) ** 2 < 30**2).astype(float)
    edge = _frame(slice(100, 130), slice(geo.COL0 - 20, geo.COL0 + 40))  # half off the field
    for frame, axes_ok, orient_ok in ((one_mirror, False, False), (disk, True, False),
                                      (edge, True, True)):
        m = _moments(plan, frame)[None]
        cents = triple_centroids(m, np.ones(6))
        sm = second_moments(m, cents, CENTRE)
        assert sm.axes_valid[0] == axes_ok and sm.orientation_valid[0] == orient_ok
        assert np.isnan(sm.orientation_deg[0]) != orient_ok


def test_truth_second_moments_match_the_frames(bar):
    frames = bar.frames[:3]
    got = truth_second_moments(frames, bar.packing, lit_bbox(frames, bar.packing))
    np.testing.assert_array_equal(got, bar.truth_second_moments[:3])
    x3, y3 = geo.moment_axes_thirds()
    f = bar.frame(0).astype(float)
    x, y = (x3 / 3.0)[None, :], (y3 / 3.0)[:, None]
    xc, yc = (f * x).sum() / f.sum(), (f * y).sum() / f.sum()
    np.testing.assert_allclose(got[0], [(f * (x - xc) ** 2).sum() / f.sum(),
                                        (f * (y - yc) ** 2).sum() / f.sum(),
                                        (f * (x - xc) * (y - yc)).sum() / f.sum()], rtol=1e-9)


def test_old_sequence_files_load_and_new_ones_keep_the_second_moments(bar, tmp_path):
    from dmdbench.sequences.sequence_file import read_sequence, write_sequence

    path = tmp_path / "bar.h5"
    write_sequence(path, bar)
    with h5py.File(path, "r") as f:
        assert f["truth/second_moments"].shape == (len(bar), 3)
    np.testing.assert_array_equal(read_sequence(path).truth_second_moments,
                                  bar.truth_second_moments)
    with h5py.File(path, "r+") as f:
        del f["truth/second_moments"]  # an old file: measured from the frames
    np.testing.assert_array_equal(read_sequence(path).truth_second_moments,
                                  bar.truth_second_moments)


def test_moments2_tracks_a_slowly_turning_bar_through_the_controller(bar, tmp_path):
    out = tmp_path / "m2.h5"
    r = run_with_controller(bar, 45, out,
                            settings=RunSettings(strategy="moments2", encoding="grey", median=1))
    assert r.strategy == "moments2" and r.frame_rate_hz == pytest.approx(1e9 / (9 * 45_000))
    assert r.errors["orientation_rmse_deg"] < 0.5
    assert r.errors["orientation_valid_frames"] == len(r.valid)
    with h5py.File(out, "r") as f:
        m = len(f["centroid"])
        assert f["orientation_deg"].shape == (m,) and f["axes_px"].shape == (m, 2)
        assert f["orientation_valid"][()].all()
        d = angle_difference_deg(f["orientation_deg"][()], f["truth_orientation_deg"][()])
        assert np.sqrt(np.mean(d**2)) < 0.5
        assert len(f["schedule"]) == 9 * m  # S1-S3 and two planes of each of S4-S6
        np.testing.assert_allclose(np.median(f["axes_px"][()], axis=0), [27.1, 9.8], atol=0.3)


def test_moments2_dithered_on_the_turning_bar_at_45_us(bar):
    """The must-show: dithered (binary) patterns at 45 µs on the ideal bench."""
    r = run_with_controller(bar, 45, None, settings=RunSettings(strategy="moments2", median=1))
    assert r.errors["orientation_rmse_deg"] < 1.5
    assert r.errors["orientation_valid_frames"] == len(r.valid) > 10


def test_moments2_program_is_symmetric_about_s1():
    plan = strategy_encoding("moments2", "dithered")
    assert len(plan.program) == 9 and plan.program[4] == (0, 1) and plan.combine.shape == (6, 9)
    mid = np.arange(9) - 4
    for row in plan.combine[3:5]:
        assert row @ mid == 0  # each pair's mean time is the pass's middle


def test_moments1_files_keep_their_streams_and_empty_second_order_ones(bar, tmp_path):
    out = tmp_path / "m1.h5"
    r = run_with_controller(bar, 45, out, settings=RunSettings(median=1))
    assert "orientation_rmse_deg" not in r.errors and r.second_order is None
    with h5py.File(out, "r") as f:
        assert len(f["orientation_deg"]) == 0 and len(f["centroid"]) == len(r.valid)


def test_complementary_halves_the_rate_and_tracks(bar):
    one = run_with_controller(bar, 45, None, settings=RunSettings(median=1))
    two = run_with_controller(bar, 45, None,
                              settings=RunSettings(strategy="complementary", median=1))
    assert two.frame_rate_hz == pytest.approx(one.frame_rate_hz / 2)
    assert two.errors["rmse_window_px"]["r"] < 0.5


def test_complementary_over_ptys_equals_the_emulated_instruments(bar):
    from dmdbench.bench.serve import serve

    short = _scene(BAR.format(frames=40))
    emulated = run_with_controller(short, 45, None,
                                   settings=RunSettings(strategy="complementary", median=1))
    with serve("pty", backend="numpy") as bench:
        served = run_with_controller(short, 45, None,
                                     settings=RunSettings(strategy="complementary", median=1),
                                     hardware=bench.hardware_spec)
    assert len(served.valid) == len(emulated.valid) > 0
    np.testing.assert_allclose(served.centroid, emulated.centroid, rtol=1e-12, atol=1e-12)


def _bright_room(tmp_path):
    """The ideal bench with strong stray light (400 pe/µs) and DMD 2 off-state leakage
    (contrast 200), object flux 1 pe/mirror/µs, and no correction."""
    from dmdbench.bench.config import CONFIGS_DIR, load_config

    text = (CONFIGS_DIR / "ideal.toml").read_text()
    for old, new in (('name = "ideal"', 'name = "bright-room"'),
                     ('flux_pe_per_mirror_us = "none"', "flux_pe_per_mirror_us = 1.0"),
                     ("ambient_background_pe_per_us = 0.0", "ambient_background_pe_per_us = 400.0"),
                     ("[pattern_dmd]\ncontrast_ratio = inf",
                      "[pattern_dmd]\ncontrast_ratio = 200.0")):
        assert old in text
        text = text.replace(old, new)
    path = tmp_path / "bright-room.toml"
    path.write_text(text)
    return load_config(path)


def test_complementary_removes_the_background_bias_that_moments1_shows(bar, tmp_path):
    cfg = _bright_room(tmp_path)
    bias = {}
    for strategy in ("moments1", "complementary"):
        r = run_with_controller(bar, 45, None, settings=RunSettings(strategy=strategy, median=1),
                                config=cfg, seed=3)
        d = r.centroid[r.valid] - r.truth[r.valid]
        bias[strategy] = float(np.hypot(*d.mean(axis=0)))
    assert bias["moments1"] > 10.0  # pulled towards (N, N) by b in every slot
    assert bias["complementary"] < 0.05 * bias["moments1"]


def test_compare_draws_the_angle_against_time_and_records_the_strategy(tmp_path):
    from dmdbench.cli import main as cli

    scene = tmp_path / "bar.toml"
    scene.write_text(BAR.format(frames=60))
    out = tmp_path / "cmp"
    assert cli(["compare", "--sequence", str(scene), "--patterns", "moments2",
                "--pattern-time-us", "45", "-o", str(out)]) == 0
    assert (out / "orientation.png").stat().st_size > 0
    with h5py.File(out / "run_45us.h5", "r") as f:
        assert 'strategy = "moments2"' in f["config"][()].decode()
        assert len(f["orientation_deg"]) == len(f["centroid"]) > 0


def test_cli_refuses_an_unknown_strategy_and_a_strategy_encoding_mismatch(tmp_path, capsys):
    from dmdbench.cli import main as cli

    with pytest.raises(SystemExit) as exit_:
        cli(["run", "--patterns", "moments3", "-o", str(tmp_path / "r.h5")])
    assert exit_.value.code == 2
    assert cli(["run", "--patterns", "moments2", "--encoding", "bitplanes:2",
                "-o", str(tmp_path / "r.h5")]) == 2
    assert "dithered or grey" in capsys.readouterr().err


DISK = static_disk(30, 10, (128.5, 128.5))


def test_a_small_disk_gets_no_angle_even_where_dithering_makes_it_look_elongated():
    disk = _scene(DISK)
    for encoding in ("dithered", "grey"):
        settings = RunSettings(strategy="moments2", encoding=encoding, median=1)
        r = run_with_controller(disk, 45, None, settings=settings)
        so = r.second_order
        assert len(r.valid) > 0 and r.valid.all()
        assert not so["orientation_valid"].any() and np.isnan(so["orientation_deg"]).all()
        assert np.isnan(so["truth_orientation_deg"]).all()  # the truth is round too
        assert np.isfinite(so["axes_px"]).all()  # its size is still reported
    np.testing.assert_allclose(so["axes_px"], 10.0, atol=0.2)  # grey: radius 10 px
