"""Each effect stage against its analytical expectation (bench.pmt.stages, bench.effects,
bench.optics). Statistical checks use seeded Generators and tolerances of 5 standard errors
derived from the expected moments."""

import math

import numpy as np
import pytest
from dmdbench.bench.effects.contrast import ContrastLeakage
from dmdbench.bench.effects.timing import ClockOffset, TransitionDarkTime, TriggerJitter
from dmdbench.bench.optics import AffineMapping, ProjectionBlur
from dmdbench.bench.pattern_dmd import pattern_schedule
from dmdbench.bench.pmt.stages import (
    ELEMENTARY_CHARGE_C,
    Background,
    Digitizer,
    FirstOrderLowPass,
    GainNoise,
    PhotonScaling,
    ShotNoise,
)
from dmdbench.contracts.timeline import Clock, slot_lengths_ns
from dmdbench.controller.dsp import first_order_inverse

DRAWS = 20_000
Z = 5.0  # tolerance in standard errors


def _moments(draws: np.ndarray):
    return draws.mean(axis=0), draws.var(axis=0, ddof=1)


# -- shot noise ---------------------------------------------------------------------------------


def test_shot_noise_mean_and_variance_are_poisson():
    lam = np.array([0.5, 10.0, 1000.0])
    rng = np.random.default_rng(11)
    draws = np.stack([ShotNoise().apply(lam, None, rng) for _ in range(DRAWS)])
    mean, var = _moments(draws)
    assert np.all(np.abs(mean - lam) < Z * np.sqrt(lam / DRAWS))
    var_se = np.sqrt((lam + 2 * lam**2) / DRAWS)  # Var(s²) of a Poisson sample
    assert np.all(np.abs(var - lam) < Z * var_se)
    assert np.all(draws == np.rint(draws))


def test_shot_noise_is_reproducible_and_needs_a_generator():
    lam = np.full(50, 20.0)
    a = ShotNoise().apply(lam, None, np.random.default_rng(3))
    b = ShotNoise().apply(lam, None, np.random.default_rng(3))
    assert np.array_equal(a, b)
    with pytest.raises(ValueError, match="Generator"):
        ShotNoise().apply(lam, None, None)
    with pytest.raises(ValueError, match=">= 0"):
        ShotNoise().apply(np.array([-1.0]), None, np.random.default_rng(0))


# -- gain noise ---------------------------------------------------------------------------------


def test_gain_noise_has_mean_n_and_variance_excess_times_n():
    n = np.array([1.0, 50.0, 1000.0])
    f = 1.3
    rng = np.random.default_rng(5)
    draws = np.stack([GainNoise(f).apply(n, None, rng) for _ in range(DRAWS)])
    mean, var = _moments(draws)
    sigma2 = (f - 1) * n
    assert np.all(np.abs(mean - n) < Z * np.sqrt(sigma2 / DRAWS))
    shape = n / (f - 1)
    var_se = sigma2 * np.sqrt((2 + 6 / shape) / DRAWS)  # gamma: excess kurtosis 6/shape
    assert np.all(np.abs(var - sigma2) < Z * var_se)


def test_gain_noise_keeps_zero_and_is_off_at_f_one():
    rng = np.random.default_rng(0)
    assert GainNoise(1.5).apply(np.zeros(4), None, rng).tolist() == [0.0] * 4
    x = np.array([3.0, 7.0])
    assert np.array_equal(GainNoise(1.0).apply(x, None, None), x)


# -- photons and background ---------------------------------------------------------------------


def test_photon_scaling_and_background_are_the_stated_formulas():
    schedule = np.array([[0, 45_000, 0], [45_000, 211_000, 1]])
    s = np.array([1000.0, 2000.0])
    lam = PhotonScaling(0.004, 0.5, 255.0).apply(s, schedule)
    assert np.allclose(lam, s * 0.5 * 0.004 / 255)
    out = Background(ambient_pe_per_ns=1e-3, dark_pe_per_ns=2e-6).apply(lam, schedule)
    assert np.allclose(out - lam, (1e-3 + 2e-6) * np.array([45_000, 166_000]))
    assert slot_lengths_ns(np.array([5, 7])).tolist() == [5, 7]


# -- detector bandwidth -------------------------------------------------------------------------


def _fine_response(x, t_ns, tau_ns, dt=5.0):
    """Slot integrals of τ·y' = u − y for piecewise-constant u, on a fine grid (trapezoid)."""
    out, y = [], x[0] / t_ns[0]
    for xn, tn in zip(x, t_ns, strict=True):
        u = xn / tn
        steps = int(round(tn / dt))
        ts = np.linspace(0.0, tn, steps + 1)
        ys = u + (y - u) * np.exp(-ts / tau_ns)
        out.append(np.trapezoid(ys, ts))
        y = ys[-1]
    return np.array(out)


