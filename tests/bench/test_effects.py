"""The bench with effects: exactly the planned stages run, every effect off is bit for bit the
ideal bench, the shortcuts (static collapse, lit rows) are exact, and the effects bias the
centroid as their equations say (and background subtraction removes what it should)."""

from dataclasses import replace

import numpy as np
import pytest
from dmdbench.bench.config import load_config
from dmdbench.bench.effects import STAGE_ORDER, plan
from dmdbench.bench.effects.integration import InnerProductStage, LitRows, TemporalIntegration
from dmdbench.bench.effects.pipeline import EffectPipeline
from dmdbench.bench.emulator import Acquisition, EmulatedBench
from dmdbench.contracts.patterns import moment_patterns
from dmdbench.contracts.timeline import Clock
from dmdbench.controller.dsp import first_order_inverse, triple_centroids
from dmdbench.sequences import Sequence, load_sequence

from tests.oracle import dark_background

N = 256
Z = 5.0


@pytest.fixture(scope="module")
def patterns():
    return moment_patterns()


def _copy(seq, frames=None, source="copy") -> Sequence:
    """A fresh Sequence object (its own G cache) holding the first ``frames`` frames."""
    n = len(seq) if frames is None else frames
    return Sequence(np.asarray(seq.frames[:n]), seq.packing, seq.frame_period_ns,
                    np.asarray(seq.truth_centroid_grid[:n]), np.asarray(seq.bbox[:n]),
                    seq.scene, source)


def _static(frames: int) -> Sequence:
    """The static disk repeated ``frames`` times (one shared frame: cheap)."""
    s = load_sequence("static-disk")
    shape = (frames,) + s.frames.shape[1:]
    return Sequence(np.broadcast_to(s.frames[0], shape), s.packing, s.frame_period_ns,
                    np.broadcast_to(s.truth_centroid_grid[0], (frames, 2)),
                    np.broadcast_to(s.bbox[0], (frames, 4)), s.scene, "static-long")


def _fig5(frames=150):
    return _copy(load_sequence("fig5"), frames, "fig5-slice")


def _centroids(acq, scale, background=None):
    return triple_centroids(acq.intensities.reshape(-1, 3), scale, background=background)


# -- every effect off is the ideal bench, bit for bit ------------------------------------------


@pytest.mark.parametrize("name", ["static-disk", "fig5"])
@pytest.mark.parametrize("encoding", ["dithered", "grey"])
def test_ideal_config_is_bit_for_bit_the_plain_bench(patterns, name, encoding):
    seq = _copy(load_sequence(name), 200)
    weights, _ = patterns.weights(encoding)
    plain = EmulatedBench(seq, weights, backend="numpy")
    for cfg in ("ideal", load_config("ideal")):
        bench = EmulatedBench(seq, weights, backend="numpy", config=cfg)
        for clock in (Clock(45_000), Clock(166_000, 12_345)):
            a, b = plain.acquire(clock), bench.acquire(clock)
            assert a.intensities.dtype == b.intensities.dtype == np.float64
            assert np.array_equal(a.intensities, b.intensities)
            assert np.array_equal(a.schedule, b.schedule)
            assert np.array_equal(a.truth, b.truth, equal_nan=True)
            assert not b.saturated.any() and b.saturated.shape == (len(b.intensities),)


def test_acquisition_saturated_defaults_to_all_false():
    acq = Acquisition(np.zeros((3, 3), np.int64), np.zeros(3), np.zeros((1, 2)))
    assert acq.saturated.dtype == bool and not acq.saturated.any() and len(acq.saturated) == 3


def test_config_and_custom_pmt_are_refused_together(patterns):
    from dmdbench.bench.pmt import IdealPMT

    with pytest.raises(ValueError, match="not both"):
        EmulatedBench(_fig5(3), patterns.binary, backend="numpy", config="paper",
                      pmt=IdealPMT(2.0))


# -- the shortcuts are exact ----------------------------------------------------------------


def _pipeline(seq, weights, cfg, static=None, rows=True):
    """An EffectPipeline whose plan is forced to (not) collapse a static scene or use lit rows."""
    p = plan(seq, cfg)
    facts = replace(p.facts, static=p.facts.static if static is None else static,
                    row_groups=p.facts.row_groups if rows else None)
    stages = dict(p.stages)
    if not rows:
        stages.pop("lit_rows", None)
    if facts.static:
        stages.pop("temporal_integration", None)
    else:
        stages.setdefault("temporal_integration", "forced")
    ordered = tuple((n, stages[n]) for n in STAGE_ORDER if n in stages)
    return EffectPipeline(seq, weights, "numpy", replace(p, facts=facts, stages=ordered),
                          cache={})


