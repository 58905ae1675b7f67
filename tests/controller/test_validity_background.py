"""issue 28, validity that holds under background light (held-out style): a pass is valid only
if its light is distinguishable from the dark level the bench config implies (the derived bound
of controller.plausibility, handed to the controller by dmdbench.corrections), whatever the
corrections; a pass in which DMD 1 lights nothing inside the field is invalid; a detector too
slow to tell consecutive slots apart is refused by the bench config check, and its numeric
extremes never read like a detector without a bandwidth limit."""

from __future__ import annotations

import math

import numpy as np
import pytest
from dmdbench.bench.config import MIN_STEP_FRACTION, ConfigError, check_run_timing, load_config
from dmdbench.bench.pmt.stages import FirstOrderLowPass
from dmdbench.controller.firmware.background import dark_sequence
from dmdbench.controller.plausibility import (
    BACKGROUND_SIGMAS,
    NO_LIGHT,
    REASONS,
    TAIL_LOG,
    DarkLevel,
)
from dmdbench.controller.settings import RunSettings
from dmdbench.sequences import load_sequence, parse_scene, render
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from dmdbench.corrections import count_scale
from dmdbench.workflows.run import run_with_controller

NUMPY = "emulated://?backend=numpy"
PAPER = load_config("paper")


@pytest.fixture(scope="module")
def disk():
    return load_sequence("static-disk")  # r = 10 px at the field's centre, 99 passes at 45 µs


@pytest.fixture(scope="module")
def leaving():
    """A r = 5 px disk that crosses the field's right edge and stays on the dark margin."""
    text = ('[sequence]\nframes = 600\n[[objects]]\nshape = "disk"\nradius_px = 5\n'
            '[objects.trajectory]\nkind = "linear"\nstart_px = [200, 100]\n'
            "velocity_px_per_ms = [10, 2]\n")
    return render(parse_scene(text, "leaving.toml"))


def run(sequence, config, seed=0, **options):
    return run_with_controller(sequence, 45, None, settings=RunSettings(median=1, **options),
                               hardware=NUMPY, config=config, seed=seed)


def truth_outside(result) -> np.ndarray:
    return ~np.isfinite(result.truth).all(axis=1)


# -- the examples --------------------------------------------------------------------


@pytest.mark.parametrize("background", [None, "measure", (0.0, 0.0, 0.0)])
def test_a_disk_leaving_the_field_leaves_no_valid_centroid_of_background(leaving, background):
    r = run(leaving, PAPER, background=background)
    out = truth_outside(r)
    assert out.sum() > 100  # before: 149 of its 153 passes outside were "valid"
    assert not r.valid[out].any() and (r.reason[out] == NO_LIGHT).all()
    assert r.valid[~out].sum() > 15  # the disk itself, while inside, still tracked


@pytest.mark.parametrize("changes", [
    {"light": {"flux_pe_per_mirror_us": 1e-300}},
    {"light": {"flux_pe_per_mirror_us": 1e-9}},
    {"optics": {"offset_mirrors": (0.0, 1024.0)}},  # mapped off DMD 2, right
    {"optics": {"offset_mirrors": (-1024.0, 0.0)}},  # and up
    {"optics": {"offset_mirrors": (0.0, -700.0)}}])  # onto DMD 2's dark margin
def test_light_that_never_reaches_the_field_gives_no_valid_centroid(disk, changes):
    r = run(disk, PAPER.with_changes(**changes))
    assert len(r.valid) == 99 and not r.valid.any()  # before: 37 of 99, x 87 to 256
    assert (r.reason == NO_LIGHT).all() and r.controller["min_m00_source"] == "dark level"
    assert (r.intensities.reshape(-1, 3)[:, 0] > 0).all()  # m00 > 0: the background's


def test_the_paper_bench_keeps_every_pass_of_a_real_object(disk):
    r = run(disk, PAPER)
    assert r.valid.all() and r.controller["min_m00_source"] == "dark level"
    m00 = r.intensities.reshape(-1, 3)[:, 0]
    dark = np.array(r.corrections["dark_level_mean"])
    assert m00.min() - dark[0] > 2 * (r.controller["min_m00"] - dark[0])  # far above it


