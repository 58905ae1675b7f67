"""The controller's firmware-style console: the line protocol, and the loop over a real pty."""

import os
import select
import threading
import tty

import numpy as np
import pytest
import serial
from dmdbench.contracts.protocol.client import ProtocolClient
from dmdbench.contracts.protocol.framing import Block, parse_reply
from dmdbench.controller.console import ControllerConsole, serve
from dmdbench.controller.firmware import Controller

from tests.fakes import FakeClock, FakeSequence, TinyPatterns, stream_hardware, triple_values
from tests.paths import REPO_ROOT

# not_under_mutants: the console's loop over a real pty, in threads
pytestmark = pytest.mark.not_under_mutants


def _console(values=None, *, run_in_thread=False, **detector):
    values = triple_values(20) if values is None else values
    clock = FakeClock(tick_ns=3)
    controller = Controller(stream_hardware(values, 45_000, **detector), clock=clock,
                            sleep_ns=clock.sleep_ns, block_samples=9,
                            timeout_ns=10_000_000)
    sequences = {"tiny": FakeSequence()}

    def load(name):
        if name not in sequences:
            raise ValueError(f"unknown preset {name!r}")
        return sequences[name]

    return ControllerConsole(controller, patterns=TinyPatterns(), load_sequence=load,
                             run_in_thread=run_in_thread)


def _ask(console, line: str) -> str:
    """A query's reply line (empty when it failed: the error is on the queue)."""
    return console.handle_line(line.encode()).decode().rstrip("\n")


def _do(console, line: str) -> str:
    """A command (silent, as SCPI says), then the error queue: "OK" when it stayed empty,
    else "ERR <code>,..." with the error it popped."""
    assert console.handle_line(line.encode()) == b""
    error = _ask(console, "SYST:ERR?")
    return "OK" if error == '0,"No error"' else f"ERR {error}"


def test_identity_state_and_a_whole_run():
    c = _console()
    assert _ask(c, "*IDN?").startswith("dmdbench,controller-firmware,")
    assert _ask(c, "STAT?") == "IDLE"
    assert _do(c, "CONF:SEQ tiny") == "OK"
    assert _do(c, "CONF:PAT:TIME 45000") == "OK" and _ask(c, "CONF:PAT:TIME?") == "45000"
    assert _do(c, "CONF:MED 1") == "OK"
    assert _do(c, "ARM") == "OK" and _ask(c, "STAT?") == "ARMED"
    assert _do(c, "INIT") == "OK" and _ask(c, "STAT?") == "IDLE"
    assert _ask(c, "FETC:COUN?") == "20,20,0,0"
    reply = _ask(c, "FETC:CENT? 3").split(",")
    assert reply[0] == "3" and [float(v) for v in reply[1:4]] == [128.0, 64.0, 1.0]
    assert _do(c, "FORM REAL") == "OK"
    reply, used = parse_reply(c.handle_line(b"FETC:CENT? 100"))
    (block,) = reply.units
    assert isinstance(block, Block) and len(block.payload) == 17 * 3 * 8
    rows = np.frombuffer(block.payload, "<f8").reshape(-1, 3)
    assert rows.shape == (17, 3) and (rows[:, :2] == [128.0, 64.0]).all()
    assert _ask(c, "SYST:ERR?") == '0,"No error"'


def test_errors_are_answered_and_queued():
    c = _console()
    assert _do(c, "BOGUS").startswith("ERR -113,")
    assert _do(c, "ARM").startswith("ERR -221,")  # no sequence yet
    assert _do(c, "CONF:PAT:TIME fast").startswith("ERR -104,")
    assert _do(c, "CONF:SEQ nowhere").startswith("ERR -222,")
    assert _do(c, "INIT").startswith("ERR -221,")
    c.handle_line(b"BOGUS")
    assert _ask(c, "SYST:ERR?").startswith('-113,"Undefined header; BOGUS is not')
    c.handle_line(b"BOGUS")
    assert _do(c, "*CLS") == "OK" and _ask(c, "SYST:ERR?") == '0,"No error"'


