"""Faults mid-run keep everything acquired: a detector whose link disconnects (a real pty, or
TCP, served by VirtualBench) faults the controller with the device and the command, and the
CLI run killed with SIGKILL leaves a readable run file; both hold every block flushed before,
equal to the same run done without a fault.

(tests/app/test_nothing_lost.py kills a RunWriter script and interrupts the CLI run with Ctrl-C.)
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest
from dmdbench.bench.serve import serve
from dmdbench.controller.firmware import ControllerFault, FaultCause
from dmdbench.controller.run_file import RunFileError, RunWriter, read_run
from dmdbench.controller.settings import RunSettings
from dmdbench.sequences import load_sequence

from dmdbench.workflows.run import RunOptions, run_with_controller

# not_under_mutants: faults over a real pty and in subprocesses
pytestmark = [pytest.mark.hard, pytest.mark.not_under_mutants]

BLOCK_SAMPLES = 60  # small detector blocks: a 300-frame scene gives several


def triples_final_after(blocks: int) -> int:
    """Triples a run has written after ``blocks`` whole detector blocks, from the schedule:
    per-slot mode, one sample per slot, the run aligned on S1 (slot 0). A triple is final
    once the slot after its S3 has arrived (a jump there would mean a missed trigger), so
    after b·B slots (0 .. b·B − 1) the triples whose S3 is at most slot b·B − 2 are written:
    floor((b·B − 1) / 3)."""
    return (blocks * BLOCK_SAMPLES - 1) // 3
STREAMS = ("schedule", "intensities", "saturated", "centroid", "valid", "truth")


@pytest.fixture(scope="module")
def disk():
    return load_sequence("static-disk")


@pytest.fixture(scope="module")
def reference(disk, tmp_path_factory):
    """The same run without a fault, in process: every stream of the whole run."""
    path = tmp_path_factory.mktemp("reference") / "run.h5"
    run_with_controller(disk, 45, path, settings=RunSettings(median=5),
                        hardware="emulated://?backend=numpy",
                        options=RunOptions(controller_options={"block_samples": BLOCK_SAMPLES}))
    run = read_run(path)
    assert run.status == "complete" and len(run.valid) == 100
    return run


def check_prefix(run, reference, rows: int) -> None:
    """``run`` holds exactly ``rows`` triples, each stream equal to the reference's first."""
    assert len(run.valid) == rows > 0
    assert len(run.schedule) == len(run.intensities) == len(run.saturated) == 3 * rows
    for name in STREAMS:
        expected = reference.streams[name][: 3 * rows if name in ("schedule", "intensities",
                                                                 "saturated") else rows]
        np.testing.assert_array_equal(run.streams[name], expected, err_msg=name)
    for name, values in run.streams.items():
        if values.dtype.kind == "f":
            assert np.isfinite(values).all(), name


def _count_appends(monkeypatch, after_block: int, action):
    """RunWriter.append records each block's triples and calls ``action`` after block n (the
    median filter's tail, appended on a fault, holds no triple and is not counted)."""
    blocks, append = [], RunWriter.append

    def counted(self, **streams):
        append(self, **streams)
        if len(streams.get("valid", ())) == 0:
            return
        blocks.append(len(streams["valid"]))
        if len(blocks) == after_block:
            action()

    monkeypatch.setattr(RunWriter, "append", counted)
    return blocks


@pytest.mark.parametrize("link, cut", [("pty", "detector link"), ("pty", "whole server"),
                                       ("tcp", "detector link")])
def test_a_detector_that_disconnects_mid_run_faults_and_keeps_every_block(
        monkeypatch, tmp_path, disk, reference, link, cut):
    out = tmp_path / "run.h5"
    with serve(link, backend="numpy") as bench:
        spec = bench.hardware_spec

        def disconnect():
            if cut == "detector link":
                bench.links["detector"].stop()
            else:
                bench.stop()

        blocks = _count_appends(monkeypatch, 2, disconnect)
        with pytest.raises(ControllerFault) as info:
            run_with_controller(disk, 45, out, settings=RunSettings(median=5), hardware=spec,
                                options=RunOptions(
                                    controller_options={"block_samples": BLOCK_SAMPLES}))
    fault = info.value.fault
    assert fault.cause is FaultCause.DEVICE_ERROR
    assert fault.detail.startswith(f"HardwareError: detector: FETC? {BLOCK_SAMPLES},")
    assert str(info.value).startswith("FAULT device error: HardwareError: detector: FETC?")
    run = read_run(out)
    assert run.status == "aborted" and run.attrs["status_reason"] == str(info.value)
    assert len(blocks) == 2 and sum(blocks) == triples_final_after(2)
    assert blocks[0] == triples_final_after(1)
    check_prefix(run, reference, sum(blocks))
    assert run.attrs["detector_url"] == spec.split("detector=")[1]