@pytest.mark.parametrize("cfg", ["ideal", "blurred"])
def test_static_collapse_equals_the_full_temporal_integration(patterns, cfg, ideal_config):
    seq = _static(40)
    config = ideal_config
    if cfg == "blurred":
        config = config.with_changes(optics=dict(blur_sigma_mirrors=1.0),
                                     pattern_dmd=dict(transition_ns=3000))
    clock = Clock(25_000, 7_000)
    collapsed = _pipeline(seq, patterns.binary, config)
    full = _pipeline(seq, patterns.binary, config, static=False, rows=False)
    assert collapsed.plan.facts.static and not full.plan.facts.static
    a = collapsed.acquire(clock, None)[1]
    b = full.acquire(clock, None)[1]
    if cfg == "ideal":
        assert np.array_equal(a, b)
    else:
        assert np.allclose(a, b, rtol=1e-13, atol=0)


@pytest.mark.parametrize("cfg", ["ideal", "leaky-blurred"])
def test_lit_row_inner_products_equal_the_full_frames(patterns, cfg, ideal_config):
    seq = _fig5(120)
    config = ideal_config
    if cfg != "ideal":
        config = config.with_changes(optics=dict(blur_sigma_mirrors=1.2),
                                     projector=dict(contrast_ratio=500.0))
    banded = _pipeline(seq, patterns.binary, config)
    full = _pipeline(seq, patterns.binary, config, rows=False)
    assert banded.plan.runs("lit_rows") and not full.plan.runs("lit_rows")
    g_banded, g_full = banded.inner_products(), full.inner_products()
    assert g_banded.dtype == g_full.dtype
    assert np.array_equal(g_banded, g_full)  # dark rows add exact zeros, in any order


# -- exactly the planned stages run ---------------------------------------------------------


def _stage_classes():
    from dmdbench.bench.effects.contrast import ContrastLeakage
    from dmdbench.bench.effects.timing import ClockOffset, TransitionDarkTime, TriggerJitter
    from dmdbench.bench.optics import AffineMapping, ProjectionBlur
    from dmdbench.bench.pmt import stages as pmt

    return {"optics_blur": ProjectionBlur, "optics_mapping": AffineMapping, "lit_rows": LitRows,
            "inner_products": InnerProductStage, "contrast_leakage": ContrastLeakage,
            "clock_offset": ClockOffset, "trigger_jitter": TriggerJitter,
            "transition_dark_time": TransitionDarkTime,
            "temporal_integration": TemporalIntegration, "photon_scaling": pmt.PhotonScaling,
            "background": pmt.Background, "shot_noise": pmt.ShotNoise,
            "gain_noise": pmt.GainNoise, "detector_bandwidth": pmt.FirstOrderLowPass,
            "digitizer": pmt.Digitizer}


@pytest.fixture
def calls(monkeypatch):
    """{stage name: number of apply calls}, counted on every stage class."""
    counts = {}
    for name, cls in _stage_classes().items():
        original = cls.apply

        def counting(self, *args, _original=original, _name=name, **kwargs):
            counts[_name] = counts.get(_name, 0) + 1
            return _original(self, *args, **kwargs)

        monkeypatch.setattr(cls, "apply", counting)
    return counts


@pytest.mark.parametrize("scene, config", [("static-disk", "ideal"), ("fig5", "harsh"),
                                           ("fig5", "paper"), ("static-disk", "paper")])
def test_the_emulator_runs_exactly_the_planned_stages(patterns, calls, scene, config):
    seq = _copy(load_sequence(scene), 90, f"{scene}-instrumented")
    bench = EmulatedBench(seq, patterns.binary, backend="numpy", config=config)
    planned = set(bench.plan.names)
    bench.acquire(Clock(45_000), np.random.default_rng(0))
    assert set(calls) == planned  # every planned stage ran, and no other
    assert all(calls[name] >= 1 for name in planned)


def test_random_stages_need_a_seeded_generator_and_repeat_with_it(patterns):
    bench = EmulatedBench(_fig5(60), patterns.binary, backend="numpy", config="harsh")
    with pytest.raises(ValueError, match="default_rng"):
        bench.acquire(Clock(45_000))
    a = bench.acquire(Clock(45_000), np.random.default_rng(7))
    b = bench.acquire(Clock(45_000), np.random.default_rng(7))
    c = bench.acquire(Clock(45_000), np.random.default_rng(8))
    assert np.array_equal(a.intensities, b.intensities)
    assert np.array_equal(a.schedule, b.schedule)
    assert not np.array_equal(a.intensities, c.intensities)


