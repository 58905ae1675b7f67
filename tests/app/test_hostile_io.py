"""A hostile week in the lab, the input/output side (issue 16), each class tried with several
members: outputs that are not regular files, two writers of one path at once, starts that fail
and must leave nothing, sizes a user or a file controls (bounded before the work), inputs that
are not regular files, storage faults mid-run (injected at the writer's I/O boundary, and a
real file-size limit), SIGTERM and SIGHUP, and clients that connect during a run.

What it expects: each class of issue 16's I/O findings with several members: outputs that are
not regular files (FIFO, folder, socket, links, /dev/null) never replaced; of concurrent
writers exactly one wins; failed starts leave nothing; sizes refused before allocation naming
the field and the limit (`dmdbench.contracts.limits`); non-regular inputs refused without
waiting; storage faults injected at `dmdbench.controller.run_file.reserve_space` and HDF5's
resize, and a real `RLIMIT_FSIZE`; SIGTERM/SIGHUP; clients connecting during a run; a run
computed off the instruments' lock
"""

from __future__ import annotations

import errno
import json
import os
import shutil
import signal
import socket
import stat
import subprocess
import sys
import textwrap
import threading

import h5py
import numpy as np
import pytest
from dmdbench.bench.instruments.world import Faults
from dmdbench.bench.serve import serve
from dmdbench.contracts.files import (
    OutputBusy,
    OutputClaim,
    atomic_path,
    refuse_existing,
    write_bytes,
)
from dmdbench.contracts.limits import MAX_RUN_SAMPLES, MAX_TRAJECTORY_STEPS
from dmdbench.contracts.ports import HardwareError
from dmdbench.controller.firmware import ControllerFault
from dmdbench.controller.run_file import RunFileError, RunWriter, read_run
from dmdbench.controller.settings import RunSettings
from dmdbench.sequences import load_sequence

from dmdbench.cli import main as cli
from dmdbench.hardware import open_hardware
from dmdbench.workflows.run import RunOptions, run_with_controller

pytestmark = pytest.mark.hard

RUN = ["run", "--sequence", "static-disk", "--backend", "numpy", "--pattern-time-us", "45"]
AUTHOR = ["author", "static-disk"]
SLOTS = ("schedule", "intensities", "saturated")
PASSES = ("centroid", "centroid_filtered", "valid", "truth", "truth_valid")


def one_line(capsys, command: str) -> str:
    """The one stderr line a command printed (nothing on stdout, no traceback)."""
    captured = capsys.readouterr()
    assert "Traceback" not in captured.err and captured.out == ""
    assert captured.err.count("\n") == 1 and captured.err.startswith(f"dmdbench {command}: ")
    return captured.err


def check_consistent(run) -> int:
    """Every stream of a pass has the same length m > 0, every slot stream 3·m; returns m."""
    m = len(run.centroid)
    assert m > 0
    assert {name: len(run.streams[name]) for name in PASSES} == dict.fromkeys(PASSES, m)
    assert {name: len(run.streams[name]) for name in SLOTS} == dict.fromkeys(SLOTS, 3 * m)
    return m


# -- 1. outputs: only a regular file (or nothing) is replaced ---------------------------------

def _make(kind: str, path, tmp_path):
    target = tmp_path / "target.txt"
    target.write_bytes(b"precious")
    if kind == "fifo":
        os.mkfifo(path)
    elif kind == "folder":
        path.mkdir()
    elif kind == "socket":
        sock = socket.socket(socket.AF_UNIX)
        sock.bind(str(path))
        return sock
    elif kind == "link to a file":
        path.symlink_to(target)
    elif kind == "link to a fifo":
        os.mkfifo(tmp_path / "fifo")
        path.symlink_to(tmp_path / "fifo")
    elif kind == "dangling link":
        path.symlink_to(tmp_path / "nowhere")
    elif kind == "link to /dev/null":  # replacing the link would never touch /dev/null itself
        path.symlink_to("/dev/null")
    return None


KINDS = ["fifo", "folder", "socket", "link to a file", "link to a fifo", "dangling link",
         "link to /dev/null"]


