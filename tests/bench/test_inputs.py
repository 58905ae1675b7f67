"""Inputs that surviving mutants showed untested (benchmarks/mutation.py): integer readings into
the float stages (no truncation), integer bytes into unpacking, a schedule of two slots with a
gap, a clock window too short for any tick, and the stage a refusal names.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from dmdbench.bench.effects.timing import ClockOffset
from dmdbench.bench.pmt.stages import FirstOrderLowPass, GainNoise
from dmdbench.contracts import geometry as geo
from dmdbench.contracts.timeline import Clock

pytestmark = pytest.mark.mutation


def test_unpacking_takes_bytes_of_any_integer_dtype():
    packed = np.array([[0x80, 0x01]], dtype=np.int64)
    out = geo.unpack_binary(packed, 16)
    assert out.dtype == np.uint8 and out.tolist() == [[1] + [0] * 14 + [1]]
    assert geo.unpack_binary([[255]], 8).tolist() == [[1] * 8]


def test_the_detector_response_takes_integer_charges():
    lp = FirstOrderLowPass(20_000.0)
    charges = np.array([900, 0, 451, 1000], dtype=np.int64)
    lengths = np.full(4, 45_000)
    out = lp.apply(charges, lengths)
    assert out.dtype == np.float64
    np.testing.assert_array_equal(out, lp.apply(charges.astype(float), lengths))
    assert out[1] != int(out[1])  # the leak into the dark slot is not cut to an integer


def test_a_gap_between_two_slots_lets_the_detector_decay():
    lp = FirstOrderLowPass(20_000.0)
    tau, t, gap = lp.tau_ns, 45_000, 20_000
    schedule = np.array([[0, t, 0], [t + gap, 2 * t + gap, 1]])
    y = lp.apply(np.array([450.0, 0.0]), schedule)
    a = math.exp(-t / tau)
    rate_after_gap = 450.0 / t * math.exp(-gap / tau)  # settled at 0.01 pe/ns, then dark
    assert y[0] == pytest.approx(450.0)
    assert y[1] == pytest.approx(rate_after_gap * tau * (1 - a), rel=1e-12)


def test_gain_noise_takes_integer_counts_and_names_itself():
    rng = np.random.default_rng(5)
    counts = np.array([0, 1, 7, 300], dtype=np.int64)
    out = GainNoise(1.4).apply(counts, None, rng)
    assert out.dtype == np.float64 and out[0] == 0.0
    assert np.any(out[1:] != np.rint(out[1:]))  # gamma gains are not whole photoelectrons
    with pytest.raises(ValueError, match="^gain_noise is random"):
        GainNoise(1.4).apply(counts, None, None)


@pytest.mark.parametrize("t0, t1", [(0, 44_999), (10, 45_009), (5, 5)])
def test_a_clock_window_shorter_than_a_tick_has_no_slots(t0, t1):
    s = ClockOffset(0, 0.0).apply(3, Clock(45_000), t0, t1)
    assert s.shape == (0, 3) and s.dtype == np.int64


def test_shot_noise_names_itself_when_it_has_no_generator():
    from dmdbench.bench.pmt.stages import ShotNoise

    with pytest.raises(ValueError, match="^shot_noise is random"):
        ShotNoise().apply(np.ones(2), None, None)


def test_the_streaming_deconvolution_edges():
    from dmdbench.controller.dsp import StreamingDeconvolution

    tau = 1e9 / (2 * math.pi * 20_000.0)
    lp = FirstOrderLowPass(20_000.0)
    x = np.array([900.0, 100.0, 500.0, 700.0, 0.0, 300.0])
    y = lp.apply(x, np.full(6, 45_000))
    d = StreamingDeconvolution(tau, 45_000)
    assert d.push(np.zeros(0), np.zeros(0, np.int64)).shape == (0,)  # an empty block
    # integer readings (ADC codes) are not truncated
    codes = np.rint(y).astype(np.int64)
    out = StreamingDeconvolution(tau, 45_000).push(codes, np.arange(6))
    assert out.dtype == np.float64
    np.testing.assert_array_equal(out, StreamingDeconvolution(tau, 45_000).push(
        codes.astype(float), np.arange(6)))
    # one lost slot (indices 0, 1, 2, 4, ...) restarts the inverse, settled on slot 4
    y_after = lp.apply(x[3:], np.full(3, 45_000))  # the detector as it restarts there
    got = StreamingDeconvolution(tau, 45_000).push(np.concatenate([y[:3], y_after]),
                                                   np.array([0, 1, 2, 4, 5, 6]))
    np.testing.assert_allclose(got, x, rtol=1e-9)
    # any time constant > 0 is taken, also below a nanosecond
    fast_detector = FirstOrderLowPass(1e9 / (2 * math.pi * 0.5))  # τ = 0.5 ns
    fast = StreamingDeconvolution(fast_detector.tau_ns, 45_000)
    assert fast.tau_ns == pytest.approx(0.5)
    np.testing.assert_allclose(fast.push(fast_detector.apply(x, np.full(6, 45_000)),
                                         np.arange(6)), x, rtol=1e-12, atol=1e-9)


def test_times_in_any_integer_or_whole_float_form_give_int64_ticks():
    clock = Clock(45_000, -7)
    for n in (np.array([0, 3], np.int32), [0.0, 3.0], (0, 3)):
        start = clock.start_ns(n)
        assert start.dtype == np.int64 and start.tolist() == [-7, 134_993]
    for t in (np.array([-8, 134_993], np.int32), [-8.0, 134_993.0]):
        tick = clock.tick_at(t)
        assert tick.dtype == np.int64 and tick.tolist() == [-1, 3]


def test_a_frame_of_the_wrong_width_names_what_its_packing_needs():
    from dmdbench.bench.compute import InnerProducts

    engine = InnerProducts(np.ones((1, 4, 20), np.uint8), backend="numpy")
    for packing, frames, needs in (("uint8", np.zeros((1, 4, 19), np.uint8), "(F, 4, 20)"),
                                   ("float", np.zeros((1, 4, 21)), "(F, 4, 20)"),
                                   ("alp_binary_topdown", np.zeros((1, 4, 2), np.uint8),
                                    "(F, 4, ceil(20/8) = 3 packed bytes)")):
        with pytest.raises(ValueError) as info:
            engine(frames, packing)
        assert str(info.value).endswith(f"packing {packing!r} needs {needs}")