# -- what the effects do to the light and the centroid ------------------------------------------


def _ideal_with(**sections):
    return load_config("ideal").with_changes(**sections)


def test_transition_dark_time_scales_a_static_scene_exactly(patterns):
    seq = _static(30)
    clock = Clock(45_000)
    ideal = EmulatedBench(seq, patterns.binary, backend="numpy").acquire(clock)
    dark = EmulatedBench(seq, patterns.binary, backend="numpy",
                         config=_ideal_with(pattern_dmd=dict(transition_ns=5_000))
                         ).acquire(clock)
    assert np.array_equal(dark.intensities * 45_000, ideal.intensities * 40_000)


def test_pattern_dmd_leakage_pulls_x_to_the_far_edge_by_its_closed_form(patterns):
    # exact when the frame's total light is the same in the S1 slot and the S2/S3 slots
    seq = _static(60)
    clock = Clock(45_000)
    c2 = 1 / 500
    ideal = EmulatedBench(seq, patterns.binary, backend="numpy").acquire(clock)
    leaky = EmulatedBench(seq, patterns.binary, backend="numpy",
                          config=_ideal_with(pattern_dmd=dict(contrast_ratio=500.0))
                          ).acquire(clock)
    x0 = _centroids(ideal, patterns.binary_scale).xy
    x1 = _centroids(leaky, patterns.binary_scale).xy
    assert np.allclose(x1, (1 - c2) * x0 + c2 * N, rtol=0, atol=1e-9)


def test_projector_leakage_is_removed_by_dark_frame_subtraction(patterns):
    seq = _fig5(60)
    clock = Clock(45_000)
    cfg = _ideal_with(projector=dict(contrast_ratio=300.0))
    ideal = _centroids(EmulatedBench(seq, patterns.binary, backend="numpy").acquire(clock),
                       patterns.binary_scale).xy
    acq = EmulatedBench(seq, patterns.binary, backend="numpy", config=cfg).acquire(clock)
    biased = _centroids(acq, patterns.binary_scale).xy
    field_centre = (N + 1) / 2
    # the leaked light is uniform over the field: it pulls every centroid towards its centre
    assert np.all(np.abs(biased - field_centre) < np.abs(ideal - field_centre))
    assert np.abs(biased - ideal).max() > 1.0
    background = dark_background(seq, patterns.binary, cfg, clock)
    fixed = _centroids(acq, patterns.binary_scale, background).xy
    assert np.allclose(fixed, ideal, rtol=0, atol=1e-9)


def test_background_bias_and_its_subtraction_within_the_shot_noise(patterns):
    seq = _static(600)
    clock = Clock(45_000)
    flux, ambient = 1.0, 200.0  # pe per mirror per µs; pe per µs (comparable to I2)
    cfg = _ideal_with(light=dict(flux_pe_per_mirror_us=flux,
                                 ambient_background_pe_per_us=ambient))
    ideal = EmulatedBench(seq, patterns.binary, backend="numpy").acquire(clock)
    acq = EmulatedBench(seq, patterns.binary, backend="numpy", config=cfg).acquire(
        clock, np.random.default_rng(21))
    s = ideal.intensities.reshape(-1, 3)[0] * flux / 1000  # mean signal pe of S1, S2, S3
    b = ambient * 45.0  # background pe per slot
    x0 = _centroids(ideal, patterns.binary_scale).xy[0]
    expected_biased = N * (s[1:] + b) / (s[0] + b)
    # first-order spread of N·I_j/I_1 with Poisson counts
    i1, ij = s[0] + b, s[1:] + b
    sigma = N * (ij / i1) * np.sqrt(1 / ij + 1 / i1)
    m = len(acq.intensities) // 3
    xy = _centroids(acq, patterns.binary_scale).xy
    assert np.all(np.abs(xy.mean(axis=0) - expected_biased) < Z * sigma / np.sqrt(m) + 1e-3)
    assert np.all(expected_biased - x0 > 10 * sigma / np.sqrt(m))  # a real bias
    fixed = _centroids(acq, patterns.binary_scale, np.full(3, b)).xy
    sigma_fixed = N * (s[1:] / s[0]) * np.sqrt(ij / s[1:] ** 2 + i1 / s[0] ** 2)
    assert np.all(np.abs(fixed.mean(axis=0) - x0) < Z * sigma_fixed / np.sqrt(m) + 1e-3)


