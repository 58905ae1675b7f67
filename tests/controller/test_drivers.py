"""The drivers: one contract, run against emulated:// and against the virtual instruments over
real ptys; URL specs; timeouts, CRC corruption and retries; the emulated world's physics."""

from __future__ import annotations

import os
import time
import tty

import numpy as np
import pytest
from dmdbench.bench.emulator import EmulatedBench
from dmdbench.bench.instruments.emulated import emulated_devices
from dmdbench.bench.pmt.ideal import slot_sums
from dmdbench.bench.pmt.sampling import PiecewiseLight, sampled_light
from dmdbench.bench.serve import serve
from dmdbench.contracts.patterns import moment_patterns
from dmdbench.contracts.ports import MARK_FIRST, MARK_SLOT, pattern_crc
from dmdbench.contracts.protocol.spec import PROTOCOL_VERSION
from dmdbench.contracts.timeline import Clock, overlap_weights
from dmdbench.controller.drivers.serial import SerialDetector, SerialPatternDMD, upload_boxes
from hypothesis import given, settings
from hypothesis import strategies as st

from dmdbench.hardware import (
    DeviceTimeout,
    EmulatedWorld,
    Faults,
    Hardware,
    HardwareError,
    open_hardware,
    open_port,
    parse_hardware_spec,
)
from tests.port_contract import (
    FRAME_NS,
    PATTERN_NS,
    acquire,
    check_bad_arguments_refused_before_any_io,
    check_fetch_before_arm_and_start_before_load_are_refused,
    check_pattern_upload_crc_round_trip,
    check_ports,
    joined,
    moving_box,
)

# not_under_mutants: the drivers against the virtual instruments over pty and TCP
pytestmark = pytest.mark.not_under_mutants


@pytest.fixture(scope="module")
def sequence():
    return moving_box()


@pytest.fixture(scope="module")
def patterns():
    return moment_patterns().binary


@pytest.fixture(scope="module")
def bench():
    with serve("pty", backend="numpy") as b:
        yield b


@pytest.fixture(params=["emulated", "pty"])
def hw(request, bench):
    """(Hardware, its EmulatedWorld), all three instruments reset."""
    if request.param == "emulated":
        hardware = open_hardware("emulated://?backend=numpy")
        world = hardware.world
    else:
        hardware = open_hardware(bench.hardware_spec, timeout_s=2.0)
        world = bench.world
    world.faults = Faults()
    for device in hardware.devices().values():
        device.reset()
    yield hardware, world
    hardware.close()
    world.faults = Faults()


def test_identify_and_ports(hw):
    hardware, _ = hw
    for kind, device in hardware.devices().items():
        identity = device.identify()
        assert identity.model == f"{kind}-emulator"
        assert identity.firmware.endswith(f"protocol={PROTOCOL_VERSION}")
        assert str(identity).startswith(f"dmdbench,{kind}-emulator,")
    check_ports(hardware)


def test_timing_and_configuration_read_back(hw):
    hardware, _ = hw
    hardware.projector.set_timing(12_345, -17, True)
    assert hardware.projector.timing() == (12_345, -17, True)
    hardware.pattern_dmd.set_timing(45_000, 250)
    assert hardware.pattern_dmd.timing() == (45_000, 250)
    hardware.detector.configure(gain=0.1 + 0.2, sample_period_ns=500)
    assert hardware.detector.configuration() == {"gain": 0.1 + 0.2, "sample_period_ns": 500}


def test_pattern_upload_crc_round_trip(hw, patterns):
    hardware, _ = hw
    check_pattern_upload_crc_round_trip(hardware, patterns)


def test_load_sequence_takes_the_sequence_period(hw, sequence):
    hardware, world = hw
    hardware.projector.set_timing(1_000, 40, False)
    hardware.projector.load_sequence(sequence)
    assert hardware.projector.timing() == (FRAME_NS, 40, False)
    assert world.frame_count() == len(sequence)
    assert np.array_equal(world.sequence().frames, sequence.frames)


def test_bad_arguments_are_refused_before_any_io(hw):
    hardware, _ = hw
    check_bad_arguments_refused_before_any_io(hardware)


