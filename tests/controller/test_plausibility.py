"""issue 16, physical plausibility: a centroid outside the moment field, or a pass whose S1
light changes more than the scene allows, is invalid with its reason recorded per centroid
(controller.plausibility); a run that can give no centroid is refused before it starts, and
one that gave no tracking error exits non-zero with one line, never a silent RMSE of nan.

What it expects: the moment field and the scene's light as bounds (derived in
controller/plausibility.py): alternating frames at six timings, a blink, moving scenes without
false alarms; timings that can give no centroid refused; runs without a tracking error exit 1
"""

from __future__ import annotations

import os
import subprocess
import sys

import h5py
import numpy as np
import pytest
from dmdbench.contracts.geometry import GRID_N
from dmdbench.controller.plausibility import (
    LIGHT_CHANGED,
    NO_LIGHT,
    NOT_FINITE,
    OUTSIDE_FIELD,
    REASONS,
    SATURATED,
    UNRESOLVED,
    VALID,
    SceneLight,
    in_field,
    reasons,
)
from dmdbench.controller.run_file import read_run
from dmdbench.controller.settings import RunSettings
from dmdbench.sequences import Sequence, load_sequence, measure
from dmdbench.sequences.sequence_file import write_sequence

from dmdbench.workflows.run import run_with_controller
from tests.paths import REPO_ROOT

ROOT = REPO_ROOT
NUMPY = "emulated://?backend=numpy"
CENTRE = (GRID_N + 1) / 2


def frames_sequence(frames: np.ndarray, period_ns: int = 45_000) -> Sequence:
    """A uint8 sequence straight from (F, 768, 1024) frames, truth measured."""
    frames = np.ascontiguousarray(frames, dtype=np.uint8)
    bbox = measure.lit_bbox(frames, "uint8")
    truth = measure.truth_centroids(frames, "uint8", bbox)
    return Sequence(frames, "uint8", period_ns, truth, bbox, None, "frames")


def alternating(n: int = 60) -> Sequence:
    """All-lit and all-dark frames, one after the other (issue 16's probe)."""
    frames = np.zeros((n, 768, 1024), np.uint8)
    frames[::2] = 255
    return frames_sequence(frames)


def dmdbench(*args):
    proc = subprocess.run([sys.executable, "-m", "dmdbench.cli", *map(str, args)],
                          capture_output=True, text=True, cwd=ROOT, timeout=300,
                          env={**os.environ, "PYTHONPATH": str(ROOT)})
    return proc.returncode, proc.stdout, proc.stderr


# -- the rules ----------------------------------------------------------------------------------


@pytest.mark.parametrize("xy, inside", [
    ((0.5, 0.5), True), ((GRID_N + 0.5, GRID_N + 0.5), True), ((CENTRE, CENTRE), True),
    ((0.0, CENTRE), False), ((CENTRE, 0.4999), False), ((GRID_N + 0.51, CENTRE), False),
    ((CENTRE, -1e300), False), ((1.5 * CENTRE, CENTRE), True), ((2 * GRID_N, CENTRE), False)])
def test_the_moment_field_is_the_bound_of_a_centroid(xy, inside):
    assert in_field(np.array([xy]))[0] == inside


def test_the_first_reason_that_applies_is_recorded():
    ok = np.ones(6, bool)
    xy = np.full((6, 2), CENTRE)
    xy[5] = (-3, CENTRE)
    finite, lit, sat, changed = ok.copy(), ok.copy(), ~ok, ~ok
    finite[1], lit[1:3], sat[1:4], changed[1:5] = False, False, True, True
    assert reasons(finite, lit, sat, changed, xy).tolist() == [
        VALID, NOT_FINITE, NO_LIGHT, SATURATED, LIGHT_CHANGED, OUTSIDE_FIELD]
    assert len(REASONS) == 9 and REASONS[VALID] == "valid"  # 6, 7: fourier; 8 unresolved
    unresolved = np.zeros(6, bool)
    unresolved[4:] = True  # after light changed, before outside field
    assert reasons(finite, lit, sat, changed, xy, unresolved).tolist() == [
        VALID, NOT_FINITE, NO_LIGHT, SATURATED, LIGHT_CHANGED, UNRESOLVED]