def test_the_ideal_bench_has_no_dark_level_and_keeps_its_threshold(disk):
    r = run_with_controller(disk, 45, None, settings=RunSettings(median=1), hardware=NUMPY)
    assert r.valid.all() and r.controller["min_m00"] == 0.0
    assert r.controller["min_m00_source"] == "default" and "dark_level_mean" not in r.corrections


# -- the bound ---------------------------------------------------------------------------------


def test_k_is_derived_from_the_longest_run_and_stated():
    assert TAIL_LOG == pytest.approx(math.log((1 << 23) // 3 / 0.01))
    assert BACKGROUND_SIGMAS == pytest.approx(6.2368, abs=1e-4)
    assert set(REASONS) == set(range(9))  # no code for background: it is "no light"
    # (6 weak fringe and 7 phase wrap are fourier's own: issue 27)


@pytest.mark.parametrize("excess, scale", [(1.0, 1 / 3), (1.2, 1.4 / 3), (2.0, 1.0),
                                           (3.0, 2.0)])
def test_the_count_scale_meets_bernsteins_condition(excess, scale):
    assert count_scale(excess) == pytest.approx(scale)
    theta = excess - 1.0
    b = count_scale(excess)
    for m in range(2, 40):  # E g^m of the gamma gain of mean 1, variance θ
        moment = math.prod(1 + j * theta for j in range(m))
        assert moment <= math.factorial(m) / 2 * excess * b ** (m - 2) * (1 + 1e-12)


def test_the_bound_for_many_counts_is_k_sigma_and_for_few_the_count_term():
    many = DarkLevel((1e6, 0, 0), (1e3, 0, 0), (1.0, 0, 0), (0.0, 0, 0))
    t = many.bound((1, 0, 0))
    assert BACKGROUND_SIGMAS * 1e3 < t < BACKGROUND_SIGMAS * 1e3 * 1.01
    few = DarkLevel((0.01, 0, 0), (0.1, 0, 0), (1 / 3, 0, 0), (0.0, 0, 0))
    assert few.bound((1, 0, 0)) > 2 * TAIL_LOG / 3  # more than six photoelectrons
    assert few.min_m00(1.0, (1, 0, 0), (0.01, 0, 0)) == pytest.approx(few.bound((1, 0, 0)))
    two = DarkLevel((10, 10), (1, 1), (0, 0), (0.5, 0.5))  # complementary: m00 = I1 − I2
    assert two.bound((1, -1)) == pytest.approx(math.sqrt(2 * 4 * TAIL_LOG) + 1.0)


@pytest.mark.parametrize("bad, match", [
    (((1.0,), (1.0, 2.0), (0.0,), (0.0,)), "one value per slot"),
    (((1.0,), (-1.0,), (0.0,), (0.0,)), ">= 0"),
    (((math.nan,), (1.0,), (0.0,), (0.0,)), "finite")])
def test_a_dark_level_that_is_not_one_is_refused(bad, match):
    with pytest.raises(ValueError, match=match):
        DarkLevel(*bad)
    with pytest.raises(ValueError, match="slots a pass"):
        DarkLevel((1.0,), (1.0,), (0.0,), (0.0,)).bound((1, 0, 0))


@pytest.mark.parametrize("changes", [
    {},  # the paper bench: ~234 codes of stray light and leakage, σ ~ 30
    {"light": {"ambient_background_pe_per_us": 1e-3}, "digitizer": {"bits": None},
     "projector": {"contrast_ratio": math.inf}, "pattern_dmd": {"contrast_ratio": math.inf},
     "pmt": {"dark_count_rate_hz": 0.0}},  # ~0.05 counts a slot: Poisson, not Gaussian
    {"light": {"ambient_background_pe_per_us": 5.0}, "pmt": {"bandwidth_hz": 8000.0}}])
def test_the_derived_level_is_what_a_dark_run_reads_and_no_dark_pass_passes(disk, changes):
    config = PAPER.with_changes(**changes)
    dark = dark_sequence(disk, 3000)  # 999 passes
    r = run_with_controller(dark, 45, None, settings=RunSettings(median=1), hardware=NUMPY,
                            config=config, seed=7)
    s1 = r.intensities.reshape(-1, 3)[2:, 0]
    assert not r.saturated.any() and not r.valid.any()
    level = run(disk, config).corrections
    mean, std = level["dark_level_mean"][0], level["dark_level_std"][0]
    assert abs(s1.mean() - mean) < 5 * std / math.sqrt(len(s1)) + 0.5  # the level is right
    assert s1.std() < 1.2 * std + 0.5  # and its noise not underestimated
    threshold = run(disk, config).controller["min_m00"]
    assert (s1 <= threshold).all()  # no dark pass would be taken for light
    if "digitizer" in changes:  # few counts: a Gaussian 6.2σ alone would take some for light
        assert (s1 > mean + BACKGROUND_SIGMAS * std).any()


# -- generated members of the class --------------------------------------------------------


@st.composite
def unlit_benches(draw):
    """A bench config on which DMD 1's light never reaches the field as light the detector
    can tell from its background: a vanishing flux or an object mapped off DMD 2, with any
    stray light, dark counts, contrast, bandwidth and digitizer."""
    light = {"ambient_background_pe_per_us": draw(st.sampled_from([0.0, 1e-6, 0.2, 30.0,
                                                                   1e4]))}
    pmt = {"dark_count_rate_hz": draw(st.sampled_from([0.0, 500.0, 1e6])),
           "excess_noise_factor": draw(st.sampled_from([1.0, 1.2, 2.5])),
           "bandwidth_hz": draw(st.sampled_from([None, 20_000.0, 5_000.0]))}
    if draw(st.booleans()):
        light["flux_pe_per_mirror_us"] = draw(st.sampled_from([1e-300, 1e-100, 1e-12, 1e-8]))
        optics = {}
    else:
        light["flux_pe_per_mirror_us"] = draw(st.sampled_from([0.005, 1.0, 100.0]))
        optics = {"offset_mirrors": draw(st.sampled_from([(0.0, 1024.0), (0.0, -1024.0),
                                                          (1024.0, 0.0), (-800.0, 0.0)]))}
    contrast = draw(st.sampled_from([math.inf, 2000.0, 50.0]))
    digitizer = {"bits": draw(st.sampled_from([None, 8, 16])),
                 "input_range_v": draw(st.sampled_from([0.5, 1000.0]))}
    return PAPER.with_changes(light=light, pmt=pmt, optics=optics, digitizer=digitizer,
                              projector={"contrast_ratio": contrast},
                              pattern_dmd={"contrast_ratio": contrast})


@settings(max_examples=14, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(config=unlit_benches(), seed=st.integers(0, 2**16),
       background=st.sampled_from([None, "measure"]))
def test_generated_unlit_benches_give_no_valid_centroid(disk, config, seed, background):
    r = run(disk, config, seed=seed, background=background)
    assert not r.valid.any(), (config.to_dict(), r.invalid_reasons())
    assert set(r.reason.tolist()) <= {NO_LIGHT, 3, 5}  # no light, saturated, outside field


@st.composite
def leaving_scenes(draw):
    """A disk that leaves the field in any direction at any speed, bright or dim."""
    angle = draw(st.floats(0, 2 * math.pi))
    speed = draw(st.sampled_from([15.0, 30.0, 60.0]))  # px/ms: out within 20 ms
    radius = draw(st.sampled_from([1.0, 5.0, 20.0]))
    vx, vy = speed * math.cos(angle), speed * math.sin(angle)
    text = (f'[sequence]\nframes = 450\n[[objects]]\nshape = "disk"\nradius_px = {radius}\n'
            '[objects.trajectory]\nkind = "linear"\nstart_px = [128.5, 128.5]\n'
            f"velocity_px_per_ms = [{vx!r}, {vy!r}]\n")
    return render(parse_scene(text, "leaving.toml"))


@settings(max_examples=8, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(sequence=leaving_scenes(), bright=st.sampled_from([0.005, 50.0]),
       dark=st.booleans())
def test_generated_objects_leaving_the_field_give_no_valid_centroid_outside(sequence, bright,
                                                                           dark):
    """A bright object on a bench without any background (perfect off mirrors on DMD 1, no
    stray light) still leaks through DMD 2's off mirrors when it is outside the field: the
    scene's light in the field (what DMD 1 shows, the controller uploaded it) rules it out."""
    changes = {"light": {"flux_pe_per_mirror_us": bright}}
    if dark:
        changes.update(projector={"contrast_ratio": math.inf}, pmt={"dark_count_rate_hz": 0.0},
                       digitizer={"bits": None})
        changes["light"]["ambient_background_pe_per_us"] = 0.0
    r = run(sequence, PAPER.with_changes(**changes))
    out = truth_outside(r)
    assert out.any() and not r.valid[out].any()


# -- the detector's bandwidth ----------------------------------------------------------------


@pytest.mark.parametrize("bandwidth_hz", [1e-300, 5e-324, 1e-3, 1.0, 20.0])
def test_a_detector_too_slow_for_the_slot_is_refused_naming_the_bound_and_the_fix(
        disk, bandwidth_hz):
    config = PAPER.with_changes(pmt={"bandwidth_hz": bandwidth_hz})
    with pytest.raises(ConfigError, match=r"pmt\.bandwidth_hz.*detector bandwidth.*"
                                          r"indistinguishable.*at least 27\.6\d Hz"):
        check_run_timing(config, 45_000)
    with pytest.raises(ValueError, match="detector bandwidth"):
        run(disk, config)


@pytest.mark.parametrize("bandwidth_hz, slot_ns", [(28.0, 45_000), (20_000.0, 45_000),
                                                   (20_000.0, 1_000_000), (1e12, 45_000)])
def test_a_detector_fast_enough_passes_the_check(bandwidth_hz, slot_ns):
    detector = FirstOrderLowPass(bandwidth_hz)
    assert detector.step_fraction(slot_ns) >= MIN_STEP_FRACTION
    config = PAPER.with_changes(pmt={"bandwidth_hz": bandwidth_hz},
                                pattern_dmd={"transition_ns": 0})
    check_run_timing(config, slot_ns)  # no error


def test_the_bound_is_where_the_step_fraction_crosses_one_grid_unit():
    slot = 45_000
    just_below, just_above = FirstOrderLowPass(27.6), FirstOrderLowPass(27.7)
    assert just_below.step_fraction(slot) < MIN_STEP_FRACTION < just_above.step_fraction(slot)


@pytest.mark.parametrize("bandwidth_hz", [1e-300, 5e-324, 1e-3])
def test_a_frozen_detector_holds_its_rate_and_never_reads_like_an_unlimited_one(bandwidth_hz):
    x = np.array([100.0, 0.0, 50.0, 300.0, 7.0])
    t = np.full(5, 45_000, np.int64)
    y = FirstOrderLowPass(bandwidth_hz).apply(x, t)
    assert np.isfinite(y).all() and not np.allclose(y, x)  # before: y == x at 1e-300 Hz
    np.testing.assert_allclose(y, 100.0, rtol=1e-5)  # the first slot's rate, held
    assert FirstOrderLowPass(bandwidth_hz).step_fraction(45_000) < 1e-6


def test_the_stage_is_unchanged_for_a_real_detector():
    x = np.array([100.0, 0.0, 50.0, 300.0, 7.0])
    t = np.full(5, 45_000, np.int64)
    lp = FirstOrderLowPass(20_000.0)
    a = math.exp(-45_000 / lp.tau_ns)
    expected, y = [], x[0] / 45_000
    for xn in x:  # the equations of the docstring, with 1 − a as it was formed
        u = xn / 45_000
        expected.append(u * 45_000 + (y - u) * lp.tau_ns * (1 - a))
        y = u + (y - u) * a
    np.testing.assert_allclose(lp.apply(x, t), expected, rtol=1e-13)
