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

import dmdbench.controller.drivers.spcm as spcm_driver
import numpy as np
import pytest
from dmdbench.contracts import geometry
from dmdbench.contracts.patterns import moment_patterns
from dmdbench.contracts.ports import MARK_FIRST, MARK_SLOT, HardwareError, pattern_bytes
from dmdbench.contracts.protocol.client import DeviceTimeout
from dmdbench.controller.drivers.spcm import decode
from dmdbench.controller.drivers.vendor import MissingDriverLibrary
from dmdbench.controller.settings import RunSettings
from dmdbench.sequences.sequence_file import Sequence

from dmdbench.cli import main
from dmdbench.hardware import open_hardware, parse_hardware_spec
from tests import fakes_alp, fakes_spcm
from tests.fakes_alp import FakeBoard
from tests.fakes_spcm import FakeCard
from tests.port_contract import (
    acquire_blocks,
    check_bad_arguments_refused_before_any_io,
    check_fetch_before_arm_and_start_before_load_are_refused,
    check_pattern_upload_crc_round_trip,
    check_ports,
    joined,
)

# not_under_mutants: the vendor drivers over fake vendor libraries (no mutated arithmetic)
pytestmark = pytest.mark.not_under_mutants

RATE_HZ = 50_000_000  # 20 ns samples
SAMPLE_NS = 10**9 // RATE_HZ
FRAME_NS = 50_000
PATTERN_NS = 45_000
OFFSET_NS = 3_000  # DMD 2 starts 3 µs after DMD 1's frame 0 (it runs on its own clock)
SPEC = (f"projector=alp://7001,pattern_dmd=alp://7002,"
        f"detector=spcm:///dev/spcm0?rate_hz={RATE_HZ}&range_mv=500")
# the two ways the synch lines reach the card (docs/hardware.md, 'Wiring'): the X lines in a
# 16-bit card's words (an M4i.44xx), or the 1:2:4 ladder on channel 1 of the paper's 8-bit
# M4i.22xx; the PMT's light in ADC codes per mirror lit on both DMDs, to suit each card's scale
CARDS = {
    "x": (dict(), "", 1 / 8),
    "ch1": (dict(product="M4i.2234-x8", sample_bytes=1, ladder_step_mv=300), "&markers=ch1",
            1 / 40),
}


def moving_box(n_frames: int = 8) -> Sequence:
    frames = np.zeros((n_frames, 768, 1024), np.uint8)
    for k in range(n_frames):
        frames[k, 300 + 6 * k : 360 + 6 * k, 400 + 9 * k : 470 + 9 * k] = 1
    return Sequence(geometry.pack_binary(frames), "alp_binary_topdown", FRAME_NS,
                    np.zeros((n_frames, 2)), None, None, "box")


class Bench:
    """The fakes wired together: what the card's channel 0 and X0..X2 see at each sample."""

    def __init__(self, boards: dict, card: FakeCard, spec: str = SPEC,
                 codes_per_mirror: float = 1 / 8):
        self.dmd1, self.dmd2, self.card = boards[7001], boards[7002], card
        self.spec, self.codes_per_mirror = spec, codes_per_mirror
        card.source = self.words
        self._light = None

    def _shown(self, board):
        if not board.runs or board.runs[-1][0] not in board.sequences:
            return None
        seq = board.sequences[board.runs[-1][0]]
        return seq, seq.picture_us * 1000

    def light(self) -> np.ndarray:
        """(F, S) light of frame k of DMD 1 under picture s of DMD 2, in ADC codes (not
        whole: ``codes`` quantizes it sample by sample)."""
        f1, f2 = self._shown(self.dmd1)[0].data, self._shown(self.dmd2)[0].data
        key = (id(f1), id(f2))
        if self._light is None or self._light[0] != key:
            both = np.array([[np.unpackbits(a & b).sum() for b in f2] for a in f1])
            self._light = key, both * self.codes_per_mirror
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
                code = np.where(on, codes(self.light()[np.minimum(k, seq1.frames - 1), s],
                                          first + np.arange(n)), 0)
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
            sums.append(float(codes(light[k, j % seq2.frames], np.arange(a, b)).sum()))
        markers = MARK_SLOT | np.where(np.arange(len(starts)) % seq2.frames == 0, MARK_FIRST, 0)
        return first * SAMPLE_NS, np.array(sums), markers


