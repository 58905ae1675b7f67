"""The host takes instruments as it finds them (issue 10): ``selftest`` works the first time
after line noise on a pty, after a device was left playing and configured, and after a host
that died in the middle of a block; an instrument serves one client at a time."""

from __future__ import annotations

import os
import socket

import numpy as np
import pytest
from dmdbench.bench.serve import serve
from dmdbench.contracts.ports import HardwareError
from dmdbench.contracts.protocol import encode_command

from dmdbench.hardware import open_hardware, open_port
from dmdbench.workflows.selftest import format_table, run_selftest

# not_under_mutants: instruments served over pty and TCP (no mutated arithmetic)
pytestmark = pytest.mark.not_under_mutants


@pytest.fixture
def bench():
    with serve("pty", backend="numpy") as b:
        yield b


def _passes(spec: str) -> None:
    checks = run_selftest(spec)
    assert all(c.passed for c in checks), format_table(checks)


@pytest.mark.parametrize("seed", [0, 1])
def test_selftest_passes_right_after_4_kib_of_random_bytes_on_a_pty(bench, seed):
    noise = np.random.default_rng(seed).integers(0, 256, 4096, dtype=np.uint8).tobytes()
    for link in bench.links.values():
        fd = os.open(link.path, os.O_WRONLY | os.O_NOCTTY)
        try:
            os.write(fd, noise)
        finally:
            os.close(fd)
    _passes(bench.hardware_spec)


def test_selftest_passes_after_a_device_was_left_playing_and_configured(bench):
    from dmdbench.contracts.patterns import moment_patterns

    from tests.port_contract import moving_box

    hw = open_hardware(bench.hardware_spec, timeout_s=2.0)
    hw.projector.load_sequence(moving_box())
    hw.pattern_dmd.load_patterns(moment_patterns().binary)
    hw.pattern_dmd.set_timing(7_000, 123)
    hw.detector.configure(gain=3.0, sample_period_ns=1000)
    hw.detector.arm()
    hw.projector.start()
    hw.pattern_dmd.start()
    assert hw.pattern_dmd.status() != "idle"
    hw.close()  # walked away: everything still playing, the detector armed
    _passes(bench.hardware_spec)


def test_selftest_passes_after_a_host_died_in_the_middle_of_a_block(bench):
    port = open_port(bench.urls["pattern_dmd"], 1.0)
    port.write(encode_command("PAT:LOAD", (), bytes(294_912))[:150_000])  # then gone
    port.close()
    _passes(bench.hardware_spec)


def test_an_instrument_serves_one_client_at_a_time():
    with serve("tcp", backend="numpy") as tcp:
        url = tcp.urls["detector"]
        with open_hardware(tcp.hardware_spec, timeout_s=2.0):
            host, port = url.removeprefix("socket://").split(":")
            with socket.create_connection((host, int(port)), timeout=2.0) as second:
                assert b"serves one client at a time" in second.recv(300)
            with pytest.raises(HardwareError):
                open_hardware(tcp.hardware_spec, timeout_s=0.5, retries=0)
        _passes(tcp.hardware_spec)  # free again once the first host closed


def test_a_pty_instrument_is_opened_by_one_host_at_a_time(bench):
    with open_hardware(bench.hardware_spec, timeout_s=2.0):
        with pytest.raises(HardwareError, match="cannot open .*exclusively lock"):
            open_hardware(bench.hardware_spec, timeout_s=0.5, retries=0)
    _passes(bench.hardware_spec)
