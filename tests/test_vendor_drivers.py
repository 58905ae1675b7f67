"""The alp:// and spcm:// drivers: the port contract (tests/port_contract.py, the checks the
emulated and serial drivers pass) over fakes of alp4lib's ALP4 and Spectrum's spcm
(tests/fakes_alp.py, tests/fakes_spcm.py), wired together as on the bench (docs/hardware.md):
DMD 1's SYNCH OUT on the card's EXT0 and X0, DMD 2's SYNCH OUT 1 and 2 on X1 and X2, the
PMT's light (mirrors lit on both DMDs) on channel 0. Also: the missing-library line, the
mixed-spec refusal, the controller's own run over the fakes, and the opt-in real-hardware
selftest (DMDBENCH_VENDOR_HARDWARE)."""

from __future__ import annotations

import os
import sys

import numpy as np
import pytest

import controller.drivers.spcm as spcm_driver
from contracts import geometry
from contracts.patterns import moment_patterns
from contracts.ports import MARK_FIRST, MARK_SLOT, HardwareError, pattern_bytes
from contracts.protocol.client import DeviceTimeout
from controller.drivers.spcm import decode
from controller.drivers.vendor import MissingDriverLibrary
from dmdbench.cli import main
from dmdbench.hardware import open_hardware, parse_hardware_spec
from sequences.sequence_file import Sequence
from tests import fakes_alp, fakes_spcm
from tests.fakes_alp import FakeBoard, fake_alp4_module
from tests.fakes_spcm import FakeCard, fake_spcm_module
from tests.port_contract import (
    acquire_blocks,
    check_bad_arguments_refused_before_any_io,
    check_fetch_before_arm_and_start_before_load_are_refused,
    check_pattern_upload_crc_round_trip,
    check_ports,
    joined,
)

RATE_HZ = 50_000_000  # 20 ns samples
SAMPLE_NS = 10**9 // RATE_HZ
FRAME_NS = 50_000
PATTERN_NS = 45_000
OFFSET_NS = 3_000  # DMD 2 starts 3 µs after DMD 1's frame 0 (it runs on its own clock)
CODES_PER_MIRROR = 1 / 8  # the PMT and card: one ADC code per 8 mirrors lit on both DMDs
SPEC = (f"projector=alp://7001,pattern_dmd=alp://7002,"
        f"detector=spcm:///dev/spcm0?rate_hz={RATE_HZ}&range_mv=500")


def moving_box(n_frames: int = 8) -> Sequence:
    frames = np.zeros((n_frames, 768, 1024), np.uint8)
    for k in range(n_frames):
        frames[k, 300 + 6 * k : 360 + 6 * k, 400 + 9 * k : 470 + 9 * k] = 1
    return Sequence(geometry.pack_binary(frames), "alp_binary_topdown", FRAME_NS,
                    np.zeros((n_frames, 2)), None, None, "box")


