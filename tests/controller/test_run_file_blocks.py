"""Every block lands in the run file, the last one included: the rows in the file are exactly
what was appended (RunWriter) and exactly what the controller handed out (on_block), and their
number is the one the run's schedule gives — for a complete run and for an aborted one.

Counts are derived, not measured: the fake detector plays n whole passes (3n slots, one
integrated sample per slot), so a complete run holds n triples, 3n slots and n filtered
centroids; a run aborted after its first block drains what it fetched, whole passes only.

What it expects: every block lands (counts from the schedule, complete and aborted runs); the
run file's contract (attrs, reasons, truth without light, damaged fields)
"""

from __future__ import annotations

import numpy as np
import pytest
from dmdbench.controller.firmware import Controller
from dmdbench.controller.run_file import STREAMS, RunWriter, read_run
from dmdbench.controller.settings import RunSettings

from tests.fakes import FakeClock, FakeSequence, TinyPatterns, stream_hardware, triple_values

pytestmark = pytest.mark.oracle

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
    c.configure(FakeSequence(), TinyPatterns(), PERIOD, RunSettings(median=median))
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
    for name, (row, _) in STREAMS.items():  # a stream no block carried is empty
        expect = np.concatenate(sent[name]) if sent[name] else np.zeros((0, *row))
        np.testing.assert_array_equal(run.streams[name], expect, err_msg=name)


# -- the file's contract (controller/run_file.py's docstring and DESIGN.md "Run") ---------------


def test_a_file_records_its_writer_and_times(tmp_path, small_run_writer):
    import os
    import socket
    import time

    t0 = time.time()
    with small_run_writer(tmp_path / "sub" / "dir" / "run.h5",
                          attrs={"detector_url": "x://"}) as w:
        w.append(intensities=[1.0])
    t1 = time.time()
    run = read_run(tmp_path / "sub" / "dir" / "run.h5")
    a = run.attrs
    assert (a["format"], a["format_version"], a["status"], a["status_reason"]) == \
        ("dmdbench.run", 1, "complete", "")
    assert a["writer_pid"] == os.getpid() and a["writer_host"] == socket.gethostname()
    assert t0 <= a["created_unix_s"] <= a["closed_unix_s"] <= t1
    assert a["detector_url"] == "x://" and isinstance(a["detector_url"], str)
    assert run.config == "[run]\nx = 1\n"
    assert run.patterns_binary.shape == (1, 8, 8) and run.patterns_binary.dtype == np.uint8
    assert run.patterns_scale.tolist() == [1.0] and run.patterns_scale.dtype == np.float64
    assert read_run(tmp_path / "sub" / "dir" / "run.h5", load_patterns=False).patterns_binary \
        is None
    assert not list((tmp_path / "sub" / "dir").glob("*.creating"))


def test_reasons_of_an_aborted_file(tmp_path, small_run_writer):
    for exc, reason in ((KeyboardInterrupt(), "interrupted (Ctrl-C)"),
                        (RuntimeError(), "RuntimeError"),
                        (RuntimeError("detector gone"), "RuntimeError: detector gone"),
                        (KeyboardInterrupt("twice"), "interrupted (Ctrl-C): twice")):
        path = tmp_path / f"{reason[:5]}{len(reason)}.h5"
        with pytest.raises(type(exc)):
            with small_run_writer(path) as w:
                w.append(intensities=[1.0])
                raise exc
        assert (read_run(path).status, read_run(path).attrs["status_reason"]) == \
            ("aborted", reason)


def test_close_is_final_and_a_long_reason_is_cut_to_fit(tmp_path, small_run_writer):
    w = small_run_writer(tmp_path / "run.h5")
    w.append(intensities=[1.0])
    w.close("aborted", "x" * 2000)
    w.close("complete", "later")  # a second close changes nothing
    run = read_run(tmp_path / "run.h5")
    assert run.status == "aborted" and run.attrs["status_reason"] == "x" * 511


def test_truth_without_light_is_stored_as_zeros_flagged_invalid(tmp_path, small_run_writer):
    with small_run_writer(tmp_path / "a.h5") as w:
        w.append(truth=[[1.0, 2.0], [np.nan, np.nan], [3.0, np.inf]])
        w.append(truth=[[5.0, 6.0]], truth_valid=[False])  # an explicit flag is kept
    run = read_run(tmp_path / "a.h5")
    assert run.truth.tolist() == [[1.0, 2.0], [0.0, 0.0], [0.0, 0.0], [5.0, 6.0]]
    assert run.truth_valid.tolist() == [True, False, False, False]


def test_an_unknown_stream_is_refused_and_nothing_is_written(tmp_path, small_run_writer):
    with small_run_writer(tmp_path / "a.h5") as w:
        with pytest.raises(KeyError, match="bogus"):
            w.append(intensities=[1.0], bogus=[1])
    assert len(read_run(tmp_path / "a.h5").intensities) == 0


