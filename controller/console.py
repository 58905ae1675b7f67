"""The controller as an instrument: a firmware-style console on a serial line.

Same conventions and framing as the instruments' protocol (contracts.protocol.spec and
.framing: SCPI-99 / IEEE 488.2), so the host's ``contracts.protocol.client.ProtocolClient``
(and pyvisa) drive it too; its settings are checked by the command line's own functions, with
the same messages, and a run runs in a thread whose errors go on the error queue. The
conventions and the command table (``*IDN?``, ``CONF:SEQ``, ``CONF:PAT:TIME``, ``CONF:MED``,
``ARM``, ``INIT``, ``FETC:CENT?``, ``FORM``, ``ABOR``, ...): docs/protocol.md, "The
controller's console".

``ControllerConsole.handle_line`` is pure I/O-free logic (bytes in, bytes out), and
``ConsoleEndpoint`` the same over a byte stream: both are the instruments' line-protocol server
(contracts.protocol.server) with the console's command table; ``serve`` is the loop over a
pyserial port object.
"""

from __future__ import annotations

import collections
import threading
from collections.abc import Callable

import numpy as np
from dmdbench.contracts.limits import check_median
from dmdbench.contracts.patterns.bitplanes import check_plane_time
from dmdbench.contracts.ports import HardwareError
from dmdbench.contracts.protocol.error_queue import ErrorQueue
from dmdbench.contracts.protocol.framing import Block, Incomplete, ProtocolError, parse_message
from dmdbench.contracts.protocol.server import Server
from dmdbench.contracts.protocol.spec import PROTOCOL_VERSION
from dmdbench.controller.firmware import Controller, ControllerFault, IllegalTransition, State
from dmdbench.controller.settings import RunSettings

CONSOLE_FIRMWARE_VERSION = "1.0"
ASCII_FETCH_MAX = 128  # centroids per ASCII reply (~30 bytes each); FORM REAL has no limit
REFUSALS = ((IllegalTransition, -221),
            ((ControllerFault, HardwareError, TimeoutError, OSError), -240),
            (ValueError, -222))  # a bad sequence file or preset name
"""The SCPI code of each exception a console command may raise (the first that matches)."""
EMPTY = (-102, "empty or incomplete command")


class ConsoleError(ProtocolError):
    """A command refused with its SCPI code: ``ConsoleError(code, message)``."""


