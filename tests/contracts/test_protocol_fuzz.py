"""The serial protocol under fuzzing: 10^5 generated inputs (10^6 with ``-m slow``) through the
pure parsers of both sides (contracts.protocol.framing: commands, blocks, replies;
contracts.protocol.samples; the client's reply loop) and the server Endpoint's byte stream.

Only the documented protocol errors may come out (ProtocolError / CrcError from the parsers,
HardwareError / DeviceTimeout from the client, nothing at all from ``Endpoint.feed``), every
error makes progress (``consumed`` > 0), a stream of n bytes is drained in at most n + 1 parser
calls, a stream split into two reads anywhere parses as it does whole (one error per bad line;
valid messages at every boundary), and everything the server answers is itself a valid reply.
A SIGALRM watchdog turns a hang into a failure.

The inputs come from a seeded numpy Generator (reproducible; the failing input's index and
bytes are in the assertion message): random bytes, truncations, bit flips, insertions, cut and
spliced messages, oversize and lying length prefixes, blocks with bytes after them (protocol 1's
CRC), and sample payloads with wrong counts and flags. Over-long lines and refused block
headers are discarded through their terminator as one unit, however the reads split them:
one input in OVER_LONG_EVERY is such a line (4 to 12 KiB) with commands hidden in it, one of
them where its tail would start, fed to the detector in 2 to 6 reads split anywhere; it must
give exactly one error, run nothing (the state those commands set is unchanged) and leave the
next line answered (issue 16).
"""

from __future__ import annotations

import contextlib
import signal
import struct
import time
import zlib

import dmdbench.bench.scene_projector.projector as world_module
import numpy as np
import pytest
from dmdbench.bench.instruments.emulated import emulated_devices
from dmdbench.bench.instruments.world import EmulatedWorld
from dmdbench.bench.serve.endpoint import Endpoint
from dmdbench.contracts.ports import HardwareError, SampleBlock
from dmdbench.contracts.protocol import (
    MAX_BLOCK_BYTES,
    MAX_LINE_BYTES,
    Block,
    Command,
    Incomplete,
    Line,
    ProtocolClient,
    ProtocolError,
    Reply,
    encode_block,
    encode_command,
    encode_error,
    pack_samples,
    parse_block,
    parse_command,
    parse_identity,
    parse_reply,
    unpack_samples,
)
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

# not_under_mutants: 10^5 fuzzed inputs, minutes a mutant (framing's mutants run test_protocol.py)
pytestmark = [pytest.mark.hard, pytest.mark.not_under_mutants]

FAST_INPUTS = 100_000
SLOW_INPUTS = 1_000_000
MAX_SECONDS_PER_INPUT = 0.5


def _samples(n: int, last: bool) -> bytes:
    block = SampleBlock(np.linspace(-1, 1e6, n), (np.arange(n) % 4).astype(np.uint8),
                        np.arange(n, dtype=np.int64) * 45_000, np.arange(n) % 3 == 0, last)
    return pack_samples(block, 17)


COMMANDS = [
    encode_command("*IDN?"), encode_command("STAT?"), encode_command("PROT:VERS?"),
    encode_command("*CLS"), encode_command("ABOR"), encode_command("CONF:TIM?"),
    encode_command("CONF:TIM", (45000, 0, 1)), encode_command("CONF:TIM", (7000, 300)),
    encode_command("SEQ:FRAME", (0, 1, 8, 2, 8, "uint8"), bytes(range(16))),
    encode_command("SEQ:FRAME", (1, 0, 0, 1, 8, "alp_binary_topdown"), b"\xff"),
    encode_command("SEQ:COUNT?"), encode_command("PAT:LOAD", (), b"\n#1\n" * 4),
    encode_command("PAT:COUNT?"), encode_command("CONF:GAIN", (1.5,)),
    encode_command("CONF:SAMP", (0,)), encode_command("FETC?", (10, 0)),
    encode_command("FETC?", (65536,)), b"conf:gain? \r\n", b"\n", b"   \n",
    encode_command("PAT:LOAD", (), b";\n#1;", then=("*OPC?", ":SYST:ERR?")),
    b"*CLS;*ESR?;*STB?\n", b'CONF:SEQ "a;b#"\n', b"SYSTem:ERRor:NEXT?\n", b":conf:samp 45e3\n",
]
REPLIES = [
    b"1\n", b"45000,0,1\n", b"dmdbench,detector-emulator,000001,0.1.0 protocol=2\n",
    encode_error(-113, "FOO; is not a detector command").encode() + b"\n",
    encode_error(-222, 'say "x"').encode() + b"\n", b'1;0,"No error"\n',
    encode_block(b"x;\n") + b';ABCD0123;0,"No error"\n',
    encode_block(b"") + b"\n", encode_block(b"abc\n#12") + b"\n",
    encode_block(_samples(5, True)) + b"\n", encode_block(_samples(0, False)) + b"\n",
    b"0.25\n", b'0,"No error"\n',
]
VALID = COMMANDS + REPLIES
ALPHABET = np.frombuffer(b"#0123456789ABCDEFabcdef\n\r ,:?*ERROK\x00\xff", np.uint8)


