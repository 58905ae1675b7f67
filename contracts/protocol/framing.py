"""Bytes ↔ messages of the dmdbench line protocol: pure functions, no I/O, no state.

A message is an ASCII line ending ``\\n``. Binary data travels as one IEEE 488.2 definite-length
block, the last argument of a command or a whole reply, followed by its CRC-32:

    #<n><len><payload><crc>        n: one digit 1..9, the number of digits of len;
                                   len: payload bytes (decimal, n digits);
                                   crc: zlib.crc32(payload) as 8 hex digits (upper case sent,
                                   either case accepted)

then the line's ``\\n``. The parsers take a buffer that may hold a partial message and answer
``(message, consumed)``, ``(Incomplete(need), 0)``, or raise ``ProtocolError`` (with the bytes
to skip in ``consumed``, so a stream always makes progress). They never raise anything else
on any input, and they look at each byte a bounded number of times.

An unparsable line is skipped through its ``\\n``; until that ``\\n`` has arrived (within
MAX_LINE_BYTES) the parsers answer Incomplete, so a bad line gets one error however the link
splits it into reads (docs/protocol.md: "each unparsable line or block once"). Only a block
longer than MAX_BLOCK_BYTES (before its payload arrives) and a line that reaches
MAX_LINE_BYTES without its end are refused at once.
"""

from __future__ import annotations

import re
import zlib
from dataclasses import dataclass

from contracts.protocol.spec import MAX_BLOCK_BYTES, MAX_LINE_BYTES, error_text

CRC_DIGITS = 8
_MAX_ERROR_TEXT = 400
_HEADER = re.compile(rb"\*?[A-Za-z][A-Za-z0-9]*(?::[A-Za-z][A-Za-z0-9]*)*\??\Z")
_PRINTABLE = re.compile(rb"[\t\x20-\x7e]*\Z")
_HEX = re.compile(rb"[0-9A-Fa-f]{8}\Z")
_ERR = re.compile(r"ERR (-?\d{1,6}),\"([^\"]*)\"\Z")


class ProtocolError(ValueError):
    """Bytes that are not a valid message: SCPI ``code``, ``message``, and ``consumed`` (how
    many bytes of the buffer to drop before parsing again)."""

    def __init__(self, code: int, message: str, consumed: int = 0):
        self.code, self.message, self.consumed = code, message, consumed
        super().__init__(f'{code},"{error_text(code)}; {message}"')


class CrcError(ProtocolError):
    """A complete block whose CRC-32 does not match its payload."""


@dataclass(frozen=True)
class Incomplete:
    """The buffer holds the start of a message: at least ``need`` more bytes are needed."""

    need: int


@dataclass(frozen=True)
class Command:
    """A host → instrument message. ``header`` upper case without ``?``; ``args`` stripped
    strings; ``block`` the payload of a trailing definite-length block (CRC checked)."""

    header: str
    query: bool
    args: tuple[str, ...] = ()
    block: bytes | None = None

    @property
    def name(self) -> str:
        """The command as the spec names it, e.g. ``CONF:TIM?``."""
        return self.header + ("?" if self.query else "")

    def label(self) -> str:
        """Short text for error messages: name and arguments, a block as ``#<len bytes>``."""
        parts = list(self.args) + ([f"#<{len(self.block)} bytes>"] if self.block is not None
                                   else [])
        return f"{self.name} {','.join(parts)}".strip()[:80]


@dataclass(frozen=True)
class Line:
    """A one-line reply (``OK`` or a value)."""

    text: str


@dataclass(frozen=True)
class Block:
    """A reply that is one binary block (CRC checked)."""

    payload: bytes


@dataclass(frozen=True)
class ErrorReply:
    """``ERR <code>,"<message>"``: the instrument refused the command."""

    code: int
    message: str


def crc32_hex(data) -> bytes:
    """CRC-32 (zlib) of ``data`` as 8 upper-case hex digits."""
    return b"%08X" % zlib.crc32(data)


