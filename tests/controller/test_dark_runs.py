"""A dark run is invalid, not random: under ``paper`` the stray light, dark counts and leakage
alone give every triple of a dark sequence m00 > 0, so with min_m00 = 0 each one is a "valid"
centroid of noise. With a measured background (``background="measure"``) the controller also
measures σ_dark(S1) over its dark run and, unless min_m00 is given, uses
min_m00 = 5·a1·σ_dark(S1): the dark sequence is then invalid and a real object stays valid.
"""

from __future__ import annotations

import tomllib

import numpy as np
import pytest
from dmdbench.bench.config import load_config
from dmdbench.controller.firmware.background import dark_sequence
from dmdbench.controller.plausibility import NO_LIGHT, OUTSIDE_FIELD
from dmdbench.controller.run_file import read_run
from dmdbench.controller.settings import RunSettings
from dmdbench.sequences import load_sequence

from dmdbench.workflows.run import run_with_controller

pytestmark = pytest.mark.hard

NUMPY = "emulated://?backend=numpy"


@pytest.fixture(scope="module")
def disk():
    return load_sequence("static-disk")  # r = 10 px at the field centre, 99 triples on paper


@pytest.fixture(scope="module")
def dark(disk):
    return dark_sequence(disk, len(disk))


def run(sequence, out=None, **options):
    return run_with_controller(sequence, 45, out, settings=RunSettings(median=1, **options),
                               hardware=NUMPY, config=load_config("paper"), seed=3)


def test_without_a_threshold_background_light_alone_gives_valid_centroids(dark, disk):
    plain = run(dark)  # issue 28: no light in the field is never valid, whatever the
    assert len(plain.valid) == 99 and (plain.reason == NO_LIGHT).all()  # corrections
    # the object's light lost on the way (the scene lights the field, the detector sees
    # background only): the bench config's dark level bounds it (controller.plausibility)
    lost = load_config("paper").with_changes(light={"flux_pe_per_mirror_us": 1e-300})
    unlit = run_with_controller(disk, 45, None, settings=RunSettings(median=1), hardware=NUMPY,
                                config=lost, seed=3)
    assert unlit.controller["min_m00_source"] == "dark level" and not unlit.valid.any()
    assert (unlit.intensities.reshape(-1, 3)[:, 0] > 0).all()  # every m00 > 0 all the same
    given = RunSettings(median=1, background="measure", min_m00=0.0)
    subtracted = run_with_controller(disk, 45, None, settings=given,
                                     hardware=NUMPY, config=lost, seed=3)  # given 0
    assert subtracted.controller["min_m00_source"] == "given"
    tossed = subtracted.reason != NO_LIGHT
    assert 0.25 < tossed.mean() < 0.75  # noise about 0: m00 > 0 is a coin toss per triple
    # issue 16: most of those "centroids" of noise lie outside the moment field and are
    # refused as such; the few left inside it are anywhere
    assert (subtracted.reason[tossed] == OUTSIDE_FIELD).mean() > 0.5
    assert subtracted.valid.mean() < 0.25
    spread = subtracted.centroid[subtracted.valid]
    assert np.ptp(spread, axis=0).min() > 50


def test_a_measured_background_sets_min_m00_to_five_sigma_of_the_dark_s1(dark, disk, tmp_path):
    out = tmp_path / "dark.h5"
    result = run(dark, out, background="measure")
    report, corrections = result.controller, result.corrections
    sigma = corrections["background_std"]
    assert report["min_m00_source"] == "dark" and len(sigma) == 3
    assert report["min_m00"] == pytest.approx(5 * 1.0 * sigma[0], rel=1e-12)  # a1 = 1
    assert 10 < sigma[0] < 100  # ADC codes of the paper digitizer's sum of 40 samples
    print(f"\ndark run: b = {corrections['background_values']}, σ = {sigma}, "
          f"min_m00 = {report['min_m00']:.1f}; valid {result.valid.sum()} of "
          f"{len(result.valid)}")
    assert result.valid.sum() <= 1  # 5σ: a dark triple is invalid (P ≈ 3e-7 each, Gaussian)
    recorded = tomllib.loads(read_run(out).config)
    assert recorded["run"]["min_m00"] == report["min_m00"]
    assert recorded["run"]["min_m00_source"] == "dark"
    assert recorded["corrections"]["background_std"] == list(sigma)
    # the same threshold (the same seed measures the same dark run) keeps every triple of a
    # real object, whose m00 (~2300 codes) is far above it
    lit = run(disk, background="measure")
    assert lit.controller["min_m00"] == report["min_m00"] and lit.valid.all()
    m00 = lit.intensities.reshape(-1, 3)[:, 0] - corrections["background_values"][0]
    assert m00.min() > 5 * report["min_m00"]


def test_a_given_threshold_or_none_measured_is_not_replaced(dark):
    given = run(dark, background="measure", min_m00=1e9)
    assert given.controller["min_m00"] == 1e9 and given.controller["min_m00_source"] == "given"
    assert not given.valid.any()
    plain = run(dark, background=(0.0, 0.0, 0.0))  # given values: nothing measured; the
    # bench config's dark level bounds it (issue 28), as without any background
    assert plain.controller["min_m00_source"] == "dark level"
    assert plain.controller["min_m00"] == run(dark).controller["min_m00"] > 0
    ideal = run_with_controller(dark, 45, None,
                                settings=RunSettings(median=1, background=(0, 0, 0)),
                                hardware=NUMPY)
    assert ideal.controller["min_m00"] == 0.0 and ideal.controller["min_m00_source"] == "default"
    with pytest.raises(ValueError, match="min_m00.*must be a finite number"):
        run(dark, min_m00=float("nan"))
