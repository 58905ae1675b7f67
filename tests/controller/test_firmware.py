"""The firmware controller on fake instruments: states, alignment, resync, faults, DSP."""

import numpy as np
import pytest
from dmdbench.contracts.ports import MARK_FIRST
from dmdbench.controller.dsp import StreamingMedian, median_filter
from dmdbench.controller.firmware import (
    LEGAL,
    Controller,
    ControllerFault,
    FaultCause,
    IllegalTransition,
    RingBuffer,
    RingOverflow,
    State,
)
from dmdbench.controller.firmware.states import StateMachine
from dmdbench.controller.run_file import RunWriter, read_run
from dmdbench.controller.settings import RunSettings
from hypothesis import given, settings
from hypothesis import strategies as st

from tests.fakes import (
    FakeClock,
    FakeHardware,
    FakePatternDMD,
    FakeSequence,
    TinyPatterns,
    stream_hardware,
    triple_values,
)

PERIOD = 45_000


def _controller(hw, clock=None, **kw):
    clock = clock or FakeClock(tick_ns=7)
    return Controller(hw, clock=clock, sleep_ns=clock.sleep_ns, **kw)


def _configured(hw, *, sample_period_ns=0, median=1, **kw):
    c = _controller(hw, **kw)
    c.configure(FakeSequence(), TinyPatterns(), PERIOD,
                RunSettings(sample_period_ns=sample_period_ns, median=median))
    c.arm()
    return c


def _run(hw, **kw):
    c = _configured(hw, **kw)
    blocks = []
    report = c.run(on_block=blocks.append)
    return c, report, _concat(blocks)


def _concat(blocks):
    keys = ("schedule", "intensities", "centroid", "centroid_filtered", "valid", "truth")
    return {k: np.concatenate([getattr(b, k) for b in blocks]) for k in keys} if blocks else {}


def _writer(path):
    binary, scale = TinyPatterns().weights()
    return RunWriter(path, config_toml="[run]\n", patterns_binary=binary, patterns_scale=scale)


# -- state machine ----------------------------------------------------------------------------


def test_a_run_walks_the_states_and_logs_every_transition_in_ns():
    c, report, out = _run(stream_hardware(triple_values(50), PERIOD), block_samples=16)
    path = [(t.source, t.target) for t in c.transitions]
    assert path == [(State.IDLE, State.CONFIGURED), (State.CONFIGURED, State.ARMED),
                    (State.ARMED, State.RUNNING), (State.RUNNING, State.DRAINING),
                    (State.DRAINING, State.IDLE)]
    stamps = [t.t_ns for t in c.transitions]
    assert all(isinstance(t, int) for t in stamps) and stamps == sorted(set(stamps))
    assert report.status == "complete" and report.centroids == 50
    np.testing.assert_allclose(out["centroid"], [[128.0, 64.0]] * 50)


@pytest.mark.parametrize("source", list(State))
def test_transition_table_is_enforced(source):
    for target in State:
        sm = StateMachine(FakeClock())
        sm.state = source
        if target in LEGAL[source]:
            sm.go(target)
            assert sm.state is target and len(sm.log) == 1
        else:
            with pytest.raises(IllegalTransition):
                sm.go(target)
            assert sm.state is source and sm.log == []


def test_commands_out_of_order_raise_and_change_nothing():
    c = _controller(stream_hardware(triple_values(3), PERIOD))
    with pytest.raises(IllegalTransition):
        c.arm()
    with pytest.raises(IllegalTransition):
        c.run()
    c.configure(FakeSequence(), TinyPatterns(), PERIOD)
    with pytest.raises(IllegalTransition):
        c.run()
    assert c.state is State.CONFIGURED


def test_fault_then_reset_returns_to_idle():
    c = _controller(FakeHardware(pattern_dmd=FakePatternDMD(crc_error=True)))
    with pytest.raises(ControllerFault):
        c.configure(FakeSequence(), TinyPatterns(), PERIOD)
    with pytest.raises(IllegalTransition):
        c.configure(FakeSequence(), TinyPatterns(), PERIOD)
    c.reset()
    assert c.state is State.IDLE and c.fault is None


# -- configuration faults ---------------------------------------------------------------------


def test_crc_error_on_pattern_upload_is_a_fault_naming_it():
    c = _controller(FakeHardware(pattern_dmd=FakePatternDMD(crc_error=True)))
    with pytest.raises(ControllerFault, match="CRC"):
        c.configure(FakeSequence(), TinyPatterns(), PERIOD)
    assert c.state is State.FAULT and c.fault.cause is FaultCause.PATTERN_CRC