def _windows(starts, slot=45_000, p=3):
    s = np.asarray(starts, dtype=np.int64)[:, None] + np.arange(p) * slot
    return s, s + slot


@pytest.mark.parametrize("light, starts, changed", [
    ([100] * 9, [0, 135_000, 20, -11], [False] * 4),  # static: no change, even off by ns
    # alternating: every pass whose slots see unequal light; half a frame late, each slot
    # sees half a lit frame, the same light: a sound measurement
    ([100, 0] * 5, [0, 90_000, 22_500], [True, True, False]),
    ([100] * 4 + [0] + [100] * 4, [0, 135_000, 180_000], [False, True, True]),  # a blink
    ([100] * 6, [180_000], [True]),  # past the sequence's end: its last slot is dark
    (list(range(100, 190, 10)), [0, 45_000, 135_000], [False] * 3)])  # a steady fade
def test_light_changes_beyond_what_the_scene_does_while_lit(light, starts, changed):
    scene = SceneLight.of(light, 45_000)
    s, e = _windows(starts)
    assert scene.changed(s, e).tolist() == changed


def test_the_allowance_is_the_scenes_step_per_frame_boundary_plus_one_grid_unit():
    scene = SceneLight.of([1000, 1010, 1000, 1010], 45_000)
    assert scene.step == 10
    s, e = _windows([0])
    assert not scene.changed(s, e)[0]  # means 1000, 1010, 1000: spread 10 <= 2·10 + 1010/256.5
    jump = SceneLight.of([1000, 1000, 1000 + 1000 / (GRID_N + 0.5) + 0.5, 1000], 45_000)
    assert jump.step > 0 and not jump.changed(s, e)[0]  # its own step is what it allows
    single = SceneLight.of([1000, 0, 1004], 45_000)  # no two lit frames in a row: step 0
    assert single.step == 0 and single.changed(s, e)[0]


# -- through the controller ---------------------------------------------------------------------


@pytest.mark.parametrize("pattern_us, phase_ns", [(45, 0), (60, 0), (45, 10_000), (75, 3),
                                                  (90, 0), (30.0, 0)])
def test_alternating_dark_and_lit_frames_never_give_a_valid_centroid_off_the_truth(
        pattern_us, phase_ns):
    """The issue's probe at several timings: a valid centroid is at the truth (128.5, 128.5)
    to the one-grid-unit allowance (δ·x <= 1 px), never at x = 0; every other is invalid,
    with its reason."""
    seq = alternating()
    settings = RunSettings(encoding="grey", pattern_phase_ns=phase_ns, median=1)
    r = run_with_controller(seq, pattern_us, None, settings=settings, hardware=NUMPY)
    assert len(r.valid) and r.reason is not None and np.array_equal(r.valid, r.reason == 0)
    np.testing.assert_allclose(r.centroid[r.valid], CENTRE, atol=1.0)
    assert set(r.reason[~r.valid].tolist()) <= {NO_LIGHT, LIGHT_CHANGED, OUTSIDE_FIELD}
    if pattern_us in (45, 60, 30.0):  # slots that see lit and dark frames unequally (at 75
        # and 90 µs each slot of a pass sees the same light: valid, at the truth)
        assert (r.reason == LIGHT_CHANGED).any()