def test_the_console_checks_settings_as_the_command_line_does():
    """CONF:PAT:TIME is refused below the DLP7000's 44 µs with the CLI's message, so ARM is
    refused too; SCPI numbers and quoted paths are taken."""
    from dmdbench.contracts.patterns.bitplanes import check_plane_time

    c = _console()
    with pytest.raises(ValueError) as cli:
        check_plane_time(1)
    message = str(cli.value).replace("µ", "u")  # the wire is ASCII
    assert _do(c, "CONF:PAT:TIME 1") == f'ERR -222,"Data out of range; CONF:PAT:TIME 1: {message}"'
    assert _ask(c, "CONF:PAT:TIME?") == "45000"
    assert _do(c, "CONF:PAT:TIME 45e3") == "OK" and _ask(c, "CONF:PAT:TIME?") == "45000"
    assert _do(c, "CONF:SEQ 'tiny'") == "OK" and _do(c, 'CONF:SEQ "tiny"') == "OK"
    assert _do(c, 'CONF:SEQ "nowhere"').startswith("ERR -222,")
    from dmdbench.cli.arguments import median_length

    with pytest.raises(Exception) as cli_median:
        median_length("0")
    assert _do(c, "CONF:MED 0") == f'ERR -222,"Data out of range; CONF:MED 0: {cli_median.value}"'
    assert _do(c, "CONF:MED 3") == "OK"


def test_a_full_error_queue_keeps_the_oldest_and_ends_in_queue_overflow():
    c = _console()  # docs/protocol.md: 16 entries, the last becomes -350 when full
    for i in range(20):
        assert _ask(c, f"BOGUS{i}") == ""
    replies = [_ask(c, "SYST:ERR?") for _ in range(17)]
    assert replies[0].startswith('-113,"Undefined header; BOGUS0 is not')
    assert replies[14].startswith('-113,"Undefined header; BOGUS14 is not')
    assert replies[15] == '-350,"Queue overflow"' and replies[16] == '0,"No error"'


def test_a_fault_shows_in_state_and_error_queue_and_rst_clears_it():
    c = _console(stall_after=10)
    for line in ("CONF:SEQ tiny", "ARM"):
        assert _do(c, line) == "OK"
    c.handle_line(b"INIT")
    assert _ask(c, "STAT?") == "FAULT"
    error = _ask(c, "SYST:ERR?")
    assert error.startswith("-240,") and "stopped answering" in error
    assert _do(c, "*RST") == "OK" and _ask(c, "STAT?") == "IDLE"


def test_background_run_and_abort():
    c = _console(triple_values(3000), run_in_thread=True)
    inside, gate = threading.Event(), threading.Event()
    original = c._keep

    def keep_then_wait(block):  # hold the run inside its first block until ABOR is sent
        original(block)
        inside.set()
        gate.wait(5)

    c._keep = keep_then_wait
    for line in ("CONF:SEQ tiny", "CONF:MED 1", "ARM", "INIT"):
        assert _do(c, line) == "OK"
    assert inside.wait(5) and _ask(c, "STAT?") == "RUNNING"
    assert _do(c, "ABOR") == "OK"
    gate.set()
    assert c.join(5)
    assert _ask(c, "STAT?") == "IDLE"
    produced = int(_ask(c, "FETC:COUN?").split(",")[0])
    assert 0 < produced < 3000


@pytest.fixture
def pty_console():
    """The console served on the slave end of a pty (opened with pyserial, as a firmware
    would open its UART); the test talks to the master end as the host."""
    master, slave = os.openpty()
    tty.setraw(slave)
    port = serial.serial_for_url(os.ttyname(slave), timeout=0.05)
    stop = threading.Event()
    thread = threading.Thread(target=serve, args=(port, _console(), stop), daemon=True)
    thread.start()
    yield master
    stop.set()
    thread.join(5)
    port.close()
    os.close(slave)
    os.close(master)


def _talk(master, line: bytes, timeout_s=10.0) -> bytes:
    os.write(master, line)
    reply = b""
    while not reply.endswith(b"\n"):
        ready, _, _ = select.select([master], [], [], timeout_s)
        assert ready, f"no reply to {line!r}"
        reply += os.read(master, 4096)
    return reply


def test_console_over_a_real_pty(pty_console):
    assert _talk(pty_console, b"*IDN?\n").startswith(b"dmdbench,controller-firmware,")
    assert _talk(pty_console, b"CONF:SEQ tiny;*OPC?\r\n") == b"1\n"
    assert _talk(pty_console, b"ARM;*OPC?\n") == b"1\n"
    assert _talk(pty_console, b"INIT;*OPC?;:SYST:ERR?\n") == b'1;0,"No error"\n'
    assert _talk(pty_console, b"STAT?\n") == b"IDLE\n"
    assert _talk(pty_console, b"FETC:CENT? 2\n").startswith(b"2,128.000000,64.000000,1,")