def test_force_replaces_a_file_and_without_it_nothing_is_touched(tmp_path, small_run_writer):
    path = tmp_path / "run.h5"
    with small_run_writer(path) as w:
        w.append(intensities=[1.0, 2.0])
    with pytest.raises(FileExistsError):
        small_run_writer(path)
    assert read_run(path).intensities.tolist() == [1.0, 2.0]
    with small_run_writer(path, force=True) as w:
        w.append(intensities=[3.0])
    assert read_run(path).intensities.tolist() == [3.0]


def test_a_file_being_written_reads_as_running_with_every_flushed_block(tmp_path,
                                                                         small_run_writer):
    path = tmp_path / "run.h5"
    with small_run_writer(path) as w:
        w.append(intensities=[1.0, 2.0])
        live = read_run(path)
        assert live.status == "running" and live.intensities.tolist() == [1.0, 2.0]
        w.append(intensities=[3.0])
        assert read_run(path).intensities.tolist() == [1.0, 2.0, 3.0]
    assert read_run(path).status == "complete"


def test_a_running_file_is_aborted_only_when_its_writer_is_known_dead(tmp_path, left_running):
    import socket

    left_running(tmp_path / "dead.h5", writer_pid=2**22 + 12345)
    run = read_run(tmp_path / "dead.h5")
    assert run.status == "aborted"
    assert str(2**22 + 12345) in run.attrs["status_reason"]
    left_running(tmp_path / "elsewhere.h5", writer_host=socket.gethostname() + "-other",
                 writer_pid=2**22 + 12345)
    assert read_run(tmp_path / "elsewhere.h5").status == "running"  # cannot tell: trusted
    left_running(tmp_path / "init.h5", writer_pid=1)  # alive, another user's: kept
    assert read_run(tmp_path / "init.h5").status == "running"


def test_a_missing_stream_attribute_is_an_attribute_error(tmp_path, small_run_writer):
    with small_run_writer(tmp_path / "a.h5"):
        pass
    run = read_run(tmp_path / "a.h5")
    assert run.intensities.shape == (0,) and run.schedule.shape == (0, 3)
    with pytest.raises(AttributeError):
        run.no_such_stream  # noqa: B018


@pytest.fixture
def edited_run(tmp_path, small_run_writer):
    """A factory: ``edited_run(name, edit)`` is the path of a small run file with one row of
    each stream, ``edit`` applied to it (an h5py.File open for writing)."""
    import h5py

    def make(name, edit):
        path = tmp_path / f"{name}.h5"
        with small_run_writer(path) as w:
            w.append(schedule=[[0, 45, 0]], intensities=[1.0], saturated=[False],
                     centroid=[[1.0, 2.0]], centroid_filtered=[[1.0, 2.0]], valid=[True],
                     truth=[[1.0, 2.0]])
        with h5py.File(path, "r+") as f:
            edit(f)
        return path

    return make


def _replace(name, data):
    def edit(f):
        del f[name]
        f.create_dataset(name, data=data)
    return edit


BAD = {
    "saturated as float": (_replace("saturated", np.zeros(1)), "/saturated", "must be bool"),
    "truth of three": (_replace("truth", np.zeros((1, 3))), "/truth", "must be (n, 2) rows"),
    "valid as rows": (_replace("valid", np.zeros((1, 1), bool)), "/valid", "must be (n,) rows"),
    "schedule as a group": (lambda f: (f.__delitem__("schedule"), f.create_group("schedule")),
                            "/schedule", "got a group"),
    "config as a list": (_replace("config", np.array([b"a", b"b"])), "/config",
                         "must be one string"),
    "scale as a matrix": (_replace("patterns/scale", np.ones((1, 1))), "/patterns/scale",
                          "1-D numeric"),
    "scale as text": (_replace("patterns/scale", np.array([b"1"])), "/patterns/scale",
                      "1-D numeric"),
    "binary of two dims": (_replace("patterns/binary", np.zeros((8, 8), np.uint8)),
                           "/patterns/binary", "must be (Q >= 1, rows, cols)"),
    "version as bool": (lambda f: f.attrs.__setitem__("format_version", True),
                        "attrs.format_version", "an integer >= 1"),
    "version zero": (lambda f: f.attrs.__setitem__("format_version", 0),
                     "attrs.format_version", "an integer >= 1"),
    "ragged slots": (_replace("saturated", np.zeros(2, bool)), "/schedule", "lengths differ"),
    "ragged passes": (_replace("truth_valid", np.zeros(2, bool)), "/centroid",
                      "lengths differ"),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_a_damaged_file_names_the_field(edited_run, case):
    from dmdbench.controller.run_file import RunFileError

    edit, field, words = BAD[case]
    path = edited_run(case.replace(" ", "_"), edit)
    with pytest.raises(RunFileError) as info:
        read_run(path)
    assert info.value.field == field and words in str(info.value), str(info.value)


def test_ragged_streams_are_fine_in_a_file_that_did_not_complete(edited_run):
    import h5py

    path = edited_run("aborted", _replace("saturated", np.zeros(2, bool)))
    with h5py.File(path, "r+") as f:
        f.attrs["status"] = "aborted"
    assert read_run(path).status == "aborted"
    empty_ok = edited_run("empty", _replace("saturated", np.zeros(0, bool)))
    assert read_run(empty_ok).status == "complete"  # an empty stream was not written