def codes(light: np.ndarray, index: np.ndarray) -> np.ndarray:
    """The card's codes of the PMT's light at samples ``index``: the light plus the noise that
    dithers it (a low-discrepancy sequence in [0, 1), the same for the same sample), floored.
    Without it an 8-bit card's ~70 codes of S1 would bias the centroid by ~1 %."""
    return np.floor(light + (index * 0.6180339887498949) % 1.0).astype(np.int64)


@pytest.fixture(params=list(CARDS))
def fakes(monkeypatch, request, fake_alp, fake_spcm):
    """The wired fakes, once with each card (CARDS); the bench's ``spec`` names it."""
    boards = {7001: FakeBoard(serial=7001), 7002: FakeBoard(serial=7002)}
    card_options, url_options, codes_per_mirror = CARDS[request.param]
    card = FakeCard(**card_options)
    fake_alp(boards)
    fake_spcm({"/dev/spcm0": card})
    monkeypatch.setattr(spcm_driver, "NOTIFY_SAMPLES", 4096)
    monkeypatch.setattr(spcm_driver, "BUFFER_SAMPLES", 4 * 4096)
    return boards, card, Bench(boards, card, SPEC + url_options, codes_per_mirror)


@pytest.fixture
def hw(fakes):
    hardware = open_hardware(fakes[2].spec)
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
    assert str(hw.detector.identify()).startswith(f"Spectrum,detector-{fakes[1].product},12345")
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
    with open_hardware(fakes[2].spec) as hw:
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


@pytest.mark.parametrize("fakes", ["x"], indirect=True)
def test_the_card_is_told_to_put_x0_x1_x2_into_bits_13_14_15(hw, fakes, patterns):
    _, card, _ = fakes
    acquire(hw, moving_box(3), patterns)
    assert card.digmode == {13: 0, 14: 1, 15: 2}
    assert card.loops == 0 and card.pre_trigger == 32
    assert all(card.x_modes[x] == fakes_spcm.C.SPCM_XMODE_DIGIN for x in range(3))


@pytest.mark.parametrize("fakes", ["x"], indirect=True)
def test_markers_missing_from_the_data_are_a_wiring_error_not_an_endless_run(
        hw, fakes, patterns, monkeypatch):
    monkeypatch.setattr(spcm_driver, "digmode_word", lambda spcm: spcm.SPCM_DIGMODE_OFF)
    with pytest.raises(HardwareError, match="no DMD 1 SYNCH OUT edge on X0 in the first 4064 "):
        acquire(hw, moving_box(3), patterns)


def test_decode_takes_the_lines_from_the_top_bits():
    words = np.array([0x0001, 0x1FFF, 0x2000 | 5, 0x4000 | 7, 0x8000 | 9], np.uint16)
    analog, x = decode(words.view(np.int16))
    assert analog.tolist() == [1, -1, 5, 7, 9]
    assert x.tolist() == [0, 0, 1, 2, 4]


