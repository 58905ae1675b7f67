"""The instrument side of the protocol, shared by the virtual instruments (bench.serve's
Endpoint) and the controller's console (controller.console): bytes in, reply bytes out, no I/O
and no threads.

``Server(handlers)`` assembles program messages from a byte stream (framing.parse_message:
lines of at most MAX_LINE_BYTES, ``;`` compounds, definite-length blocks, garbage skipped with
one error and, for an over-long line or a refused block header, the rest of its line discarded
through its terminator however many reads it spans), dispatches each unit by its canonical
header (spec.canonical: short or long form, any case, a leading colon; a header without one
after ``;`` is first tried in the previous unit's subsystem, as SCPI-99 says) to
``handlers[name](command)``, and answers the message's queries (a str line or a framing.Block
each) joined by ``;`` on one line. Commands are silent; errors go on the error queue and set
the event status register. The IEEE 488.2 common commands (``*CLS *ESE *ESE? *ESR? *OPC
*OPC? *SRE *SRE? *STB? *TST? *WAI``) and ``SYST:ERR[:NEXT]?`` are built in; ``*IDN?`` and
``*RST`` come from the handlers.

A handler refuses with a ProtocolError (its code); other exceptions are mapped by
``refusals`` (exception types → code, first match), anything else to -240, so no exception
leaves ``feed``. Exceptions in ``silent`` (an instrument stalled on purpose) abandon the whole
message: no reply at all.
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable, Mapping

from dmdbench.contracts.protocol.error_queue import ErrorQueue
from dmdbench.contracts.protocol.framing import (
    Block,
    Command,
    Incomplete,
    ProtocolError,
    encode_block,
    parse_message,
)
from dmdbench.contracts.protocol.spec import canonical

Handler = Callable[[Command], "str | Block | None"]

ESR_OPC, ESR_QYE, ESR_DDE, ESR_EXE, ESR_CME, ESR_PON = 1, 4, 8, 16, 32, 128
STB_EAV, STB_MAV, STB_ESB, STB_MSS = 4, 16, 32, 64


def esr_bit(code: int) -> int:
    """The event status register bit an error sets (IEEE 488.2 / SCPI-99 classes)."""
    if -199 <= code <= -100:
        return ESR_CME
    if -299 <= code <= -200:
        return ESR_EXE
    if -399 <= code <= -300 or code > 0:
        return ESR_DDE
    if -499 <= code <= -400:
        return ESR_QYE
    return 0


def register_value(cmd: Command) -> int:
    """The one 0..255 parameter of ``*ESE`` / ``*SRE`` (SCPI numeric forms rounded)."""
    if len(cmd.args) != 1 or cmd.block is not None:
        raise ProtocolError(-109 if not cmd.args else -108, f"{cmd.name} takes one value")
    try:
        value = round(float(cmd.args[0]))
    except (ValueError, OverflowError):
        raise ProtocolError(-104, f"{cmd.name} needs a number, got {cmd.args[0][:24]!r}") \
            from None
    if not 0 <= value <= 255:
        raise ProtocolError(-222, f"{cmd.name} takes 0..255, got {value}")
    return value


class Server:
    """One side of a link (the ``feed``/``pending``/``discard_partial``/``reset_stream``
    interface of bench.serve.links). ``kind`` names it in errors; ``lock`` (optional) is held
    while a message runs; ``empty``: the (code, message) an empty line is refused with (None:
    an empty line is no message)."""

    def __init__(self, handlers: Mapping[str, Handler], *, kind: str,
                 errors: ErrorQueue | None = None,
                 refusals: tuple[tuple[type[BaseException] | tuple, int], ...] = (),
                 silent: tuple[type[BaseException], ...] = (), lock=None,
                 empty: tuple[int, str] | None = None):
        self.kind = kind
        self.errors = errors if errors is not None else ErrorQueue()
        self.refusals, self.silent, self.empty = refusals, silent, empty
        self.lock = lock
        self.esr, self.ese, self.sre = ESR_PON, 0, 0
        common = {"*CLS": self._cls, "*ESE": self._set_ese, "*ESE?": lambda c: str(self.ese),
                  "*ESR?": self._read_esr, "*OPC": self._opc, "*OPC?": lambda c: "1",
                  "*SRE": self._set_sre, "*SRE?": lambda c: str(self.sre),
                  "*STB?": lambda c: str(self.status_byte()), "*TST?": lambda c: "0",
                  "*WAI": lambda c: None, "SYST:ERR?": lambda c: self.errors.pop()}
        self.handlers = {canonical(name): h for name, h in {**common, **handlers}.items()}
        self._buf = bytearray()
        self._discarding = False

    def feed(self, data: bytes) -> bytes:
        """Take bytes from the host; return the replies to every message completed."""
        self._buf += data
        out = []
        while self._buf:
            if self._discarding:
                nl = self._buf.find(b"\n")
                del self._buf[: len(self._buf) if nl < 0 else nl + 1]
                self._discarding = nl < 0
                continue
            try:
                commands, used = parse_message(self._buf)
            except ProtocolError as exc:
                del self._buf[: max(1, exc.consumed)]
                self._discarding = exc.discard
                self.error(exc.code, exc.message)
                continue
            if isinstance(commands, Incomplete):
                break
            del self._buf[:used]
            reply = self.run(commands)
            if reply:
                out.append(reply)
        return b"".join(out)

    def run(self, commands: tuple[Command, ...]) -> bytes:
        """Execute one program message; its reply line (b"" when it has no query)."""
        if not commands:
            if self.empty is not None:
                self.error(*self.empty)
            return b""
        replies, path = [], ""
        try:
            with self.lock if self.lock is not None else contextlib.nullcontext():
                for command in commands:
                    name, path = self._resolve(command, path)
                    result = self._unit(command, name)
                    if command.query and result is not None:
                        replies.append(result)
        except self.silent:
            return b""
        if not replies:
            return b""
        return b";".join(encode_block(r.payload) if isinstance(r, Block)
                         else str(r).encode("ascii", "replace") for r in replies) + b"\n"

    def _resolve(self, command: Command, path: str) -> tuple[str, str]:
        """(canonical name, the subsystem path for the next unit)."""
        name = canonical(command.name)
        if command.header.startswith("*"):
            return name, path
        if path and not command.absolute:
            relative = canonical(f"{path}:{command.name}")
            if relative in self.handlers:
                name = relative
        return name, name.rstrip("?").rpartition(":")[0]

    def _unit(self, command: Command, name: str):
        handler = self.handlers.get(name)
        if handler is None:
            self.error(-113, f"{command.name} is not a {self.kind} command")
            return None
        try:
            return handler(command)
        except self.silent:
            raise
        except ProtocolError as exc:
            self.error(exc.code, exc.message)
        except Exception as exc:  # the server must go on, whatever the handler did
            self.error(*self._refusal(exc))
        return None

    def error(self, code: int, message: str) -> None:
        """Queue an error and set its event status bit."""
        self.errors.push(code, message)
        self.esr |= esr_bit(code)

    def status_byte(self) -> int:
        """``*STB?``: error queue not empty (bit 2), ESB (bit 5), MSS (bit 6)."""
        stb = (STB_EAV if len(self.errors) else 0) | (STB_ESB if self.esr & self.ese else 0)
        return stb | (STB_MSS if stb & self.sre & ~STB_MSS else 0)

    def clear_status(self) -> None:
        """``*CLS``: empty the error queue and the event status register."""
        self.errors.clear()
        self.esr = 0

    def _cls(self, cmd):
        self._no_params(cmd)
        self.clear_status()

    def _set_ese(self, cmd):
        self.ese = register_value(cmd)

    def _set_sre(self, cmd):
        self.sre = register_value(cmd) & ~STB_MSS

    def _read_esr(self, cmd):
        self._no_params(cmd)
        value, self.esr = self.esr, 0
        return str(value)

    def _opc(self, cmd):
        self._no_params(cmd)
        self.esr |= ESR_OPC  # every command completes before the next is read

    @staticmethod
    def _no_params(cmd):
        if cmd.args or cmd.block is not None:
            raise ProtocolError(-108, f"{cmd.name} takes no parameters")

    def pending(self) -> bool:
        """True while a partial message waits for more bytes."""
        return bool(self._buf) or self._discarding

    def discard_partial(self) -> None:
        """Drop a partial message the host never finished (the link calls this after a
        silence); the error goes on the queue only, since no command is waiting for it. The
        rest of its line, should it arrive, is discarded through its terminator, as is that
        of a line already refused (over-long, or its block header), however long the
        silence: a line is one unit, and its tail is never run as a command. (A host that
        takes over a link sends a ``\\n`` first, as ProtocolClient.synchronise does.)"""
        if self._buf:
            self.error(-160, f"incomplete message of {len(self._buf)} bytes discarded")
            self._buf.clear()
            self._discarding = True

    def reset_stream(self) -> None:
        """A new host connected: forget any partial message of the previous one."""
        self._buf.clear()
        self._discarding = False

    def _refusal(self, exc: Exception) -> tuple[int, str]:
        for types, code in self.refusals:
            if isinstance(exc, types):
                return code, str(exc)
        return -240, f"{type(exc).__name__}: {exc}"
