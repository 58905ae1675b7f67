"""moments2's orientation guard against motion within a pass (issue 27, orientation): the
derived bound (controller.dsp.motion_anisotropy), its inputs (pass_times, pair_speeds) and
the runs it must and must not change (docs/strategies.md, "Motion within a pass").

What it expects: moments2's motion bound against exact passes of moving, accelerating and
brightening point clouds (the change within the bound, the bound within 10× of it); fig5 no
pass oriented, the turning and spinning bars as before
"""

from __future__ import annotations

import numpy as np
import pytest
from dmdbench.contracts import geometry as geo
from dmdbench.contracts.patterns.strategies import CENTRE, HALF, strategy_encoding
from dmdbench.controller.dsp import (
    NO_AXES,
    ORIENTATION_REASONS,
    ORIENTED,
    ROUND,
    WITHIN_MOTION,
    Centroids,
    central_from_origin,
    light_anisotropy,
    motion_anisotropy,
    pair_speeds,
    pass_times,
    second_moments,
)
from dmdbench.controller.settings import RunSettings
from dmdbench.sequences.renderer import render
from dmdbench.sequences.scene import parse_scene
from dmdbench.sequences.sequence_file import PRESETS_DIR

from dmdbench.workflows.run import run_with_controller
from tests.paths import TESTS

PRESETS = PRESETS_DIR  # the installed package's presets (the wheel's layout too)
N = geo.GRID_N

FAST_DISK = """
[sequence]
frames = 400
frame_period_us = 45
encoding = "binary"

[[objects]]
name = "disk"
shape = "disk"
radius_px = 10

[objects.trajectory]
kind = "circle"
center_px = [150, 115]
radius_px = 40
period_us = 6000
"""

SLOW_ELLIPSE = """
[sequence]
frames = 400
frame_period_us = 45
encoding = "binary"

[[objects]]
name = "ellipse"
shape = "ellipse"
a_px = 20
b_px = 9
rotation_deg = -30
spin_deg_per_ms = 3

[objects.trajectory]
kind = "linear"
start_px = [100, 150]
velocity_px_per_ms = [2, -1]
"""


def _run(text_or_preset: str, encoding: str = "dithered"):
    text = (PRESETS / f"{text_or_preset}.toml").read_text() \
        if "\n" not in text_or_preset else text_or_preset
    seq = render(parse_scene(text, "test scene"))
    return run_with_controller(seq, 45, None, settings=RunSettings(
        strategy="moments2", encoding=encoding, median=1))


# the analytic patterns of moments2's planes, in its plane order (contracts.patterns.strategies)
def _pattern(plane, x, y):
    u, v = (x - CENTRE) / HALF, (y - CENTRE) / HALF
    return [np.ones_like(x), x / N, y / N, u * u, u * u, v * v, v * v,
            ((u + v) / 2) ** 2, ((u + v) / 2) ** 2][plane]


def _pass_of(cloud, xc, v, a):
    """One pass of moments2's program (dithered scale, exact weights) over a rigid point
    cloud whose centroid moves by v·t + a·t²/2 at slot time t (slots from the middle)."""
    plan = strategy_encoding("moments2", "dithered")
    t = np.arange(len(plan.program)) - (len(plan.program) - 1) / 2
    readings = []
    for (plane, _), ts in zip(plan.program, t, strict=True):
        shift = np.asarray(xc) + np.asarray(v) * ts + np.asarray(a) * ts**2 / 2
        readings.append(_pattern(plane, cloud[:, 0] + shift[0], cloud[:, 1] + shift[1]).sum())
    readings = np.asarray(readings)
    return readings, (plan.combine @ readings) * plan.scale, plan


def test_pass_times_of_the_symmetric_program():
    times = pass_times(strategy_encoding("moments2", "dithered").combine)
    # S4a S5a S6a S2 S1 S3 S6b S5b S4b: S2 at −1, S3 at +1, the pairs at ±4, ±3, ±2
    assert (times.x, times.y, times.t20, times.t02, times.t11) == (-1.0, 1.0, 4.0, 3.0, 2.0)


