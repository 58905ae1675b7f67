"""Bytes ↔ messages of the dmdbench SCPI protocol: pure functions, no I/O, no state.

A program message is an ASCII line ending ``\\n``: one or more message units separated by
``;`` (``*CLS;*OPC?``). A unit is ``[:]HEADER[?][ arg[,arg...]]``; a quoted string (``"..."``
or ``'...'``) may hold ``,`` ``;`` and ``#``. Binary data travels as IEEE 488.2 definite-length
blocks with nothing after them but the next ``;`` or the line's ``\\n``::

    #<n><len><payload>             n: one digit 1..9, the number of digits of len;
                                   len: payload bytes (decimal, n digits)

A response message is the same: the replies of the message's queries joined by ``;``, then
``\\n``. Integrity is asked for by queries (``PAT:CRC?``, ``SEQ:CRC?``, ``FETC:CRC?``), never
carried after a block.

The parsers take a buffer that may hold a partial message and answer ``(message, consumed)``,
``(Incomplete(need), 0)``, or raise ``ProtocolError`` (with the bytes to skip in ``consumed``,
and ``discard`` True when the rest of the line, up to its ``\\n``, must be dropped as well,
however many reads it spans: Server does that, with no further error). They never raise
anything else on any input.

An unparsable line is skipped through its ``\\n``; until that ``\\n`` has arrived (within
MAX_LINE_BYTES) the parsers answer Incomplete, so a bad line gets one error however the link
splits it into reads. A block header announcing more than MAX_BLOCK_BYTES, a bad block header
and a line that reaches MAX_LINE_BYTES without its end are refused at once and their line is
discarded through its terminator (one error).
"""

from __future__ import annotations

import re
from dataclasses import dataclass

from dmdbench.contracts.protocol.spec import MAX_BLOCK_BYTES, MAX_LINE_BYTES, error_text

_MAX_ERROR_TEXT = 400
_HEADER = re.compile(rb":?(\*[A-Za-z]+|[A-Za-z][A-Za-z0-9]*(?::[A-Za-z][A-Za-z0-9]*)*)\??\Z")
_PRINTABLE = re.compile(rb"[\t\x20-\x7e]*\Z")
_SPECIAL = re.compile(rb"[\n;#\"']")
_ERROR = re.compile(r"(-?\d{1,6}),\"([^\"]*)\"\Z")


class ProtocolError(ValueError):
    """Bytes that are not a valid message: SCPI ``code``, ``message``, ``consumed`` (how many
    bytes of the buffer to drop before parsing again) and ``discard`` (drop the rest of the
    line through its ``\\n`` too, silently)."""

    def __init__(self, code: int, message: str, consumed: int = 0, discard: bool = False):
        self.code, self.message, self.consumed, self.discard = code, message, consumed, discard
        super().__init__(f'{code},"{error_text(code)}; {message}"')


class CrcError(ProtocolError):
    """A block whose CRC-32 query answer does not match its payload."""


@dataclass(frozen=True)
class Incomplete:
    """The buffer holds the start of a message: at least ``need`` more bytes are needed."""

    need: int


@dataclass(frozen=True)
class Command:
    """One message unit. ``header`` upper case, without ``?`` or a leading colon, long forms
    as sent (spec.canonical maps them); ``args`` stripped strings (quotes kept); ``block`` the
    payload of a trailing definite-length block; ``absolute`` when sent with a leading colon."""

    header: str
    query: bool
    args: tuple[str, ...] = ()
    block: bytes | None = None
    absolute: bool = False

    @property
    def name(self) -> str:
        """The command as sent, e.g. ``CONF:TIM?``."""
        return self.header + ("?" if self.query else "")

    def label(self) -> str:
        """Short text for error messages: name and arguments, a block as ``#<len bytes>``."""
        parts = list(self.args) + ([f"#<{len(self.block)} bytes>"] if self.block is not None
                                   else [])
        return f"{self.name} {','.join(parts)}".strip()[:80]


@dataclass(frozen=True)
class Line:
    """One reply unit that is text (a value)."""

    text: str


@dataclass(frozen=True)
class Block:
    """One reply unit that is a definite-length block."""

    payload: bytes


@dataclass(frozen=True)
class ErrorReply:
    """A ``SYST:ERR?`` answer ``<code>,"<message>"`` (code 0: no error)."""

    code: int
    message: str


@dataclass(frozen=True)
class Reply:
    """A response message: its units (Line or Block) in order."""

    units: tuple

    @property
    def text(self) -> str:
        """The whole reply as text (blocks as ``#<len bytes>``), for messages."""
        return ";".join(u.text if isinstance(u, Line) else f"#<{len(u.payload)} bytes>"
                        for u in self.units)


def encode_block(payload: bytes) -> bytes:
    """``#<n><len><payload>`` (no terminator, nothing after it)."""
    size = str(len(payload)).encode()
    if len(payload) > MAX_BLOCK_BYTES:
        raise ValueError(f"block of {len(payload)} bytes exceeds {MAX_BLOCK_BYTES}")
    return b"#%d%s%s" % (len(size), size, payload)


