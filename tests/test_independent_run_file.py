"""Every block lands in the run file, the last one included: the rows in the file are exactly
what was appended (RunWriter) and exactly what the controller handed out (on_block), and their
number is the one the run's schedule gives — for a complete run and for an aborted one.

Counts are derived, not measured: the fake detector plays n whole passes (3n slots, one
integrated sample per slot), so a complete run holds n triples, 3n slots and n filtered
centroids; a run aborted after its first block drains what it fetched, whole passes only.
"""

from __future__ import annotations

import numpy as np
import pytest

from controller.firmware import Controller
from controller.run_file import STREAMS, RunWriter, read_run
from tests.fakes import FakeClock, FakeSequence, TinyPatterns, stream_hardware, triple_values

PERIOD = 45_000
SLOT_STREAMS = ("schedule", "intensities", "saturated")
PASS_STREAMS = ("centroid", "valid", "truth", "truth_valid", "centroid_filtered")


def _writer(path):
    binary, scale = TinyPatterns().weights()
    return RunWriter(path, config_toml="[run]\n", patterns_binary=binary, patterns_scale=scale)


def _controller(values, *, median, block_samples):
    clock = FakeClock(tick_ns=7)
    c = Controller(stream_hardware(values, PERIOD), clock=clock, sleep_ns=clock.sleep_ns,
                   block_samples=block_samples)
    c.configure(FakeSequence(), TinyPatterns(), PERIOD, median=median)
    c.arm()
    return c


def _concat(blocks, name):
    return np.concatenate([b.streams()[name] for b in blocks])


@pytest.mark.parametrize("n_passes, block_samples, median", [(200, 30, 5), (101, 17, 1),
                                                             (50, 7, 4), (64, 300, 3)])
def test_a_complete_run_file_holds_every_block_including_the_last(tmp_path, n_passes,
                                                                  block_samples, median):
    rng = np.random.default_rng(n_passes)
    values = triple_values(n_passes) * np.repeat(rng.uniform(0.9, 1.1, n_passes), 3)
    c = _controller(values, median=median, block_samples=block_samples)
    blocks = []
    with _writer(tmp_path / "run.h5") as w:
        report = c.run(w, on_block=blocks.append)
    run = read_run(tmp_path / "run.h5")
    assert report.status == "complete" and run.status == "complete"
    assert report.centroids == n_passes
    for name in SLOT_STREAMS:
        assert len(run.streams[name]) == 3 * n_passes, name
    for name in PASS_STREAMS:
        assert len(run.streams[name]) == n_passes, name
    for name in ("schedule", "intensities", "saturated", "centroid", "valid",
                 "centroid_filtered"):
        np.testing.assert_array_equal(run.streams[name], _concat(blocks, name), err_msg=name)
    np.testing.assert_array_equal(run.intensities, values)  # the last slot too
    assert run.schedule[-1, 0] == (3 * n_passes - 1) * PERIOD


@pytest.mark.parametrize("block_samples", [30, 31, 45])
def test_an_aborted_run_file_holds_every_block_it_acquired(tmp_path, block_samples):
    values = triple_values(200)
    c = _controller(values, median=5, block_samples=block_samples)
    blocks = []

    def first_block_then_abort(block):
        blocks.append(block)
        c.abort()

    with _writer(tmp_path / "run.h5") as w:
        report = c.run(w, on_block=first_block_then_abort)
    run = read_run(tmp_path / "run.h5")
    assert report.status == "aborted" and run.status == "aborted"
    whole_passes = report.samples // 3  # everything fetched, drained: whole passes only
    assert report.samples == block_samples * report.blocks
    assert len(run.valid) == whole_passes == sum(len(b) for b in blocks)
    assert len(run.centroid_filtered) == whole_passes
    assert len(run.intensities) == len(run.schedule) == 3 * whole_passes
    for name in ("schedule", "intensities", "centroid", "valid", "centroid_filtered"):
        np.testing.assert_array_equal(run.streams[name], _concat(blocks, name), err_msg=name)


@pytest.mark.parametrize("sizes", [[1], [5, 0, 3], [4096, 1, 4097], [7] * 9])
def test_the_writer_keeps_every_appended_row(tmp_path, sizes):
    rng = np.random.default_rng(len(sizes))
    sent = {name: [] for name in STREAMS}
    with _writer(tmp_path / "run.h5") as w:
        for n in sizes:
            block = {"schedule": rng.integers(0, 10**9, (3 * n, 3)),
                     "intensities": rng.normal(size=3 * n),
                     "saturated": rng.random(3 * n) < 0.5,
                     "centroid": rng.normal(size=(n, 2)),
                     "centroid_filtered": rng.normal(size=(n, 2)),
                     "valid": rng.random(n) < 0.5,
                     "truth": rng.normal(size=(n, 2)),
                     "truth_valid": rng.random(n) < 2}
            w.append(**block)
            for name, rows in block.items():
                sent[name].append(rows)
        assert w.counts == {name: sum(len(b) for b in sent[name]) for name in STREAMS}
    run = read_run(tmp_path / "run.h5")
    for name in STREAMS:
        np.testing.assert_array_equal(run.streams[name], np.concatenate(sent[name]),
                                      err_msg=name)