def test_low_pass_leakage_into_a_dark_slot_is_the_closed_form():
    lp = FirstOrderLowPass(20_000.0)
    t = 45_000.0
    x = np.array([900.0] * 6 + [0.0, 0.0])
    y = lp.apply(x, np.full(8, 45_000))
    u, tau = 900.0 / t, lp.tau_ns
    assert np.allclose(y[:6], 900.0)  # settled: no leakage between equal slots
    assert y[6] == pytest.approx(u * tau * (1 - math.exp(-t / tau)), rel=1e-12)
    assert y[7] == pytest.approx(u * tau * math.exp(-t / tau) * (1 - math.exp(-t / tau)),
                                 rel=1e-12)


def test_low_pass_matches_a_fine_integration_and_conserves_charge():
    rng = np.random.default_rng(2)
    lengths = rng.integers(20_000, 200_000, size=12)
    x = rng.uniform(0, 1000, size=12)
    lp = FirstOrderLowPass(15_000.0)
    y = lp.apply(x, lengths)
    assert np.allclose(y, _fine_response(x, lengths.astype(float), lp.tau_ns), rtol=1e-6)
    # charge balance of τ·y' = u − y: Σ Y = Σ X − τ·(y_end − y_0), with y_0 = u_0.
    y_end = _fine_tail(x, lengths, lp.tau_ns)
    assert y.sum() == pytest.approx(x.sum() - lp.tau_ns * (y_end - x[0] / lengths[0]),
                                    rel=1e-12)
    assert np.allclose(first_order_inverse(y, lengths, lp.tau_ns)[0], x, rtol=1e-9, atol=1e-9)


def _fine_tail(x, lengths, tau):
    y = x[0] / lengths[0]
    for xn, tn in zip(x, lengths, strict=True):
        u = xn / tn
        y = u + (y - u) * math.exp(-tn / tau)
    return y


def test_low_pass_decays_across_gaps():
    lp = FirstOrderLowPass(20_000.0)
    schedule = np.array([[0, 45_000, 0], [45_000, 90_000, 1], [100_000, 145_000, 2]])
    y = lp.apply(np.array([450.0, 0.0, 0.0]), schedule)
    tau, u, a = lp.tau_ns, 0.01, math.exp(-45_000 / lp.tau_ns)
    y2_start = u * a * math.exp(-10_000 / tau)
    assert y[2] == pytest.approx(y2_start * tau * (1 - a), rel=1e-12)


# -- digitizer ----------------------------------------------------------------------------------


def _digitizer(k=4):
    return Digitizer(bits=8, input_range_v=0.5, samples_per_slot=k, gain_e_per_pe=1e6,
                     transimpedance_v_per_a=1e5)


def _pe_for_volts(d: Digitizer, volts, slot_ns):
    return volts / (d.gain_e_per_pe * ELEMENTARY_CHARGE_C * d.transimpedance_v_per_a) \
        * slot_ns / 1e9


def test_adc_codes_at_and_beyond_full_scale_set_the_saturation_flag():
    d, t = _digitizer(k=4), 45_000
    lsb = d.lsb_v
    assert lsb == pytest.approx(0.5 / 128)
    volts = np.array([0.0, 10.4 * lsb, 127 * lsb, 0.5, 1.5, -0.5, -0.5 - lsb])
    pe = _pe_for_volts(d, volts, t)
    codes = d.apply(pe, np.full(len(pe), t))
    sat = d.saturated(pe, np.full(len(pe), t))
    assert codes.tolist() == [0, 42, 508, 508, 508, -512, -512]  # k·code, k = 4
    assert sat.tolist() == [False, False, False, True, True, False, True]
    assert d.volts(pe, np.full(len(pe), t)) == pytest.approx(volts)


# -- timing -------------------------------------------------------------------------------------


def test_clock_offset_without_drift_is_the_nominal_schedule():
    clock = Clock(45_000, 0)
    nominal = pattern_schedule(3, clock, 0, 72_405_000)
    assert np.array_equal(ClockOffset(0, 0.0).apply(3, clock, 0, 72_405_000), nominal)
    shifted = ClockOffset(7000, 0.0).apply(3, clock, 0, 72_405_000)
    assert np.array_equal(shifted[:, :2], pattern_schedule(3, Clock(45_000, 7000), 0,
                                                           72_405_000)[:, :2])


def test_clock_drift_scales_the_pattern_clock_in_integer_ns():
    clock = Clock(45_000, 0)
    s = ClockOffset(0, 100.0).apply(3, clock, 0, 72_405_000)
    assert s.dtype == np.int64 and (s[:, 2] == np.arange(len(s)) % 3).all()
    assert np.array_equal(s[1:, 0], s[:-1, 1])
    n = len(s)
    assert s[-1, 1] == round(n * 45_000 * (1 + 100e-6))
    assert set(np.unique(s[:, 1] - s[:, 0])) <= {45_004, 45_005}
    assert s[-1, 1] <= 72_405_000 and n % 3 == 0


