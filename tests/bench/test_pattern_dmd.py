"""bench.pattern_dmd.dmd.PatternDMDModel.load: new planes make the DMD "loaded" (its states are
idle | loaded | running, as the instruments report them), keep their CRC, and put the
display program back to each plane once.

What it expects: PatternDMD.load: the state loaded, the CRC kept, the program back to each
plane once
"""

from __future__ import annotations

import numpy as np
from dmdbench.bench.pattern_dmd.dmd import PatternDMDModel


def test_load_makes_the_dmd_loaded_with_the_default_program():
    dmd = PatternDMDModel(pattern_period_ns=45_000)
    assert dmd.state == "idle" and dmd.plane_count == 0
    dmd.program, dmd.state = ((1, 2), (0, 1)), "running"
    planes = np.zeros((3, 768, 1024), np.uint8)
    dmd.load(planes, 0x1234ABCD)
    assert dmd.state == "loaded" and dmd.crc == 0x1234ABCD and dmd.binary is planes
    assert dmd.program is None and dmd.shown_program() == ((0, 1), (1, 1), (2, 1))
