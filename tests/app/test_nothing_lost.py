"""Nothing already acquired is lost: a writer killed mid-run (real SIGKILL), Ctrl-C (real
SIGINT, to a RunWriter script and to ``python -m dmdbench.cli run``), and outputs that are
never overwritten without --force.
"""

from __future__ import annotations

import signal
import subprocess
import sys
import textwrap

import numpy as np
import pytest
from dmdbench.controller.run_file import RunWriter, read_run

from dmdbench.cli import main as cli

pytestmark = pytest.mark.hard

WRITER = textwrap.dedent("""
    import sys, time
    import numpy as np
    from dmdbench.controller.run_file import RunWriter

    def blocks(w):
        for i in range(10_000):  # block i: 3·(i + 1) slots of value i, i + 1 centroids
            w.append(intensities=np.full(3 * (i + 1), float(i)),
                     schedule=np.zeros((3 * (i + 1), 3), np.int64),
                     centroid=np.full((i + 1, 2), float(i)), valid=np.ones(i + 1, bool),
                     truth=np.full((i + 1, 2), np.nan if i % 2 else 100.0 + i))
            print("flushed", i, flush=True)
            time.sleep(0.02)

    w = RunWriter(sys.argv[1], config_toml="[run]\\n", patterns_binary=np.zeros((3, 8, 16)),
                  patterns_scale=np.array([1.0, 256, 256]))
    if sys.argv[2] == "with":
        with w:
            blocks(w)
    else:
        blocks(w)
""")


def start_writer(hc, path, mode):
    return subprocess.Popen([sys.executable, "-c", WRITER, str(path), mode], cwd=hc.ROOT,
                            env=hc.child_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)


def wait_for_blocks(proc, n) -> int:
    """Read the writer's reports until block n - 1 is flushed; returns that block's index."""
    for line in proc.stdout:
        i = int(line.split()[1])
        if i >= n - 1:
            return i
    raise AssertionError(f"writer ended early: {proc.stderr.read()}")


def check_blocks(run, flushed: int):
    """The file holds every block up to ``flushed`` (and maybe the next), each intact."""
    values = np.concatenate([np.full(3 * (i + 1), float(i)) for i in range(flushed + 1)])
    assert len(run.intensities) >= len(values)
    assert np.array_equal(run.intensities[:len(values)], values)
    m = (flushed + 1) * (flushed + 2) // 2
    assert len(run.valid) >= m and run.valid.all()
    assert np.isfinite(run.truth).all()
    blocks = np.repeat(np.arange(flushed + 1), np.arange(1, flushed + 2))
    assert np.array_equal(run.truth_valid[:m], blocks % 2 == 0)
    assert np.array_equal(run.truth[:m, 0], np.where(blocks % 2 == 0, 100.0 + blocks, 0.0))


def test_a_killed_writer_leaves_every_flushed_block_readable(hc, tmp_path):
    path = tmp_path / "run.h5"
    proc = start_writer(hc, path, "plain")
    try:
        wait_for_blocks(proc, 3)
        live = read_run(path)  # a reader while the writer runs (SWMR)
        assert live.status == "running"
        check_blocks(live, 2)
        flushed = wait_for_blocks(proc, 6)
        proc.send_signal(signal.SIGKILL)
        assert proc.wait(timeout=30) == -signal.SIGKILL
    finally:
        proc.kill()
    run = read_run(path)
    assert run.status == "aborted"
    assert f"writer process {proc.pid} ended without closing" in run.attrs["status_reason"]
    check_blocks(run, flushed)
    assert run.config == "[run]\n" and run.patterns_binary.shape == (3, 8, 16)


def test_ctrl_c_marks_the_run_file_aborted_interrupted(hc, tmp_path):
    path = tmp_path / "run.h5"
    proc = start_writer(hc, path, "with")
    try:
        flushed = wait_for_blocks(proc, 4)
        proc.send_signal(signal.SIGINT)
        code = proc.wait(timeout=30)
    finally:
        proc.kill()
    assert code != 0 and "KeyboardInterrupt" in proc.stderr.read()
    run = read_run(path)
    assert run.status == "aborted"
    assert run.attrs["status_reason"].startswith("interrupted (Ctrl-C)")
    check_blocks(run, flushed)


def test_ctrl_c_to_the_cli_run_keeps_the_acquired_block(hc, tmp_path):
    out = tmp_path / "run.h5"
    args = ["run", "--sequence", "static-disk", "--pattern-time-us", "45", "-o", str(out)]
    proc = subprocess.Popen([sys.executable, "-c", hc.CLI_WAITING, *args], cwd=hc.ROOT,
                            env=hc.child_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)
    try:
        for line in proc.stderr:
            if line.startswith("flushed"):
                centroids = int(line.split()[1])
                break
        else:
            raise AssertionError("the run ended before its first block")
        proc.send_signal(signal.SIGINT)
        code = proc.wait(timeout=60)
        err = proc.stderr.read()
    finally:
        proc.kill()
    assert code == 130 and err.strip() == "dmdbench: interrupted"
    run = read_run(out)
    assert run.status == "aborted" and "interrupted" in run.attrs["status_reason"]
    assert len(run.valid) == centroids > 0 and run.valid.all()
    np.testing.assert_allclose(run.centroid, [[128.5, 128.5]] * centroids, atol=0.5)


@pytest.mark.parametrize("command", ["author", "run"])
def test_outputs_are_never_overwritten_without_force(tmp_path, capsys, command):
    out = tmp_path / "out.h5"
    out.write_bytes(b"precious results")
    argv = (["author", "static-disk", "-o", str(out)] if command == "author" else
            ["run", "--sequence", "static-disk", "--encoding", "grey", "-o", str(out)])
    assert cli(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "exists" in err and "--force" in err and str(out) in err
    assert out.read_bytes() == b"precious results"
    assert cli([*argv, "--force"]) == 0
    if command == "run":
        assert read_run(out).status == "complete"
    else:
        from dmdbench.sequences import read_sequence

        assert len(read_sequence(out)) == 300
    assert [p.name for p in tmp_path.iterdir()] == ["out.h5"]  # no temporary left over


def test_the_preview_is_not_overwritten_either(tmp_path, capsys):
    png = tmp_path / "preview.png"
    png.write_bytes(b"a picture")
    assert cli(["author", "static-disk", "-o", str(tmp_path / "s.h5"), "--preview",
                str(png)]) == 2
    assert png.read_bytes() == b"a picture" and not (tmp_path / "s.h5").exists()
    assert "preview.png exists" in capsys.readouterr().err


def test_run_writer_keeps_the_old_file_until_the_new_one_is_whole(tmp_path):
    path = tmp_path / "run.h5"
    path.write_bytes(b"old results")
    with pytest.raises(TypeError):  # an attr HDF5 cannot store: creation fails
        RunWriter(path, config_toml="", patterns_binary=np.zeros((3, 4, 4)),
                  patterns_scale=np.ones(3), attrs={"bad": object()}, force=True)
    assert path.read_bytes() == b"old results"
    assert [p.name for p in tmp_path.iterdir()] == ["run.h5"]  # no half-made file left over