class _LoopbackPort:
    """A pyserial-like port whose other end is the console (for the host's ProtocolClient)."""

    def __init__(self, console):
        self.console, self.timeout, self.write_timeout = console, 1.0, 1.0
        self._pending, self._replies = b"", bytearray()

    def write(self, data):
        self._pending += data
        while b"\n" in self._pending:
            line, self._pending = self._pending.split(b"\n", 1)
            self._replies += self.console.handle_line(line)
        return len(data)

    def read(self, n):
        out, self._replies[:n] = bytes(self._replies[:n]), b""
        return out

    def flush(self):
        pass

    def reset_input_buffer(self):
        self._replies.clear()


def test_the_hosts_protocol_client_drives_the_console():
    client = ProtocolClient(_LoopbackPort(_console()), "controller")
    assert client.query("*IDN?").split(",")[1] == "controller-firmware"
    for name, args in (("CONF:SEQ", ("tiny",)), ("CONF:MED", (1,)), ("ARM", ()), ("INIT", ()),
                       ("FORM", ("REAL",))):
        client.command(name, *args)
    rows = np.frombuffer(client.query_block("FETC:CENT?", 50), "<f8").reshape(-1, 3)
    assert rows.shape == (20, 3) and rows[:, 2].all()


def test_dmdbench_console_on_a_pty_runs_a_scene_and_stops_on_sigterm():
    """The controller as an instrument, as a user starts it: ``dmdbench console --pty``."""
    import os
    import signal
    import subprocess
    import sys
    import time

    import serial

    root = REPO_ROOT
    proc = subprocess.Popen([sys.executable, "-m", "dmdbench.cli", "console", "--pty"],
                            cwd=root, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, env={**os.environ, "PYTHONPATH": str(root)})
    try:
        line = proc.stdout.readline().split()
        assert line[0] == "console" and line[1].startswith("/dev/")
        with serial.serial_for_url(line[1], timeout=10) as port:
            def ask(text):
                port.write(text.encode() + b"\n")
                return port.readline().decode().strip()

            assert ask("*IDN?").startswith("dmdbench,controller-firmware,")
            assert ask("CONF:SEQ static-disk;*OPC?") == "1"
            assert ask("CONF:PAT:TIME 45000;*OPC?") == "1"
            assert ask("ARM;INIT;*OPC?;:SYST:ERR?") == '1;0,"No error"'
            deadline = time.monotonic() + 60
            while ask("STAT?") != "IDLE":
                assert time.monotonic() < deadline
                time.sleep(0.05)
            produced = int(ask("FETC:COUN?").split(",")[0])
            assert produced == 100  # static-disk: 300 frames of 45 µs = 100 triples
            first = ask("FETC:CENT? 1").split(",")
            assert first[0] == "1" and abs(float(first[1]) - 128.5) < 1.0
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=10) == 0
    finally:
        if proc.poll() is None:
            proc.kill()


def test_the_console_endpoint_is_the_instruments_stream_server():
    """ConsoleEndpoint assembles messages as the instruments do (contracts.protocol.server):
    a line split across reads, CR LF, an empty line (-102 on the queue), an overrun (-363,
    once, the rest of its line discarded), one error queue with the console's line
    interface."""
    from dmdbench.contracts.protocol.spec import MAX_LINE_BYTES
    from dmdbench.controller.console import ConsoleEndpoint

    c = _console()
    ep = ConsoleEndpoint(c)
    assert ep.feed(b"*ID") == b"" and ep.pending()
    assert ep.feed(b"N?\r\nSTAT?\n").split(b"\n")[1] == b"IDLE"
    assert ep.feed(b"\n") == b""
    assert ep.feed(b"X" * MAX_LINE_BYTES) == b"" and ep.pending()  # discarding to its end
    assert ep.feed(b"X" * 100 + b"\n") == b"" and not ep.pending()
    assert _ask(c, "SYST:ERR?").startswith("-102,") and _ask(c, "SYST:ERR?").startswith("-363,")


def test_an_unexpected_exception_in_a_command_is_answered_not_raised():
    c = _console()

    def broken(name):
        raise ZeroDivisionError("bug")

    c._load_sequence = broken
    assert _do(c, "CONF:SEQ tiny").startswith('ERR -240,"Hardware error; ZeroDivisionError: bug')
    assert _ask(c, "STAT?") == "IDLE"