def _oversize(rng) -> bytes:
    """A block header whose length lies: beyond MAX_BLOCK_BYTES, or more than follows."""
    size = int(rng.choice([MAX_BLOCK_BYTES + 1, 10**9 - 1, 99, 5, 2**31]))
    digits = str(size).encode()
    tail = bytes(rng.integers(0, 256, int(rng.integers(0, 40)), dtype=np.uint8))
    prefix = b"PAT:LOAD " if rng.random() < 0.5 else b""
    return prefix + b"#%d%s" % (len(digits), digits) + tail


def _bad_crc(rng) -> bytes:
    """A block followed by bytes (protocol 1's CRC-32): -102, the line skipped."""
    payload = bytes(rng.integers(0, 256, int(rng.integers(0, 64)), dtype=np.uint8))
    crc = zlib.crc32(payload) ^ int(rng.integers(1, 2**32))
    body = b"#%d%d%s%08X\n" % (len(str(len(payload))), len(payload), payload, crc)
    return body if rng.random() < 0.5 else b"PAT:LOAD " + body


def _mutate(rng, data: bytes) -> bytes:
    """Bit flips, insertions and cuts of ``data``."""
    out = bytearray(data)
    for _ in range(int(rng.integers(1, 5))):
        op = int(rng.integers(0, 4))
        i = int(rng.integers(0, len(out) + 1))
        if op == 0 and out:  # one bit flipped
            out[min(i, len(out) - 1)] ^= 1 << int(rng.integers(0, 8))
        elif op == 1:  # a few bytes inserted, often protocol characters
            out[i:i] = bytes(rng.choice(ALPHABET, int(rng.integers(1, 5))))
        elif op == 2:  # truncated
            del out[i:]
        else:  # a slice removed
            del out[i : i + int(rng.integers(1, 8))]
    return bytes(out)


TAILS = [b"CONF:GAIN 7", b"*CLS", b"*ESE 255", b"CONF:SAMP 45000", b"SEQ:CLEAR", b"ABOR",
         b"*RST", b":CONF:GAIN 3;*CLS"]
"""Commands hidden in the body of an over-long line: each changes state that the fuzz checks
(the gain, the error queue, the status enable register), so running a tail shows."""
OVER_LONG_HEADS = [b"", b"CONF:GAIN 2;", b"PAT:LOAD #9999999999", b"#x", b'CONF:SEQ "a;b',
                   b"*IDN?;"]
_BODY = np.frombuffer(b"abcXYZ019 ,:;?*\t\r", np.uint8)
OVER_LONG_EVERY = 32
"""One fuzz input in this many is an over-long line (4 to 12 KiB: they cost the most)."""


def over_long_line(rng) -> tuple[bytes, bool]:
    """A line over MAX_LINE_BYTES (or with a refused block header first), with commands
    hidden in its body and at the very place a tail would start: (bytes, terminated). When
    terminated, a valid ``*IDN?`` line follows, which must be answered."""
    head = OVER_LONG_HEADS[int(rng.integers(len(OVER_LONG_HEADS)))]
    n = int(rng.integers(MAX_LINE_BYTES - len(head), 3 * MAX_LINE_BYTES))
    body = bytearray(rng.choice(_BODY, n))
    for _ in range(int(rng.integers(1, 6))):  # hidden commands, one right at the limit
        at = (MAX_LINE_BYTES - len(head) - 1 if rng.random() < 0.3
              else int(rng.integers(0, n)))
        tail = b";" + TAILS[int(rng.integers(len(TAILS)))] + b";"
        body[at : at + len(tail)] = tail
    terminated = rng.random() < 0.8
    return head + bytes(body) + (b"\n*IDN?\n" if terminated else b""), terminated


