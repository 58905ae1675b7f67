"""The virtual instruments: served in a thread (pty and TCP), and as ``dmdbench serve``."""

from __future__ import annotations

import io
import os
import selectors
import signal
import socket
import subprocess
import sys
import threading
import time

import pytest
from dmdbench.bench.serve import VirtualBench, serve, serve_forever

from dmdbench.cli import main as cli
from dmdbench.hardware import open_hardware
from tests.paths import REPO_ROOT

# not_under_mutants: serves the instruments in threads and as `dmdbench serve` subprocesses
pytestmark = pytest.mark.not_under_mutants

ROOT = REPO_ROOT
KINDS = ("projector", "pattern_dmd", "detector")


class _Lines(io.TextIOBase):
    """A text stream a test thread can wait on, line by line."""

    def __init__(self):
        self.text, self.cond = "", threading.Condition()

    def write(self, s):
        with self.cond:
            self.text += s
            self.cond.notify_all()
        return len(s)

    def wait_lines(self, n, timeout_s=10.0):
        with self.cond:
            self.cond.wait_for(lambda: self.text.count("\n") >= n, timeout_s)
            return self.text.splitlines()


def check_printed(lines: list[str]) -> str:
    """The --hardware value, after checking the instrument lines; returns the spec."""
    assert [line.split(" ")[0] for line in lines[:3]] == list(KINDS)
    assert lines[3].startswith("--hardware ")
    spec = lines[3].removeprefix("--hardware ")
    assert spec.split(",")[0].startswith("projector=")
    return spec


def identify_all(spec: str) -> None:
    with open_hardware(spec, timeout_s=2.0) as hw:
        for kind, device in hw.devices().items():
            assert device.identify().model == f"{kind}-emulator"


def test_serve_forever_in_a_thread_prints_a_working_hardware_spec():
    out, stop, result = _Lines(), threading.Event(), []
    thread = threading.Thread(target=lambda: result.append(
        serve_forever("pty", out=out, stop_event=stop, backend="numpy")))
    thread.start()
    try:
        lines = out.wait_lines(4)
        spec = check_printed(lines)
        assert lines[0].startswith("projector serial:///dev/")
        assert spec == ",".join(f"{k}={line.split(' ')[1].removeprefix('serial://')}"
                                for k, line in zip(KINDS, lines, strict=False))
        identify_all(spec)
    finally:
        stop.set()
        thread.join(10)
    assert result == [0] and not thread.is_alive()


def test_pty_links_can_be_opened_again_and_again():
    with serve("pty", backend="numpy") as bench:
        for _ in range(3):
            identify_all(bench.hardware_spec)
        assert all(os.path.exists(url.removeprefix("serial://")) for url in bench.urls.values())


def test_tcp_links_on_any_free_ports():
    with serve("tcp", backend="numpy") as bench:
        spec = check_printed(bench.lines())
        assert all(url.startswith("socket://127.0.0.1:") for url in bench.urls.values())
        identify_all(spec)
        port = int(bench.urls["detector"].rsplit(":", 1)[1])
        with socket.create_connection(("127.0.0.1", port)) as first:
            first.settimeout(2.0)
            first.sendall(b"*IDN?\n")
            assert first.recv(200).startswith(b"dmdbench,detector-emulator,")
            with socket.create_connection(("127.0.0.1", port)) as second:
                second.settimeout(2.0)  # one client at a time: a clear refusal, then closed
                assert second.recv(300).startswith(b"instrument in use: detector on 127.0.0.1:")
                assert second.recv(200) == b""
            first.sendall(b"*OPC?\n")  # the first is still served
            assert first.recv(200) == b"1\n"
        with socket.create_connection(("127.0.0.1", port)) as after:  # free once it closed
            after.settimeout(2.0)
            after.sendall(b"*IDN?\n")
            assert after.recv(200).startswith(b"dmdbench,detector-emulator,")


def _free_consecutive_ports() -> int:
    for _ in range(20):
        with socket.socket() as probe:
            probe.bind(("127.0.0.1", 0))
            base = probe.getsockname()[1]
        if base + 2 > 65535:
            continue
        try:
            with socket.socket() as a, socket.socket() as b:
                a.bind(("127.0.0.1", base + 1))
                b.bind(("127.0.0.1", base + 2))
            return base
        except OSError:
            continue
    pytest.skip("no three consecutive free ports")


def test_tcp_on_a_given_port_uses_three_consecutive_ports():
    base = _free_consecutive_ports()
    bench = VirtualBench("tcp", base, backend="numpy").start()
    try:
        assert bench.urls == {k: f"socket://127.0.0.1:{base + i}" for i, k in enumerate(KINDS)}
        identify_all(f"socket://127.0.0.1:{base}")  # one URL: three consecutive ports
    finally:
        bench.stop()


def test_run_serve_refuses_a_busy_port(capsys):
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen(1)
        port = busy.getsockname()[1]
        assert cli(["serve", "--tcp", str(port), "--backend", "numpy"]) == 2
    assert "cannot open the tcp links" in capsys.readouterr().err


def _read_lines(proc, n, timeout_s=20.0) -> list[str]:
    selector = selectors.DefaultSelector()
    selector.register(proc.stdout, selectors.EVENT_READ)
    data, deadline = b"", time.monotonic() + timeout_s
    while data.count(b"\n") < n and time.monotonic() < deadline:
        if selector.select(timeout=0.2):
            chunk = os.read(proc.stdout.fileno(), 4096)
            if not chunk:
                break
            data += chunk
    return data.decode().splitlines()


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_dmdbench_serve_prints_its_lines_and_exits_cleanly(sig):
    env = {**os.environ, "PYTHONPATH": str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    proc = subprocess.Popen([sys.executable, "-m", "dmdbench.cli", "serve", "--pty", "--backend",
                             "numpy"], cwd=ROOT, env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE)
    try:
        lines = _read_lines(proc, 4)
        assert len(lines) == 4, (lines, proc.poll())
        identify_all(check_printed(lines))
        proc.send_signal(sig)
        assert proc.wait(timeout=10) == 0, proc.stderr.read().decode()
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        proc.stdout.close()
        proc.stderr.close()