@pytest.mark.parametrize("seed", range(6))
def test_the_bound_holds_the_motion_error_of_an_exact_pass(seed):
    """Exact weights, a rigid body moving and accelerating within the pass: the change the
    motion makes in (μ20 − μ02)/2 and μ11 is within B, and B is not loose by orders."""
    rng = np.random.default_rng(seed)
    cloud = rng.normal(size=(400, 2)) * [6.0, 2.5]
    angle = rng.uniform(0, np.pi)
    rot = np.array([[np.cos(angle), -np.sin(angle)], [np.sin(angle), np.cos(angle)]])
    cloud = (cloud - cloud.mean(axis=0)) @ rot.T
    true = np.cov(cloud.T, bias=True)
    worst = 0.0
    for _ in range(40):
        xc = CENTRE + rng.uniform(-60, 60, 2)
        v, a = rng.uniform(-2, 2, 2), rng.uniform(-0.4, 0.4, 2)
        _, moments, plan = _pass_of(cloud, xc, v, a)
        cents = Centroids(xy=(moments[1:3] / moments[0])[None], valid=np.array([True]),
                          m00=moments[:1])
        cov = second_moments(moments[None], cents, CENTRE).covariance[0]
        if not np.all(np.isfinite(cov)):
            continue
        d20, d02, d11 = cov - [true[0, 0], true[1, 1], true[0, 1]]
        change = np.hypot((d20 - d02) / 2, d11)
        bound = motion_anisotropy(cents.xy, np.abs(v)[None], np.abs(a)[None], CENTRE,
                                  pass_times(plan.combine))[0]
        assert change <= bound * (1 + 1e-9) + 1e-9
        worst = max(worst, change / bound)
    assert worst > 0.1  # a bound, but not a vacuous one


@pytest.mark.parametrize("seed", range(4))
def test_the_light_bound_holds_a_body_whose_light_changes_between_slots(seed):
    """A static body whose light differs slot to slot by up to 2 % (a rasterised shape's
    area jumping frame to frame): the change in the anisotropy is within light_anisotropy's
    bound, fed the slots' light as the pipeline measures it (each row's positive weights)."""
    rng = np.random.default_rng(seed)
    cloud = rng.normal(size=(400, 2)) * [7.0, 3.0]
    cloud -= cloud.mean(axis=0)
    true = np.cov(cloud.T, bias=True)
    worst = 0.0
    for _ in range(20):
        xc = CENTRE + rng.uniform(-80, 80, 2)
        readings, _, plan = _pass_of(cloud, xc, (0.0, 0.0), (0.0, 0.0))
        light = 1 + rng.uniform(-0.02, 0.02, len(readings))
        moments = (plan.combine @ (readings * light)) * plan.scale
        cents = Centroids(xy=(moments[1:3] / moments[0])[None], valid=np.array([True]),
                          m00=moments[:1])
        about = moments[3:6] / moments[0]
        d20, d02, d11 = (central_from_origin(cents.xy, about[None], CENTRE)[0]
                         - [true[0, 0], true[1, 1], true[0, 1]])
        rows = np.clip(plan.combine[1:6], 0.0, None)
        change = np.abs((rows / rows.sum(axis=1, keepdims=True)) @ light / light[4] - 1)
        bound = light_anisotropy(about[None], cents.xy, change[None], CENTRE)[0]
        assert np.hypot((d20 - d02) / 2, d11) <= bound
        worst = max(worst, np.hypot((d20 - d02) / 2, d11) / bound)
    assert worst > 0.1