def encode_unit(name: str, args=(), block: bytes | None = None) -> bytes:
    """One message unit (no terminator): ``NAME a,b,c`` or ``NAME a,b,#<block>``."""
    text = ",".join(str(a) for a in args)
    unit = f"{name} {text}".rstrip().encode("ascii")
    if block is None:
        return unit
    return unit + (b"," if text else b" ") + encode_block(block)


def encode_command(name: str, args=(), block: bytes | None = None, *, then=()) -> bytes:
    """One program message: the unit, then the units ``then`` (e.g. ``("*OPC?",)``) after
    ``;``, terminated by ``\\n``."""
    units = [encode_unit(name, args, block)] + [u.encode("ascii") for u in then]
    return b";".join(units) + b"\n"


def encode_line(text: str) -> bytes:
    """A reply line (no ``#`` first: that would read as a block)."""
    return text.encode("ascii", "replace") + b"\n"


def error_detail(code: int, message: str) -> str:
    """The quoted part of an error: standard text, then ``; message`` (no double quotes)."""
    detail = message.replace('"', "'").replace("\n", " ").replace("µ", "u")
    return (error_text(code) + (f"; {detail}" if detail else ""))[:_MAX_ERROR_TEXT]


def encode_error(code: int, message: str) -> str:
    """``<code>,"<standard text>; <message>"``: a ``SYST:ERR?`` answer."""
    return f'{code},"{error_detail(code, message)}"'


def parse_error(text: str) -> ErrorReply:
    """ErrorReply of a ``SYST:ERR?`` answer; ProtocolError if it is not one."""
    m = _ERROR.match(text)
    if not m:
        raise ProtocolError(-102, f"not an error queue entry: {text[:40]!r}")
    return ErrorReply(int(m.group(1)), m.group(2))


def _skip_line(buf, start: int) -> int:
    """Bytes to drop: through the next ``\\n`` at or after ``start``, else all of ``buf``."""
    nl = buf.find(b"\n", start)
    return len(buf) if nl < 0 else nl + 1


def _refuse(buf, start: int, code: int, message: str, error=ProtocolError):
    """Refuse at once: skip through the next ``\\n`` if it is here, else drop the buffer and
    have the caller discard the rest of the line as it arrives."""
    nl = buf.find(b"\n", start)
    raise error(code, message, len(buf) if nl < 0 else nl + 1, discard=nl < 0)


def _bad(buf, start: int, code: int, message: str, line_start: int, error=ProtocolError):
    """Raise ``error`` skipping through the bad line's ``\\n`` (the next one at or after
    ``start``), or return Incomplete while it has not arrived and the line is shorter than
    MAX_LINE_BYTES (beyond that, refuse at once and discard the rest of the line)."""
    nl = buf.find(b"\n", start)
    if nl < 0 and len(buf) - line_start < MAX_LINE_BYTES:
        return Incomplete(1)
    return _refuse(buf, start, code, message, error)


def parse_block(buf, pos: int = 0):
    """The block starting at ``buf[pos] == '#'``: ``(payload, end)`` with ``end`` the index after
    the payload, or ``Incomplete``. Raises ProtocolError (consumed counted from 0)."""
    have = len(buf) - pos
    if have < 2:
        return Incomplete(2 - have)
    n = buf[pos + 1] - 48
    if not 1 <= n <= 9:
        return _refuse(buf, pos + 1, -161, "block header must be #<1-9><length>")
    if have < 2 + n:
        return Incomplete(2 + n - have)
    digits = bytes(buf[pos + 2 : pos + 2 + n])
    if not digits.isdigit():
        return _refuse(buf, pos + 2, -161, "block length must be decimal digits")
    size = int(digits)
    if size > MAX_BLOCK_BYTES:
        return _refuse(buf, pos + 2 + n, -223, f"block of {size} bytes exceeds "
                                               f"{MAX_BLOCK_BYTES}")
    start = pos + 2 + n
    end = start + size
    if len(buf) < end:
        return Incomplete(end - len(buf))
    return bytes(buf[start:end]), end