@pytest.mark.parametrize("fakes", ["ch1"], indirect=True)
@pytest.mark.parametrize("edge", [1, 2, 3])
def test_ladder_edges_between_levels_never_make_markers_of_their_own(fakes, patterns, edge):
    """An 8-bit card's markers on the ladder: however many samples an edge spends between its
    levels (where X1 rising alone passes through X0's level), the card sees one slot per
    picture and one frame edge per frame, each timed to its first settled sample: late by at
    most the edge's length."""
    boards, card, bench = fakes
    with open_hardware(bench.spec) as hw:
        sharp = acquire(hw, moving_box(), patterns)
    card.edge_samples = edge
    with open_hardware(bench.spec) as hw:
        slow = acquire(hw, moving_box(), patterns)
    assert np.array_equal(joined(slow, "markers"), joined(sharp, "markers"))
    late = joined(slow, "t_ns") - joined(sharp, "t_ns")  # how far an edge's shape delays it
    assert late.min() >= 0 and late.max() <= edge * SAMPLE_NS and late.any()
    # each slot loses or gains at most the samples its two ends moved by
    assert np.abs(joined(slow, "values") - joined(sharp, "values")).max() <= 2 * edge * 127


@pytest.mark.parametrize("step, offset", [(0.5, 0), (3.7, 7), (30.0, 1000)])
def test_the_ladder_decoder_is_the_same_however_the_blocks_fall(step, offset):
    rng = np.random.default_rng(int(step * 10))
    lines = np.repeat(rng.integers(0, 8, 60), rng.integers(1, 9, 60))  # runs of 1..8 samples
    ladder = lines * step + rng.uniform(-0.3, 0.3, len(lines)) * step
    analog = np.arange(len(lines)) + offset
    whole = spcm_driver.LadderMarkers(step, 3)
    a1, x1 = whole(analog, ladder)
    assert len(a1) == len(lines) - 2 and np.array_equal(a1, analog[:len(a1)])
    # a level counts from the first of three samples that read it; shorter runs keep the last
    held = [i for i in range(len(a1)) if len(set(lines[i:i + 3])) == 1]
    assert all(x1[i] == lines[i] for i in held)
    assert all(x1[i] == x1[i - 1] for i in range(1, len(a1)) if i not in held)
    for cuts in (np.sort(rng.integers(0, len(lines), 7)), [1, 2, 3], [len(lines) - 1]):
        split = spcm_driver.LadderMarkers(step, 3)
        parts = [split(a, b) for a, b in zip(np.split(analog, cuts), np.split(ladder, cuts),
                                               strict=True)]
        assert np.array_equal(np.concatenate([p[1] for p in parts]), x1)
        assert np.array_equal(np.concatenate([p[0] for p in parts]), a1)


@pytest.mark.parametrize("fakes", ["ch1"], indirect=True)
@pytest.mark.parametrize("url_step, wired, why", [
    (150, 300, "holds 14 steps of the ladder"),  # the URL's step half the wired one
    (300, None, "no DMD 1 SYNCH OUT edge on X0"),  # nothing on channel 1
])
def test_a_ladder_that_is_not_what_the_url_says_is_a_wiring_error(fakes, patterns, url_step,
                                                                   wired, why):
    _, card, bench = fakes
    card.ladder_step_mv = wired
    with open_hardware(bench.spec + f"&marker_step_mv={url_step}") as hw:
        with pytest.raises(HardwareError, match=why) as info:
            acquire(hw, moving_box(3), patterns)
    assert info.value.device == "detector" and "docs/hardware.md" in str(info.value)


@pytest.mark.parametrize("query, why", [
    ("markers=ch2", "markers=x|ch1"),
    ("markers=ch1&marker_step_mv=400", "7 x marker_step_mv = 2800 mV, beyond"),
    ("markers=ch1&marker_range_mv=1000", "7 x marker_step_mv = 2100 mV, beyond"),
    ("marker_step_mv=-3", "bad option"),
])
def test_bad_marker_options_are_refused_with_the_fix(query, why):
    with pytest.raises(ValueError, match=why):
        spcm_driver.parse_spcm_url(f"spcm:///dev/spcm0?{query}")


# -- close, faults, allocation -----------------------------------------------------------------