def test_pair_speeds_read_a_steady_motion_from_the_pass_itself():
    cloud = np.random.default_rng(1).normal(size=(300, 2)) * 4
    cloud -= cloud.mean(axis=0)
    readings, moments, plan = _pass_of(cloud, (150.0, 100.0), (0.8, -0.5), (0.0, 0.0))
    cents = Centroids(xy=(moments[1:3] / moments[0])[None], valid=np.array([True]),
                      m00=moments[:1])
    speed = pair_speeds(readings[None], plan.combine, plan.scale, cents, CENTRE)[0]
    # exact up to the centroid's own shift (S2 at −1, S3 at +1): |v|·|X|/|X − v·t_x|
    x_arm, y_arm = np.abs(cents.xy[0] - CENTRE)
    np.testing.assert_allclose(speed, [0.8 * (150 - CENTRE) / x_arm,
                                       0.5 * (CENTRE - 100) / y_arm], rtol=1e-9)


def test_second_moments_names_why_a_pass_has_no_orientation():
    cov = np.array([[100.0, 25.0, 0.0], [50.0, 50.0, 0.0], [0.0, 0.0, 0.0], [100.0, 25.0, 0.0]])
    xy = np.full((4, 2), CENTRE)
    moments = np.column_stack([np.ones(4), xy, cov])  # about c at the centroid: a = μ
    cents = Centroids(xy=xy, valid=np.ones(4, bool), m00=np.ones(4))
    bound = np.array([0.0, 0.0, 0.0, 40.0])  # λ1 − λ2 = 75 <= 2·40: within the motion
    sm = second_moments(moments, cents, CENTRE, motion_px2=bound)
    assert sm.orientation_valid.tolist() == [True, False, False, False]
    assert sm.orientation_reason.tolist() == [ORIENTED, ROUND, NO_AXES, WITHIN_MOTION]
    assert ORIENTATION_REASONS[WITHIN_MOTION] == "within motion"
    assert np.isfinite(sm.axes_px[3]).all()  # its size is still reported


@pytest.mark.parametrize("encoding", ["dithered", "grey"])
def test_fig5_under_moments2_flags_no_pass_oriented(encoding):
    """The must-show: the fast round disk (whose slots see different frames) gets no angle;
    before the guard 21 (dithered) and 35 (grey) of 178 passes had one, at random."""
    r = _run("fig5", encoding)
    assert len(r.valid) == 178 and r.valid.all()
    assert not r.second_order["orientation_valid"].any()
    assert np.isnan(r.second_order["orientation_deg"]).all()


def test_a_fast_disk_on_a_circle_gets_no_angle():
    r = _run(FAST_DISK)
    assert r.valid.all() and not r.second_order["orientation_valid"].any()


def test_the_turning_bar_keeps_its_orientation_and_every_pass():
    r = _run("turning-bar")
    assert r.errors["orientation_valid_frames"] == len(r.valid) == 44
    assert r.errors["orientation_rmse_deg"] == pytest.approx(1.103, abs=0.01)  # as before


def test_a_slow_ellipse_stays_oriented():
    r = _run(SLOW_ELLIPSE)
    assert len(r.valid) == 44
    assert r.errors["orientation_valid_frames"] >= 43  # one pass: no axes (dithering), as before
    assert r.errors["orientation_rmse_deg"] < 5.0


def test_the_held_out_off_centre_bar_as_it_stands():
    """Issue 27's held-out case (tests/orientation_off_centre_bar.toml): every pass keeps its
    orientation under the guard, 2.34° RMS at 2469 Hz: above the issue's 1.0° (not reached:
    docs/strategies.md, "Off the field's centre"), pinned so a change shows."""
    r = _run((TESTS / "orientation_off_centre_bar.toml").read_text())
    assert len(r.valid) == 44 and r.valid.all()
    assert r.frame_rate_hz == pytest.approx(1e9 / (9 * 45_000))
    assert r.errors["orientation_valid_frames"] == 44
    assert r.errors["orientation_rmse_deg"] == pytest.approx(2.339, abs=0.01)
