"""The wire protocol: framing, CRC, garbage handling, the server endpoint, spec ↔ docs."""

from __future__ import annotations

import re
import zlib

import numpy as np
import pytest
from dmdbench.bench.instruments.emulated import emulated_devices
from dmdbench.bench.instruments.world import EmulatedWorld
from dmdbench.bench.serve.endpoint import Endpoint
from dmdbench.bench.serve.handlers import COMMON, HANDLERS
from dmdbench.contracts.ports import SampleBlock
from dmdbench.contracts.protocol import (
    COMMANDS,
    KINDS,
    MAX_LINE_BYTES,
    PROTOCOL_VERSION,
    Block,
    Command,
    ErrorReply,
    Incomplete,
    Line,
    ProtocolError,
    Reply,
    canonical,
    commands_of,
    encode_block,
    encode_command,
    encode_error,
    pack_samples,
    parse_command,
    parse_error,
    parse_message,
    parse_reply,
    unpack_samples,
)
from hypothesis import given, settings
from hypothesis import strategies as st

from tests.paths import REPO_ROOT

DOCS = REPO_ROOT / "docs" / "protocol.md"
PAYLOADS = [b"", b"x", b"\n\n#12\n", bytes(range(256)) * 3, b"#9" + b"\xff" * 1000]


@pytest.mark.parametrize("payload", PAYLOADS, ids=lambda p: f"{len(p)}B")
def test_block_round_trip_as_command_and_as_reply(payload):
    wire = encode_command("SEQ:FRAME", (3, 0, 8, 1, 8, "uint8"), payload)
    command, used = parse_command(wire + b"*IDN?\n")
    assert used == len(wire)
    assert command == Command("SEQ:FRAME", False, ("3", "0", "8", "1", "8", "uint8"), payload)
    reply, used = parse_reply(encode_block(payload) + b"\n")
    assert reply.units == (Block(payload),) and used == len(encode_block(payload)) + 1


@pytest.mark.parametrize("payload", PAYLOADS, ids=lambda p: f"{len(p)}B")
def test_a_block_in_a_compound_message_and_reply(payload):
    wire = encode_command("PAT:LOAD", (), payload, then=("*OPC?", ":SYST:ERR?"))
    commands, used = parse_message(wire)
    assert used == len(wire) and [c.name for c in commands] == ["PAT:LOAD", "*OPC?", "SYST:ERR?"]
    assert commands[0].block == payload and commands[2].absolute
    reply, _ = parse_reply(encode_block(payload) + b';1;0,"No error"\n')
    assert reply.units == (Block(payload), Line("1"), Line('0,"No error"'))


def test_a_block_is_its_header_and_payload_with_nothing_after_it():
    assert encode_block(b"hello") == b"#15hello"
    assert encode_block(b"") == b"#10"
    assert parse_command(b"PAT:LOAD #15hello\n")[0].block == b"hello"
    with pytest.raises(ProtocolError) as info:
        parse_command(b"PAT:LOAD #15helloAF14CAA\n")  # v1's CRC after the block
    assert info.value.code == -102


def test_every_prefix_of_a_message_is_incomplete():
    for wire, parse in ((encode_command("PAT:LOAD", (), b"abc\ndef"), parse_command),
                        (encode_command("CONF:TIM", (45000, 0, 1)), parse_command),
                        (encode_block(b"abc\n#1") + b"\n", parse_reply),
                        (b'-113,"Undefined; header"\n', parse_reply)):
        for cut in range(len(wire)):
            result, used = parse(wire[:cut])
            assert isinstance(result, Incomplete) and result.need >= 1 and used == 0
        assert not isinstance(parse(wire)[0], Incomplete)


@pytest.mark.parametrize("garbage", [
    b"\xff\xfe\x00\n", b"#9999999999\n", b"#0\n", b"#x12\n", b"#15hello!\n", b"FOO BAR,,\n",
    b"CONF:TIM 1,,2\n", b"::\n", b"*\n", b"A" * 5000, b"#15helloXXXXXXXX\n",
    b"#15hello%08X!" % zlib.crc32(b"hello"), b'X "unterminated\n', b";;\n",
])
def test_garbage_is_a_protocol_error_not_a_crash(garbage):
    for parse in (parse_command, parse_reply):
        try:
            result, used = parse(garbage)
        except ProtocolError as exc:
            assert 0 < exc.consumed <= len(garbage) and exc.code < 0
        else:
            assert isinstance(result, Incomplete | Command | Reply | type(None))
            assert 0 <= used <= len(garbage)