def test_timing_read_back_mismatch_names_the_field():
    c = _controller(FakeHardware(pattern_dmd=FakePatternDMD(timing_error=8)))
    with pytest.raises(ControllerFault, match=r"pattern_dmd\.pattern_period_ns: set 45000, "
                                              r"read back 45008"):
        c.configure(FakeSequence(), TinyPatterns(), PERIOD)
    assert c.fault.cause is FaultCause.READBACK_MISMATCH


def test_detector_sampling_read_back_mismatch():
    hw = stream_hardware(triple_values(1), PERIOD, config_error=1)
    with pytest.raises(ControllerFault, match=r"detector\.sample_period_ns"):
        _controller(hw).configure(FakeSequence(), TinyPatterns(), PERIOD)


# -- alignment and resync ---------------------------------------------------------------------


def test_a_run_that_starts_mid_triple_aligns_on_s1():
    values = np.concatenate([[7.0, 9.0], triple_values(20)])  # S2, S3 of a pass before
    c, report, out = _run(stream_hardware(values, PERIOD, first_slot=1), block_samples=5)
    assert report.stats["leading_slots"] == 2 and report.stats["resyncs"] == 0
    assert report.centroids == 20
    assert out["schedule"][0].tolist() == [3 * PERIOD, 4 * PERIOD, 0]
    np.testing.assert_array_equal(out["intensities"], values[2:])


@pytest.mark.parametrize("mode", ["per-slot", "per-slot merged", "sampled"])
def test_a_dropped_marker_discards_the_broken_triple_and_resyncs(mode):
    values = triple_values(30)
    values[3 * 10 + 1] = 1e9  # S2 of pass 10: if it ever reached a centroid, it would show
    options = {"drop_markers": {3 * 10 + 1}}
    sample_period = 0
    if mode == "per-slot merged":
        options["merge"] = True
    if mode == "sampled":
        sample_period = PERIOD // 5
    hw = stream_hardware(values, PERIOD, **options)
    c, report, out = _run(hw, sample_period_ns=sample_period, block_samples=13)
    assert report.stats["resyncs"] == 1
    assert report.stats["discarded_triples"] == 1
    assert report.centroids == 29
    assert 10 not in out["schedule"][::3, 0] // (3 * PERIOD)
    np.testing.assert_allclose(out["centroid"], [[128.0, 64.0]] * 29)


