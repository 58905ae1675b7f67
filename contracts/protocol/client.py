"""The host side of the protocol over a pyserial-like port: commands synchronised with
``*OPC?`` and checked with ``SYST:ERR?`` in the same message, queries answered with the error
queue's head (docs/protocol.md, "Host behaviour").

The port (``serial.serial_for_url(...)``, a pty, a socket, or a test fake) needs ``write``,
``read(n)`` (returns what arrived within ``port.timeout`` seconds of silence, maybe less than n),
``reset_input_buffer``, ``timeout`` and ``write_timeout``; ``in_waiting`` and ``baudrate`` are
used when present. pyserial's numeric timeout never raises: a short read is a timeout, and
``DeviceTimeout`` (a HardwareError and a TimeoutError) names the device and the command.

Every command goes out as ``<command>;*OPC?;:SYST:ERR?`` (reply ``1;0,"No error"``) and every
query as ``<query>;:SYST:ERR?`` (reply ``<value>;0,"No error"``, or only the error when the
query failed), so one round trip both synchronises and checks. A non-zero error raises
HardwareError with the instrument's ``<code>,"<message>"`` (the queue is then cleared with
``*CLS``). Idempotent queries (spec.COMMANDS) are repeated up to ``retries`` times after a
timeout, a CRC mismatch or a garbled reply; commands are sent once; an error is never retried.
"""

from __future__ import annotations

import time
import zlib

import serial as pyserial
from dmdbench.contracts.ports import HardwareError, Identity
from dmdbench.contracts.protocol.framing import (
    Block,
    CrcError,
    ErrorReply,
    Incomplete,
    Line,
    ProtocolError,
    Reply,
    encode_command,
    parse_error,
    parse_reply,
)
from dmdbench.contracts.protocol.spec import PROTOCOL_VERSION, command_spec

try:  # pyserial's POSIX ports let termios.error (not an OSError) out of reset_input_buffer
    from termios import error as _TermiosError
except ImportError:  # Windows
    _TermiosError = OSError

PORT_ERRORS = (OSError, pyserial.SerialException, _TermiosError)
"""What a port raises when its device went away (a closed pty, a dropped socket)."""

_BIG_WRITE_BYTES = 4096
_BITS_PER_BYTE_MARGIN = 20  # 10 bits per byte on a UART, twice over


class DeviceTimeout(HardwareError, TimeoutError):
    """The device did not answer, or did not take the bytes, in time."""

    def __init__(self, device: str, command: str, message: str):
        super().__init__(device, command, message)
        self.detail = message


