"""dual's second channel through the real ports (issue 27, step 1): the serial protocol's
``CONF:CHAN?`` and the fetch queries' channel argument against the served emulator, and the
run file's /intensities_off.

What it expects: a served dual run = the in-process one bit for bit, `/intensities_off` too.
"""

from __future__ import annotations

import h5py
import numpy as np
import pytest
from dmdbench.bench.config import load_config
from dmdbench.bench.serve import serve
from dmdbench.bench.serve.handlers import HANDLERS
from dmdbench.contracts.ports import HardwareError
from dmdbench.contracts.protocol import unpack_samples
from dmdbench.controller.run_file import read_run
from dmdbench.controller.settings import RunSettings
from dmdbench.sequences.sequence_file import load_sequence

from dmdbench.hardware import open_hardware
from dmdbench.workflows.run import RunOptions, run_with_controller
from tests.paths import REPO_ROOT

DOCS = REPO_ROOT / "docs" / "dual"


@pytest.fixture(scope="module")
def paper_dual():
    return load_config(DOCS / "paper-dual.toml")


@pytest.fixture(scope="module")
def sequence():
    return load_sequence("static-disk")


def _dual(sequence, out, **where):
    return run_with_controller(sequence, 45.0, out, settings=RunSettings(strategy="dual"),
                               options=RunOptions(force=True), **where)


def test_a_dual_run_over_the_served_ports_equals_the_in_process_one(paper_dual, sequence,
                                                                    tmp_path):
    """The paper's bench with a second PMT, served over ptys: two channels, and the whole dual
    run (dark run, gain calibration, run) bit for bit the in-process one, off channel and all."""
    with serve("pty", backend="numpy", config=paper_dual, seed=0) as bench:
        hw = open_hardware(bench.hardware_spec, timeout_s=5.0)
        try:
            assert hw.detector.channels() == 2
            served = _dual(sequence, tmp_path / "served.h5", hardware=hw)
        finally:
            hw.close()
    direct = _dual(sequence, tmp_path / "direct.h5", config=paper_dual, seed=0)
    assert np.array_equal(served.centroid, direct.centroid) and served.valid.all()
    a, b = read_run(tmp_path / "served.h5"), read_run(tmp_path / "direct.h5")
    for name in ("intensities", "intensities_off", "schedule"):
        assert np.array_equal(a.streams[name], b.streams[name]), name
    assert len(a.intensities_off) == len(a.intensities) > 0
    assert not np.array_equal(a.intensities_off, a.intensities)


def test_fetch_channel_argument_on_one_and_two_channel_detectors(paper_dual, sequence):
    """FETC? <max>,<start>,<channel>: channel 1 the off detector's values with channel 0's
    markers, times and flags; its CRC query takes the channel too; a one-channel detector says
    so and refuses channel 1; a channel other than 0 or 1 is out of range."""
    from dmdbench.contracts.patterns.strategies import strategy_encoding

    plan = strategy_encoding("dual")
    for config, channels in ((paper_dual, 2), (None, 1)):
        with serve("pty", backend="numpy", config=config, seed=0) as bench:
            hw = open_hardware(bench.hardware_spec, timeout_s=5.0)
            try:
                assert hw.detector.channels() == channels
                hw.projector.load_sequence(sequence)
                hw.pattern_dmd.load_patterns(plan.planes)
                hw.pattern_dmd.set_timing(45_000, 0)
                hw.detector.arm()
                hw.projector.start()
                hw.pattern_dmd.start()
                client = hw.detector.client
                on, start = unpack_samples(client.query_block("FETC?", 50, 0, crc=True))
                assert start == 0 and len(on) == 50
                on0, _ = unpack_samples(client.query_block("FETC?", 50, 0, 0, crc=True))
                assert np.array_equal(on.values, on0.values)
                if channels == 2:
                    off, _ = unpack_samples(client.query_block("FETC?", 50, 0, 1, crc=True))
                    for name in ("markers", "t_ns", "saturated"):
                        assert np.array_equal(getattr(off, name), getattr(on, name))
                    assert not np.array_equal(off.values, on.values)
                    block = hw.detector.fetch(50)  # the driver: both channels in one block
                    assert np.array_equal(block.values, on.values)
                    assert np.array_equal(block.values_off, off.values)
                else:
                    with pytest.raises(HardwareError, match="-221"):
                        client.query_block("FETC?", 50, 0, 1)
                    assert hw.detector.fetch(50).values_off is None
                with pytest.raises(HardwareError, match="-222"):
                    client.query_block("FETC?", 50, 0, 2)
            finally:
                hw.close()


def test_an_instrument_without_the_channel_query_has_one_channel(monkeypatch, paper_dual):
    """An instrument of before CONF:CHAN? answers -113 (undefined header): one channel, even
    where the world behind it has two."""
    monkeypatch.delitem(HANDLERS["detector"], "CONF:CHAN?")
    with serve("pty", backend="numpy", config=paper_dual) as bench:
        hw = open_hardware(bench.hardware_spec, timeout_s=5.0)
        try:
            assert hw.detector.channels() == 1
        finally:
            hw.close()


def test_old_run_files_without_the_off_channel_still_read(paper_dual, sequence, tmp_path):
    _dual(sequence, tmp_path / "dual.h5", config=paper_dual, seed=0)
    run = read_run(tmp_path / "dual.h5")
    with h5py.File(tmp_path / "dual.h5", "a") as f:  # as a file of before the off channel
        del f["intensities_off"]
    old = read_run(tmp_path / "dual.h5")
    assert "intensities_off" not in old.streams
    assert np.array_equal(old.intensities, run.intensities)
    one = run_with_controller(sequence, 45.0, tmp_path / "one.h5",
                              options=RunOptions(force=True))
    assert one.valid.any() and len(read_run(tmp_path / "one.h5").intensities_off) == 0
