"""DMD 2's display program (steps of (plane, units)): the same port on the emulated device and
over the wire, validated the same way, reset by a new pattern upload."""

from __future__ import annotations

import numpy as np
import pytest
from dmdbench.bench.serve import serve
from dmdbench.contracts.patterns import moment_patterns
from dmdbench.contracts.ports import HardwareError

from dmdbench.hardware import open_hardware


@pytest.fixture(scope="module")
def binary():
    return moment_patterns().binary


def _check_program_port(dmd, binary):
    dmd.load_patterns(binary)
    assert dmd.program() == ((0, 1), (1, 1), (2, 1))  # the default: each plane once
    dmd.set_program([(0, 7), (2, 1), (1, 4), (2, 2)])
    assert dmd.program() == ((0, 7), (2, 1), (1, 4), (2, 2))
    dmd.load_patterns(binary)  # a new upload resets it
    assert dmd.program() == ((0, 1), (1, 1), (2, 1))
    for bad in ([], [(0, 0)], [(-1, 1)], [(0, 1, 2)], [(0, 1 << 17)], "x"):
        with pytest.raises((ValueError, TypeError)):
            dmd.set_program(bad)
    with pytest.raises((HardwareError, ValueError), match="plane 3"):
        dmd.set_program([(3, 1)])  # only planes 0..2 are loaded
    assert dmd.program() == ((0, 1), (1, 1), (2, 1))


def test_the_emulated_pattern_dmd_holds_a_program(binary):
    with open_hardware("emulated://?backend=numpy") as hw:
        _check_program_port(hw.pattern_dmd, binary)


def test_the_serial_driver_carries_the_program_over_a_pty(binary):
    with serve("pty", backend="numpy") as bench, open_hardware(bench.hardware_spec) as hw:
        _check_program_port(hw.pattern_dmd, binary)
        hw.pattern_dmd.set_program([(0, 3), (1, 1), (2, 2)])
        assert bench.world.pattern.program == ((0, 3), (1, 1), (2, 2))


def test_a_program_shapes_the_slots_the_detector_reports(binary):
    """Per-slot mode: one detector value per step, each as long as its units of ticks."""
    from dmdbench.sequences.sequence_file import load_sequence

    seq = load_sequence("static-disk")
    with open_hardware("emulated://?backend=numpy") as hw:
        hw.projector.load_sequence(seq)
        hw.pattern_dmd.load_patterns(binary)
        hw.pattern_dmd.set_program([(0, 3), (1, 1), (2, 2)])
        hw.pattern_dmd.set_timing(50_000, 0)
        hw.detector.configure(gain=1.0, sample_period_ns=0)
        hw.detector.arm()
        hw.pattern_dmd.start()
        hw.projector.start()
        blocks = []
        while True:
            block = hw.detector.fetch(4096)
            blocks.append(block)
            if block.last:
                break
        t = np.concatenate([b.t_ns for b in blocks])
        assert np.diff(t)[:6].tolist() == [150_000, 50_000, 100_000] * 2
        schedule = hw.world.run.schedule
        assert schedule[:3, 2].tolist() == [0, 1, 2]
        # the S1 step collects 3 ticks of light: three times a one-tick S1
        values = np.concatenate([b.values for b in blocks])
        lit_s1 = values[0] / 3
        assert lit_s1 > 0 and values[3] == values[0]