class ProtocolClient:
    """Speaks the protocol to one instrument of kind ``device`` on ``port``."""

    def __init__(self, port, device: str, *, url: str = "", retries: int = 2):
        self.port, self.device, self.url, self.retries = port, device, url, retries
        self.retried = 0  # queries repeated so far (for tests and diagnostics)

    def command(self, name: str, *args, block: bytes | None = None,
                timeout_s: float | None = None) -> None:
        """Send a command, wait for it (``*OPC?``) and check the error queue."""
        self.call(name, *args, block=block, timeout_s=timeout_s)

    def query(self, name: str, *args, timeout_s: float | None = None) -> str:
        """A query answered by one line."""
        reply = self.call(name, *args, timeout_s=timeout_s)
        if not isinstance(reply, Line):
            raise self._unexpected(name, args, reply, "a line")
        return reply.text

    def query_block(self, name: str, *args, timeout_s: float | None = None,
                    crc: bool = False) -> bytes:
        """A query answered by one block; with ``crc``, checked against ``<name>:CRC?``
        asked in the same message (a mismatch is retried like a timeout)."""
        reply = self.call(name, *args, timeout_s=timeout_s, crc=crc)
        if not isinstance(reply, Block):
            raise self._unexpected(name, args, reply, "a block")
        return reply.payload

    def error_queue(self) -> ErrorReply:
        """The oldest entry of the instrument's error queue (``SYST:ERR?``)."""
        reply = self._once("SYST:ERR?", (), None, None, check=False)
        return parse_error(reply.text)

    def call(self, name: str, *args, block: bytes | None = None,
             timeout_s: float | None = None, crc: bool = False) -> Line | Block | None:
        """Send one message and return its value (None for a command); retries idempotent
        queries."""
        spec = command_spec(self.device, name)
        attempts = 1 + self.retries if spec is not None and spec.idempotent else 1
        label = _label(name, args, block)
        for attempt in range(1, attempts + 1):
            try:
                return self._once(name, args, block, timeout_s, crc=crc)
            except (DeviceTimeout, ProtocolError) as exc:
                if attempt < attempts:
                    self.retried += 1
                    continue
                raise self._failure(exc, label, attempt) from exc
        raise AssertionError("unreachable")

    def _once(self, name: str, args, block, timeout_s, *, check: bool = True,
              crc: bool = False):
        query = name.endswith("?")
        then = ([] if query else ["*OPC?"]) + ([f":{name[:-1]}:CRC? {','.join(map(str, args))}"]
                                              if crc else []) + ([":SYST:ERR?"] if check else [])
        label = _label(name, args, block)
        reply = self._exchange(encode_command(name, args, block, then=then), label, timeout_s)
        units = list(reply.units)
        if not check:
            if len(units) != 1 or not isinstance(units[0], Line):
                raise ProtocolError(-102, f"expected one line, got {reply.text[:60]!r}")
            return units[0]
        error = parse_error(_line(units.pop(), reply))
        if error.code != 0:
            self._clear_after_error(label)
            raise HardwareError(self.device, label, f'{error.code},"{error.message}"'
                                                    f"{self._where()}")
        if not query:
            if len(units) != 1 or _line(units[0], reply) != "1":
                raise ProtocolError(-102, f"*OPC? answered {reply.text[:60]!r}")
            return None
        if crc:
            expected = _line(units.pop(), reply) if len(units) == 2 else ""
            if len(units) == 1 and isinstance(units[0], Block):
                if expected.upper() != f"{zlib.crc32(units[0].payload):08X}":
                    raise CrcError(-161, f"CRC mismatch on a {len(units[0].payload)}-byte "
                                         "block")
        if len(units) != 1:
            raise ProtocolError(-102, f"expected one value, got {reply.text[:60]!r}")
        return units[0]

    def _clear_after_error(self, label: str) -> None:
        """Empty the queue (``*CLS``) so the next step's check sees only its own errors."""
        try:
            self._write(b"*CLS\n", label)
        except HardwareError:
            pass

    def synchronise(self, attempts: int | None = None, settle_s: float = 2.5) -> None:
        """Bring the link to a known point whatever the last host left: end any partial line
        (``\\n``), drop stale input, and ask ``*CLS;*OPC?`` until it answers ``1``. An
        instrument still waiting for a dead host's block discards it after its silence limit,
        so a failed try waits ``settle_s`` before the next."""
        last: Exception | None = None
        attempts = 1 + self.retries if attempts is None else attempts
        for attempt in range(attempts):
            try:
                self._write(b"\n", "*CLS;*OPC?")
                reply = self._exchange(b"*CLS;*OPC?\n", "*CLS;*OPC?", None)
                if [u.text if isinstance(u, Line) else None for u in reply.units] == ["1"]:
                    return
                last = ProtocolError(-102, f"*OPC? answered {reply.text[:60]!r}")
            except (DeviceTimeout, ProtocolError) as exc:
                last = exc
            if attempt + 1 < attempts:
                time.sleep(settle_s)
        raise self._failure(last, "*CLS;*OPC?", attempts)

    def _exchange(self, data: bytes, label: str, timeout_s: float | None):
        saved = self.port.timeout
        try:
            if timeout_s is not None and timeout_s != saved:
                self.port.timeout = timeout_s
            self._discard_stale(label)
            self._write(data, label)
            return self._read_reply(label)
        finally:
            if self.port.timeout != saved:
                self.port.timeout = saved

    def _discard_stale(self, label: str) -> None:
        """Drop bytes left by an earlier reply that came too late, so they cannot answer us."""
        try:
            self.port.reset_input_buffer()
        except PORT_ERRORS as exc:
            raise HardwareError(self.device, label, f"port failed: {exc}{self._where()}") from exc

    def _write(self, data: bytes, label: str) -> None:
        saved = self.port.write_timeout
        try:
            if saved is not None and len(data) > _BIG_WRITE_BYTES:
                baud = getattr(self.port, "baudrate", 0) or 9600
                self.port.write_timeout = saved + _BITS_PER_BYTE_MARGIN * len(data) / baud
            self.port.write(data)
        except pyserial.SerialTimeoutException as exc:
            raise DeviceTimeout(self.device, label, f"device did not take {len(data)} bytes in "
                                f"time{self._where()}") from exc
        except PORT_ERRORS as exc:
            raise HardwareError(self.device, label, f"write failed: {exc}{self._where()}") from exc
        finally:
            if self.port.write_timeout != saved:
                self.port.write_timeout = saved

    def _read_reply(self, label: str):
        buf = bytearray()
        while True:
            while buf[:1] in (b"\n", b"\r"):  # an empty line is never a reply
                del buf[:1]
            reply, used = parse_reply(buf)
            if not isinstance(reply, Incomplete):
                return reply
            want = max(reply.need, getattr(self.port, "in_waiting", 0) or 0)
            try:
                chunk = self.port.read(want)
            except PORT_ERRORS as exc:
                raise HardwareError(self.device, label, f"read failed: {exc}"
                                                        f"{self._where()}") from exc
            if not chunk:
                got = f"reply stopped after {len(buf)} bytes" if buf else "no answer"
                raise DeviceTimeout(self.device, label, f"{got} within {self.port.timeout} s"
                                                        f"{self._where()}")
            buf += chunk

    def _failure(self, exc: Exception, label: str, attempts: int) -> HardwareError:
        tries = f" (after {attempts} tries)" if attempts > 1 else ""
        if isinstance(exc, DeviceTimeout):
            return DeviceTimeout(self.device, label, f"{exc.detail}{tries}")
        return HardwareError(self.device, label, f"garbled reply: {exc}{tries}{self._where()}")

    def _unexpected(self, name, args, reply, wanted: str) -> HardwareError:
        return HardwareError(self.device, _label(name, args, None),
                             f"expected {wanted}, got {reply!r:.80}{self._where()}")

    def _where(self) -> str:
        return f" [{self.url}]" if self.url else ""