def test_device_refusals_are_hardware_errors(hw, sequence, patterns):
    hardware, _ = hw
    check_fetch_before_arm_and_start_before_load_are_refused(hardware)
    acquire(hardware, sequence, patterns)
    with pytest.raises(HardwareError, match="stop it first") as info:
        hardware.pattern_dmd.set_timing(45_000)
    assert info.value.device == "pattern_dmd"


def test_short_run_per_slot_equals_the_bench(hw, sequence, patterns):
    hardware, _ = hw
    blocks = acquire(hardware, sequence, patterns)
    acq = EmulatedBench(sequence, patterns, backend="numpy").acquire(Clock(PATTERN_NS, 300))
    assert np.array_equal(joined(blocks, "values"), acq.intensities)
    assert np.array_equal(joined(blocks, "t_ns"), acq.schedule[:, 0])
    want = MARK_SLOT | np.where(acq.schedule[:, 2] == 0, MARK_FIRST, 0)
    assert np.array_equal(joined(blocks, "markers"), want)
    assert [b.last for b in blocks] == [False] * (len(blocks) - 1) + [True]
    assert max(len(b) for b in blocks) <= 40
    assert hardware.detector.status() == "done" and hardware.projector.status() == "done"


def test_sampled_samples_sum_to_the_slot_intensities(hw, sequence, patterns):
    hardware, _ = hw
    per_slot = joined(acquire(hardware, sequence, patterns), "values")
    for device in hardware.devices().values():
        device.stop()
    blocks = acquire(hardware, sequence, patterns, sample_period_ns=PATTERN_NS // 7)
    values = joined(blocks, "values")
    assert len(values) == 7 * len(per_slot)
    assert np.array_equal(values.reshape(-1, 7).sum(axis=1), per_slot)
    markers = joined(blocks, "markers").reshape(-1, 7)
    assert np.all(markers[:, 0] & MARK_SLOT) and not markers[:, 1:].any()
    assert np.array_equal(np.diff(joined(blocks, "t_ns")), np.full(len(values) - 1, 1000))


def test_faults_dropped_marker_and_late_start(hw, sequence, patterns):
    hardware, world = hw
    world.faults = Faults(drop_marker_at=4, skip_slots=1)
    blocks = acquire(hardware, sequence, patterns)
    acq = EmulatedBench(sequence, patterns, backend="numpy").acquire(Clock(PATTERN_NS, 300))
    assert np.array_equal(joined(blocks, "values"), acq.intensities[1:])
    markers = joined(blocks, "markers")
    assert markers[3] == 0 and markers[0] == MARK_SLOT and markers[2] == MARK_SLOT | MARK_FIRST


def test_a_stalled_detector_times_out_naming_device_and_command(hw, sequence, patterns):
    hardware, world = hw
    world.faults = Faults(stall_after_samples=10)
    port = getattr(hardware.detector, "port", None)
    if port is not None:
        port.timeout = 0.2  # the fixture's 2 s, three tries, would be a slow test
    t0 = time.monotonic()
    with pytest.raises(DeviceTimeout, match="stalled after 10 samples|no answer") as info:
        acquire(hardware, sequence, patterns, chunk=4)
    assert info.value.device == "detector"
    assert info.value.command.startswith(("fetch", "FETC?"))
    assert isinstance(info.value, TimeoutError | HardwareError)
    assert time.monotonic() - t0 < 3 * 0.2 + 2


# -- emulated and pty agree to the bit --------------------------------------------------------


@pytest.mark.parametrize("sample_period_ns", [0, 1_000, 3_000])
def test_emulated_pty_and_tcp_runs_are_identical_to_the_bit(bench, patterns, sample_period_ns):
    sequence = moving_box(12, "uint8")
    bench.world.faults = Faults()
    runs = []
    with serve("tcp", backend="numpy") as tcp:
        for spec in ("emulated://?backend=numpy", bench.hardware_spec, tcp.hardware_spec):
            with open_hardware(spec, timeout_s=2.0) as hardware:
                for device in hardware.devices().values():
                    device.reset()
                hardware.detector.configure(gain=1.25)
                runs.append(acquire(hardware, sequence, patterns, phase_ns=-1234,
                                    sample_period_ns=sample_period_ns, chunk=33))
    emulated = runs[0]
    for other in runs[1:]:
        assert len(emulated) == len(other)
        for a, b in zip(emulated, other, strict=True):
            assert a.last == b.last
            for field in ("values", "markers", "t_ns", "saturated"):
                assert np.asarray(getattr(a, field)).tobytes() == \
                    np.asarray(getattr(b, field)).tobytes(), field


def test_g_is_computed_once_for_two_pattern_periods(monkeypatch, patterns):
    import dmdbench.bench.g_methods as g_methods
    calls = []
    real = g_methods.InnerProducts

    def counting(*args, **kwargs):
        calls.append(1)
        return real(*args, **kwargs)

    monkeypatch.setattr(g_methods, "InnerProducts", counting)
    sequence = moving_box(9)
    with open_hardware("emulated://?backend=numpy") as hardware:
        for period in (7_000, 5_000):
            hardware.projector.stop()
            hardware.pattern_dmd.stop()
            hardware.projector.load_sequence(sequence)
            hardware.pattern_dmd.load_patterns(patterns)
            hardware.pattern_dmd.set_timing(period)
            hardware.detector.arm()
            hardware.projector.start()
            hardware.pattern_dmd.start()
            assert hardware.detector.fetch(1000).last
    assert len(calls) == 1


# -- specs, kinds, dead links, corruption -----------------------------------------------------


def test_hardware_spec_parsing():
    assert parse_hardware_spec("") == dict.fromkeys(
        ("projector", "pattern_dmd", "detector"), "emulated://")
    spec = "projector=/dev/pts/5,pattern_dmd=serial:///dev/ttyUSB0?baud=9600,detector=loop://"
    assert parse_hardware_spec(spec) == {"projector": "/dev/pts/5",
                                         "pattern_dmd": "serial:///dev/ttyUSB0?baud=9600",
                                         "detector": "loop://"}
    assert parse_hardware_spec("socket://127.0.0.1:5000")["detector"] == \
        "socket://127.0.0.1:5002"
    assert parse_hardware_spec("emulated://?backend=numpy&seed=3")["projector"] == \
        "emulated://?backend=numpy&seed=3"


@pytest.mark.parametrize("spec, names", [
    ("nonsense://x", "nonsense"), ("projector=/dev/a,detector=/dev/b", "missing pattern_dmd"),
    ("projector=/dev/a,projector=/dev/b", "twice"), ("camera=/dev/a", "camera"),
    ("projector=,pattern_dmd=/dev/b,detector=/dev/c", "empty URL"),
    ("/dev/ttyUSB0", "one serial URL"), ("socket://127.0.0.1", "HOST:PORT"),
    ("emulated://?backend=cuda", "backend"), ("serial://?baud=9600", "device path"),
    ("projector=serial:///dev/x?baud=fast,pattern_dmd=loop://,detector=loop://", "baud"),
])
def test_malformed_specs_name_the_part_and_the_forms(spec, names):
    with pytest.raises(ValueError, match="allowed:") as info:
        parse_hardware_spec(spec)
    assert names in str(info.value)


def test_wrong_instrument_kind_is_a_clear_error(bench):
    urls = bench.urls
    spec = (f"projector={urls['detector']},pattern_dmd={urls['pattern_dmd']},"
            f"detector={urls['projector']}")
    with pytest.raises(HardwareError, match="answered as 'detector'.*expected a projector"):
        open_hardware(spec, timeout_s=2.0)


def test_a_silent_device_times_out_naming_device_and_command():
    master, slave = os.openpty()
    tty.setraw(slave)
    try:
        spec = f"projector={os.ttyname(slave)},pattern_dmd=loop://,detector=loop://"
        t0 = time.monotonic()
        with pytest.raises(DeviceTimeout) as info:
            open_hardware(spec, timeout_s=0.1, retries=1)
        assert time.monotonic() - t0 < 5.0  # two tries, one settling pause between them
        assert info.value.device == "projector" and info.value.command == "*CLS;*OPC?"
        assert "after 2 tries" in str(info.value)
    finally:
        os.close(master)
        os.close(slave)


def test_an_echoing_loop_is_not_an_instrument():
    spec = "projector=loop://,pattern_dmd=loop://,detector=loop://"
    with pytest.raises(HardwareError, match="projector"):
        open_hardware(spec, timeout_s=0.1, retries=0)


class CorruptingPort:
    """A real port whose replies (or writes) get one byte flipped: ``replies`` maps the index of
    an exchange (counted by writes) to the reply offset to corrupt; ``writes`` likewise."""

    def __init__(self, port, replies=None, writes=None):
        self.port, self.replies, self.writes = port, dict(replies or {}), dict(writes or {})
        self.sent: list[bytes] = []
        self._offset = 0

    def __getattr__(self, name):
        return getattr(self.port, name)

    def __setattr__(self, name, value):
        if name in ("timeout", "write_timeout"):
            setattr(self.port, name, value)
        else:
            object.__setattr__(self, name, value)

    def write(self, data):
        index = len(self.sent)
        self.sent.append(bytes(data))
        self._offset = 0
        if index in self.writes:
            data = bytearray(data)
            data[self.writes[index]] ^= 0x55
        return self.port.write(bytes(data))

    def read(self, n):
        data = bytearray(self.port.read(n))
        at = self.replies.get(len(self.sent) - 1)
        if at is not None and self._offset <= at < self._offset + len(data):
            data[at - self._offset] ^= 0x80
        self._offset += len(data)
        return bytes(data)


def _prepared_detector(bench, sequence, patterns, **corruption):
    with open_hardware(bench.hardware_spec, timeout_s=2.0) as hardware:
        for device in hardware.devices().values():
            device.reset()
        bench.world.faults = Faults()
        hardware.projector.load_sequence(sequence)
        hardware.pattern_dmd.load_patterns(patterns)
        hardware.pattern_dmd.set_timing(PATTERN_NS, 0)
        hardware.projector.start()
        hardware.pattern_dmd.start()
    port = CorruptingPort(open_port(bench.urls["detector"], 2.0), **corruption)
    return SerialDetector(port, url="test"), port


def test_a_corrupted_fetch_is_asked_again_with_the_same_start(bench, sequence, patterns):
    detector, port = _prepared_detector(bench, sequence, patterns, replies={1: 30, 3: 20})
    try:
        detector.arm()
        blocks = [detector.fetch(20), detector.fetch(1000)]
        assert detector.client.retried == 2
        assert [p.split(b" ")[1].split(b";")[0] for p in port.sent if p.startswith(b"FETC?")] == \
            [b"20,0", b"20,0", b"1000,20", b"1000,20"]
        acq = EmulatedBench(sequence, patterns, backend="numpy").acquire(Clock(PATTERN_NS))
        assert np.array_equal(joined(blocks, "values"), acq.intensities) and blocks[-1].last
    finally:
        detector.close()


def test_a_garbled_reply_to_a_command_is_an_error_not_a_retry(bench, sequence, patterns):
    detector, port = _prepared_detector(bench, sequence, patterns, replies={0: 0})
    try:
        with pytest.raises(HardwareError, match="garbled") as info:
            detector.arm()
        assert info.value.command == "ARM" and len(port.sent) == 1
    finally:
        detector.close()


def test_a_corrupted_upload_is_caught_by_the_crc_query_and_not_resent(bench, patterns):
    port = CorruptingPort(open_port(bench.urls["pattern_dmd"], 2.0), writes={1: 5000})
    dmd = SerialPatternDMD(port, url="test")
    try:
        dmd.reset()
        with pytest.raises(HardwareError, match="-161.*CRC mismatch") as info:
            dmd.load_patterns(patterns)
        assert info.value.device == "pattern_dmd" and info.value.command.startswith("PAT:LOAD")
        assert len(port.sent) == 3  # *RST, PAT:LOAD, PAT:CRC?
        assert dmd.load_patterns(patterns) == pattern_crc(patterns)  # the link is fine after
    finally:
        dmd.close()


def test_upload_boxes_are_byte_aligned_and_cover_the_lit_mirrors(sequence):
    boxes = list(upload_boxes(sequence.frames, sequence.packing))
    assert [b[0] for b in boxes] == list(range(len(sequence)))  # the dark last frame too
    k, r0, c0, rows, cols, data = boxes[0]
    assert (r0, c0, rows, cols) == (300, 400, 40, 56) and len(data) == 40 * 7
    assert boxes[-1][1:] == (0, 0, 0, 0, b"")


# -- the light integral (bench.pmt.sampling) --------------------------------------------------


@settings(max_examples=60, deadline=None)
@given(frame_ns=st.integers(3, 40), slot_ns=st.integers(2, 30), phase=st.integers(-20, 20),
       sample_ns=st.integers(1, 25), seed=st.integers(0, 2**16))
def test_sampled_light_equals_a_brute_force_integral(frame_ns, slot_ns, phase, sample_ns, seed):
    rng = np.random.default_rng(seed)
    n_frames, n_patterns = 12, 3
    inner = rng.integers(0, 1000, (n_frames, n_patterns))
    frames = Clock(frame_ns)
    schedule = EmulatedBench.schedule(_Stub(n_frames, frame_ns, n_patterns), Clock(slot_ns, phase))
    if not len(schedule):
        return
    w = overlap_weights(schedule[:, 0], schedule[:, 1], frames, n_frames)
    t_ns, values = sampled_light(schedule, w, inner, frames, sample_ns)
    per_ns = np.zeros(n_frames * frame_ns + 2 * sample_ns + slot_ns, np.int64)
    for s, e, p in schedule:
        t = np.arange(s, e)
        per_ns[t] = inner[t // frame_ns, p]
    brute = [per_ns[t : t + sample_ns].sum() for t in t_ns]
    assert np.array_equal(values, brute) and values.dtype == np.int64
    assert values.sum() == slot_sums(w, inner, schedule[:, 2]).sum()


class _Stub:
    """Just enough of an EmulatedBench for its ``schedule`` method."""

    def __init__(self, n_frames, frame_ns, n_patterns):
        self.duration_ns, self.pattern_count = n_frames * frame_ns, n_patterns
        self.shown_program = tuple((q, 1) for q in range(n_patterns))


def test_piecewise_light_cumulative_is_exact_at_breakpoints():
    light = PiecewiseLight(np.array([0, 10, 30]), np.array([10, 5, 2]), np.array([3, 7, 11]))
    assert light.cumulative([-5, 0, 5, 10, 12, 15, 20, 31, 40]).tolist() == \
        [0, 0, 15, 30, 44, 65, 65, 76, 87]
    with pytest.raises(ValueError, match="overlap"):
        PiecewiseLight(np.array([0, 5]), np.array([10, 5]), np.array([1, 1]))


class _Doubling:
    """A detector stage: gain 2, and 'clipped' above a level."""

    name = "doubling"

    def __init__(self, level):
        self.level, self.seen = level, []

    def apply(self, values, slot_ns, rng):
        self.seen.append((len(values), np.asarray(slot_ns).shape, isinstance(
            rng, np.random.Generator)))
        return 2 * values

    def saturated(self, values):
        return values > self.level


@pytest.mark.parametrize("sample_period_ns", [0, 1_000])
def test_detector_stages_plug_into_the_world(sequence, patterns, sample_period_ns):
    ideal = EmulatedBench(sequence, patterns, backend="numpy").acquire(Clock(PATTERN_NS, 300))
    stage = _Doubling(level=float(np.median(2 * ideal.intensities)))
    world = EmulatedWorld(backend="numpy", stages=[stage], seed=7)
    hardware = Hardware(*emulated_devices(world), world=world)
    blocks = acquire(hardware, sequence, patterns, sample_period_ns=sample_period_ns)
    values = joined(blocks, "values")
    n = len(values)
    assert stage.seen == [(n, (n, 3), True)]
    if sample_period_ns == 0:
        assert np.array_equal(values, 2 * ideal.intensities)
    assert np.array_equal(joined(blocks, "saturated"), values > stage.level)
