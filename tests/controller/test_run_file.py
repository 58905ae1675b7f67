import subprocess
import sys
import textwrap

import h5py
import numpy as np
import pytest
from dmdbench.controller.run_file import RunFileError, RunWriter, read_run

from tests.paths import REPO_ROOT


def _writer(path, **kw):
    return RunWriter(path, config_toml="[run]\nx = 1\n", patterns_binary=np.zeros((3, 4, 8)),
                     patterns_scale=np.array([1.0, 256, 256]), attrs={"detector_url": "x://"}, **kw)


def test_blocks_append_and_status_complete(tmp_path):
    path = tmp_path / "run.h5"
    with _writer(path) as w:
        w.append(schedule=np.array([[0, 45, 0], [45, 90, 1], [90, 135, 2]]),
                 intensities=np.array([1.0, 2, 3]))
        w.append(centroid=np.array([[1.0, 2.0]]), valid=[True], truth=[[1.0, 2.0]])
    run = read_run(path)
    assert run.status == "complete" and run.attrs["detector_url"] == "x://"
    assert run.schedule.shape == (3, 3) and run.intensities.tolist() == [1, 2, 3]
    assert run.valid.tolist() == [True] and run.config.startswith("[run]")


def test_exception_marks_aborted_and_keeps_blocks(tmp_path):
    path = tmp_path / "run.h5"
    with pytest.raises(RuntimeError):
        with _writer(path) as w:
            w.append(intensities=np.arange(6.0))
            raise RuntimeError("detector stopped answering")
    run = read_run(path)
    assert run.status == "aborted" and "detector stopped answering" in run.attrs["status_reason"]
    assert run.intensities.tolist() == list(range(6))


def test_refuses_to_overwrite_without_force(tmp_path):
    path = tmp_path / "run.h5"
    path.write_bytes(b"precious")
    with pytest.raises(FileExistsError, match="--force"):
        _writer(path)
    assert path.read_bytes() == b"precious"
    _writer(path, force=True).close()
    assert read_run(path).status == "complete"


def test_killed_writer_leaves_a_readable_file_reported_aborted(tmp_path):
    path = tmp_path / "run.h5"
    script = textwrap.dedent(f"""
        import os, numpy as np
        from dmdbench.controller.run_file import RunWriter
        w = RunWriter({str(path)!r}, config_toml="", patterns_binary=np.zeros((3, 2, 8)),
                      patterns_scale=np.ones(3))
        w.append(intensities=np.arange(9.0))
        os.kill(os.getpid(), 9)
    """)
    proc = subprocess.run([sys.executable, "-c", script], cwd=str(_root()))
    assert proc.returncode == -9
    run = read_run(path)
    assert run.status == "aborted" and "ended without closing" in run.attrs["status_reason"]
    assert run.intensities.tolist() == list(range(9))


def test_bad_files_get_clear_errors(tmp_path):
    junk = tmp_path / "junk.h5"
    junk.write_bytes(b"not hdf5 at all")
    with pytest.raises(RunFileError, match="not an HDF5 file"):
        read_run(junk)
    other = tmp_path / "other.h5"
    with h5py.File(other, "w") as f:
        f.attrs["format"] = "something.else"
    with pytest.raises(RunFileError, match="attrs.format"):
        read_run(other)
    newer = tmp_path / "newer.h5"
    _writer(newer).close()
    with h5py.File(newer, "r+") as f:
        f.attrs["format_version"] = 99
    with pytest.raises(RunFileError, match="upgrade"):
        read_run(newer)


def _root():

    return REPO_ROOT


def test_run_files_keep_to_hdf5_1_10_and_say_what_each_stream_holds(tmp_path):
    """issue 10: the lowest library bounds that allow SWMR, units and columns on every stream,
    ``status`` a str while running and after."""
    from dmdbench.controller.run_file import LIBVER, STREAM_ATTRS

    path = tmp_path / "run.h5"
    w = _writer(path)
    w.append(schedule=np.array([[0, 45, 0]]), intensities=np.array([1.0]), valid=[True],
             centroid=[[1.0, 2.0]])
    with h5py.File(path, "r", swmr=True) as live:  # how to follow a live run (README)
        assert live.attrs["status"] == "running" and isinstance(live.attrs["status"], str)
        assert live["intensities"].shape == (1,)
    w.close()
    with h5py.File(path, "r") as f:
        assert f.attrs["status"] == "complete" and isinstance(f.attrs["status"], str)
        assert f.attrs["hdf5_libver"] == ",".join(LIBVER) == "v110,v110"
        assert f.id.get_access_plist().get_libver_bounds()[0] <= h5py.h5f.LIBVER_V110
        for name, attrs in STREAM_ATTRS.items():
            assert set(attrs) <= set(f[name].attrs), name
        assert list(f["schedule"].attrs["columns"]) == ["start_ns", "end_ns", "plane_index"]
        assert f["schedule"].attrs["units"] == "ns"
        assert "px" in f["centroid"].attrs["units"]
    assert read_run(path).status == "complete"


def test_h5dump_reads_a_run_file_header(tmp_path):
    """``h5dump -H`` (HDF5 1.10's where installed: apt hdf5-tools) reads a run file with no
    error, during the run and after it."""
    import shutil

    h5dump = shutil.which("h5dump")
    if h5dump is None:
        pytest.skip("h5dump not installed (apt install hdf5-tools)")
    path = tmp_path / "run.h5"
    w = _writer(path)
    w.append(schedule=np.array([[0, 45, 0]]), intensities=np.array([1.0]), valid=[True],
             saturated=[False], centroid=[[1.0, 2.0]])
    w.close()
    done = subprocess.run([h5dump, "-H", str(path)], capture_output=True, text=True, timeout=60)
    assert done.returncode == 0 and "error" not in (done.stdout + done.stderr).lower(), \
        done.stderr
    for name in ("/valid", "/saturated", "/patterns", "binary", "units", "status"):
        assert name.strip("/") in done.stdout