def encode_block(payload: bytes) -> bytes:
    """``#<n><len><payload><crc>`` (no terminator)."""
    size = str(len(payload)).encode()
    if len(payload) > MAX_BLOCK_BYTES:
        raise ValueError(f"block of {len(payload)} bytes exceeds {MAX_BLOCK_BYTES}")
    return b"#%d%s%s%s" % (len(size), size, payload, crc32_hex(payload))


def encode_command(name: str, args=(), block: bytes | None = None) -> bytes:
    """One command line: ``NAME a,b,c`` or ``NAME a,b,#<block>``, terminated by ``\\n``."""
    text = ",".join(str(a) for a in args)
    line = f"{name} {text}".rstrip().encode("ascii")
    if block is None:
        return line + b"\n"
    sep = b"," if text else b" "
    return line + sep + encode_block(block) + b"\n"


def encode_line(text: str) -> bytes:
    """A reply line (no ``#`` first: that would read as a block)."""
    return text.encode("ascii", "replace") + b"\n"


def error_detail(code: int, message: str) -> str:
    """The quoted part of an error: standard text, then ``; message`` (no double quotes)."""
    detail = message.replace('"', "'").replace("\n", " ")
    return (error_text(code) + (f"; {detail}" if detail else ""))[:_MAX_ERROR_TEXT]


def encode_error(code: int, message: str) -> bytes:
    """``ERR <code>,"<standard text>; <message>"``."""
    return encode_line(f'ERR {code},"{error_detail(code, message)}"')


def _skip_line(buf, start: int) -> int:
    """Bytes to drop: through the next ``\\n`` at or after ``start``, else all of ``buf``."""
    nl = buf.find(b"\n", start)
    return len(buf) if nl < 0 else nl + 1


def _bad(buf, start: int, code: int, message: str, line_start: int, error=ProtocolError):
    """Raise ``error`` skipping through the bad line's ``\\n`` (the next one at or after
    ``start``), or return Incomplete while it has not arrived and the line is shorter than
    MAX_LINE_BYTES (beyond that, skip all of ``buf``, as an overrun would)."""
    nl = buf.find(b"\n", start)
    if nl < 0 and len(buf) - line_start < MAX_LINE_BYTES:
        return Incomplete(1)
    raise error(code, message, len(buf) if nl < 0 else nl + 1)


def parse_block(buf, pos: int = 0):
    """The block starting at ``buf[pos] == '#'``: ``(payload, end)`` with ``end`` the index after
    the CRC, or ``Incomplete``. Raises ProtocolError (consumed counted from 0)."""
    have = len(buf) - pos
    if have < 2:
        return Incomplete(2 - have)
    n = buf[pos + 1] - 48
    if not 1 <= n <= 9:
        return _bad(buf, pos + 1, -161, "block header must be #<1-9><length>", pos)
    if have < 2 + n:
        return Incomplete(2 + n - have)
    digits = bytes(buf[pos + 2 : pos + 2 + n])
    if not digits.isdigit():
        return _bad(buf, pos + 2, -161, "block length must be decimal digits", pos)
    size = int(digits)
    if size > MAX_BLOCK_BYTES:
        raise ProtocolError(-223, f"block of {size} bytes exceeds {MAX_BLOCK_BYTES}",
                            _skip_line(buf, pos + 2 + n))
    start = pos + 2 + n
    end = start + size + CRC_DIGITS
    if len(buf) < end:
        return Incomplete(end - len(buf))
    payload = bytes(buf[start : start + size])
    crc = bytes(buf[start + size : end])
    if not _HEX.match(crc):
        return _bad(buf, start + size, -161, "block must be followed by its CRC-32 as 8 hex "
                    "digits", start + size)
    if int(crc, 16) != zlib.crc32(payload):
        return _bad(buf, end, -161, f"CRC mismatch on a {size}-byte block", end, CrcError)
    return payload, end