@pytest.mark.parametrize("command", ["run", "author"])
@pytest.mark.parametrize("kind", KINDS)
def test_what_is_not_a_regular_file_is_never_replaced_even_with_force(tmp_path, capsys,
                                                                       command, kind):
    path = tmp_path / "out.h5"
    sock = _make(kind, path, tmp_path)
    before = sorted(os.listdir(tmp_path))
    mode = os.lstat(path).st_mode
    try:
        argv = [*(RUN if command == "run" else AUTHOR), "-o", str(path), "--force"]
        assert cli(argv) == 2
    finally:
        if sock is not None:
            sock.close()
    err = one_line(capsys, command)
    assert f"{path} exists and is not a regular file" in err and "never replaced" in err
    assert os.lstat(path).st_mode == mode and sorted(os.listdir(tmp_path)) == before
    assert (tmp_path / "target.txt").read_bytes() == b"precious"


def test_a_character_device_is_refused_and_never_touched():
    for call in (lambda: refuse_existing(["/dev/null"], True),
                 lambda: OutputClaim("/dev/null", True).acquire(),
                 lambda: write_bytes("/dev/null", b"x", force=True)):
        with pytest.raises(FileExistsError, match="a character device"):
            call()
    assert stat.S_ISCHR(os.lstat("/dev/null").st_mode)
    assert not os.path.lexists("/dev/.null.lock")


@pytest.mark.parametrize("force", [False, True])
def test_writers_of_one_path_at_once_exactly_one_wins(tmp_path, force):
    path, start = tmp_path / "out.bin", threading.Barrier(4)
    if force:
        path.write_bytes(b"old")
    won, refused = [], []

    def writer(i):
        start.wait(timeout=30)
        try:
            with atomic_path(path, force) as tmp:
                tmp.write_bytes(b"writer %d" % i)
                threading.Event().wait(0.3)  # the others arrive while this one writes
            won.append(i)
        except OutputBusy as exc:
            refused.append(str(exc))

    threads = [threading.Thread(target=writer, args=(i,)) for i in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=60)
    assert len(won) == 1 and len(refused) == 3
    assert all("is being written by another writer" in e and str(path) in e for e in refused)
    assert path.read_bytes() == b"writer %d" % won[0]
    assert os.listdir(tmp_path) == ["out.bin"]  # no temporary, no lock left


HOLDER = textwrap.dedent("""
    import sys
    from dmdbench.contracts.files import claim_outputs
    with claim_outputs([sys.argv[1]], True):
        print("held", flush=True)
        sys.stdin.readline()
""")