def test_a_dropped_s1_marker_in_sampled_mode_costs_the_two_passes_it_merges():
    values = triple_values(30)
    hw = stream_hardware(values, PERIOD, drop_markers={3 * 10})
    _, report, out = _run(hw, sample_period_ns=PERIOD // 4, block_samples=50)
    # S3 of pass 9 swallows S1 of pass 10: both passes are broken, one resync
    assert report.stats["resyncs"] == 1 and report.stats["discarded_triples"] == 2
    assert report.centroids == 28


def test_an_s1_marker_out_of_pattern_order_breaks_the_triple():
    def s1_one_slot_late(values, markers, t_ns, saturated):
        markers[3 * 5] &= ~np.uint8(MARK_FIRST)  # DMD 2 slipped: S1 shows in the S2 slot
        markers[3 * 5 + 1] |= MARK_FIRST

    hw = stream_hardware(triple_values(20), PERIOD, tamper=s1_one_slot_late)
    _, report, out = _run(hw, block_samples=7)
    assert report.stats["resyncs"] == 1 and report.stats["discarded_triples"] == 1
    assert 5 not in out["schedule"][::3, 0] // (3 * PERIOD)


@pytest.mark.parametrize("shift, lost", [(PERIOD // 3, ()), (-PERIOD // 3, ()),
                                         (PERIOD * 6 // 10, ()), (-PERIOD * 6 // 10, ()),
                                         (PERIOD * 16 // 10, (7, 8)), (-PERIOD * 16 // 10, (7,)),
                                         (-PERIOD, (7,))])
def test_a_slot_keeps_its_index_by_the_observed_clock_or_collides(shift, lost):
    # Slots are numbered by the observed clock: a trigger a third of a period off is jitter
    # (kept); 0.6 of a period off, S3 of pass 7 would take a neighbour's index, but that
    # index is taken while its own is free, so it keeps its own. A period and a half off (or
    # a time stamp repeated from the slot before) it collides and breaks the passes involved.
    def moved(values, markers, t_ns, saturated):
        t_ns[3 * 7 + 2] += shift

    _, report, out = _run(stream_hardware(triple_values(20), PERIOD, tamper=moved))
    assert report.stats["discarded_triples"] == len(lost) and report.centroids == 20 - len(lost)
    assert report.stats["resyncs"] == (1 if lost else 0)
    kept = [k for k in range(20) if k not in lost]
    np.testing.assert_array_equal(out["schedule"][::3, 0], 3 * PERIOD * np.array(kept))
    if not lost:  # the slot as it happened: S2 ends where the moved S3 starts
        rows = out["schedule"][3 * 7 : 3 * 8]
        assert rows[1, 1] == rows[2, 0] == (3 * 7 + 2) * PERIOD + shift


def test_sampled_mode_sums_each_slot_exactly():
    values = np.arange(1.0, 3 * 40 + 1) * 1001.0
    _, _, per_slot = _run(stream_hardware(values, PERIOD))
    _, _, sampled = _run(stream_hardware(values, PERIOD), sample_period_ns=PERIOD // 9,
                         block_samples=100)
    np.testing.assert_array_equal(sampled["intensities"], values)
    for key in per_slot:
        np.testing.assert_array_equal(sampled[key], per_slot[key])


def test_dark_triples_are_invalid_never_nan():
    values = triple_values(10)
    values[9:12] = 0.0
    _, _, out = _run(stream_hardware(values, PERIOD), median=3)
    assert out["valid"].tolist() == [True] * 3 + [False] + [True] * 6
    assert np.isfinite(out["centroid"]).all() and np.isfinite(out["centroid_filtered"]).all()


def test_a_saturated_slot_invalidates_its_triple():
    saturated = np.zeros(30, bool)
    saturated[4] = True
    _, _, out = _run(stream_hardware(triple_values(10), PERIOD, saturated=saturated))
    assert out["valid"].tolist() == [True, False] + [True] * 8


# -- run-time faults --------------------------------------------------------------------------


def test_a_detector_that_stops_answering_is_a_timeout_fault_and_the_file_keeps_every_block(
        tmp_path):
    hw = stream_hardware(triple_values(40), PERIOD, stall_after=70)
    clock = FakeClock()
    c = _configured(hw, clock=clock, block_samples=12, timeout_ns=50_000_000)
    blocks = []
    with pytest.raises(ControllerFault, match="stopped answering"):
        with _writer(tmp_path / "run.h5") as w:
            c.run(w, on_block=blocks.append)
    assert c.state is State.FAULT and c.fault.cause is FaultCause.DEVICE_TIMEOUT
    assert clock.now_ns > 50_000_000  # the injected clock, not the wall clock, ran out
    run = read_run(tmp_path / "run.h5")
    assert run.status == "aborted" and "device timeout" in run.attrs["status_reason"]
    got = _concat(blocks)
    assert 0 < len(run.valid) == len(got["valid"]) <= 70 // 3
    for key, rows in got.items():
        np.testing.assert_array_equal(getattr(run, key), rows)
    assert "stop" in hw.detector.calls


def test_a_device_error_mid_run_is_a_fault_with_its_message(tmp_path):
    hw = stream_hardware(triple_values(40), PERIOD, error_after=60)
    c = _configured(hw, block_samples=12)
    with pytest.raises(ControllerFault, match="CRC mismatch in sample block"):
        with _writer(tmp_path / "run.h5") as w:
            c.run(w)
    assert c.fault.cause is FaultCause.DEVICE_ERROR
    run = read_run(tmp_path / "run.h5")
    assert run.status == "aborted" and "FETC?" in run.attrs["status_reason"]
    assert 0 < len(run.valid) <= 60 // 3


def test_ring_buffer_overflow_is_a_fault_not_silent_loss():
    hw = stream_hardware(triple_values(100), PERIOD, ignore_max=True)
    c = _configured(hw, sample_ring=64, block_samples=16)
    with pytest.raises(ControllerFault, match="ring buffer overflow"):
        c.run()
    assert c.fault.cause is FaultCause.RING_OVERFLOW


def test_a_stream_without_markers_fills_the_ring_and_faults():
    hw = stream_hardware(triple_values(100), PERIOD, drop_markers=set(range(300)))
    c = _configured(hw, sample_period_ns=PERIOD // 4, sample_ring=256, block_samples=64)
    with pytest.raises(ControllerFault, match="ring buffer overflow"):
        c.run()


def test_abort_during_a_run_stops_at_the_next_block(tmp_path):
    hw = stream_hardware(triple_values(200), PERIOD)
    c = _configured(hw, block_samples=30)
    with _writer(tmp_path / "run.h5") as w:
        report = c.run(w, on_block=lambda block: c.abort())
    assert report.status == "aborted" and c.state is State.IDLE
    run = read_run(tmp_path / "run.h5")
    assert run.status == "aborted" and "ABOR" in run.attrs["status_reason"]
    assert 0 < len(run.valid) < 200
    assert len(run.centroid_filtered) == len(run.valid)  # the median drained what was acquired
    assert len(run.intensities) == len(run.schedule) == 3 * len(run.valid)


# -- building blocks --------------------------------------------------------------------------


def test_ring_buffer_wraps_and_keeps_order():
    ring = RingBuffer("t", 8, a=np.int64)
    ring.push(a=np.arange(6))
    ring.consume(5)
    ring.push(a=np.arange(6, 13))
    assert len(ring) == 8 and ring.peek()["a"].tolist() == list(range(5, 13))
    with pytest.raises(RingOverflow):
        ring.push(a=np.arange(1))
    ring.consume(3)
    assert ring.peek(2)["a"].tolist() == [8, 9] and ring.free == 3


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 80), st.integers(1, 8), st.integers(0, 2**32 - 1), st.floats(0, 1))
def test_streaming_median_equals_whole_run_median(n, size, seed, p_invalid):
    rng = np.random.default_rng(seed)
    xy = rng.normal(size=(n, 2)).round(2)  # ties too
    valid = rng.random(n) >= p_invalid
    cuts = np.sort(rng.integers(0, n + 1, size=rng.integers(0, 6)))
    stream = StreamingMedian(size)
    bounds = zip(np.r_[0, cuts], np.r_[cuts, n], strict=True)
    parts = [stream.push(xy[a:b], valid[a:b]) for a, b in bounds]
    got = np.concatenate(parts + [stream.flush()])
    np.testing.assert_array_equal(got, median_filter(xy, valid, size))


def test_streaming_median_through_the_controller_equals_the_whole_run_median():
    rng = np.random.default_rng(5)
    values = triple_values(300) * np.repeat(rng.uniform(0.9, 1.1, 300), 3)
    values[3 * rng.choice(300, 20, replace=False)] = 0.0  # dark passes: invalid rows
    _, _, out = _run(stream_hardware(values, PERIOD), median=5, block_samples=17)
    np.testing.assert_array_equal(out["centroid_filtered"],
                                  median_filter(out["centroid"], out["valid"], 5))


# -- the same faults, injected by the emulated drivers' world ---------------------------------


@pytest.fixture(scope="module")
def scene():
    from dmdbench.workflows.selftest import known_scene

    return known_scene(90)  # 30 passes of 45 µs patterns


def _emulated_run(scene, tmp_path=None, *, sample_period_ns=0, **faults):
    from dmdbench.contracts.patterns import moment_patterns

    import dmdbench.hardware as drivers

    hw = drivers.open_hardware("emulated://?backend=numpy")
    hw.world.faults = drivers.Faults(**faults)
    c = _controller(hw, block_samples=40, timeout_ns=10_000_000)
    c.configure(scene, moment_patterns(), PERIOD,
                RunSettings(sample_period_ns=sample_period_ns, median=1))
    c.arm()
    blocks = []
    if tmp_path is None:
        return c, c.run(on_block=blocks.append), _concat(blocks)
    with _writer(tmp_path / "run.h5") as w:
        return c, c.run(w, on_block=blocks.append), _concat(blocks)


@pytest.mark.parametrize("sample_period_ns", [0, PERIOD // 9])
def test_emulated_world_mid_triple_start_and_dropped_marker(scene, sample_period_ns):
    _, clean, ref = _emulated_run(scene, sample_period_ns=sample_period_ns)
    assert clean.centroids == 30 and clean.stats["resyncs"] == 0
    _, report, out = _emulated_run(scene, sample_period_ns=sample_period_ns, skip_slots=1,
                                   drop_marker_at=3 * 12 + 1)
    assert report.stats["leading_slots"] == 2
    assert report.stats["resyncs"] == 1 and report.stats["discarded_triples"] == 1
    keep = np.ones(30, bool)
    keep[[0, 12]] = False  # the pass cut by the late start, and the one with the lost marker
    np.testing.assert_array_equal(out["centroid"], ref["centroid"][keep])
    np.testing.assert_array_equal(out["intensities"], ref["intensities"].reshape(-1, 3)[keep]
                                  .ravel())


def test_sampled_mode_on_the_emulated_world_equals_per_slot(scene):
    _, _, per_slot = _emulated_run(scene)
    _, _, sampled = _emulated_run(scene, sample_period_ns=PERIOD // 5)
    for key in per_slot:
        np.testing.assert_array_equal(sampled[key], per_slot[key], err_msg=key)


def test_emulated_world_stall_is_a_timeout_fault(scene, tmp_path):
    with pytest.raises(ControllerFault, match="device timeout"):
        _emulated_run(scene, tmp_path, stall_after_samples=50)
    run = read_run(tmp_path / "run.h5")
    assert run.status == "aborted" and "stalled after 50 samples" in run.attrs["status_reason"]
    assert 0 < len(run.valid) <= 50 // 3