def test_oversized_block_is_refused_before_it_arrives():
    with pytest.raises(ProtocolError) as info:
        parse_command(b"PAT:LOAD #9999999999")
    assert info.value.code == -223


def test_error_queue_entries_parse():
    assert parse_error(encode_error(-113, 'no "FOO"; here')) == \
        ErrorReply(-113, "Undefined header; no 'FOO'; here")
    with pytest.raises(ProtocolError):
        parse_error("ERR nonsense")


def test_headers_are_case_insensitive_and_empty_lines_ignored():
    assert parse_command(b"conf:tim? \r\n")[0] == Command("CONF:TIM", True)
    assert parse_command(b":conf:tim?\n")[0] == Command("CONF:TIM", True, absolute=True)
    assert parse_command(b"   \n") == (None, 4)


@pytest.mark.parametrize("spelling", ["SYST:ERR?", "SYSTem:ERRor?", "syst:err:next?",
                                      ":SYSTEM:ERROR:NEXT?", "System:Error?"])
def test_long_and_short_forms_are_one_header(spelling):
    assert canonical(spelling) == "SYST:ERR?"


def test_quoted_strings_hold_separators():
    (command,), _ = parse_message(b'CONF:SEQ "a;b,#c"\n')
    assert command.args == ('"a;b,#c"',)


def _check_parse(parse, data: bytes) -> None:
    """The fuzzing invariant: an answer or a ProtocolError that makes progress; nothing else."""
    try:
        result, used = parse(data)
    except ProtocolError as exc:
        assert 0 < exc.consumed <= len(data)
        return
    if isinstance(result, Incomplete):
        assert used == 0 and result.need >= 1
    else:
        assert 0 < used <= len(data)


_MESSAGES = [encode_command("SEQ:FRAME", (0, 1, 8, 2, 8, "uint8"), b"\x00" * 16),
             encode_command("CONF:TIM", (45000, 0)), encode_block(b"abc") + b"\n",
             b'-222,"Data out of range"\n', b"FETC? 10,0;:FETC:CRC? 10,0\n"]


@st.composite
def mutated(draw):
    """Valid messages with bytes flipped, inserted or cut: the garbage a noisy line makes."""
    data = bytearray(b"".join(draw(st.lists(st.sampled_from(_MESSAGES), min_size=1,
                                            max_size=3))))
    for _ in range(draw(st.integers(0, 4))):
        i = draw(st.integers(0, len(data)))
        op = draw(st.sampled_from(["flip", "insert", "cut"]))
        if op == "flip" and i < len(data):
            data[i] ^= draw(st.integers(1, 255))
        elif op == "insert":
            data[i:i] = draw(st.binary(min_size=1, max_size=4))
        else:
            del data[i:]
    return bytes(data)


@settings(max_examples=2000, deadline=None)
@given(st.binary(max_size=300))
def test_fuzz_parsers_on_random_bytes(data):
    _check_parse(parse_command, data)
    _check_parse(parse_reply, data)


@settings(max_examples=2000, deadline=None)
@given(mutated())
def test_fuzz_parsers_on_mutated_messages(data):
    _check_parse(parse_command, data)
    _check_parse(parse_reply, data)


@pytest.fixture(scope="module")
def endpoints():
    world = EmulatedWorld(backend="numpy")
    return {d.kind: Endpoint(d) for d in emulated_devices(world)}


@settings(max_examples=300, deadline=None)
@given(chunks=st.lists(st.one_of(st.binary(max_size=40), mutated()), max_size=6))
def test_fuzz_endpoint_stream_never_raises(endpoints, chunks):
    for endpoint in endpoints.values():
        endpoint.reset_stream()
        for chunk in chunks:
            reply = endpoint.feed(chunk)
            assert isinstance(reply, bytes)
        endpoint.discard_partial()  # what the link does after a silence
        assert endpoint.feed(b"\n*IDN?\n").endswith(
            b"-emulator,000001,0.1.0 protocol=%d\n" % PROTOCOL_VERSION)


def test_commands_are_silent_queries_answer_errors_are_queued(endpoints):
    ep = endpoints["pattern_dmd"]
    ep.feed(b"*CLS\n")
    replies = ep.feed(b"CONF:TIM 7000,300\nCONF:TIM?\nBOGUS\n\xff\nSYST:ERR?\nSYST:ERR?\n"
                      b"SYST:ERR?\n")
    lines = replies.decode().splitlines()
    assert lines[0] == "7000,300"
    assert lines[1].startswith("-113,") and lines[2].startswith("-102,")
    assert lines[3] == '0,"No error"'