def test_the_cli_reports_a_disconnect_in_one_line_and_exit_1(monkeypatch, tmp_path, capsys):
    from dmdbench.cli import main

    out = tmp_path / "run.h5"
    with serve("pty", backend="numpy") as bench:
        _count_appends(monkeypatch, 1, bench.links["detector"].stop)
        import dmdbench.controller.firmware.controller as firmware
        init = firmware.Controller.__init__
        monkeypatch.setattr(firmware.Controller, "__init__", lambda self, hw, **kw: init(
            self, hw, **{**kw, "block_samples": BLOCK_SAMPLES}))
        code = main(["run", "--sequence", "static-disk", "--hardware", bench.hardware_spec,
                     "-o", str(out)])
    err = capsys.readouterr().err
    assert code == 1 and err.count("\n") == 1 and "Traceback" not in err
    assert err.startswith("dmdbench run: FAULT device error: HardwareError: detector: FETC? ")
    assert err.rstrip().endswith(f"{out} keeps every block before it, marked aborted")
    assert read_run(out).status == "aborted"
    assert len(read_run(out).valid) == triples_final_after(1)


# -- SIGKILL of the real CLI run -----------------------------------------------------------------

SMALL_BLOCKS = textwrap.dedent("""
    import sys, time
    import dmdbench.controller.firmware.controller as firmware
    import dmdbench.controller.run_file as run_file
    init, append = firmware.Controller.__init__, run_file.RunWriter.append

    def small_blocks(self, hardware, **options):  # several blocks from a short scene
        init(self, hardware, **{**options, "block_samples": int(sys.argv[1])})

    def append_slowly(self, **blocks):  # time for the parent to see a block and kill us
        append(self, **blocks)
        time.sleep(0.2)

    firmware.Controller.__init__ = small_blocks
    run_file.RunWriter.append = append_slowly
    from dmdbench.cli import main
    sys.exit(main(sys.argv[2:]))
""")


def poll_rows(path, proc, timeout_s=60.0) -> int:
    """Read the live run file (SWMR) until it holds a block; returns its triples."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline and proc.poll() is None:
        if path.exists():
            try:
                rows = len(read_run(path, load_patterns=False).valid)
            except RunFileError:  # between creation and the first flush
                rows = 0
            if rows:
                return rows
        time.sleep(0.01)
    raise AssertionError(f"no block before the run ended: {proc.communicate()[1][-2000:]}")


def test_sigkill_of_the_cli_run_leaves_every_flushed_block(hc, tmp_path, disk, reference):
    out = tmp_path / "run.h5"
    args = [str(BLOCK_SAMPLES), "run", "--sequence", "static-disk", "--backend", "numpy",
            "--median", "5", "-o", str(out)]  # the reference's filter (the CLI's is a span)
    proc = subprocess.Popen([sys.executable, "-c", SMALL_BLOCKS, *args], cwd=hc.ROOT,
                            env=hc.child_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)
    try:
        seen = poll_rows(out, proc)
        live = read_run(out)
        assert live.status == "running"
        os.kill(proc.pid, signal.SIGKILL)
        assert proc.wait(timeout=30) == -signal.SIGKILL
    finally:
        proc.kill()
        proc.communicate()
    run = read_run(out)
    assert run.status == "aborted"
    assert run.attrs["status_reason"].startswith(f"writer process {proc.pid} ended without")
    assert 0 < seen <= len(run.valid) < len(reference.valid)  # killed mid-run
    check_prefix(run, reference, len(run.valid))
    assert len(run.centroid_filtered) <= len(run.valid)  # the median lags, never leads
    assert run.config == reference.config and run.patterns_binary.shape == (3, 768, 1024)