@pytest.mark.parametrize("pattern_us", [45, 60, 166])
def test_a_blink_invalidates_exactly_the_passes_that_see_it(pattern_us):
    seq = load_sequence("static-disk")
    frames = np.array(seq.frames[:120])
    frames[60] = 0  # one dark frame
    blink = Sequence(frames, seq.packing, seq.frame_period_ns, seq.truth_centroid_grid[:120],
                     None, None, "blink")
    r = run_with_controller(blink, pattern_us, None,
                            settings=RunSettings(encoding="grey", median=1), hardware=NUMPY)
    start, end = r.schedule[:, 0].reshape(len(r.valid), -1), r.schedule[:, 1].reshape(
        len(r.valid), -1)
    dark_start, dark_end = 60 * 45_000, 61 * 45_000
    sees_it = (start[:, 0] < dark_end) & (end[:, -1] > dark_start)
    assert sees_it.any()
    assert np.isin(r.reason[sees_it], [NO_LIGHT, LIGHT_CHANGED]).all()  # dark in S1: no light
    assert r.valid[~sees_it].all()
    if pattern_us != 45:  # at 45 µs the dark frame fills one pass's S1 slot: no light there
        assert (r.reason[sees_it] == LIGHT_CHANGED).any()
    np.testing.assert_allclose(r.centroid[r.valid], CENTRE, atol=1e-9)


@pytest.mark.parametrize("preset", ["spinning-bar", "linear-slow"])
@pytest.mark.parametrize("pattern_us", [45, 166])
def test_a_lit_scene_in_motion_keeps_every_pass(preset, pattern_us):
    """No false alarm: a moving, spinning object's own changes of light are what its scene
    allows, on the dithered patterns a DMD shows."""
    r = run_with_controller(load_sequence(preset), pattern_us, None,
                            settings=RunSettings(median=1), hardware=NUMPY)
    assert len(r.valid) > 10 and (r.reason == VALID).all(), r.invalid_reasons()


def test_the_run_file_records_a_reason_per_centroid(tmp_path):
    out = tmp_path / "alt.h5"
    r = run_with_controller(alternating(), 45, out,
                            settings=RunSettings(encoding="grey", median=1), hardware=NUMPY)
    run = read_run(out)
    assert run.reason.dtype == np.uint8 and len(run.reason) == len(run.valid)
    assert np.array_equal(run.valid, run.reason == 0) and np.array_equal(run.reason, r.reason)
    with h5py.File(out) as f:
        assert f["reason"].attrs["codes"].startswith("0 valid, 1 not finite, 2 no light")
    assert r.invalid_reasons() == {"no light": 10, "light changed": 10}


# -- a run that yields no centroid --------------------------------------------------------------


@pytest.mark.parametrize("args, words", [
    (("--pattern-time-us", "5000"), "one pass of the 3 patterns takes 15000 µs, longer than "
                                    "the sequence (300 frames × 45 µs = 13500 µs)"),
    (("--pattern-time-us", "100000"), "takes 300000 µs, longer than the sequence"),
    (("--pattern-time-us", "15000", "--encoding", "bitplanes:4"), "longer than the sequence"),
    (("--sample-period-ns", "45001"), "detector_sample_period_ns = 45001 is longer than a "
                                      "pattern slot (45000 ns)"),
    (("--sample-period-ns", "1000000", "--pattern-time-us", "90"), "slot (90000 ns)")])
def test_a_timing_that_can_give_no_centroid_is_refused_before_the_run(tmp_path, args, words):
    rc, out, err = dmdbench("run", "--sequence", "static-disk", "--backend", "numpy",
                            "-o", tmp_path / "r.h5", *args)
    assert rc == 2 and len(err.strip().splitlines()) == 1 and words in err, err
    assert not (tmp_path / "r.h5").exists()


def _write(tmp_path, name, frames, truth=None):
    seq = frames_sequence(frames)
    if truth is not None:
        seq.truth_centroid_grid = truth
    return write_sequence(tmp_path / name, seq)