def generate(rng, count: int):
    """``count`` fuzz inputs (bytes), a mix of the kinds in the module docstring."""
    for i in range(count):
        if i % OVER_LONG_EVERY == OVER_LONG_EVERY - 1:
            yield over_long_line(rng)[0]
            continue
        kind = int(rng.integers(0, 8))
        if kind == 0:  # random bytes, from a protocol-heavy alphabet or uniform
            n = int(rng.integers(0, 200))
            yield (bytes(rng.choice(ALPHABET, n)) if rng.random() < 0.5
                   else bytes(rng.integers(0, 256, n, dtype=np.uint8)))
        elif kind == 1:  # a valid message cut short
            m = VALID[int(rng.integers(len(VALID)))]
            yield m[: int(rng.integers(0, len(m)))]
        elif kind in (2, 3):  # mutated messages, one to three in a row
            k = int(rng.integers(1, 4))
            yield _mutate(rng, b"".join(VALID[int(i)] for i in rng.integers(0, len(VALID), k)))
        elif kind == 4:
            yield _oversize(rng)
        elif kind == 5:
            yield _bad_crc(rng)
        elif kind == 6:  # a sample payload with its count, flags or length damaged
            payload = bytearray(_samples(int(rng.integers(0, 6)), bool(rng.integers(0, 2))))
            yield encode_block(_mutate(rng, bytes(payload))) + b"\n"
        else:  # valid messages back to back
            yield b"".join(VALID[int(i)] for i in rng.integers(0, len(VALID), 3))


# -- the invariants ------------------------------------------------------------------------------


def check_one(parse, data: bytes) -> None:
    """One call: a message and bytes used, Incomplete, or a ProtocolError that makes progress."""
    try:
        result, used = parse(data)
    except ProtocolError as exc:
        assert 0 < exc.consumed <= len(data) and exc.code < 0, (exc, exc.consumed)
        return
    if isinstance(result, Incomplete):
        assert used == 0 and result.need >= 1
    elif result is None:  # an empty command line
        assert parse is parse_command and 0 < used <= len(data)
    else:
        assert isinstance(result, Command | Reply), result
        assert 0 < used <= len(data)


def drain(parse, data: bytes, discarding: bool = False):
    """Parse a whole stream as a link does (contracts.protocol.server): (messages and error
    codes, bytes left waiting, still discarding a refused line). At most len(data) + 1
    calls: every call either ends the stream or consumes a byte."""
    buf, out, calls = bytearray(data), [], 0
    while buf:
        calls += 1
        assert calls <= len(data) + 1, "the parser stopped making progress"
        if discarding:
            nl = buf.find(b"\n")
            del buf[: len(buf) if nl < 0 else nl + 1]
            discarding = nl < 0
            continue
        try:
            result, used = parse(buf)
        except ProtocolError as exc:
            assert 0 < exc.consumed <= len(buf)
            out.append(("ERR", exc.code))
            del buf[: exc.consumed]
            discarding = exc.discard
            continue
        if isinstance(result, Incomplete):
            break
        out.append(result)
        del buf[:used]
    return out, bytes(buf), discarding


def check_split(parse, data: bytes, cut: int) -> None:
    """The stream parses the same delivered whole or in two reads split at ``cut``: one
    error per bad line (docs/protocol.md), a line refused as it arrives (over 4 KiB, a block
    over 8 MiB, a bad block header) discarded through its terminator as one unit."""
    whole, chunked = drain(parse, data), drain_chunked(parse, data, [cut])
    assert whole == chunked, f"split at {cut}: {whole} != {chunked}"


