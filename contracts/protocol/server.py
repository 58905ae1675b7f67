"""The instrument side of the line protocol, shared by the virtual instruments (bench.serve's
Endpoint) and the controller's console (controller.console): bytes in, reply bytes out, no I/O
and no threads.

``Server(handlers)`` assembles messages from a byte stream (framing.parse_command: lines of at
most MAX_LINE_BYTES, CRC-checked blocks, garbage skipped with one error), dispatches each
command by name to ``handlers[name](command)`` and answers it with exactly one reply: ``OK``
for None, a value line for a str, a block for a framing.Block, or ``ERR <code>,"<message>"``,
which also goes on the SCPI error queue. A handler refuses with a ProtocolError (its code);
other exceptions are answered by ``refusals`` (exception types → code, first match), and
anything else with -240, so no exception leaves ``feed``. Exceptions in ``silent`` (an
instrument stalled on purpose) get no reply at all.
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable, Mapping

from contracts.protocol.error_queue import ErrorQueue
from contracts.protocol.framing import (
    Block,
    Command,
    Incomplete,
    ProtocolError,
    encode_block,
    encode_error,
    encode_line,
    parse_command,
)

Handler = Callable[[Command], "str | Block | None"]


class Server:
    """One side of a link (the ``feed``/``pending``/``discard_partial``/``reset_stream``
    interface of bench.serve.links). ``kind`` names it in errors; ``lock`` (optional) is held
    while a handler runs; ``empty``: the (code, message) an empty line is answered with (None:
    an empty line is no message and gets no reply)."""

    def __init__(self, handlers: Mapping[str, Handler], *, kind: str,
                 errors: ErrorQueue | None = None,
                 refusals: tuple[tuple[type[BaseException] | tuple, int], ...] = (),
                 silent: tuple[type[BaseException], ...] = (), lock=None,
                 empty: tuple[int, str] | None = None):
        self.handlers, self.kind = handlers, kind
        self.errors = errors if errors is not None else ErrorQueue()
        self.refusals, self.silent, self.empty = refusals, silent, empty
        self.lock = lock
        self._buf = bytearray()

    def feed(self, data: bytes) -> bytes:
        """Take bytes from the host; return the replies to every message completed."""
        self._buf += data
        out = []
        while self._buf:
            try:
                command, used = parse_command(self._buf)
            except ProtocolError as exc:
                del self._buf[: max(1, exc.consumed)]
                out.append(self.error(exc.code, exc.message))
                continue
            if isinstance(command, Incomplete):
                break
            del self._buf[:used]
            reply = self.handle(command) if command is not None else self._empty_reply()
            if reply is not None:
                out.append(reply)
        return b"".join(out)

    def handle(self, command: Command | None) -> bytes | None:
        """The reply to one parsed command (None: a silent exception, no reply)."""
        if command is None:
            return self._empty_reply()
        handler = self.handlers.get(command.name)
        if handler is None:
            return self.error(-113, f"{command.name} is not a {self.kind} command")
        try:
            with self.lock if self.lock is not None else contextlib.nullcontext():
                result = handler(command)
        except self.silent:
            return None
        except ProtocolError as exc:
            return self.error(exc.code, exc.message)
        except Exception as exc:  # the server must answer, whatever the handler did
            return self.error(*self._refusal(exc))
        if result is None:
            return encode_line("OK")
        if isinstance(result, Block):
            return encode_block(result.payload) + b"\n"
        return encode_line(str(result))

    def error(self, code: int, message: str) -> bytes:
        """An ``ERR`` reply, also put on the error queue."""
        self.errors.push(code, message)
        return encode_error(code, message)

    def pending(self) -> bool:
        """True while a partial message waits for more bytes."""
        return bool(self._buf)

    def discard_partial(self) -> None:
        """Drop a partial message the host never finished (the link calls this after a
        silence); the error goes on the queue only, since no command is waiting for it."""
        if self._buf:
            self.errors.push(-160, f"incomplete message of {len(self._buf)} bytes discarded")
            self._buf.clear()

    def reset_stream(self) -> None:
        """A new host connected: forget any partial message of the previous one."""
        self._buf.clear()

    def _empty_reply(self) -> bytes | None:
        return None if self.empty is None else self.error(*self.empty)

    def _refusal(self, exc: Exception) -> tuple[int, str]:
        for types, code in self.refusals:
            if isinstance(exc, types):
                return code, str(exc)
        return -240, f"{type(exc).__name__}: {exc}"
