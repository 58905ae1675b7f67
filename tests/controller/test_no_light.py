"""No light: empty frames, an object that leaves the pattern field, a zero photon budget.

Every such triple is ``valid = False`` and the run file the controller writes (on the emulated
bench) holds no NaN or inf in any stream (a window without truth is stored as (0, 0) with
/truth_valid False).
"""

from __future__ import annotations

import numpy as np
import pytest
from dmdbench.bench.pmt import IdealPMT
from dmdbench.bench.pmt.stages import PhotonScaling
from dmdbench.controller.plausibility import LIGHT_CHANGED, NO_LIGHT, OUTSIDE_FIELD, UNRESOLVED
from dmdbench.controller.run_file import read_run
from dmdbench.controller.settings import RunSettings

from dmdbench.hardware import open_hardware
from dmdbench.workflows.run import run_with_controller
from tests.oracle import direct_run

pytestmark = pytest.mark.hard


def product_run(seq, out, *, encoding="dithered", median=5, stages=()):
    """The one product path: the controller on emulated instruments (detector ``stages``)."""
    hw = open_hardware("emulated://?backend=numpy")
    hw.world.stages = list(stages)
    return run_with_controller(seq, 45, out,
                               settings=RunSettings(encoding=encoding, median=median),
                               hardware=hw)

PACKED_COLS = {"alp_binary_topdown": 128, "uint8": 1024}


def assert_run_file_finite(path):
    """Every stream of the run file, and its pattern scale, is finite; returns the Run."""
    run = read_run(path)
    assert run.status == "complete"
    for name, values in run.streams.items():
        if values.dtype.kind in "fc":
            assert np.isfinite(values).all(), f"{name} holds NaN or inf"
    assert np.isfinite(run.patterns_scale).all()
    return run


@pytest.mark.parametrize("encoding", ["dithered", "grey"])
@pytest.mark.parametrize("packing", ["alp_binary_topdown", "uint8"])
def test_empty_frames_give_invalid_triples_and_a_finite_run_file(hc, tmp_path, packing,
                                                                 encoding):
    frames = np.zeros((31, 768, PACKED_COLS[packing]), np.uint8)
    seq = hc.sequence_of(frames, packing)
    assert np.isnan(seq.truth_centroid_grid).all()
    result = product_run(seq, tmp_path / "run.h5", encoding=encoding)
    run = assert_run_file_finite(tmp_path / "run.h5")
    assert len(run.valid) == 10 and not run.valid.any() and not result.valid.any()
    assert not run.truth_valid.any()
    assert np.array_equal(run.intensities, np.zeros(30))
    assert np.array_equal(run.centroid, np.zeros((10, 2)))
    assert np.array_equal(run.centroid_filtered, np.zeros((10, 2)))
    assert np.array_equal(run.truth, np.zeros((10, 2)))


@pytest.mark.parametrize("encoding", ["dithered", "grey"])
def test_an_object_leaving_the_field_is_invalid_exactly_while_it_is_out(hc, tmp_path,
                                                                          encoding):
    # r = 5 px disk from x = 226 at 40 px/ms: it crosses the field's right edge (x = 256.5)
    # and ends on the DMD's dark margin (mirror columns 896..1023, where no pattern is).
    text = ('[sequence]\nframes = 60\n[[objects]]\nshape = "disk"\nradius_px = 5\n'
            '[objects.trajectory]\nkind = "linear"\nstart_px = [226, 100]\n'
            "velocity_px_per_ms = [40, 0]\n")
    seq = hc.render_text(text)
    outside = np.isnan(seq.truth_centroid_grid).all(axis=1)
    assert 10 < outside.sum() < 50 and seq.frames[outside].any()  # lit, but off the field
    product_run(seq, tmp_path / "run.h5", encoding=encoding)
    run = assert_run_file_finite(tmp_path / "run.h5")
    lit_in_field = ~outside.reshape(20, 3).all(axis=1)  # 45 µs slots on 45 µs frames
    all_lit = ~outside.reshape(20, 3).any(axis=1)
    crossing = lit_in_field & ~all_lit  # the pass whose slots see it leave
    # dithered patterns: the sliver of disk a pass sees at the edge can be below their
    # resolution (reason 8, unresolved); grey patterns have no such limit
    unresolved = run.reason == UNRESOLVED
    assert not unresolved.any() if encoding == "grey" else unresolved.sum() <= 2
    kept = ~crossing & ~unresolved
    assert crossing.sum() == 1 and np.array_equal(run.valid[kept], all_lit[kept])
    assert np.array_equal(run.truth_valid, lit_in_field)
    assert (run.reason[~lit_in_field] == NO_LIGHT).all()
    # issue 16: the pass it leaves in sees S1 light its S3 slot no longer has, so its centroid
    # (y -> 0) is outside the field: invalid, with the reason, never a "valid" y far from 100
    assert run.valid[crossing] or run.reason[crossing] in (LIGHT_CHANGED, OUTSIDE_FIELD,
                                                           UNRESOLVED)
    assert (run.centroid[run.valid] < 256.5).all() and (run.centroid[run.valid] > 0.5).all()
    assert (run.intensities.reshape(-1, 3)[~lit_in_field] == 0).all()