def test_digitizer_flags_saturated_slots(patterns):
    seq = _static(30)
    cfg = _ideal_with(light=dict(flux_pe_per_mirror_us=0.05),
                      digitizer=dict(bits=8, input_range_v=0.05, samples_per_slot=2))
    acq = EmulatedBench(seq, patterns.binary, backend="numpy", config=cfg).acquire(
        Clock(45_000), np.random.default_rng(1))
    assert acq.saturated.all()
    assert np.all(acq.intensities == 2 * 127)


def test_mapping_offset_moves_the_centroid_by_its_mirrors(patterns):
    seq = _static(9)
    clock = Clock(45_000)
    ideal = _centroids(EmulatedBench(seq, patterns.binary, backend="numpy").acquire(clock),
                       patterns.binary_scale).xy
    grey, scale = patterns.weights("grey")
    base = _centroids(EmulatedBench(seq, grey, backend="numpy").acquire(clock), scale).xy
    moved = EmulatedBench(seq, grey, backend="numpy",
                          config=_ideal_with(optics=dict(offset_mirrors=[-6.0, 3.0]))
                          ).acquire(clock)
    xy = _centroids(moved, scale).xy
    # 3 mirrors right = +1 px in x; 6 mirrors up (row − 6) = +2 px in y
    assert np.allclose(xy - base, [1.0, 2.0], atol=1e-9)
    assert np.allclose(base, ideal, atol=0.5)


def test_clock_drift_changes_the_schedule_not_the_light_per_ns(patterns):
    seq = _static(300)
    cfg = _ideal_with(clocks=dict(drift_ppm=500.0, phase_ns=1_000))
    acq = EmulatedBench(seq, patterns.binary, backend="numpy", config=cfg).acquire(
        Clock(45_000))
    lengths = acq.schedule[:, 1] - acq.schedule[:, 0]
    assert set(np.unique(lengths)) <= {45_022, 45_023}
    assert acq.schedule[0, 0] == 1_000
    g = EmulatedBench(seq, patterns.binary, backend="numpy").inner_products()[0]
    assert np.array_equal(acq.intensities, (lengths * g[acq.schedule[:, 2]]).astype(float))


# -- calibration (docs/calibration.md) --------------------------------------------------------


def test_guard_tuned_paper_flux_keeps_the_static_disk_spread_of_the_papers_experiment(patterns):
    # A guard on a tuned value, not a physics test: light.flux_pe_per_mirror_us of paper.toml
    # was chosen so that this spread is the paper's 4.5 px (docs/calibration.md); changing the
    # config or the photon chain moves it. The physics it rests on (spread = shot and gain
    # noise of the photons a run collects, at any flux) is tested without the tuned value in
    # tests/bench/test_noise.py.
    seq = _static(4000)
    bench = EmulatedBench(seq, patterns.binary, backend="numpy", config="paper")
    acq = bench.acquire(Clock(185_000), np.random.default_rng(2021))
    cents = _centroids(acq, patterns.binary_scale)
    assert cents.valid.all() and not acq.saturated.any()
    std = cents.xy.std(axis=0, ddof=1)
    # paper: std up to 4.5 px; 324 triples give the std to ±4 % (1 sigma)
    assert np.all((std > 3.8) & (std < 5.2)), std


def test_detector_leakage_is_undone_by_the_exact_inverse_and_a_matching_dark_reference(
        patterns):
    from dmdbench.bench.pmt.stages import FirstOrderLowPass

    seq = _fig5(90)
    clock = Clock(45_000)
    cfg = _ideal_with(pmt=dict(bandwidth_hz=20_000.0), projector=dict(contrast_ratio=500.0))
    ideal = _centroids(EmulatedBench(seq, patterns.binary, backend="numpy").acquire(clock),
                       patterns.binary_scale).xy
    acq = EmulatedBench(seq, patterns.binary, backend="numpy", config=cfg).acquire(clock)
    leaky = _centroids(acq, patterns.binary_scale).xy
    assert np.abs(leaky - ideal).max() > 5.0  # τ = 8 µs against 45 µs slots: a big bias
    tau_ns = FirstOrderLowPass(20_000.0).tau_ns

    def invert(values, slot_ns):
        return first_order_inverse(values, slot_ns, tau_ns)[0]

    background = dark_background(seq, patterns.binary, cfg, clock, transform=invert)
    fixed = triple_centroids(invert(acq.intensities, acq.schedule).reshape(-1, 3),
                             patterns.binary_scale, background=background).xy
    assert np.allclose(fixed, ideal, rtol=0, atol=1e-6)