def _line(unit, reply: Reply) -> str:
    if not isinstance(unit, Line):
        raise ProtocolError(-102, f"expected a line, got {reply.text[:60]!r}")
    return unit.text


def _label(name: str, args, block) -> str:
    parts = [str(a) for a in args] + ([f"#<{len(block)} bytes>"] if block is not None else [])
    return f"{name} {','.join(parts)}".strip()[:80]


def identity_line(kind: str, serial: str, firmware: str) -> str:
    """The ``*IDN?`` answer of an emulated instrument of ``kind``."""
    return f"dmdbench,{kind}-emulator,{serial},{firmware} protocol={PROTOCOL_VERSION}"


def parse_identity(text: str) -> Identity:
    """Identity from an ``*IDN?`` line (four comma-separated fields); ProtocolError if not."""
    fields = text.split(",")
    if len(fields) != 4 or not all(f.strip() for f in fields):
        raise ProtocolError(-102, f"*IDN? answer must have 4 fields, got {text[:60]!r}")
    return Identity(*(f.strip() for f in fields))


def identity_kind(identity: Identity) -> str:
    """The instrument kind an identity claims: its model up to the first '-'."""
    return identity.model.split("-", 1)[0]


def protocol_version(identity: Identity) -> int | None:
    """The ``protocol=N`` of an identity's firmware field, or None when absent."""
    for part in identity.firmware.replace(";", " ").split():  # v1 wrote "1.0;protocol=1"
        key, _, value = part.partition("=")
        if key.strip() == "protocol" and value.strip().isdigit():
            return int(value)
    return None