def check_over_long(detector, data: bytes, terminated: bool, cuts) -> None:
    """An over-long (or refused) line fed in reads split at ``cuts``: exactly one error,
    nothing of it run (the gain, sampling and status enable register the hidden commands
    would change are unchanged, the error queue was not cleared), and the line after it
    answered. An unterminated one is ended by the ``\\n`` a host resynchronises with."""
    detector.reset_stream()  # whatever the previous input left half-parsed
    detector.feed(b"*RST;*CLS;*ESE 0\n")
    state = detector.feed(b"CONF:GAIN?;CONF:SAMP?;*ESE?\n")
    pieces = [data[a:b] for a, b in zip([0, *sorted(cuts)], [*sorted(cuts), len(data)],
                                        strict=True)]
    replies = b"".join(detector.feed(p) for p in pieces)
    if not terminated:
        replies += detector.feed(b"\n")
    assert replies == (detector.feed(b"*IDN?\n") if terminated else b""), replies[:200]
    errors = _errors(detector)
    assert len(errors) == 1, errors
    assert detector.feed(b"CONF:GAIN?;CONF:SAMP?;*ESE?\n") == state, "a tail was run"


def check_block(data: bytes) -> None:
    """parse_block wherever a '#' is: (payload, end) within the buffer, Incomplete, or error."""
    pos = data.find(b"#")
    if pos < 0:
        return
    try:
        result = parse_block(data, pos)
    except ProtocolError as exc:
        assert 0 < exc.consumed <= len(data)
        return
    if isinstance(result, Incomplete):
        assert result.need >= 1
        return
    payload, end = result
    assert pos < end <= len(data) and len(payload) <= MAX_BLOCK_BYTES


def check_samples(payload: bytes) -> None:
    """A payload unpacks iff its 13-byte header's count matches its length and its flags are
    only the last-block bit; otherwise error -161."""
    fits = len(payload) >= 13
    if fits:
        count, _, flags = struct.unpack_from("<IQB", payload)  # count, start, flags
        fits = len(payload) == 13 + 18 * count and not flags & ~1
    try:
        block, start = unpack_samples(payload)
    except ProtocolError as exc:
        assert not fits and exc.code == -161, (payload[:40], exc)
        return
    assert fits
    n = len(block)
    assert len(payload) == 8 * (3 + 4 * n) and start >= 0
    assert len(block.markers) == len(block.t_ns) == len(block.saturated) == n


def check_identity(data: bytes) -> None:
    """An identity has exactly four non-blank comma-separated fields, returned stripped, and
    prints back to a line that parses to itself; anything else is error -102."""
    text = data.decode("ascii", "replace")
    fields = text.split(",")
    well_formed = len(fields) == 4 and all(f.strip() for f in fields)
    try:
        identity = parse_identity(text)
    except ProtocolError as exc:
        assert not well_formed and exc.code == -102, (text, exc)
        return
    assert well_formed, text
    assert [identity.manufacturer, identity.model, identity.serial,
            identity.firmware] == [f.strip() for f in fields]
    assert parse_identity(str(identity)) == identity


def replies_are_valid(out: bytes) -> None:
    """What the server sends parses as replies, whole, with nothing left over."""
    buf = bytearray(out)
    while buf:
        reply, used = parse_reply(buf)  # a ProtocolError here fails the test
        assert not isinstance(reply, Incomplete), f"a reply cut short: {bytes(buf)[:80]!r}"
        del buf[:used]


class ScriptedPort:
    """A pyserial-like port that answers every write with ``reply``, in pieces of
    ``chunk`` bytes, then silence (a short read: the timeout)."""

    timeout, write_timeout, baudrate = 0.01, 0.01, 115200

    def __init__(self, reply: bytes, chunk: int):
        self.reply, self.chunk, self.pending = reply, max(1, chunk), b""
        self.reads = 0

    def write(self, data):
        self.pending = self.reply
        return len(data)

    def read(self, n):
        self.reads += 1
        assert self.reads < 10_000, "the client keeps reading"
        take = min(n, self.chunk)
        data, self.pending = self.pending[:take], self.pending[take:]
        return data

    def reset_input_buffer(self):
        self.pending = b""


def check_client(data: bytes, chunk: int):
    """The client's reply loop on ``data``: a reply, or HardwareError (DeviceTimeout too,
    returned as None)."""
    port = ScriptedPort(data, chunk)
    client = ProtocolClient(port, "detector", retries=1)
    try:
        reply = client.call("FETC?", 10, 0)  # idempotent: retried once on garbage
    except HardwareError as exc:
        assert "detector: FETC? 10,0:" in str(exc)
        return None
    assert isinstance(reply, Line | Block)
    return reply