class Bench:
    """The fakes wired together: what the card's channel 0 and X0..X2 see at each sample."""

    def __init__(self, boards: dict, card: FakeCard):
        self.dmd1, self.dmd2, self.card = boards[7001], boards[7002], card
        card.source = self.words
        self._light = None

    def _shown(self, board):
        if not board.runs or board.runs[-1][0] not in board.sequences:
            return None
        seq = board.sequences[board.runs[-1][0]]
        return seq, seq.picture_us * 1000

    def light(self) -> np.ndarray:
        """(F, S) ADC codes of frame k of DMD 1 under picture s of DMD 2."""
        f1, f2 = self._shown(self.dmd1)[0].data, self._shown(self.dmd2)[0].data
        key = (id(f1), id(f2))
        if self._light is None or self._light[0] != key:
            both = np.array([[np.unpackbits(a & b).sum() for b in f2] for a in f1])
            self._light = key, (both * CODES_PER_MIRROR).astype(np.int64)
        return self._light[1]

    def words(self, first: int, n: int, rate_hz: int) -> np.ndarray:
        t = (first + np.arange(n, dtype=np.int64)) * 10**9 // rate_hz
        x0 = x1 = x2 = np.zeros(n, bool)
        code = np.zeros(n, np.int64)
        one = self._shown(self.dmd1)
        two = self._shown(self.dmd2) if self.dmd2.running is not None else None
        if one is not None and two is not None:
            self.shown = (one, two, self.light())  # what expected_slots accounts for
        if one is not None:
            seq1, t1 = one
            k = t // t1
            lit = (t >= 0) & (k < seq1.frames)
            x0 = lit & (t % t1 < t1 // 2)
            if two is not None:
                seq2, t2 = two
                j = (t - OFFSET_NS) // t2
                on = lit & (t >= OFFSET_NS)
                s = j % seq2.frames
                phase = (t - OFFSET_NS) % t2 < t2 // 2
                x1, x2 = on & phase, on & phase & (s == 0)
                code = np.where(on, self.light()[np.minimum(k, seq1.frames - 1), s], 0)
            if t[-1] >= seq1.frames * t1:
                self.dmd1.finish()
        return np.minimum(code, 4095), (x0 | x1 << 1 | x2 << 2).astype(np.uint8)

    def expected_slots(self):
        """(t_ns, sums, markers) of every slot that starts before the run ends, from the
        light and the clocks (an independent account of what the card should integrate)."""
        (seq1, t1), (seq2, t2), light = self.shown
        end = seq1.frames * t1
        starts = np.arange(OFFSET_NS, end, t2)
        first = -(-starts // SAMPLE_NS)  # the first sample at or after each slot's start
        bounds = np.append(first, end // SAMPLE_NS)
        sums = []
        for j, (a, b) in enumerate(zip(bounds[:-1], bounds[1:], strict=True)):
            k = np.arange(a, b) * SAMPLE_NS // t1
            sums.append(float(light[k, j % seq2.frames].sum()))
        markers = MARK_SLOT | np.where(np.arange(len(starts)) % seq2.frames == 0, MARK_FIRST, 0)
        return first * SAMPLE_NS, np.array(sums), markers


@pytest.fixture
def fakes(monkeypatch):
    boards = {7001: FakeBoard(serial=7001), 7002: FakeBoard(serial=7002)}
    card = FakeCard()
    monkeypatch.setitem(sys.modules, "ALP4", fake_alp4_module(boards))
    monkeypatch.setitem(sys.modules, "spcm", fake_spcm_module({"/dev/spcm0": card}))
    monkeypatch.setattr(spcm_driver, "NOTIFY_SAMPLES", 4096)
    monkeypatch.setattr(spcm_driver, "BUFFER_SAMPLES", 4 * 4096)
    return boards, card, Bench(boards, card)


@pytest.fixture
def hw(fakes):
    hardware = open_hardware(SPEC)
    yield hardware
    hardware.close()


@pytest.fixture(scope="module")
def patterns():
    return moment_patterns().binary


def acquire(hardware, sequence, patterns, *, sample_period_ns=0, chunk=40):
    return acquire_blocks(hardware, sequence, patterns, pattern_ns=PATTERN_NS,
                          sample_period_ns=sample_period_ns, chunk=chunk)


# -- the port contract -------------------------------------------------------------------------


def test_ports_and_identity(hw, fakes):
    check_ports(hw)
    assert hw.projector.identify().manufacturer == "ViALUX"
    assert hw.projector.identify().serial == "7001"
    assert hw.pattern_dmd.identify().serial == "7002"
    assert str(hw.detector.identify()).startswith("Spectrum,detector-M4i.4421-x8,12345")
    assert hw.pattern_dmd.identify().model == "pattern_dmd-ALP4"


def test_bad_arguments_are_refused_before_any_io(hw, fakes):
    boards, card, _ = fakes
    before = [len(b.calls) for b in boards.values()] + [len(card.calls)]
    check_bad_arguments_refused_before_any_io(hw)
    assert [len(b.calls) for b in boards.values()] + [len(card.calls)] == before


def test_pattern_upload_is_topdown_at_bit_depth_one(hw, fakes, patterns):
    boards, _, _ = fakes
    check_pattern_upload_crc_round_trip(hw, patterns)
    (seq,) = boards[7002].sequences.values()
    assert seq.bit_depth == 1 and seq.data_format == fakes_alp.C.ALP_DATA_BINARY_TOPDOWN
    assert seq.data.tobytes() == pattern_bytes(patterns)
    assert seq.bin_mode == fakes_alp.C.ALP_BIN_UNINTERRUPTED


def test_device_refusals_are_hardware_errors(hw, fakes, patterns):
    check_fetch_before_arm_and_start_before_load_are_refused(hw)
    with pytest.raises(HardwareError, match="no per-slot gain|no gain of its own"):
        hw.detector.configure(gain=2.0)
    with pytest.raises(HardwareError, match="whole µs"):
        hw.pattern_dmd.set_timing(45_500)
    with pytest.raises(HardwareError, match="44000 ns"):
        hw.pattern_dmd.set_timing(40_000)
    with pytest.raises(HardwareError, match="defines t = 0"):
        hw.projector.set_timing(50_000, 300)
    hw.pattern_dmd.load_patterns(patterns)
    with pytest.raises(HardwareError, match="different lengths"):
        hw.pattern_dmd.set_program([(0, 1), (1, 2), (2, 1)])
    with pytest.raises(HardwareError, match="plane 5 does not exist"):
        hw.pattern_dmd.set_program([(5, 1)])
    grey = Sequence(np.zeros((2, 768, 1024), np.uint8), "uint8", FRAME_NS, np.zeros((2, 2)),
                    None, None, "grey")
    with pytest.raises(HardwareError, match="bit-depth-1"):
        hw.projector.load_sequence(grey)


def test_the_boards_limits_are_inquired(fakes, patterns):
    boards, _, _ = fakes
    boards[7001].memory_frames = 5
    boards[7002].min_picture_us = 60
    with open_hardware(SPEC) as hw:
        with pytest.raises(HardwareError, match="8 frames do not fit: the board has room for 5"):
            hw.projector.load_sequence(moving_box(8))
        hw.pattern_dmd.load_patterns(patterns)
        with pytest.raises(HardwareError, match=r"outside the board's \[60, 10000000\] µs"):
            hw.pattern_dmd.set_timing(45_000)


def test_timing_and_configuration_read_back(hw):
    hw.projector.set_timing(12_000, 0, True)
    assert hw.projector.timing() == (12_000, 0, True)
    hw.pattern_dmd.set_timing(45_000, 250)
    assert hw.pattern_dmd.timing() == (45_000, 250)
    hw.detector.configure(gain=1.0, sample_period_ns=20)
    assert hw.detector.configuration() == {"gain": 1.0, "sample_period_ns": 20}


def test_load_sequence_takes_the_sequence_period(hw, fakes):
    boards, _, _ = fakes
    hw.projector.set_timing(1_000_000, 0, False)
    sequence = moving_box()
    hw.projector.load_sequence(sequence)
    assert hw.projector.timing() == (FRAME_NS, 0, False)
    (seq,) = boards[7001].sequences.values()
    assert np.array_equal(seq.data, sequence.frames)


def test_short_run_per_slot_is_what_the_card_integrates(hw, fakes, patterns):
    boards, _, bench = fakes
    blocks = acquire(hw, moving_box(), patterns)
    t_ns, sums, markers = bench.expected_slots()
    assert np.array_equal(joined(blocks, "t_ns"), t_ns)
    assert np.array_equal(joined(blocks, "values"), sums)
    assert np.array_equal(joined(blocks, "markers"), markers)
    assert not joined(blocks, "saturated").any()
    assert [b.last for b in blocks] == [False] * (len(blocks) - 1) + [True]
    assert max(len(b) for b in blocks) <= 40
    assert hw.detector.status() == "done" and hw.projector.status() == "loaded"
    assert hw.pattern_dmd.status() == "running"
    one, two = boards[7001], boards[7002]
    assert one.runs[-1][1] is False and two.runs[-1][1] is True  # DMD 1 once, DMD 2 looped
    assert two.proj_mode == fakes_alp.C.ALP_MASTER
    gates = two.gates
    assert gates[fakes_alp.C.ALP_DEV_DYN_SYNCH_OUT1_GATE] == (1, 1, (1,))
    assert gates[fakes_alp.C.ALP_DEV_DYN_SYNCH_OUT2_GATE] == (3, 1, (1, 0, 0))


def test_sampled_samples_sum_to_the_slot_intensities(hw, fakes, patterns):
    per_slot = joined(acquire(hw, moving_box(), patterns), "values")
    for device in hw.devices().values():
        device.stop()
    blocks = acquire(hw, moving_box(), patterns, sample_period_ns=SAMPLE_NS, chunk=5000)
    values, markers, t_ns = (joined(blocks, n) for n in ("values", "markers", "t_ns"))
    assert np.array_equal(t_ns, np.arange(len(values)) * SAMPLE_NS)
    starts = np.flatnonzero(markers & MARK_SLOT)
    assert len(starts) == len(per_slot)
    assert np.array_equal(np.add.reduceat(values, starts), per_slot)
    assert hw.detector.configuration()["sample_period_ns"] == SAMPLE_NS


def test_a_stalled_card_times_out_naming_device_and_command(hw, fakes, patterns):
    _, card, _ = fakes
    card.stall_after = 8192
    with pytest.raises(DeviceTimeout, match="EXT0") as info:
        acquire(hw, moving_box(), patterns)
    assert info.value.device == "detector" and info.value.command == "fetch"


def test_the_card_is_told_to_put_x0_x1_x2_into_bits_13_14_15(hw, fakes, patterns):
    _, card, _ = fakes
    acquire(hw, moving_box(3), patterns)
    assert card.digmode == {13: 0, 14: 1, 15: 2}
    assert card.loops == 0 and card.pre_trigger == 32
    assert all(card.x_modes[x] == fakes_spcm.C.SPCM_XMODE_DIGIN for x in range(3))


def test_markers_missing_from_the_data_are_a_wiring_error_not_an_endless_run(
        hw, fakes, patterns, monkeypatch):
    monkeypatch.setattr(spcm_driver, "digmode_word", lambda spcm: spcm.SPCM_DIGMODE_OFF)
    with pytest.raises(HardwareError, match="no DMD 1 SYNCH OUT edge on X0 in the first 4064"):
        acquire(hw, moving_box(3), patterns)


def test_decode_takes_the_lines_from_the_top_bits():
    words = np.array([0x0001, 0x1FFF, 0x2000 | 5, 0x4000 | 7, 0x8000 | 9], np.uint16)
    analog, x = decode(words.view(np.int16))
    assert analog.tolist() == [1, -1, 5, 7, 9]
    assert x.tolist() == [0, 0, 1, 2, 4]


# -- close, faults, allocation -----------------------------------------------------------------


def test_close_halts_and_frees_everything(fakes, patterns):
    boards, card, _ = fakes
    hw = open_hardware(SPEC)
    acquire(hw, moving_box(), patterns)
    hw.close()
    assert not any(b.allocated or b.sequences for b in boards.values())
    assert not card.opened and not card.running
    assert boards[7002].calls[-3:] == ["AlpDevHalt", "AlpSeqFree", "AlpDevFree"]


def test_a_failed_upload_frees_its_sequence_and_close_still_frees(fakes, patterns):
    boards, _, _ = fakes
    hw = open_hardware(SPEC)
    board = boards[7002]
    module = sys.modules["ALP4"]
    real_put = module.ALP4.SeqPut

    def failing_put(self, *args, **kwargs):
        raise module.ALPError(fakes_alp.ADDR_INVALID)

    module.ALP4.SeqPut = failing_put
    try:
        with pytest.raises(HardwareError, match="AlpSeqPut: Error accessing user data") as info:
            hw.pattern_dmd.load_patterns(patterns)
        assert info.value.device == "pattern_dmd"
        assert board.sequences == {}
    finally:
        module.ALP4.SeqPut = real_put
    hw.close()
    assert not board.allocated


def test_alp_default_takes_the_first_free_board_and_a_missing_board_is_named(fakes):
    boards, _, _ = fakes
    spec = "projector=alp://0,pattern_dmd=alp://0?trigger=in,detector=spcm:///dev/spcm0"
    with open_hardware(spec) as hw:
        assert hw.projector.identify().serial == "7001"
        assert hw.pattern_dmd.identify().serial == "7002"
    assert not any(b.allocated for b in boards.values())
    with pytest.raises(HardwareError, match="AlpDevAlloc: The specified ALP device has not"):
        open_hardware(SPEC.replace("alp://7002", "alp://9999"))
    assert not any(b.allocated for b in boards.values())  # the projector opened first is freed
    with pytest.raises(HardwareError, match="cannot open /dev/spcm1"):
        open_hardware(SPEC.replace("spcm0", "spcm1"))


def test_trigger_in_makes_dmd2_a_slave_with_the_phase_as_trigger_delay(fakes, patterns):
    boards, _, _ = fakes
    with open_hardware(SPEC.replace("alp://7002", "alp://7002?trigger=in")) as hw:
        hw.pattern_dmd.load_patterns(patterns)
        with pytest.raises(HardwareError, match="trigger-in delay"):
            hw.pattern_dmd.set_timing(45_000, 500)
        hw.pattern_dmd.set_timing(45_000, 2_000)
        hw.pattern_dmd.start()
        board = boards[7002]
        (seq,) = board.sequences.values()
        assert board.proj_mode == fakes_alp.C.ALP_SLAVE and seq.trigger_in_delay_us == 2
        assert board.trigger_edge == fakes_alp.C.ALP_EDGE_RISING


def test_the_card_refuses_what_it_cannot_do(fakes):
    _, card, _ = fakes
    card.x_avail = (fakes_spcm.C.SPCM_XMODE_TRIGOUT,) * 3
    with open_hardware(SPEC) as hw:
        hw.detector.configure(sample_period_ns=0)
        with pytest.raises(HardwareError, match="X0 cannot be a digital input"):
            hw.detector.arm()
    with open_hardware(SPEC.replace("range_mv=500", "range_mv=300")) as hw:
        with pytest.raises(HardwareError, match="input range ±300 mV"):
            hw.detector.arm()
    card.x_avail = FakeCard().x_avail
    card.sample_bytes = 1  # an 8-bit M4i.22xx
    with open_hardware(SPEC) as hw:
        with pytest.raises(HardwareError, match="1-byte samples: the marker lines"):
            hw.detector.arm()
    with open_hardware(SPEC) as hw:
        with pytest.raises(HardwareError, match="divides 10"):
            hw.detector.configure(sample_period_ns=3)


# -- the switch point, the CLI, the controller -------------------------------------------------


@pytest.mark.parametrize("missing", [("ALP4", "spcm"), ("ALP4",), ("spcm",)])
def test_a_missing_vendor_library_is_one_line_exit_2(fakes, monkeypatch, capsys, missing):
    for name in missing:
        monkeypatch.setitem(sys.modules, name, None)  # import fails, installed or not
    rc = main(["selftest", "--hardware",
               "projector=alp://0,pattern_dmd=alp://1,detector=spcm:///dev/spcm0"])
    out, err = capsys.readouterr()
    assert rc == 2 and out == "" and len(err.strip().splitlines()) == 1
    assert "Traceback" not in err
    for name, package, extra in (("ALP4", "alp4lib", "alp"), ("spcm", "spcm", "spcm")):
        assert (f"needs the {package} package" in err) == (name in missing)
        assert (f"pip install 'dmdbench[{extra}]'" in err) == (name in missing)
    with pytest.raises(MissingDriverLibrary):
        open_hardware("projector=alp://0,pattern_dmd=alp://1,detector=spcm:///dev/spcm0")


@pytest.mark.parametrize("spec, why", [
    ("projector=alp://0,pattern_dmd=alp://1,detector=emulated://", "emulated DMDs' light"),
    ("projector=emulated://,pattern_dmd=emulated://,detector=spcm:///dev/spcm0",
     "make all three real"),
    ("projector=alp://7001,pattern_dmd=alp://7001,detector=spcm:///dev/spcm0", "both DMDs"),
    ("projector=alp://0,pattern_dmd=spcm:///dev/spcm0,detector=alp://1", "is a detector"),
    ("projector=alp://0,pattern_dmd=alp://1,detector=alp://2", "is a DMD"),
    ("projector=alp://x,pattern_dmd=alp://1,detector=spcm:///dev/spcm0", "alp://N"),
    ("projector=alp://0?trigger=maybe,pattern_dmd=alp://1,detector=spcm:///dev/spcm0",
     "trigger=internal|in"),
    ("projector=alp://0,pattern_dmd=alp://1,detector=spcm://?rate_hz=1", "needs the card"),
    ("projector=alp://0,pattern_dmd=alp://1,detector=spcm:///dev/spcm0?gain=2", "range_mv"),
])
def test_bad_and_mixed_vendor_specs_are_refused_with_the_reason(spec, why):
    with pytest.raises(ValueError, match=why):
        parse_hardware_spec(spec)


def test_the_mixed_spec_is_refused_in_the_cli_before_any_library_is_needed(capsys):
    rc = main(["selftest", "--hardware",
               "projector=alp://0,pattern_dmd=alp://1,detector=emulated://"])
    out = capsys.readouterr().out
    assert rc == 1 and "emulated DMDs' light" in out


def test_the_controller_runs_unchanged_over_the_vendor_drivers(fakes, tmp_path):
    """run_with_controller, THE chain, on the fakes: the run completes, and every pass's
    centroid is N·I2/I1, N·I3/I1 of the slot sums the card integrated."""
    from dmdbench.run import run_with_controller

    _, _, bench = fakes
    result = run_with_controller(moving_box(20), 45, tmp_path / "run.h5", hardware=SPEC,
                                 median=1)
    import h5py

    with h5py.File(tmp_path / "run.h5") as f:
        assert f.attrs["status"] == "complete"
        intensities, centroid = f["intensities"][()], f["centroid"][()]
        valid = f["valid"][()]
    t_ns, sums, markers = bench.expected_slots()
    first = int(np.argmax(markers & MARK_FIRST))
    passes = (len(sums) - first) // 3
    assert passes >= 6
    triples = sums[first : first + 3 * passes].reshape(-1, 3)
    assert np.array_equal(intensities[: 3 * passes], triples.ravel())
    assert valid[:passes].all()
    scale = moment_patterns().binary_scale
    want = np.stack([triples[:, 1] / triples[:, 0] * scale[1] / scale[0],
                     triples[:, 2] / triples[:, 0] * scale[2] / scale[0]], axis=1)
    np.testing.assert_allclose(centroid[:passes], want, rtol=1e-9)
    assert result is not None


def test_selftest_passes_on_the_fakes(fakes):
    """dmdbench selftest, every check, through the vendor drivers on the wired fakes."""
    from dmdbench.selftest import run_selftest

    checks = run_selftest(SPEC)
    assert [c.name for c in checks if not c.passed] == [], checks
    assert {c.name for c in checks} >= {"identify projector", "static scene centroid"}


@pytest.mark.hardware
@pytest.mark.skipif(not os.environ.get("DMDBENCH_VENDOR_HARDWARE"),
                    reason="set DMDBENCH_VENDOR_HARDWARE to the hardware spec, e.g. "
                           "projector=alp://0,pattern_dmd=alp://7002,detector=spcm:///dev/spcm0")
def test_selftest_on_the_real_bench():
    from dmdbench.selftest import run_selftest

    checks = run_selftest(os.environ["DMDBENCH_VENDOR_HARDWARE"])
    assert all(c.passed for c in checks), [c for c in checks if not c.passed]