def test_a_writer_in_another_process_is_refused_at_once_naming_its_pid(hc, tmp_path, capsys):
    path = tmp_path / "seq.h5"
    holder = subprocess.Popen([sys.executable, "-c", HOLDER, str(path)], cwd=hc.ROOT,
                              env=hc.child_env(), stdin=subprocess.PIPE,
                              stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline() == "held\n"
        for force in ([], ["--force"]):
            assert cli([*AUTHOR, "-o", str(path), *force]) == 2
            err = one_line(capsys, "author")
            assert f"is being written by another writer (pid {holder.pid})" in err
        assert not path.exists()
        holder.stdin.write("\n")
        holder.stdin.flush()
        assert holder.wait(timeout=30) == 0
    finally:
        holder.kill()
    assert cli([*AUTHOR, "-o", str(path)]) == 0  # released: the next writer goes ahead
    assert sorted(os.listdir(tmp_path)) == ["seq.h5"]


def test_a_file_that_appears_meanwhile_is_kept_never_replaced(tmp_path):
    path = tmp_path / "out.bin"
    with pytest.raises(FileExistsError, match="it is kept, and this output was not written"), \
            atomic_path(path) as tmp:
        tmp.write_bytes(b"mine")
        path.write_bytes(b"someone else's")  # a writer that does not claim
    assert path.read_bytes() == b"someone else's" and os.listdir(tmp_path) == ["out.bin"]
    with pytest.raises(FileExistsError, match="written by another writer meanwhile"), \
            atomic_path(path, force=True) as tmp:
        tmp.write_bytes(b"mine")
        (tmp_path / "other").write_bytes(b"a third one")
        os.replace(tmp_path / "other", path)
    assert path.read_bytes() == b"a third one" and os.listdir(tmp_path) == ["out.bin"]


CONFIGS = {  # a bench config that fails only once the run's timing is known
    "jitter 1e9": ("[clocks]\ntrigger_jitter_ns_rms = 1e9\n", "clocks.trigger_jitter_ns_rms"),
    "jitter above a tenth": ("[clocks]\ntrigger_jitter_ns_rms = 4200\n",
                             "clocks.trigger_jitter_ns_rms"),
    "transition = slot": ("[pattern_dmd]\ntransition_ns = 45000\n", "pattern_dmd.transition_ns"),
    "transition > slot": ("[pattern_dmd]\ntransition_ns = 90000\n", "pattern_dmd.transition_ns"),
}


@pytest.mark.parametrize("case", sorted(CONFIGS))
def test_a_config_that_cannot_run_is_refused_before_the_run_file_exists(tmp_path, capsys,
                                                                         case):
    text, field = CONFIGS[case]
    config = tmp_path / "bad.toml"
    config.write_text(text)
    out = tmp_path / "runs" / "run.h5"
    assert cli([*RUN, "--config", str(config), "-o", str(out)]) == 2
    err = one_line(capsys, "run")
    assert f"{config}: {field}: " in err
    assert os.listdir(tmp_path) == ["bad.toml"]  # no run file, no folder, no temporary
    old = tmp_path / "old.h5"
    old.write_bytes(b"old results")
    assert cli([*RUN, "--config", str(config), "-o", str(old), "--force"]) == 2
    assert field in one_line(capsys, "run") and old.read_bytes() == b"old results"
    assert cli([*RUN, "-o", str(out)]) == 0  # the retry needs no --force
    assert read_run(out).status == "complete"


def test_the_same_transition_runs_at_a_pattern_time_it_fits(tmp_path, capsys):
    config = tmp_path / "slow.toml"
    config.write_text("[pattern_dmd]\ntransition_ns = 45000\n")
    out = tmp_path / "run.h5"
    argv = [a if a != "45" else "90" for a in RUN]
    assert cli([*argv, "--config", str(config), "-o", str(out)]) == 0
    capsys.readouterr()
    assert read_run(out).status == "complete"


def test_a_device_fault_before_the_first_block_leaves_nothing(tmp_path):
    seq = load_sequence("static-disk")
    old = tmp_path / "old.h5"
    old.write_bytes(b"old results")
    for out, force in ((tmp_path / "new.h5", False), (old, True)):
        with open_hardware("emulated://?backend=numpy") as hw:
            hw.world.faults = Faults(stall_after_samples=0)
            with pytest.raises(ControllerFault, match="stalled"):
                run_with_controller(seq, 45, out, settings=RunSettings(median=5), hardware=hw,
                                    options=RunOptions(force=force))
    assert os.listdir(tmp_path) == ["old.h5"] and old.read_bytes() == b"old results"


def _refuse_opening_in(monkeypatch, folder):
    """os.open fails with EACCES for anything created in ``folder`` (a read-only folder, even
    for root, who ignores the mode bits)."""
    real = os.open

    def guarded(path, flags, *args, **kw):
        if os.path.dirname(os.path.abspath(path)) == str(folder) and flags & os.O_CREAT:
            raise PermissionError(errno.EACCES, os.strerror(errno.EACCES), str(path))
        return real(path, flags, *args, **kw)

    monkeypatch.setattr(os, "open", guarded)


@pytest.mark.parametrize("how", ["EACCES", "mode 555", "a file, not a folder"])
def test_a_preview_that_cannot_be_written_leaves_no_sequence(tmp_path, capsys, monkeypatch,
                                                              how):
    folder = tmp_path / "ro"
    if how == "a file, not a folder":
        folder.write_bytes(b"")
    else:
        folder.mkdir()
    if how == "EACCES":
        _refuse_opening_in(monkeypatch, folder)
    elif how == "mode 555":
        if os.geteuid() == 0:
            pytest.skip("root writes into a folder of mode 555 (the EACCES case covers it)")
        folder.chmod(0o555)
    seq = tmp_path / "seq.h5"
    assert cli([*AUTHOR, "-o", str(seq), "--preview", str(folder / "p.png")]) == 2
    err = one_line(capsys, "author")
    assert str(folder) in err and not seq.exists()
    assert sorted(os.listdir(tmp_path)) == ["ro"]
    if folder.is_dir():
        assert os.listdir(folder) == []


# -- 2. sizes bounded before the work ---------------------------------------------------------

def _walk_scene(step_us: float, frames: int = 300) -> str:
    return (f"[sequence]\nframes = {frames}\n[[objects]]\nshape = \"disk\"\nradius_px = 5\n"
            f"[objects.trajectory]\nkind = \"random_walk\"\nstart_px = [128, 128]\n"
            f"step_px_rms = 1\nstep_us = {step_us!r}\nseed = 0\n")


BOMBS = {
    "background passes": ([*RUN, "--background", "measure", "--background-passes",
                           "100000000"], "background_passes = 100000000", MAX_RUN_SAMPLES),
    "passes just over": ([*RUN, "--background", "measure", "--background-passes",
                          str(MAX_RUN_SAMPLES // 3 + 1)], "background_passes", MAX_RUN_SAMPLES),
    "1 ns samples": ([*RUN, "--sample-period-ns", "1"], "detector_sample_period_ns = 1",
                     MAX_RUN_SAMPLES),
    "walk step 1e-5 us": (["author", "walk.toml:1e-05"], "objects[0].trajectory.step_us",
                          MAX_TRAJECTORY_STEPS),
    "walk step 1e-3 us": (["author", "walk.toml:0.001"], "objects[0].trajectory.step_us",
                          MAX_TRAJECTORY_STEPS),
}


@pytest.mark.parametrize("case", sorted(BOMBS))
def test_a_size_beyond_its_bound_is_refused_naming_the_field_and_the_limit(tmp_path, capsys,
                                                                           case):
    argv, field, limit = BOMBS[case]
    if argv[1].startswith("walk.toml:"):
        scene = tmp_path / "walk.toml"
        scene.write_text(_walk_scene(float(argv[1].split(":")[1])))
        argv = ["author", str(scene)]
    out = tmp_path / "out.h5"
    assert cli([*argv, "-o", str(out)]) == 2
    err = one_line(capsys, argv[0])
    assert field in err and f"limit of {limit:,}" in err
    assert not out.exists()


def test_the_random_walk_bound_leaves_ordinary_steps_alone(tmp_path):
    scene = tmp_path / "walk.toml"
    scene.write_text(_walk_scene(0.5, frames=20))  # 1800 steps
    assert len(load_sequence(scene)) == 20


DECLARED = textwrap.dedent("""
    import resource, sys
    resource.setrlimit(resource.RLIMIT_AS, (16 << 30, 16 << 30))  # far below what they declare
    from dmdbench.cli import main
    sys.exit(main(["run", "--sequence", sys.argv[1], "--backend", "numpy", "-o", sys.argv[2]]))
""")


@pytest.mark.parametrize("frames, packing, width", [(10**7, "alp_binary_topdown", 128),
                                                    (10**6, "uint8", 1024),
                                                    (44_000, "alp_binary_topdown", 128)])
def test_a_sequence_file_declaring_frames_it_does_not_hold_is_refused_unread(
        hc, tmp_path, frames, packing, width):
    path = tmp_path / "declared.h5"
    with h5py.File(path, "w") as f:  # a few KB on disk: no chunk is ever written
        f.attrs["format"] = "dmdbench.sequence"
        f.attrs["format_version"] = 1
        f.attrs["frame_period_ns"] = 45_000
        ds = f.create_dataset("frames", shape=(frames, 768, width), dtype=np.uint8,
                              chunks=(1, 768, width), compression="gzip")
        ds.attrs["packing"] = packing
    assert path.stat().st_size < 1 << 20
    out = tmp_path / "run.h5"
    proc = hc.run_python(["-c", DECLARED, str(path), str(out)])
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.count("\n") == 1 and "Traceback" not in proc.stderr
    assert f"{path}: /frames: declares {frames:,} frames" in proc.stderr
    assert ("more than the limit of 4,000,000" in proc.stderr  # a run's bound on frames
            or "but stores 0: the others were never written" in proc.stderr)
    assert not out.exists()


INPUTS = textwrap.dedent("""
    import contextlib, io, json, sys
    from dmdbench.cli import main
    results = []
    for argv in json.loads(sys.argv[1]):
        err = io.StringIO()
        with contextlib.redirect_stderr(err):
            code = main(argv)
        results.append([code, err.getvalue()])
    print(json.dumps(results))
""")


def test_inputs_that_are_not_regular_files_are_refused_without_waiting(hc, tmp_path):
    fifo = tmp_path / "input.toml"
    os.mkfifo(fifo)
    fifo_h5 = tmp_path / "input.h5"
    os.mkfifo(fifo_h5)
    sprite_scene = tmp_path / "sprite.toml"
    sprite_scene.write_text('[sequence]\nframes = 2\n[[objects]]\nshape = "sprite"\n'
                            'file = "sprite.npy"\n[objects.trajectory]\nkind = "static"\n'
                            "position_px = [128, 128]\n")
    os.mkfifo(tmp_path / "sprite.npy")
    big = tmp_path / "big.toml"
    with open(big, "wb") as fh:  # sparse: 17 MiB of nothing
        fh.truncate(17 << 20)
    out = str(tmp_path / "out.h5")
    cases = [([*RUN, "--config", str(fifo), "-o", out], "not a regular file"),
             ([*RUN, "--config", "/dev/zero", "-o", out], "not a regular file"),
             ([*RUN, "--config", str(big), "-o", out], "larger than 16 MiB"),
             (["run", "--sequence", str(fifo_h5), "-o", out], "not a regular file"),
             (["run", "--sequence", "/dev/zero", "-o", out], "not a regular file"),
             (["author", str(fifo), "-o", out], "not a regular file"),
             (["author", str(big), "-o", out], "larger than 16 MiB"),
             (["author", str(sprite_scene), "-o", out], "not a regular file")]
    proc = hc.run_python(["-c", INPUTS, json.dumps([argv for argv, _ in cases])], timeout=120)
    assert proc.returncode == 0, proc.stderr
    for (argv, words), (code, err) in zip(cases, json.loads(proc.stdout), strict=True):
        assert code == 2 and err.count("\n") == 1 and words in err, (argv, err)
    assert not os.path.exists(out)


def test_an_instrument_refuses_a_run_beyond_its_bound_and_stays_responsive():
    seq = load_sequence("static-disk")
    with serve("tcp", backend="numpy") as bench, open_hardware(bench.hardware_spec) as hw:
        from dmdbench.contracts.patterns import moment_patterns

        hw.projector.load_sequence(seq)
        hw.pattern_dmd.load_patterns(moment_patterns().binary)
        hw.pattern_dmd.set_timing(1, 0)  # CONF:TIM 1,0: 13.5 million slots over 300 frames
        hw.detector.configure(gain=1.0, sample_period_ns=0)
        hw.detector.arm()
        hw.pattern_dmd.start()
        with pytest.raises(HardwareError, match=r"pattern_period_ns = 1: 13,500,000 slots .* "
                                                rf"limit of {MAX_RUN_SAMPLES:,}"):
            hw.projector.start()
        assert bench.world.run is None and bench.world.projector.state != "running"
        assert "pattern_dmd" in str(hw.pattern_dmd.identify())  # the others still answer
        assert "detector" in str(hw.detector.identify())
        hw.pattern_dmd.stop()
        hw.pattern_dmd.set_timing(45_000, 0)
        hw.pattern_dmd.start()
        hw.projector.start()  # a run within the bound starts
        assert bench.world.run is not None and len(bench.world.run) == 300


# -- 3. storage faults mid-run ----------------------------------------------------------------

BLOCK_SAMPLES = 60


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """The same run without a fault: every stream of the whole run."""
    path = tmp_path_factory.mktemp("reference") / "run.h5"
    run_with_controller(load_sequence("static-disk"), 45, path, settings=RunSettings(median=5),
                        hardware="emulated://?backend=numpy",
                        options=RunOptions(controller_options={"block_samples": BLOCK_SAMPLES}))
    return read_run(path)


def _small_blocks(monkeypatch):
    import dmdbench.controller.firmware.controller as firmware
    init = firmware.Controller.__init__
    monkeypatch.setattr(firmware.Controller, "__init__", lambda self, hw, **kw: init(
        self, hw, **{**kw, "block_samples": BLOCK_SAMPLES}))


def _check_kept(run, reference, cause: str) -> None:
    assert run.status == "aborted" and cause in run.attrs["status_reason"]
    m = check_consistent(run)
    assert m < len(reference.centroid)
    for name in ("schedule", "intensities", "centroid", "valid", "truth"):
        rows = 3 * m if name in SLOTS else m
        np.testing.assert_array_equal(run.streams[name], reference.streams[name][:rows])


@pytest.mark.parametrize("code", [errno.ENOSPC, errno.EDQUOT, errno.EFBIG, errno.EIO])
def test_a_disk_that_fills_mid_run_stops_it_in_one_line_keeping_every_block(
        tmp_path, capsys, monkeypatch, reference, code):
    import dmdbench.controller.run_file as run_file
    _small_blocks(monkeypatch)
    written, real, append = [], run_file.reserve_space, RunWriter.append

    def counted(self, **blocks):
        append(self, **blocks)
        written.append(len(blocks.get("valid", ())))

    def failing(fd, start, end):
        if len(written) == 2:  # block 3 finds the disk full
            raise OSError(code, os.strerror(code))
        return real(fd, start, end)

    monkeypatch.setattr(RunWriter, "append", counted)
    monkeypatch.setattr(run_file, "reserve_space", failing)
    out = tmp_path / "run.h5"
    assert cli([*RUN, "-o", str(out)]) == 1
    err = one_line(capsys, "run")
    name = errno.errorcode[code]
    assert f"{os.strerror(code)} ({name})" in err and "marked aborted" in err
    _check_kept(read_run(out), reference, name)
    assert os.listdir(tmp_path) == ["run.h5"]


def test_a_write_failing_inside_hdf5_is_rolled_back_to_the_blocks_before_it(
        tmp_path, capsys, monkeypatch, reference):
    _small_blocks(monkeypatch)
    calls, real = [], h5py.Dataset.resize

    def failing(self, size, axis=None):
        calls.append(self.name)
        if len(calls) == 2 * len(PASSES + SLOTS) + 3:  # some streams of block 3 grown
            raise OSError(errno.EIO, "Can't write data")
        return real(self, size, axis)

    monkeypatch.setattr(h5py.Dataset, "resize", failing)
    out = tmp_path / "run.h5"
    assert cli([*RUN, "-o", str(out)]) == 1
    assert "Input/output error (EIO)" in one_line(capsys, "run")
    monkeypatch.undo()
    _check_kept(read_run(out), reference, "EIO")


def test_a_folder_that_vanishes_mid_run_stops_it_in_one_line(tmp_path, capsys, monkeypatch):
    _small_blocks(monkeypatch)
    folder, append = tmp_path / "runs", RunWriter.append

    def then_vanish(self, **blocks):
        append(self, **blocks)
        shutil.rmtree(folder, ignore_errors=True)

    monkeypatch.setattr(RunWriter, "append", then_vanish)
    assert cli([*RUN, "-o", str(folder / "run.h5")]) == 1
    err = one_line(capsys, "run")
    assert "the run file was removed from its folder" in err and "(ENOENT)" in err
    assert not folder.exists()


LIMITED = textwrap.dedent("""
    import os, resource, sys
    import dmdbench.controller.run_file as run_file
    import dmdbench.controller.firmware.controller as firmware
    init = firmware.Controller.__init__
    firmware.Controller.__init__ = lambda self, hw, **kw: init(self, hw, **{**kw,
                                                               "block_samples": 60})
    append = run_file.RunWriter.append

    def append_then_limit(self, **blocks):  # after block 2, a file-size limit just past what
        append(self, **blocks)              # the file holds: the next block is EFBIG
        self.blocks = getattr(self, "blocks", 0) + 1
        if self.blocks == 2:  # room to close the file, not for another block's chunks
            size = self._file.id.get_filesize() + (64 << 10)
            resource.setrlimit(resource.RLIMIT_FSIZE, (size, size))

    run_file.RunWriter.append = append_then_limit
    from dmdbench.cli import main
    sys.exit(main(sys.argv[1:]))
""")


def test_a_real_file_size_limit_is_efbig_not_a_crash(hc, tmp_path, reference):
    out = tmp_path / "run.h5"
    proc = hc.run_python(["-c", LIMITED, *RUN, "-o", str(out)])
    assert proc.returncode == 1, proc.stderr  # not -SIGXFSZ, not -SIGSEGV
    assert proc.stderr.count("\n") == 1 and "Traceback" not in proc.stderr
    assert "File too large (EFBIG)" in proc.stderr and "marked aborted" in proc.stderr
    run = read_run(out)
    _check_kept(run, reference, "EFBIG")
    assert len(run.centroid) >= 2 * ((BLOCK_SAMPLES - 1) // 3)


def test_a_file_size_limit_below_the_header_leaves_nothing(hc, tmp_path):
    out = tmp_path / "run.h5"
    code = ("import resource, sys; resource.setrlimit(resource.RLIMIT_FSIZE, (20000, 20000)); "
            "from dmdbench.cli import main; sys.exit(main(sys.argv[1:]))")
    proc = hc.run_python(["-c", code, *RUN, "-o", str(out)])
    assert proc.returncode == 2 and proc.stderr.count("\n") == 1, proc.stderr
    assert f"run file {out}: File too large (EFBIG); nothing was written" in proc.stderr
    assert os.listdir(tmp_path) == []


# -- 4. signals and ownership -----------------------------------------------------------------

@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGHUP])
def test_sigterm_and_sighup_end_a_run_as_ctrl_c_does(hc, tmp_path, sig):
    out = tmp_path / "run.h5"
    with serve("tcp", backend="numpy") as bench:
        args = ["run", "--sequence", "static-disk", "--hardware", bench.hardware_spec,
                "-o", str(out)]
        proc = subprocess.Popen([sys.executable, "-c", hc.CLI_WAITING, *args], cwd=hc.ROOT,
                                env=hc.child_env(), stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE, text=True)
        try:
            line = proc.stderr.readline()
            assert line.startswith("flushed"), line + proc.stderr.read()
            assert bench.world.pattern.state == "running"
            proc.send_signal(sig)
            code = proc.wait(timeout=60)
            err = proc.stderr.read()
        finally:
            proc.kill()
        states = (bench.world.projector.state, bench.world.pattern.state,
                  bench.world.detector.state)
    name = signal.Signals(sig).name
    assert code == 128 + sig and err == f"dmdbench: terminated by {name}\n"
    assert "running" not in states  # every instrument stopped (ABOR)
    run = read_run(out)
    assert run.status == "aborted" and f"terminated by {name}" in run.attrs["status_reason"]
    check_consistent(run)


def _intrude(port: int, stop: threading.Event, replies: list) -> None:
    """Connect, send commands that would end a run, read the answer, close; again and again."""
    while not stop.is_set():
        try:
            with socket.create_connection(("127.0.0.1", port), timeout=2.0) as sock:
                sock.sendall(b"ABOR\n*RST\nSEQ:CLEAR\n")
                replies.append(sock.recv(300))
        except OSError:
            replies.append(b"")


def test_clients_connecting_during_a_run_never_drop_it(tmp_path):
    seq = load_sequence("static-disk")
    small_blocks = RunOptions(controller_options={"block_samples": BLOCK_SAMPLES})
    expected = run_with_controller(seq, 45, settings=RunSettings(median=5),
                                   hardware="emulated://?backend=numpy", options=small_blocks)
    out = tmp_path / "run.h5"
    with serve("tcp", backend="numpy") as bench, open_hardware(bench.hardware_spec) as hw:
        stop, replies = threading.Event(), []
        ports = [int(url.rsplit(":", 1)[1]) for url in bench.urls.values()]
        intruders = [threading.Thread(target=_intrude, args=(port, stop, replies))
                     for port in ports for _ in range(2)]
        for t in intruders:
            t.start()
        try:
            result = run_with_controller(seq, 45, out, settings=RunSettings(median=5),
                                         hardware=hw, options=small_blocks)
        finally:
            stop.set()
            for t in intruders:
                t.join(timeout=30)
    assert read_run(out).status == "complete"
    np.testing.assert_array_equal(result.centroid, expected.centroid)
    np.testing.assert_array_equal(result.intensities, expected.intensities)
    assert len(replies) >= len(intruders)
    assert all(r.startswith(b"instrument in use: ") for r in replies if r), replies[:3]



def test_a_run_being_computed_never_holds_the_other_instruments(monkeypatch):
    """INIT on the projector computes the run; meanwhile the pattern DMD and the detector
    answer (a request of one instrument never blocks the others): the computation is held
    until both have answered, so a held lock would time their queries out."""
    from dmdbench.bench.instruments import world as world_module

    entered, release = threading.Event(), threading.Event()
    real = world_module.EmulatedWorld._acquire

    def slow(self):
        entered.set()
        assert release.wait(timeout=30)
        return real(self)

    monkeypatch.setattr(world_module.EmulatedWorld, "_acquire", slow)
    seq = load_sequence("static-disk")
    with serve("tcp", backend="numpy") as bench, open_hardware(bench.hardware_spec) as hw:
        from dmdbench.contracts.patterns import moment_patterns

        hw.projector.load_sequence(seq)
        hw.pattern_dmd.load_patterns(moment_patterns().binary)
        hw.detector.configure(gain=1.0, sample_period_ns=0)
        hw.detector.arm()
        hw.pattern_dmd.start()
        starting = threading.Thread(target=hw.projector.start)
        starting.start()
        assert entered.wait(timeout=30)
        replies = [str(hw.pattern_dmd.identify()), str(hw.detector.identify()),
                   hw.detector.status()]  # over the run's own links, through the world's lock
        assert starting.is_alive()  # the projector's INIT is still computing
        release.set()
        starting.join(timeout=60)
        assert not starting.is_alive()
        assert "pattern_dmd" in replies[0] and "detector" in replies[1]
        assert replies[2] == "armed"  # the run was not started yet while they answered
        assert bench.world.run is not None and len(bench.world.run) == 300


@pytest.mark.parametrize("name, shape", [("intensities", (10**9,)), ("centroid", (10**8, 2)),
                                         ("patterns/binary", (10**4, 768, 1024))])
def test_a_run_file_declaring_rows_it_does_not_hold_is_refused_unread(tmp_path, name, shape):
    path = tmp_path / "run.h5"
    with RunWriter(path, config_toml="[run]\n", patterns_binary=np.zeros((3, 8, 16)),
                   patterns_scale=np.ones(3)) as w:
        w.append(intensities=[1.0, 2.0, 3.0], centroid=[[1.0, 2.0]])
    with h5py.File(path, "r+") as f:  # grown, never written: a few KB on disk
        del f[name]
        f.create_dataset(name, shape=shape, maxshape=(None,) + shape[1:], dtype=np.float64
                         if name != "patterns/binary" else np.uint8, chunks=(1,) + shape[1:])
    assert path.stat().st_size < 1 << 20
    with pytest.raises(RunFileError, match=rf"/{name}: declares .*more than"):
        read_run(path)


def test_a_config_one_rate_of_a_comparison_cannot_play_is_refused_before_any_run(tmp_path,
                                                                                  capsys):
    config = tmp_path / "jitter.toml"
    config.write_text("[clocks]\ntrigger_jitter_ns_rms = 8000\n")  # fits 166 µs, not 45 µs
    out = tmp_path / "cmp"
    assert cli(["compare", "--sequence", "static-disk", "--hardware",
                "emulated://?backend=numpy", "--pattern-time-us", "166", "--pattern-time-us",
                "45", "--config", str(config), "-o", str(out)]) == 2
    assert "clocks.trigger_jitter_ns_rms" in one_line(capsys, "compare")
    assert not out.exists()


def test_a_sequence_that_cannot_be_written_takes_its_new_preview_with_it(tmp_path, capsys,
                                                                         monkeypatch):
    import dmdbench.sequences.sequence_file as sequence_file
    def full(*_args):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(sequence_file, "_write_frames", full)
    assert cli([*AUTHOR, "-o", str(tmp_path / "s.h5"), "--preview",
                str(tmp_path / "p.png")]) == 2
    assert "No space left on device" in one_line(capsys, "author")
    assert os.listdir(tmp_path) == []