class ControllerConsole:
    """``ControllerConsole(controller).handle_line(b"STAT?")`` → ``b"IDLE\\n"``."""

    def __init__(self, controller: Controller, *, patterns=None,
                 load_sequence: Callable | None = None, serial: str = "0001",
                 run_in_thread: bool = True):
        self.controller, self.serial = controller, serial
        self._patterns, self._load_sequence = patterns, load_sequence
        self.run_in_thread = run_in_thread
        self.errors = ErrorQueue()
        self._centroids: collections.deque = collections.deque()
        self._settings = {"sequence": None, "pattern_period_ns": 45_000,
                          "run": RunSettings()}
        self._format = "ASC"
        self._produced = 0
        self._thread: threading.Thread | None = None
        self._lock = threading.Lock()
        commands = {
            "*IDN?": self._idn, "*RST": self._rst, "*CLS": self._cls, "STAT?": self._stat,
            "SYST:ERR?": self._err, "CONF:SEQ": self._conf_seq,
            "CONF:PAT:TIME": self._conf_time, "CONF:PAT:TIME?": self._conf_time_q,
            "CONF:MED": self._conf_med, "CONF:SAMP": self._conf_samp, "ARM": self._arm,
            "INIT": self._init, "FETC:CENT?": self._fetch, "FETC:COUN?": self._count,
            "FORM": self._form, "FORM?": lambda arg: self._format, "ABOR": self._abort,
        }
        self.handlers = {name: _with_argument(command) for name, command in commands.items()}
        self._server = ConsoleEndpoint(self)

    # -- the line protocol ---------------------------------------------------------------------

    def handle_line(self, line: bytes) -> bytes:
        """One program message (terminator optional) → its reply line (b"" when it holds no
        query, or failed: the error is on the queue)."""
        try:
            commands, _ = parse_message(bytes(line).rstrip(b"\r\n") + b"\n")
        except ProtocolError as exc:
            self._server.error(exc.code, exc.message)
            return b""
        if isinstance(commands, Incomplete):
            self._server.error(*EMPTY)
            return b""
        return self._server.run(commands)

    # -- commands ------------------------------------------------------------------------------

    def _idn(self, arg):
        return (f"dmdbench,controller-firmware,{self.serial},{CONSOLE_FIRMWARE_VERSION} "
                f"protocol={PROTOCOL_VERSION}")

    def _rst(self, arg):
        self._abort(arg)
        self.join()
        self.controller.reset()
        self._centroids.clear()
        self._settings.update(sequence=None, pattern_period_ns=45_000, run=RunSettings())
        self._format = "ASC"

    def _cls(self, arg):
        self.errors.clear()

    def _stat(self, arg):
        return self.controller.state.value

    def _err(self, arg):
        return self.errors.pop()

    def _conf_seq(self, arg):
        if not arg:
            raise ConsoleError(-109, "CONF:SEQ needs a preset name or a file path")
        self._settings["sequence"] = self._loader()(_unquoted(arg))

    def _conf_time(self, arg):
        period = _positive_int(arg, "CONF:PAT:TIME")
        try:
            check_plane_time(period)  # the command line's check and message
        except ValueError as exc:
            raise ConsoleError(-222, f"CONF:PAT:TIME {period}: {exc}") from None
        self._settings["pattern_period_ns"] = period

    def _conf_time_q(self, arg):
        return self._settings["pattern_period_ns"]

    def _conf_med(self, arg):
        try:
            median = check_median(arg)  # the command line's check
            self._settings["run"] = self._settings["run"].replace(median=median, median_us=None)
        except ValueError as exc:
            raise ConsoleError(-222, f"CONF:MED {arg}: {exc}") from None

    def _conf_samp(self, arg):
        period = _positive_int(arg, "CONF:SAMP", allow_zero=True)
        self._settings["run"] = self._settings["run"].replace(sample_period_ns=period)

    def _arm(self, arg):
        s = self._settings
        if s["sequence"] is None:
            raise ConsoleError(-221, "no sequence: send CONF:SEQ <preset or path> first")
        self.controller.configure(s["sequence"], self._pattern_set(), s["pattern_period_ns"],
                                  s["run"])
        self.controller.arm()

    def _init(self, arg):
        if self.controller.state is not State.ARMED:
            raise ConsoleError(-221, f"INIT needs state ARMED, not {self.controller.state.value}"
                                     "; send ARM first")
        self._centroids.clear()
        self._produced = 0
        if not self.run_in_thread:
            return self._run()
        self._thread = threading.Thread(target=self._run, name="controller-run", daemon=True)
        self._thread.start()

    def _run(self):
        try:
            self.controller.run(on_block=self._keep)
        except Exception as exc:  # noqa: BLE001 - a run thread has no caller but the queue
            if not self.run_in_thread:
                raise  # handle_line answers it
            self.errors.push(*_refusal(exc))  # SYST:ERR? says it; STAT? says FAULT

    def _keep(self, block):
        rows = np.column_stack([block.centroid, block.valid.astype(np.float64)])
        with self._lock:
            self._centroids.extend(map(tuple, rows))
            self._produced += len(rows)

    def _fetch(self, arg):
        limit = _positive_int(arg or str(ASCII_FETCH_MAX), "FETC:CENT?")
        if self._format == "ASC":
            limit = min(limit, ASCII_FETCH_MAX)  # one reply line stays under MAX_LINE_BYTES
        with self._lock:
            n = min(limit, len(self._centroids))
            rows = np.array([self._centroids.popleft() for _ in range(n)], np.float64)
        rows = rows.reshape(-1, 3)
        if self._format == "REAL":
            return Block(rows.astype("<f8").tobytes())
        values = ",".join(f"{x:.6f},{y:.6f},{int(v)}" for x, y, v in rows)
        return f"{n},{values}" if n else "0"

    def _count(self, arg):
        stats = (self.controller.report.stats if self.controller.report else {}) or {}
        with self._lock:
            queued = len(self._centroids)
        return (f"{self._produced},{queued},{stats.get('resyncs', 0)},"
                f"{stats.get('discarded_triples', 0)}")

    def _form(self, arg):
        if arg.upper() not in ("ASC", "REAL"):
            raise ConsoleError(-108, f"FORM takes ASC or REAL, not {arg!r}")
        self._format = arg.upper()

    def _abort(self, arg):
        self.controller.abort()

    # -- helpers -------------------------------------------------------------------------------

    def join(self, timeout_s: float | None = None) -> bool:
        """Wait for a background run to finish; True when none is left running."""
        if self._thread is not None:
            self._thread.join(timeout_s)
            if self._thread.is_alive():
                return False
            self._thread = None
        return True

    def _pattern_set(self):
        if self._patterns is None:
            from dmdbench.contracts.patterns import moment_patterns

            self._patterns = moment_patterns()
        return self._patterns

    def _loader(self):
        if self._load_sequence is None:
            from dmdbench.sequences.sequence_file import load_sequence

            self._load_sequence = load_sequence
        return self._load_sequence