@contextlib.contextmanager
def watchdog(seconds: float):
    """Raise in the test (instead of hanging the suite) if the block runs past ``seconds``."""
    def fire(signum, frame):
        raise TimeoutError(f"fuzzing hung: still running after {seconds} s")

    previous = signal.signal(signal.SIGALRM, fire)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, previous)


@pytest.fixture
def endpoints(monkeypatch):
    """The three instruments' Endpoints over one world; uploads capped at 64 MiB so that a
    mutated SEQ:FRAME index cannot make the fuzz allocate gigabytes."""
    monkeypatch.setattr(world_module, "MAX_SEQUENCE_BYTES", 64 << 20)
    world = EmulatedWorld(backend="numpy")
    return [Endpoint(d) for d in emulated_devices(world)]


def fuzz(count: int, endpoints, seed: int) -> dict:
    """Every generated input through every check; returns throughput figures."""
    rng = np.random.default_rng(seed)
    slowest, total_bytes, t0 = 0.0, 0, time.perf_counter()
    for i, data in enumerate(generate(rng, count)):
        start = time.perf_counter()
        try:
            cut = int(rng.integers(0, len(data) + 1))
            for parse in (parse_command, parse_reply):
                check_one(parse, data)
                check_split(parse, data, cut)
            check_block(data)
            if i % 4 == 0:
                check_samples(data[2:] if data[:1] == b"#" else data)
                check_identity(data)
            if i % 8 == 0:
                check_client(data, int(rng.integers(1, 64)))
            endpoint = endpoints[i % 3]
            if i % OVER_LONG_EVERY == OVER_LONG_EVERY - 1:
                cuts = rng.integers(0, len(data) + 1, int(rng.integers(1, 6)))
                check_over_long(endpoints[2], data, data.endswith(b"\n*IDN?\n"), cuts)
            reply = endpoint.feed(data)
            replies_are_valid(reply)
            if i % 64 == 63:  # what the link does after a silence; then, after the \n a
                endpoint.discard_partial()  # host resynchronises with, it must answer
                assert endpoint.feed(b"\n*IDN?\n").startswith(b"dmdbench,")
        except Exception as exc:  # an undocumented exception, a broken invariant, a hang
            raise AssertionError(f"input {i} (seed {seed}): {data[:200]!r}: "
                                 f"{type(exc).__name__}: {exc}") from exc
        slowest = max(slowest, time.perf_counter() - start)
        total_bytes += len(data)
    wall = time.perf_counter() - t0
    assert slowest < MAX_SECONDS_PER_INPUT, f"one input took {slowest:.3f} s"
    return {"inputs": count, "bytes": total_bytes, "wall_s": wall,
            "inputs_per_s": count / wall, "slowest_input_s": slowest}


def test_fuzz_1e5_inputs_through_both_sides_of_the_protocol(endpoints):
    with watchdog(120):
        stats = fuzz(FAST_INPUTS, endpoints, seed=20210927)
    print(f"\nprotocol fuzz: {stats['inputs']} inputs, {stats['bytes']} bytes in "
          f"{stats['wall_s']:.1f} s ({stats['inputs_per_s']:.0f} inputs/s, slowest "
          f"{stats['slowest_input_s'] * 1e3:.1f} ms)")
    assert stats["inputs"] == FAST_INPUTS


@pytest.mark.slow
def test_fuzz_1e6_inputs_through_both_sides_of_the_protocol(endpoints):
    with watchdog(1800):
        stats = fuzz(SLOW_INPUTS, endpoints, seed=1)
    print(f"\nprotocol fuzz: {stats['inputs']} inputs in {stats['wall_s']:.1f} s "
          f"({stats['inputs_per_s']:.0f} inputs/s)")


@pytest.mark.parametrize("line, ok", [
    ("dmdbench,detector-emulator,000001,0.1.0;protocol=1", True),
    (" a , b ,c,d ", True), ("a,b,c", False), ("a,b,c,d,e", False), ("a,,c,d", False),
    ("", False), ("a,b,c, ", False)])
def test_check_identity_accepts_exactly_the_four_field_lines(line, ok):
    check_identity(line.encode())  # the property itself holds
    try:
        parse_identity(line)
    except ProtocolError:
        assert not ok
    else:
        assert ok