def split_message(buf):
    """The units of the first message in ``buf``: ``([(text, block | None), ...], consumed)``
    or ``(Incomplete, 0)``; text is the unit's bytes without its block. Raises ProtocolError."""
    units, unit_start, i, text_bytes = [], 0, 0, 0
    while True:
        m = _SPECIAL.search(buf, i)
        stop = m.start() if m else len(buf)
        text_bytes += stop - i
        if text_bytes >= MAX_LINE_BYTES:
            _refuse(buf, stop if m else len(buf), -363,
                    f"no line end within {MAX_LINE_BYTES} bytes")
        if m is None:
            return Incomplete(1), 0
        c = buf[stop]
        if c == 10:  # '\n'
            units.append((bytes(buf[unit_start:stop]), None))
            return units, stop + 1
        if c == 59:  # ';'
            units.append((bytes(buf[unit_start:stop]), None))
            unit_start, i = stop + 1, stop + 1
            continue
        if c in (34, 39):  # a quoted string runs to its closing quote, within the line
            close = stop + 1
            while True:
                close = buf.find(bytes((c,)), close)
                nl = buf.find(b"\n", stop + 1, close if close >= 0 else len(buf))
                # the line so far (its text before the string too) against the limit, as the
                # bytes arrive: the same verdict however the reads split the line
                if (nl >= 0 or close < 0) and text_bytes + (nl if nl >= 0 else len(buf)) \
                        - stop >= MAX_LINE_BYTES:
                    _refuse(buf, stop, -363, f"no line end within {MAX_LINE_BYTES} bytes")
                if nl >= 0:
                    raise ProtocolError(-102, "unterminated string", nl + 1)
                if close < 0:
                    return Incomplete(1), 0
                if buf[close + 1 : close + 2] == bytes((c,)):  # a doubled quote is one quote
                    close += 2
                    continue
                break
            text_bytes += close + 1 - stop
            i = close + 1
            continue
        block = parse_block(buf, stop)  # '#'
        if isinstance(block, Incomplete):
            return block, 0
        payload, end = block
        if len(buf) <= end:
            return Incomplete(1), 0
        if buf[end] not in (10, 59):  # the line's text so far counts towards its limit
            return _bad(buf, end, -102, "a block must end its message unit",
                        end - text_bytes), 0
        units.append((bytes(buf[unit_start:stop]), payload))
        if buf[end] == 10:
            return units, end + 1
        unit_start, i = end + 1, end + 1


def parse_message(buf):
    """Parse the first program message in ``buf`` (bytes-like).

    Returns ``(tuple[Command, ...], consumed)`` (empty for an empty line), or
    ``(Incomplete(need), 0)``. Raises ProtocolError with ``consumed`` > 0 on garbage.
    """
    units, consumed = split_message(buf)
    if isinstance(units, Incomplete):
        return units, 0
    if len(units) == 1 and units[0][1] is None and not units[0][0].strip():
        return (), consumed
    return tuple(_command_text(raw, block, consumed) for raw, block in units), consumed


def parse_command(buf):
    """The first message's first unit: ``(Command, consumed)``, ``(None, consumed)`` for an
    empty line, or ``(Incomplete(need), 0)`` (see parse_message)."""
    commands, consumed = parse_message(buf)
    if isinstance(commands, Incomplete):
        return commands, 0
    return (commands[0] if commands else None), consumed


def _command_text(raw, block: bytes | None, consumed: int) -> Command:
    """Header and comma-separated arguments of one message unit (without its block)."""
    raw = bytes(raw).strip()
    if not _PRINTABLE.match(raw):
        raise ProtocolError(-102, "commands are printable ASCII", consumed)
    if not raw:
        raise ProtocolError(-102, "empty message unit", consumed)
    header, _, rest = raw.replace(b"\t", b" ").partition(b" ")
    if not _HEADER.match(header):
        raise ProtocolError(-102, f"bad header {header[:24].decode()!r}", consumed)
    rest = rest.strip()
    if block is not None:
        if rest and not rest.endswith(b","):
            raise ProtocolError(-102, "a block must follow a comma or the header", consumed)
        rest = rest[:-1]
    args = tuple(a.strip().decode() for a in _split_args(rest)) if rest.strip() else ()
    if any(not a for a in args):
        raise ProtocolError(-109, "empty parameter", consumed)
    text = header.decode().upper()
    absolute = text.startswith(":")
    text = text.lstrip(":")
    return Command(text.rstrip("?"), text.endswith("?"), args, block, absolute)


def _split_args(rest: bytes) -> list[bytes]:
    """``rest`` split at commas outside quoted strings."""
    out, start, quote = [], 0, 0
    for i, c in enumerate(rest):
        if quote:
            quote = 0 if c == quote else quote
        elif c in (34, 39):
            quote = c
        elif c == 44:
            out.append(rest[start:i])
            start = i + 1
    out.append(rest[start:])
    return out


def parse_reply(buf):
    """Parse the first response message in ``buf``: ``(Reply, consumed)`` or
    ``(Incomplete(need), 0)``. Raises ProtocolError."""
    if not buf:
        return Incomplete(1), 0
    units, consumed = split_message(buf)
    if isinstance(units, Incomplete):
        return units, 0
    parts = []
    for raw, block in units:
        if block is not None:
            if raw.strip():
                raise ProtocolError(-102, "text before a block in a reply", consumed)
            parts.append(Block(block))
            continue
        text = raw.rstrip(b"\r")
        if not _PRINTABLE.match(text):
            raise ProtocolError(-102, "reply is not printable ASCII", consumed)
        parts.append(Line(text.decode()))
    return Reply(tuple(parts)), consumed
