"""A saturating detector and ADC: codes at and beyond full scale read the top code exactly and
set the saturation flag, codes never wrap, and a triple with a clipped slot is invalid and
flagged (``/saturated`` beside ``/intensities``) on both run paths, never a silently wrong
centroid.
"""

from __future__ import annotations

import numpy as np
import pytest
from dmdbench.bench.config import load_config
from dmdbench.bench.emulator import EmulatedBench
from dmdbench.bench.pmt.stages import ELEMENTARY_CHARGE_C, Digitizer
from dmdbench.contracts.patterns import moment_patterns
from dmdbench.contracts.timeline import Clock
from dmdbench.controller.run_file import read_run
from dmdbench.controller.settings import RunSettings

from dmdbench.workflows.run import run_with_controller
from tests.oracle import direct_run

pytestmark = pytest.mark.hard

NUMPY = "emulated://?backend=numpy"
T_NS = 45_000


def digitizer(bits, k, range_v=0.5):
    return Digitizer(bits=bits, input_range_v=range_v, samples_per_slot=k, gain_e_per_pe=1e6,
                     transimpedance_v_per_a=1e5)


def pe_for_volts(d: Digitizer, volts):
    """Photoelectrons of a 45-µs slot whose mean amplifier voltage is ``volts``."""
    volts = np.asarray(volts, dtype=np.float64)
    return volts / (d.gain_e_per_pe * ELEMENTARY_CHARGE_C * d.transimpedance_v_per_a) \
        * T_NS / 1e9


def codes(d, pe):
    t = np.full(len(pe), T_NS)
    return d.apply(pe, t), d.saturated(pe, t)


OVERFLOW_OK = pytest.mark.filterwarnings("ignore:overflow encountered:RuntimeWarning")


@OVERFLOW_OK
@pytest.mark.parametrize("bits", [1, 2, 8, 12, 16, 24])
@pytest.mark.parametrize("k", [1, 40, 10**7])
def test_at_and_beyond_full_scale_the_top_code_exactly_and_the_flag(bits, k):
    d = digitizer(bits, k)
    half = 2 ** (bits - 1)
    top, bottom = k * (half - 1), -k * half
    v = d.input_range_v
    beyond = np.array([v, np.nextafter(v, 2 * v), 1.001 * v, 2 * v, 1e3 * v, 1e300])
    pe = np.concatenate([pe_for_volts(d, beyond), [1e300, np.inf]])  # volts overflow to inf
    high, high_sat = codes(d, pe)
    assert high.tolist() == [top] * len(pe) and high_sat.all()
    # −V is the bottom code itself (codes −2^(b−1) … 2^(b−1) − 1): beyond is one LSB further
    low, low_sat = codes(d, -pe_for_volts(d, beyond + d.lsb_v))
    assert low.tolist() == [bottom] * len(beyond) and low_sat.all()
    assert codes(d, np.array([-np.inf]))[0].tolist() == [bottom]
    # the last code inside the range reads the same top code, without the flag
    inside, inside_sat = codes(d, pe_for_volts(d, [(half - 1) * d.lsb_v, -half * d.lsb_v]))
    assert inside.tolist() == [top, bottom] and not inside_sat.any()


@pytest.mark.parametrize("bits, k", [(8, 40), (8, 1), (12, 3), (24, 10**7)])
def test_the_flag_starts_where_the_rounded_sum_leaves_the_code_range(bits, k):
    d = digitizer(bits, k)
    top = k * (2 ** (bits - 1) - 1)
    edge = (top + 0.5) * d.lsb_v / k  # k·v/LSB = top + ½: rounds beyond the top code
    eps = 0.1 * d.lsb_v / k  # a tenth of a code of the sum
    out, sat = codes(d, pe_for_volts(d, [edge - eps, edge + eps]))
    assert out.tolist() == [top, top] and sat.tolist() == [False, True]
    assert edge < d.input_range_v  # the flag is set below full scale already, for k > 1 too


@OVERFLOW_OK
@pytest.mark.parametrize("bits, k", [(8, 40), (16, 1), (24, 10**7)])
def test_codes_never_wrap_over_the_whole_input_range(bits, k):
    d = digitizer(bits, k)
    half = 2 ** (bits - 1)
    v = d.input_range_v
    volts = np.concatenate([-np.logspace(300, -6, 2000), [0.0], np.logspace(-6, 300, 2000),
                            np.linspace(-1.5 * v, 1.5 * v, 20_001)])
    volts.sort()
    out, sat = codes(d, pe_for_volts(d, volts))
    assert np.isfinite(out).all() and np.array_equal(out, np.rint(out))
    assert out.min() == -k * half and out.max() == k * (half - 1)
    assert (np.diff(out) >= 0).all(), "a larger voltage gave a smaller code: it wrapped"
    assert np.array_equal(out.astype(np.int64).astype(np.float64), out)  # exact as int64
    assert sat[volts >= v].all() and sat[volts <= -v - d.lsb_v].all()
    assert not sat[np.abs(volts) < v - d.lsb_v].any()


# -- through the bench and into run files --------------------------------------------------------