def test_close_halts_and_frees_everything(fakes, patterns):
    boards, card, _ = fakes
    hw = open_hardware(fakes[2].spec)
    acquire(hw, moving_box(), patterns)
    hw.close()
    assert not any(b.allocated or b.sequences for b in boards.values())
    assert not card.opened and not card.running
    assert boards[7002].calls[-3:] == ["AlpDevHalt", "AlpSeqFree", "AlpDevFree"]


def test_a_failed_upload_frees_its_sequence_and_close_still_frees(fakes, patterns):
    boards, _, _ = fakes
    hw = open_hardware(fakes[2].spec)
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
        open_hardware(fakes[2].spec.replace("alp://7002", "alp://9999"))
    assert not any(b.allocated for b in boards.values())  # the projector opened first is freed
    with pytest.raises(HardwareError, match="cannot open /dev/spcm1"):
        open_hardware(fakes[2].spec.replace("spcm0", "spcm1"))


def test_trigger_in_makes_dmd2_a_slave_with_the_phase_as_trigger_delay(fakes, patterns):
    boards, _, _ = fakes
    with open_hardware(fakes[2].spec.replace("alp://7002", "alp://7002?trigger=in")) as hw:
        hw.pattern_dmd.load_patterns(patterns)
        with pytest.raises(HardwareError, match="trigger-in delay"):
            hw.pattern_dmd.set_timing(45_000, 500)
        hw.pattern_dmd.set_timing(45_000, 2_000)
        hw.pattern_dmd.start()
        board = boards[7002]
        (seq,) = board.sequences.values()
        assert board.proj_mode == fakes_alp.C.ALP_SLAVE and seq.trigger_in_delay_us == 2
        assert board.trigger_edge == fakes_alp.C.ALP_EDGE_RISING


@pytest.mark.parametrize("fakes", ["x"], indirect=True)
def test_the_card_refuses_what_it_cannot_do(fakes):
    _, card, _ = fakes
    card.x_avail = (fakes_spcm.C.SPCM_XMODE_TRIGOUT,) * 3
    with open_hardware(fakes[2].spec) as hw:
        hw.detector.configure(sample_period_ns=0)
        with pytest.raises(HardwareError, match="X0 cannot be a digital input"):
            hw.detector.arm()
    with open_hardware(fakes[2].spec.replace("range_mv=500", "range_mv=300")) as hw:
        with pytest.raises(HardwareError, match="input range ±300 mV"):
            hw.detector.arm()
    card.x_avail = FakeCard().x_avail
    card.sample_bytes = 1  # an 8-bit M4i.22xx
    with open_hardware(fakes[2].spec) as hw:
        with pytest.raises(HardwareError, match="1-byte samples, with no spare bits .*"
                                                "markers=ch1"):
            hw.detector.arm()
    with open_hardware(fakes[2].spec) as hw:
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
    from dmdbench.workflows.run import run_with_controller

    _, _, bench = fakes
    result = run_with_controller(moving_box(20), 45, tmp_path / "run.h5",
                                 settings=RunSettings(median=1), hardware=fakes[2].spec)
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
    from dmdbench.workflows.selftest import run_selftest

    checks = run_selftest(fakes[2].spec)
    assert [c.name for c in checks if not c.passed] == [], [c for c in checks if not c.passed]
    assert {c.name for c in checks} >= {"identify projector", "static scene centroid"}


@pytest.mark.hardware
@pytest.mark.skipif(not os.environ.get("DMDBENCH_VENDOR_HARDWARE"),
                    reason="set DMDBENCH_VENDOR_HARDWARE to the hardware spec, e.g. "
                           "projector=alp://0,pattern_dmd=alp://7002,detector=spcm:///dev/spcm0")
def test_selftest_on_the_real_bench():
    from dmdbench.workflows.selftest import run_selftest

    checks = run_selftest(os.environ["DMDBENCH_VENDOR_HARDWARE"])
    assert all(c.passed for c in checks), [c for c in checks if not c.passed]