def _terminated(buf, end: int):
    """Index after the ``\\n`` that must follow a block ending at ``end``, or Incomplete."""
    if len(buf) <= end:
        return Incomplete(1)
    if buf[end] != 10:
        return _bad(buf, end, -102, "a block must end its message", end)
    return end + 1


def parse_command(buf):
    """Parse the first command in ``buf`` (bytes-like).

    Returns ``(Command, consumed)``, ``(None, consumed)`` for an empty line, or
    ``(Incomplete(need), 0)``. Raises ProtocolError with ``consumed`` > 0 on garbage.
    """
    nl = buf.find(b"\n", 0, MAX_LINE_BYTES)
    mark = buf.find(b"#", 0, nl if nl >= 0 else MAX_LINE_BYTES)
    if mark < 0:
        if nl < 0:
            if len(buf) >= MAX_LINE_BYTES:
                raise ProtocolError(-363, f"no line end within {MAX_LINE_BYTES} bytes",
                                    _skip_line(buf, MAX_LINE_BYTES))
            return Incomplete(1), 0
        return _command_text(buf[:nl], None, nl + 1), nl + 1
    block = _terminated_block(buf, mark)
    if isinstance(block, Incomplete):
        return block, 0
    payload, done = block
    prefix = bytes(buf[:mark]).rstrip()
    if prefix.endswith(b","):
        prefix = prefix[:-1]
    return _command_text(prefix, payload, done), done


def _terminated_block(buf, start: int):
    """The block at ``buf[start]`` and its line end: ``(payload, consumed)`` or Incomplete."""
    block = parse_block(buf, start)
    if isinstance(block, Incomplete):
        return block
    payload, end = block
    done = _terminated(buf, end)
    return done if isinstance(done, Incomplete) else (payload, done)


def _command_text(raw, block: bytes | None, consumed: int) -> Command | None:
    """Header and comma-separated arguments of one command line (without its ``\\n``)."""
    raw = bytes(raw).strip()
    if not raw and block is None:
        return None
    if not _PRINTABLE.match(raw):
        raise ProtocolError(-102, "commands are printable ASCII", consumed)
    header, _, rest = raw.partition(b" ")
    if not _HEADER.match(header):
        raise ProtocolError(-102, f"bad header {header[:24].decode()!r}", consumed)
    args = tuple(a.strip().decode() for a in rest.split(b",")) if rest.strip() else ()
    if any(not a for a in args):
        raise ProtocolError(-109, "empty parameter", consumed)
    text = header.decode().upper()
    return Command(text.rstrip("?"), text.endswith("?"), args, block)


def parse_reply(buf):
    """Parse the first reply in ``buf``: ``(Line | Block | ErrorReply, consumed)`` or
    ``(Incomplete(need), 0)``. Raises ProtocolError (CrcError for a corrupted block)."""
    if not buf:
        return Incomplete(1), 0
    if buf[0] == 35:  # '#'
        block = _terminated_block(buf, 0)
        if isinstance(block, Incomplete):
            return block, 0
        payload, done = block
        return Block(payload), done
    nl = buf.find(b"\n", 0, MAX_LINE_BYTES)
    if nl < 0:
        if len(buf) >= MAX_LINE_BYTES:
            raise ProtocolError(-363, f"no line end within {MAX_LINE_BYTES} bytes", len(buf))
        return Incomplete(1), 0
    raw = bytes(buf[:nl]).rstrip(b"\r")
    if not _PRINTABLE.match(raw):
        raise ProtocolError(-102, "reply is not printable ASCII", nl + 1)
    text = raw.decode()
    if text.startswith("ERR"):
        m = _ERR.match(text)
        if not m:
            raise ProtocolError(-102, f"malformed error reply {text[:40]!r}", nl + 1)
        return ErrorReply(int(m.group(1)), m.group(2)), nl + 1
    return Line(text), nl + 1