def test_trigger_jitter_moves_shared_edges_with_the_stated_spread():
    sched = pattern_schedule(3, Clock(45_000), 0, 45_000 * 30_000)
    jit = TriggerJitter(200.0).apply(sched, np.random.default_rng(9))
    assert jit.dtype == np.int64
    assert np.array_equal(jit[1:, 0], jit[:-1, 1])  # the trigger ending a slot starts the next
    d = (jit[:, 0] - sched[:, 0]).astype(float)
    assert abs(d.mean()) < Z * 200 / math.sqrt(len(d))
    assert abs(d.std() - 200) < Z * 200 / math.sqrt(2 * len(d))
    again = TriggerJitter(200.0).apply(sched, np.random.default_rng(9))
    assert np.array_equal(jit, again)


def test_transition_dark_time_shortens_every_light_window():
    sched = pattern_schedule(3, Clock(45_000), 0, 450_000)
    start, end = TransitionDarkTime(4000).apply(sched)
    assert np.array_equal(start, sched[:, 0] + 4000) and np.array_equal(end, sched[:, 1])
    with pytest.raises(ValueError, match="transition_ns"):
        TransitionDarkTime(45_000).apply(sched)


# -- optics -------------------------------------------------------------------------------------


def test_blur_is_its_own_adjoint():
    rng = np.random.default_rng(4)
    f = rng.integers(0, 2, size=(1, 48, 64)).astype(float)
    p = rng.uniform(0, 1, size=(1, 48, 64))
    blur = ProjectionBlur(1.7)
    assert np.sum(blur.apply(f) * p) == pytest.approx(np.sum(f * blur.apply(p)), rel=1e-12)
    inner = np.zeros((1, 48, 64))
    inner[0, 24, 32] = 1.0
    assert blur.apply(inner).sum() == pytest.approx(1.0)  # light is kept away from the edges


def test_mapping_adjoint_equals_imaging_the_frame():
    rng = np.random.default_rng(6)
    p = rng.uniform(0, 1, size=(2, 768, 1024))
    f = np.zeros((768, 1024))
    f[300:340, 500:530] = 1.0
    m = AffineMapping(offset_mirrors=(2.0, -3.0))
    imaged = np.roll(f, (2, -3), axis=(0, 1))  # DMD 1 mirror x lands on x + offset
    direct = (imaged[None] * p).sum(axis=(1, 2))
    adjoint = (f[None] * m.apply(p)).sum(axis=(1, 2))
    assert np.allclose(direct, adjoint, rtol=1e-12)


def map_point(mapping, row, col):
    """Where DMD 1 point (row, col) lands on DMD 2, as (row, col)."""
    a, o = mapping.matrix_offset()
    q = a @ np.array([row, col], np.float64) + o
    return q[0], q[1]


def test_mapping_geometry_rotates_counter_clockwise_about_the_centre():
    m = AffineMapping(rotation_deg=90.0)
    r, c = map_point(m, 383.5, 511.5 + 10)  # 10 mirrors right of the centre
    assert (r, c) == (pytest.approx(383.5 - 10), pytest.approx(511.5))  # → 10 mirrors up
    r, c = map_point(AffineMapping(scale=2.0), 383.5 + 1, 511.5)
    assert (r, c) == (pytest.approx(385.5), pytest.approx(511.5))


# -- contrast -----------------------------------------------------------------------------------


def test_contrast_leakage_equals_the_leaky_mirrors_computed_directly():
    rng = np.random.default_rng(8)
    frames = rng.integers(0, 256, size=(5, 16, 24)).astype(float)
    patterns = np.stack([np.ones((16, 24)), rng.integers(0, 769, size=(16, 24))]).astype(float)
    patterns[:, :, :4] = 0.0  # the pattern field does not cover the whole DMD
    c1, c2, fmax = 1 / 300, 1 / 2000, 255.0
    full_on = patterns.reshape(2, -1).max(axis=1)
    leaky_f = frames + c1 * (fmax - frames)
    leaky_p = patterns + c2 * (full_on[:, None, None] - patterns)
    direct = np.einsum("krc,prc->kp", leaky_f, leaky_p)
    ones = np.ones((1, 16, 24))
    ext = np.concatenate([patterns, ones])
    g = np.einsum("krc,prc->kp", frames, ext)
    stage = ContrastLeakage(c1, c2, fmax, full_on, patterns.reshape(2, -1).sum(axis=1),
                            float(ones.sum()))
    assert np.allclose(stage.apply(g), direct, rtol=1e-12)
