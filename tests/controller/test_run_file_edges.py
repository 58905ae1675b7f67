"""Run-file edges that surviving mutants showed untested (benchmarks/mutation.py): a live file's
empty reason, writers that cannot be identified or belong to another user, a stream missing
before a damaged one, errors that name their file, flat blocks, integer scales, a failure
while the file is made, and a Run that copies and pickles.
"""

from __future__ import annotations

import copy
import os
import pickle

import dmdbench.controller.run_file as run_file
import h5py
import numpy as np
import pytest
from dmdbench.controller.run_file import RunFileError, RunWriter, read_run

pytestmark = pytest.mark.mutation


def _writer(path, **kw):
    kw.setdefault("patterns_scale", np.array([1.0, 256.0, 256.0]))
    return RunWriter(path, config_toml="[run]\n", patterns_binary=np.zeros((3, 2, 8)), **kw)


def test_a_live_file_has_an_empty_reason(tmp_path):
    with _writer(tmp_path / "run.h5") as w:
        w.append(intensities=[1.0])  # the file appears at its path with its first block
        live = read_run(tmp_path / "run.h5")
        assert live.attrs["status"] == "running" and live.attrs["status_reason"] == ""


def _left_running(path, **attrs):
    _writer(path).close()
    with h5py.File(path, "r+") as f:
        f.attrs["status"] = "running"
        for key in attrs.pop("delete", ()):
            del f.attrs[key]
        for key, value in attrs.items():
            f.attrs[key] = value


def test_a_writer_that_cannot_be_identified_is_not_signalled(tmp_path, monkeypatch):
    # issue 28: without writer_pid the check called os.kill(-1, 0), which succeeds, so the
    # file read as running for ever; no pid is signalled and the file reads as aborted
    _left_running(tmp_path / "anon.h5", delete=["writer_pid"])
    signalled = []
    monkeypatch.setattr(run_file.os, "kill", lambda pid, sig: signalled.append(pid))
    run = read_run(tmp_path / "anon.h5")
    assert signalled == [] and run.status == "aborted"
    assert "writer_pid is missing" in run.attrs["status_reason"]


def test_a_writer_of_another_user_is_alive(tmp_path, monkeypatch):
    _left_running(tmp_path / "theirs.h5", writer_pid=4242)

    def not_ours(pid, sig):
        raise PermissionError(1, "Operation not permitted")

    monkeypatch.setattr(run_file.os, "kill", not_ours)
    assert read_run(tmp_path / "theirs.h5").status == "running"


def test_every_present_stream_is_checked_when_an_earlier_one_is_missing(tmp_path):
    path = tmp_path / "run.h5"
    _writer(path).close()
    with h5py.File(path, "r+") as f:
        del f["saturated"]  # optional: a reader copes without it
        del f["truth"]
        f.create_dataset("truth", data=np.zeros((1, 3)))
    with pytest.raises(RunFileError) as info:
        read_run(path)
    assert info.value.field == "/truth" and info.value.path == str(path)
    assert "must be (n, 2) rows, got (1, 3)" in str(info.value)


def test_flat_blocks_are_stored_as_rows_and_an_integer_scale_as_float(tmp_path):
    with _writer(tmp_path / "run.h5", patterns_scale=[1, 256, 256]) as w:
        w.append(schedule=[0, 45, 0, 45, 90, 1], centroid=[1.0, 2.0, 3.0, 4.0],
                 truth=[5.0, 6.0, 7.0, 8.0], valid=[[True], [False]])
    run = read_run(tmp_path / "run.h5")
    assert run.schedule.tolist() == [[0, 45, 0], [45, 90, 1]]
    assert run.centroid.tolist() == [[1.0, 2.0], [3.0, 4.0]]
    assert run.truth.tolist() == [[5.0, 6.0], [7.0, 8.0]]
    assert run.valid.tolist() == [True, False]
    assert run.patterns_scale.dtype == np.float64 and run.patterns_scale.tolist() == [1, 256, 256]


def test_a_failure_while_the_file_is_made_is_the_error_raised_and_leaves_nothing(tmp_path,
                                                                                monkeypatch):
    def disk_full(*args, **kwargs):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(run_file.h5py, "File", disk_full)
    with pytest.raises(OSError, match="No space left") as info:
        _writer(tmp_path / "run.h5")
    assert not isinstance(info.value, FileNotFoundError)
    assert os.listdir(tmp_path) == []


def test_a_run_copies_and_pickles(tmp_path):
    with _writer(tmp_path / "run.h5") as w:
        w.append(intensities=[1.0, 2.0])
    run = read_run(tmp_path / "run.h5")
    for other in (copy.copy(run), copy.deepcopy(run), pickle.loads(pickle.dumps(run))):
        assert other.status == "complete" and other.intensities.tolist() == [1.0, 2.0]


@pytest.mark.parametrize("keep", [0.5, 0.9])
def test_a_truncated_file_says_how_much_of_it_is_left(tmp_path, keep):
    import signal

    path = tmp_path / "run.h5"
    with _writer(path) as w:
        w.append(intensities=np.arange(5000.0))
    data = path.read_bytes()
    cut = data[: int(len(data) * keep)]
    path.write_bytes(cut)

    def hung(signum, frame):
        raise TimeoutError("read_run kept retrying a truncated file")

    previous = signal.signal(signal.SIGALRM, hung)
    signal.alarm(30)
    try:
        with pytest.raises(RunFileError) as info:
            read_run(path)
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, previous)
    assert info.value.field == "file"
    assert f"is truncated: {len(cut)} of its {len(data)} bytes" in str(info.value)


def test_a_run_and_its_errors_name_their_file(tmp_path):
    path = tmp_path / "run.h5"
    _writer(path).close()
    assert read_run(path).path == str(path)
    with h5py.File(path, "r+") as f:
        f.attrs["format_version"] = 99
    with pytest.raises(RunFileError) as info:
        read_run(path)
    assert info.value.path == str(path) and str(info.value).startswith(f"{path}: ")