def test_the_generator_is_reproducible_and_covers_every_kind():
    a = list(generate(np.random.default_rng(5), 2000))
    assert a == list(generate(np.random.default_rng(5), 2000))
    assert a != list(generate(np.random.default_rng(6), 2000))
    outcomes = set()
    for data in a:
        try:
            result, _ = parse_command(data)
            outcomes.add(type(result).__name__)
        except ProtocolError as exc:
            outcomes.add(f"{type(exc).__name__} {exc.code}")
    # valid commands, partial ones, empty lines, and each kind of protocol error
    assert {"Command", "Incomplete", "NoneType", "ProtocolError -223",
            "ProtocolError -102", "ProtocolError -161"} <= outcomes, outcomes


# -- split at every boundary ---------------------------------------------------------------------


def drain_chunked(parse, data: bytes, cuts):
    """``drain`` fed in pieces, as reads from a link deliver them."""
    buf, out, discarding = b"", [], False
    for a, b in zip([0, *cuts], [*cuts, len(data)], strict=True):
        msgs, buf, discarding = drain(parse, buf + data[a:b], discarding)
        out += msgs
    return out, buf, discarding


@pytest.mark.parametrize("parse, messages", [(parse_command, COMMANDS),
                                             (parse_reply, REPLIES)],
                         ids=["commands", "replies"])
def test_valid_streams_split_at_every_boundary_parse_as_whole(parse, messages):
    stream = b"".join(messages)
    whole = drain(parse, stream)
    assert whole[1] == b"" and not any(isinstance(m, tuple) for m in whole[0])
    assert not whole[2]
    for cut in range(len(stream) + 1):
        assert drain_chunked(parse, stream, [cut]) == whole, cut


def test_the_server_answers_a_stream_split_at_every_boundary_as_whole(endpoints):
    detector = endpoints[2]
    stream = b"".join([b"*CLS\n", encode_command("CONF:GAIN", (1.5,)), b"CONF:GAIN?\n",
                       b"BOGUS 1,2\n", encode_command("FETC?", (10, 0)), b"STAT?\n",
                       b"CONF:SAMP 0\n", b"*IDN?\n", b"SYST:ERR?\n"])
    whole = detector.feed(stream)
    replies_are_valid(whole)
    assert whole.count(b"\n") == 4 and b"1.5\n" in whole and b"\n-113," in whole
    for cut in range(len(stream) + 1):
        assert detector.feed(stream[:cut]) + detector.feed(stream[cut:]) == whole, cut


@settings(max_examples=400, deadline=None, database=None)
@given(picks=st.lists(st.integers(0, len(VALID) - 1), min_size=1, max_size=6),
       cuts=st.lists(st.integers(0, 2000), max_size=5))
def test_valid_messages_in_any_chunks_parse_as_whole(picks, cuts):
    stream = b"".join(VALID[i] for i in picks)
    cuts = sorted({c % (len(stream) + 1) for c in cuts})
    for parse in (parse_command, parse_reply):
        whole = drain(parse, stream)
        assert drain_chunked(parse, stream, cuts) == whole


@settings(max_examples=300, deadline=None, database=None)
@given(data=st.binary(max_size=120), chunk=st.integers(1, 40))
def test_the_client_reply_loop_on_arbitrary_bytes(data, chunk):
    check_client(data, chunk)
    # a clean block of any payload arrives whole, however the port splits it
    assert check_client(encode_block(data) + b';0,"No error"\n', chunk) == Block(data)


def _errors(endpoint) -> list[bytes]:
    """Empty the endpoint's error queue: its entries, oldest first."""
    out = []
    while not (entry := endpoint.feed(b"SYST:ERR?\n")).startswith(b"0,"):
        out.append(entry)
    return out


@pytest.mark.parametrize("bad", [b"#x12", b"PAT:LOAD #3abc", encode_block(b"hello") + b"AF14CAA",
                                 encode_block(b"hello") + b"!!", b'CONF:SEQ "open'],
                         ids=["block header", "length digits", "v1 CRC", "no line end",
                              "open string"])
def test_a_bad_line_split_across_reads_gets_one_error(endpoints, bad):
    # docs/protocol.md: "each unparsable line or block once". The error used to be raised on
    # the part received so far, and the rest of the line, read later, got an error of its own.
    detector = endpoints[2]
    stream = bad + b"\n*IDN?\n"
    _errors(detector)
    whole = detector.feed(stream)
    assert len(_errors(detector)) == 1 and whole.endswith(b"protocol=2\n"), whole
    for cut in range(1, len(bad) + 1):
        assert detector.feed(stream[:cut]) + detector.feed(stream[cut:]) == whole, cut
        assert len(_errors(detector)) == 1, cut