def test_a_dark_gap_mid_run_leaves_the_filtered_track_on_the_object(hc, tmp_path):
    text = ('[sequence]\nframes = 90\nencoding = "uint8"\n[[objects]]\nshape = "disk"\n'
            'radius_px = 8\n[objects.trajectory]\nkind = "static"\nposition_px = [60, 200]\n')
    seq = hc.render_text(text)
    frames = np.array(seq.frames)
    frames[30:45] = 0  # 15 dark frames = 5 dark triples
    gap = hc.sequence_of(frames, "uint8")
    product_run(gap, tmp_path / "run.h5", encoding="grey", median=5)
    run = assert_run_file_finite(tmp_path / "run.h5")
    assert run.valid.tolist() == [True] * 10 + [False] * 5 + [True] * 15
    np.testing.assert_allclose(run.centroid[run.valid], [[60, 200]] * 25, atol=2e-3)
    # the median fills the gap from its valid neighbours: no pull towards (0, 0)
    np.testing.assert_allclose(run.centroid_filtered, [[60, 200]] * 30, atol=2e-3)


def _run_with_flux(monkeypatch, seq, out, flux, encoding):
    return product_run(seq, out, encoding=encoding, stages=[PhotonScaling(flux)])


@pytest.fixture(scope="module")
def static_disk(hc):
    text = ('[sequence]\nframes = 30\n[[objects]]\nshape = "disk"\nradius_px = 10\n'
            '[objects.trajectory]\nkind = "static"\nposition_px = [100.25, 150.75]\n')
    return hc.render_text(text)


@pytest.mark.parametrize("encoding", ["dithered", "grey"])
def test_zero_photon_budget_gives_invalid_triples_and_a_finite_run_file(
        monkeypatch, tmp_path, static_disk, encoding):
    result = _run_with_flux(monkeypatch, static_disk, tmp_path / "run.h5", 0.0, encoding)
    run = assert_run_file_finite(tmp_path / "run.h5")
    assert not run.valid.any() and not result.valid.any()
    assert run.truth_valid.all()  # the object is there; only the light is missing
    assert np.array_equal(run.intensities, np.zeros(30))


@pytest.mark.parametrize("flux", [1e-300, 2.0**-1074])
@pytest.mark.parametrize("encoding", ["dithered", "grey"])
def test_a_vanishing_photon_budget_still_gives_the_same_centroid(
        monkeypatch, tmp_path, static_disk, encoding, flux):
    # 2^-1074 is the smallest subnormal double: I = flux·ΣW·G is still exact (an integer
    # multiple of it), only the scale a2 = 1/3 of the grey patterns rounds on the subnormal grid
    # (relative 2^-1074 / (ΣW·G2 / 3 · 2^-1074) ~ 1e-10).
    reference = direct_run(static_disk, 45, encoding=encoding)
    result = _run_with_flux(monkeypatch, static_disk, tmp_path / "run.h5", flux, encoding)
    run = assert_run_file_finite(tmp_path / "run.h5")
    assert run.valid.all() and (run.intensities.reshape(-1, 3)[:, 0] > 0).all()
    np.testing.assert_allclose(run.intensities, reference.intensities * flux, rtol=1e-15, atol=0)
    np.testing.assert_allclose(result.centroid, reference.centroid, rtol=0, atol=1e-6)


@pytest.mark.parametrize("flux", [float("nan"), float("inf"), -1.0])
def test_a_non_physical_flux_is_refused(flux):
    with pytest.raises(ValueError, match="flux"):
        IdealPMT(flux_pe_per_mirror_ns=flux)
