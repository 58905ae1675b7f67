"""The port contract every driver passes, whatever is behind it: the emulated and serial
drivers (tests/controller/test_drivers.py) and the vendor drivers over fakes of alp4lib and spcm
(tests/controller/test_vendor_drivers.py) call these same checks."""

from __future__ import annotations

import numpy as np
import pytest
from dmdbench.contracts import geometry
from dmdbench.contracts.ports import Detector, HardwareError, PatternDMD, Projector, pattern_crc
from dmdbench.sequences.sequence_file import Sequence


def check_ports(hardware) -> None:
    """Each device is the port it is wired as, identifies itself, and starts idle."""
    assert isinstance(hardware.projector, Projector)
    assert isinstance(hardware.pattern_dmd, PatternDMD)
    assert isinstance(hardware.detector, Detector)
    for device in hardware.devices().values():
        identity = device.identify()
        assert identity.manufacturer and identity.model and identity.serial
        assert device.status() == "idle"


def check_bad_arguments_refused_before_any_io(hardware) -> None:
    with pytest.raises(ValueError, match="frame_period_ns"):
        hardware.projector.set_timing(0)
    with pytest.raises(TypeError, match="phase_ns"):
        hardware.pattern_dmd.set_timing(45_000, 1.5)
    with pytest.raises(ValueError, match="patterns must be"):
        hardware.pattern_dmd.load_patterns(np.zeros((3, 10, 10)))
    with pytest.raises(ValueError, match="gain"):
        hardware.detector.configure(gain=-1.0)
    with pytest.raises(ValueError, match="max_samples"):
        hardware.detector.fetch(0)


def check_pattern_upload_crc_round_trip(hardware, patterns) -> None:
    crc = hardware.pattern_dmd.load_patterns(patterns)
    assert crc == pattern_crc(patterns) == hardware.pattern_dmd.patterns_crc()
    assert hardware.pattern_dmd.status() == "loaded"
    assert hardware.pattern_dmd.program() == tuple((q, 1) for q in range(len(patterns)))


def check_fetch_before_arm_and_start_before_load_are_refused(hardware) -> None:
    with pytest.raises(HardwareError, match="arm") as info:
        hardware.detector.fetch(10)
    assert info.value.device == "detector"
    with pytest.raises(HardwareError, match="no patterns") as info:
        hardware.pattern_dmd.start()
    assert info.value.device == "pattern_dmd"


def acquire_blocks(hardware, sequence, patterns, *, pattern_ns: int, phase_ns: int = 0,
                   sample_period_ns: int = 0, chunk: int = 40) -> list:
    """Drive the three ports by hand through one run (load, time, arm, start, fetch until the
    last block) and return every SampleBlock: the port sequence the controller follows."""
    hardware.projector.load_sequence(sequence)
    hardware.pattern_dmd.load_patterns(patterns)
    hardware.pattern_dmd.set_timing(pattern_ns, phase_ns)
    hardware.detector.configure(sample_period_ns=sample_period_ns)
    hardware.detector.arm()
    hardware.projector.start()
    hardware.pattern_dmd.start()
    blocks = []
    while not (blocks and blocks[-1].last):
        blocks.append(hardware.detector.fetch(chunk))
        assert len(blocks) < 10_000
    return blocks


def joined(blocks, field):
    """One field of every block, concatenated."""
    return np.concatenate([np.asarray(getattr(b, field)) for b in blocks])


# The drivers' shared run: a box drifting over a sequence of 15 frames, acquired in blocks.
FRAME_NS = 10_000
PATTERN_NS = 7_000


def moving_box(n_frames: int = 15, packing: str = "alp_binary_topdown") -> Sequence:
    """A lit box drifting right and down, one step per frame, with a dark last frame."""
    frames = np.zeros((n_frames, 768, 1024), np.uint8)
    for k in range(n_frames - 1):
        frames[k, 300 + 5 * k : 340 + 5 * k, 401 + 7 * k : 450 + 7 * k] = 1 + (k % 3)
    if packing == "alp_binary_topdown":
        stored = geometry.pack_binary(frames)
    else:
        stored = frames * 40
    return Sequence(stored, packing, FRAME_NS, np.zeros((n_frames, 2)), None, None, "box")


def acquire(hardware, sequence, patterns, *, phase_ns=300, sample_period_ns=0, chunk=40):
    return acquire_blocks(hardware, sequence, patterns, pattern_ns=PATTERN_NS,
                          phase_ns=phase_ns, sample_period_ns=sample_period_ns, chunk=chunk)