@pytest.mark.parametrize("head", [b"", b"CONF:GAIN 1;", b"PAT:LOAD #9999999999", b"#5", b"#x"],
                         ids=["text", "after a unit", "block over 8 MiB", "block too short",
                              "bad block header"])
@pytest.mark.parametrize("read", [1000, 4096, 4097, 9000])
def test_an_over_long_or_refused_line_is_one_unit_whatever_the_reads(endpoints, head, read):
    """issue 16: a line over MAX_LINE_BYTES, or one whose block header is refused, is
    discarded through its terminator however many reads it spans, with one error; the next
    line is answered."""
    from dmdbench.contracts.protocol import MAX_LINE_BYTES

    projector = endpoints[0]
    _errors(projector)
    line = head + bytes(np.random.default_rng(len(head) + read).choice(
        np.frombuffer(b"abc,;:#0123456789\"' ", np.uint8), 3 * MAX_LINE_BYTES)) + b"\n"
    if head == b"#5":
        line = b"#5" + b"9" * 5 + line[2:]  # waits for 99999 bytes that include the \n
    replies = b"".join(projector.feed(line[i : i + read]) for i in range(0, len(line), read))
    replies += projector.feed(b"*IDN?\n")
    if head == b"#5":  # a block of 99999 bytes may hold newlines: it ends after its length
        projector.discard_partial()  # a silence; the host resynchronises with a \n first
        replies += projector.feed(b"\n*IDN?\n")
    assert replies.count(b"protocol=2") >= 1
    errors = _errors(projector)
    assert len(errors) <= 2 and errors, errors  # #5: one for the line, one for the discard


@settings(max_examples=200, deadline=None, database=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])  # reset in the check
@given(seed=st.integers(0, 2**32 - 1), reads=st.integers(1, 12))
def test_over_long_lines_in_any_reads_are_one_error_and_run_nothing(endpoints, seed, reads):
    """issue 16: an over-long or refused line, with commands hidden in it (one where its
    tail would start), fed in ``reads`` pieces anywhere: one error, nothing of it run, the
    next line answered (the detector's server: its state is what the hidden commands set)."""
    rng = np.random.default_rng(seed)
    data, terminated = over_long_line(rng)
    check_over_long(endpoints[2], data, terminated, rng.integers(0, len(data) + 1, reads - 1))


@pytest.mark.parametrize("before", [1, 100, MAX_LINE_BYTES - 10, MAX_LINE_BYTES + 10])
def test_a_silence_inside_an_over_long_line_does_not_run_its_tail(endpoints, before):
    """The link's silence timeout (discard_partial) drops a partial message and the rest of
    its line, and never ends the discarding of a line already refused: a tail arriving
    after the silence is not a command."""
    detector = endpoints[2]
    detector.feed(b"*RST;*CLS\n")
    gain = detector.feed(b"CONF:GAIN?\n")
    line = b"x" * (MAX_LINE_BYTES + 100) + b";CONF:GAIN 7\n"
    assert detector.feed(line[:before]) == b""
    detector.discard_partial()  # 2 s of silence
    detector.feed(line[before:])
    assert detector.feed(b"CONF:GAIN?\n") == gain
    # refused before the silence (-363), or dropped by it (-160): one error, the rest of the
    # line discarded through its terminator either way
    assert [e[:5] for e in _errors(detector)] == [
        b"-363," if before >= MAX_LINE_BYTES else b"-160,"]


@pytest.mark.parametrize("text_before", [0, 2000, MAX_LINE_BYTES - 2])
def test_a_quoted_string_counts_towards_its_lines_limit(text_before):
    """The limit is the line's, text before an unterminated string included: refused once
    the line reaches MAX_LINE_BYTES, whatever the split between text and string."""
    line = b"CONF:SEQ " + b"a" * text_before + b'"' + b"b" * (MAX_LINE_BYTES - text_before)
    with pytest.raises(ProtocolError) as err:
        parse_command(line)
    assert err.value.code == -363 and err.value.discard
    short = line[: MAX_LINE_BYTES - 1]
    assert isinstance(parse_command(short)[0], Incomplete)