def _refusal(exc: Exception) -> tuple[int, str]:
    """(SCPI code, message) of an exception a run raised, as the server maps a command's."""
    for types, code in REFUSALS:
        if isinstance(exc, types):
            return code, str(exc) or type(exc).__name__
    return -240, f"{type(exc).__name__}: {exc}"


def _unquoted(arg: str) -> str:
    """A SCPI string parameter without its quotes (a doubled quote inside is one quote)."""
    if len(arg) >= 2 and arg[0] == arg[-1] and arg[0] in "\"'":
        return arg[1:-1].replace(arg[0] * 2, arg[0])
    return arg


def _positive_int(arg: str, command: str, *, allow_zero: bool = False) -> int:
    try:
        value = int(arg)
    except ValueError:
        try:  # SCPI numeric forms: 45e3, 45000.0
            number = float(arg)
            value = int(number) if number.is_integer() else None
        except (ValueError, OverflowError):
            value = None
        if value is None:
            raise ConsoleError(-104, f"{command} takes an integer, got {arg!r}") from None
    if value < 0 or (value == 0 and not allow_zero):
        raise ConsoleError(-222, f"{command} {value}: out of range (must be > 0)")
    return value


def serve(port, console: ControllerConsole, stop: threading.Event | None = None) -> None:
    """Answer every line that arrives on ``port`` (a pyserial object with a read timeout)
    until ``stop`` is set or the port closes."""
    endpoint = ConsoleEndpoint(console)
    while stop is None or not stop.is_set():
        try:
            chunk = port.read(max(1, port.in_waiting))
        except OSError:  # the other end went away
            return
        reply = endpoint.feed(chunk) if chunk else b""
        if reply:
            port.write(reply)
            port.flush()


class ConsoleEndpoint(Server):
    """The console as a link endpoint (``feed`` bytes → replies), the interface of
    ``bench.serve.links``' PtyLink/TcpLink, so the controller can sit on a pty like an
    instrument: the instruments' server (contracts.protocol.server) with the console's
    commands and error queue; an empty line is queued as -102."""

    def __init__(self, console: ControllerConsole):
        self.console = console
        super().__init__(console.handlers, kind="controller", errors=console.errors,
                         refusals=REFUSALS, empty=EMPTY)


def _with_argument(command: Callable) -> Callable:
    """A console command (it takes its arguments as one comma-separated string) as a server
    handler (it takes the parsed Command)."""
    return lambda parsed: command(",".join(parsed.args))
