"""The protocol server of one instrument: bytes in, reply bytes out (no I/O, no threads).

``Endpoint(device)`` wraps an emulated device (controller/drivers/emulated.py) and is the
reference implementation of docs/protocol.md: it buffers a byte stream, parses each command
(contracts.protocol.framing), runs it on the device under the bench's lock and answers exactly
one reply per command — ``OK``, a value line, a block, or ``ERR <code>,"<message>"`` (also put
on the SCPI error queue). Garbage gets protocol errors, never an exception out of ``feed``.
A device that raises DeviceTimeout (an injected stall) gets no reply at all.
"""

from __future__ import annotations

import threading

from bench.serve.handlers import COMMON, HANDLERS, CommandError
from contracts.ports import HardwareError
from contracts.protocol.client import DeviceTimeout
from contracts.protocol.error_queue import ErrorQueue
from contracts.protocol.framing import (
    Block,
    Incomplete,
    ProtocolError,
    encode_block,
    encode_error,
    encode_line,
    parse_command,
)


class Endpoint:
    """One instrument's side of a link. ``lock`` is shared by the instruments of one world."""

    def __init__(self, device, lock=None):
        self.device, self.kind = device, device.kind
        self.lock = lock if lock is not None else threading.RLock()
        self.errors = ErrorQueue()
        self.handlers = {**COMMON, **HANDLERS[self.kind]}
        self._buf = bytearray()

    def feed(self, data: bytes) -> bytes:
        """Take bytes from the host; return the replies to every command completed."""
        self._buf += data
        out = []
        while self._buf:
            try:
                command, used = parse_command(self._buf)
            except ProtocolError as exc:
                del self._buf[: max(1, exc.consumed)]
                out.append(self._error(exc.code, exc.message))
                continue
            if isinstance(command, Incomplete):
                break
            del self._buf[:used]
            if command is not None:
                reply = self.handle(command)
                if reply is not None:
                    out.append(reply)
        return b"".join(out)

    def pending(self) -> bool:
        """True while a partial command waits for more bytes."""
        return bool(self._buf)

    def discard_partial(self) -> None:
        """Drop a partial command the host never finished (the link calls this after a
        silence); the error goes on the queue only, since no command is waiting for it."""
        if self._buf:
            self.errors.push(-160, f"incomplete message of {len(self._buf)} bytes discarded")
            self._buf.clear()

    def reset_stream(self) -> None:
        """A new host connected: forget any partial command of the previous one."""
        self._buf.clear()

    def handle(self, command) -> bytes | None:
        """The reply to one parsed command (None: the device stalled, no reply)."""
        handler = self.handlers.get(command.name)
        if handler is None:
            return self._error(-113, f"{command.name} is not a {self.kind} command")
        try:
            with self.lock:
                result = handler(self, command)
        except DeviceTimeout:
            return None
        except (CommandError, ProtocolError) as exc:
            return self._error(exc.code, exc.message)
        except HardwareError as exc:
            return self._error(-221, str(exc))
        except (ValueError, TypeError) as exc:
            return self._error(-222, str(exc))
        except Exception as exc:  # the server must answer, whatever the device did
            return self._error(-240, f"{type(exc).__name__}: {exc}")
        if result is None:
            return encode_line("OK")
        if isinstance(result, Block):
            return encode_block(result.payload) + b"\n"
        return encode_line(result)

    def _error(self, code: int, message: str) -> bytes:
        self.errors.push(code, message)
        return encode_error(code, message)