@pytest.fixture(scope="module")
def big_then_small(hc):
    """A disk of r = 10 px for 90 frames, then r = 5 px for 90 frames, at the field centre."""
    def frames(radius):
        return hc.render_text(hc.disk_scene([(128.5, 128.5)], radius, "binary")).frames[0]

    big, small = frames(10.0), frames(5.0)
    return hc.sequence_of(np.stack([big] * 90 + [small] * 90), "alp_binary_topdown")


@pytest.fixture(scope="module")
def clipping():
    """``paper`` with 3× the flux: the r = 10 px disk's S1 slot (~0.7 V) is beyond the ±0.5 V
    range, its S2 and S3 (~0.35 V) and the r = 5 px disk (~0.2 V) are not. (No bandwidth
    limit: the slot-to-slot leakage of the 20 kHz detector would bias the centroids.)"""
    paper = load_config("paper")
    return paper.with_changes(light={"flux_pe_per_mirror_us":
                                     3 * paper.light.flux_pe_per_mirror_us},
                              pmt={"bandwidth_hz": None})


def _direct(seq, config, seed):
    bench = EmulatedBench(seq, moment_patterns().binary, backend="numpy", config=config)
    return bench.acquire(Clock(T_NS), np.random.default_rng(seed))


@pytest.mark.parametrize("path", ["direct_run", "controller"])
def test_a_saturated_triple_is_invalid_and_flagged_in_the_run_file(tmp_path, big_then_small,
                                                                   clipping, path):
    out = tmp_path / "run.h5"
    if path == "direct_run":
        result = direct_run(big_then_small, 45, out, backend="numpy", config=clipping, seed=4)
    else:
        result = run_with_controller(big_then_small, 45, out, settings=RunSettings(median=5),
                                     hardware=NUMPY, config=clipping, seed=4)
    acq = _direct(big_then_small, clipping, 4)
    run = read_run(out)
    assert run.status == "complete"
    assert run.saturated.shape == run.intensities.shape == (3 * len(run.valid),)
    np.testing.assert_array_equal(run.saturated, acq.saturated)
    np.testing.assert_array_equal(result.saturated, acq.saturated)
    np.testing.assert_array_equal(run.intensities, acq.intensities)
    sat = run.saturated.reshape(-1, 3)
    top = clipping.digitizer.samples_per_slot * (2 ** (clipping.digitizer.bits - 1) - 1)
    # the r = 10 px disk clips its S1 slot, and only that; the r = 5 px disk never clips
    assert sat[:25, 0].all() and not sat[:25, 1:].any() and not sat[35:].any()
    assert (run.intensities[run.saturated] == top).all() and run.intensities.max() == top
    clipped = sat.any(axis=1)
    np.testing.assert_array_equal(run.valid, ~clipped)
    assert (run.centroid[clipped] == 0).all()  # marked, stored as (0, 0), never half-right
    assert 20 <= clipped.sum() <= 35
    # the unclipped triples see the small disk where it is: ~10 px of shot noise per triple
    # (σ_x ≈ x·sqrt(F·(1/λ1 + 1/λ2)), λ1 ≈ 550 pe), their mean within 4σ of the centre
    mean = run.centroid[run.valid].mean(axis=0)
    assert np.all(np.abs(mean - 128.5) < 4 * 10 / np.sqrt(run.valid.sum())), mean


def test_both_paths_flag_the_same_slots_bit_for_bit(tmp_path, big_then_small, clipping):
    direct = direct_run(big_then_small, 45, tmp_path / "a.h5", backend="numpy",
                          config=clipping, seed=9)
    ctrl = run_with_controller(big_then_small, 45, tmp_path / "b.h5",
                               settings=RunSettings(median=5), hardware=NUMPY, config=clipping,
                               seed=9)
    a, b = read_run(tmp_path / "a.h5"), read_run(tmp_path / "b.h5")
    # (not /schedule: the direct path records the slots as they happened, jitter included;
    # the controller knows only its configured clock)
    for name in ("intensities", "saturated", "valid", "centroid"):
        np.testing.assert_array_equal(a.streams[name], b.streams[name], err_msg=name)
    np.testing.assert_array_equal(direct.valid, ctrl.valid)


@pytest.mark.parametrize("flux", [1e3, 1e9])  # 1e9 pe per mirror per µs: the config's maximum
def test_an_absurd_flux_clips_every_slot_to_the_top_code_and_never_wraps(tmp_path, flux):
    from dmdbench.sequences import load_sequence

    seq = load_sequence("static-disk")
    cfg = load_config("paper").with_changes(light={"flux_pe_per_mirror_us": flux})
    run_with_controller(seq, 45, tmp_path / "run.h5", settings=RunSettings(median=5),
                        hardware=NUMPY, config=cfg, seed=1)
    run = read_run(tmp_path / "run.h5")
    top = cfg.digitizer.samples_per_slot * (2 ** (cfg.digitizer.bits - 1) - 1)
    assert np.isfinite(run.intensities).all() and run.intensities.min() > 0  # never wraps
    assert (run.intensities == top).all() and run.saturated.all()
    assert not run.valid.any() and (run.centroid == 0).all()