def test_the_ieee_488_2_status_model(endpoints):
    ep = endpoints["detector"]
    assert ep.feed(b"*CLS;*ESR?;*STB?\n") == b"0;0\n"
    assert ep.feed(b"BOGUS;*STB?\n") == b"4\n"  # bit 2: the error queue holds an entry
    assert ep.feed(b"*ESE 32;*ESE?;*STB?\n") == b"32;36\n"  # ESB: a command error, enabled
    assert ep.feed(b"*SRE 32;*SRE?;*STB?\n") == b"32;100\n"  # MSS follows
    assert ep.feed(b"*ESR?;*ESR?\n") == b"32;0\n"  # read clears
    assert ep.feed(b"CONF:GAIN -1;*ESR?\n") == b"16\n"  # execution error
    assert ep.feed(b"*OPC;*ESR?;*OPC?;*TST?;*WAI\n") == b"1;1;0\n"
    assert ep.feed(b"*CLS;*ESE 0;*SRE 0;*STB?\n") == b"0\n"


def test_compounds_follow_the_scpi_path_and_numbers_take_scpi_forms(endpoints):
    ep = endpoints["detector"]
    ep.feed(b"*RST;*CLS\n")
    assert ep.feed(b"CONF:SAMP 45e3;GAIN 2.5;:CONF:SAMP?;GAIN?;:SYST:ERR?\n") == \
        b'45000;2.5;0,"No error"\n'
    assert ep.feed(b"configure:sampling +0.0E0;:CONFigure:SAMPle?\n") == b"0\n"
    assert ep.feed(b"CONF:SAMP 4.5;:SYST:ERR?\n").startswith(b"-104,")
    ep.feed(b"*RST;*CLS\n")


def test_a_line_over_the_limit_is_one_error_however_many_reads_it_spans(endpoints):
    ep = endpoints["projector"]
    ep.feed(b"*CLS\n")
    for _ in range(5):
        assert ep.feed(b"X" * MAX_LINE_BYTES) == b""
    assert ep.feed(b"#;*IDN?\n*ESR?\n") == b"8\n"  # one -363 (device error); no *IDN? reply
    assert ep.feed(b"SYST:ERR?;SYST:ERR?\n").split(b";")[0].startswith(b"-363,")
    assert ep.feed(b"SYST:ERR?\n") == b'0,"No error"\n'
    assert ep.feed(b"PAT:LOAD #9123456789" + b"x" * 9000) == b""  # refused block header
    assert ep.feed(b"yy\n*OPC?;:SYST:ERR?;:SYST:ERR?\n").startswith(b"1;-223,")


def test_endpoint_discards_a_partial_message(endpoints):
    ep = endpoints["projector"]
    ep.feed(b"*CLS\nSEQ:FRAME 0,0,0,1,8,uint8,#18abc")
    assert ep.pending()
    ep.discard_partial()
    assert ep.pending()  # the rest of that line, should it come, is discarded too
    assert ep.feed(b"defgh;*CLS\nSYST:ERR?\n").startswith(b"-160,")
    assert not ep.pending()


def test_sample_payload_round_trip():
    block = SampleBlock(np.array([1.5, -0.0, np.inf]), np.array([3, 0, 1], np.uint8),
                        np.array([-5, 0, 2**53 - 1], np.int64), np.array([0, 1, 0], bool), True)
    payload = pack_samples(block, 7)
    a = np.frombuffer(payload, "<f8")  # what query_binary_values(datatype="d") gives
    assert list(a[:3]) == [3, 7, 1] and a[3:].reshape(4, 3)[2].tolist() == [-5, 0, 2**53 - 1]
    back, start = unpack_samples(payload)
    assert start == 7 and back.last
    for field in ("values", "markers", "t_ns", "saturated"):
        assert np.asarray(getattr(back, field)).tobytes() == \
            np.asarray(getattr(block, field)).tobytes()
    with pytest.raises(ProtocolError):
        unpack_samples(pack_samples(block, 7)[:-1])


def test_spec_handlers_and_docs_agree():
    docs = DOCS.read_text()
    built_in = set(Endpoint(emulated_devices(EmulatedWorld(backend="numpy"))[0]).handlers)
    for kind in KINDS:
        served = {canonical(n) for n in set(COMMON) | set(HANDLERS[kind])}
        served |= {n for n in built_in if n.startswith("*") or n == "SYST:ERR?"}
        assert served == {canonical(c.name) for c in commands_of(kind)}, kind
    for spec in COMMANDS:
        assert f"`{spec.name}`" in docs, spec.name
        assert not spec.idempotent or spec.query
    assert re.search(rf"version {PROTOCOL_VERSION}\b", docs)