@pytest.mark.parametrize("case", ["alternating", "dark", "one pass"])
def test_a_run_without_a_tracking_error_exits_1_with_one_line(tmp_path, case):
    if case == "alternating":
        path, words = write_sequence(tmp_path / "alt.h5", alternating(30)), \
            "no valid centroid of 10 (5 no light, 5 light changed)"
    elif case == "dark":
        path, words = _write(tmp_path, "dark.h5", np.zeros((9, 768, 1024))), \
            "no valid centroid of 3 (3 no light)"
    else:
        frames = np.zeros((3, 768, 1024))
        frames[:, 300:330, 400:430] = 255
        path, words = _write(tmp_path, "one.h5", frames), "1 valid centroid: a tracking " \
                                                          "error needs two"
    out = tmp_path / "r.h5"
    rc, stdout, err = dmdbench("run", "--sequence", path, "--backend", "numpy",
                               "--encoding", "grey", "-o", out)
    assert rc == 1 and len(err.strip().splitlines()) == 1 and words in err, err
    assert "nan" not in stdout and "Traceback" not in err
    assert read_run(out).status == "complete"  # nothing acquired is lost


@pytest.mark.parametrize("bad", [1e308, np.inf, -2e6, np.nan])  # -1 px is a truth off the
# field, the file's own (sequences.sequence_file.TRUTH_REACH_PX); beyond ±1e6 px it is not
def test_unusable_truth_is_refused_with_one_line(tmp_path, bad):
    frames = np.zeros((6, 768, 1024))
    frames[:, 300:330, 400:430] = 255
    truth = measure.truth_centroids(frames.astype(np.uint8), "uint8",
                                    measure.lit_bbox(frames.astype(np.uint8), "uint8"))
    truth[2] = bad
    path = tmp_path / "truth.h5"
    with h5py.File(_write(tmp_path, "t.h5", frames), "r") as f, h5py.File(path, "w") as g:
        for key, value in f.attrs.items():
            g.attrs[key] = value
        for name in ("frames", "bbox"):
            f.copy(name, g)
        g["truth/centroid_grid"] = truth
    rc, out, err = dmdbench("run", "--sequence", path, "--backend", "numpy", "-o",
                            tmp_path / "r.h5")
    assert rc == 2 and len(err.strip().splitlines()) == 1, err
    assert "/truth/centroid_grid: frame 2" in err and not (tmp_path / "r.h5").exists()


def test_compare_exits_1_naming_a_rate_without_a_tracking_error(tmp_path):
    path = write_sequence(tmp_path / "alt.h5", alternating(30))
    rc, out, err = dmdbench("compare", "--sequence", path, "--pattern-time-us", "45", "90",
                            "-o", tmp_path / "c")
    assert rc == 1 and len(err.strip().splitlines()) == 1, err
    assert "no tracking error at 45 µs (0 of 10 centroids valid)" in err
    assert "90 µs" not in err and "Traceback" not in err  # at 90 µs each slot sees one light
    assert (tmp_path / "c" / "run_45us.h5").exists()  # nothing acquired is lost


def test_a_cold_kernel_cache_prints_no_compiler_log(tmp_path):
    """A new user's first run compiles the kernels (PoCL's cache is empty): the build log that
    PyOpenCL raises as a CompilerWarning is not printed; the error stays one line."""
    path = write_sequence(tmp_path / "alt.h5", alternating(30))
    cold = tmp_path / "pocl-cache"
    proc = subprocess.run([sys.executable, "-m", "dmdbench.cli", "compare", "--sequence",
                           str(path), "--pattern-time-us", "45", "-o", str(tmp_path / "c")],
                          capture_output=True, text=True, cwd=ROOT, timeout=300,
                          env={**os.environ, "PYTHONPATH": str(ROOT), "POCL_CACHE_DIR": str(cold),
                               "PYOPENCL_NO_CACHE": "1"})
    assert proc.returncode == 1 and len(proc.stderr.strip().splitlines()) == 1, proc.stderr
    assert "CompilerWarning" not in proc.stderr and "no tracking error" in proc.stderr
