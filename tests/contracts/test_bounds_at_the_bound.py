"""Every bound tested at the bound (issue 30, item 3): at limit − 1, limit and limit + 1, with
hypothesis where a range fits. The protocol's line and block limits (contracts/protocol
/framing.py), contracts/limits.py's check_size and run_samples, the TOML file's size and
nesting, an HDF5 dataset's external raw data with its offset and the readers' integer ranges
(contracts/hdf5_inputs.py), a sweep's points, its journal's lines and its connect deadline.
The median's and the console's bounds are tests/controller/test_median_bounds.py's.

What it expects: each bound at limit − 1, limit, limit + 1: protocol lines (`MAX_LINE_BYTES`,
terminator included, ended or not, a quoted string, fed in reads, replies) and blocks
(`MAX_BLOCK_BYTES`, refused from the header), `check_size` and `run_samples` (hypothesis), a
TOML file's size and nesting, external raw data with its offset, `as_int`/`int_array` at their
ends, a sweep's points, journal lines and connect deadline; the bounds of contracts/limits.py
still untested at the bound are listed there (tests/controller/test_median_bounds.py has the
median's and the console's)
"""

from __future__ import annotations

import math

import h5py
import numpy as np
import pytest
from dmdbench.contracts import hdf5_inputs
from dmdbench.contracts.limits import (
    MAX_BLOCK_BYTES,
    MAX_JOURNAL_LINE_BYTES,
    MAX_LINE_BYTES,
    MAX_SCHEDULER_CONNECT_S,
    MAX_SWEEP_POINTS,
    MAX_TOML_BYTES,
    MAX_TOML_DEPTH,
    LimitError,
    check_size,
    run_samples,
)
from dmdbench.contracts.protocol import framing
from dmdbench.contracts.protocol.framing import Incomplete, ProtocolError
from dmdbench.contracts.strict_toml import Kind, TomlError, parse, read_text
from hypothesis import given, settings
from hypothesis import strategies as st

from tests.paths import REPO_ROOT

# --- protocol lines: MAX_LINE_BYTES counts the terminator --------------------------------------


def line_of(text_bytes: int, head: bytes = b"CONF:NAME ") -> bytes:
    return head + b"a" * (text_bytes - len(head))


@pytest.mark.parametrize("text_bytes", [MAX_LINE_BYTES - 2, MAX_LINE_BYTES - 1])
def test_a_line_up_to_the_limit_with_its_terminator_parses(text_bytes):
    buf = line_of(text_bytes) + b"\n"
    assert len(buf) <= MAX_LINE_BYTES
    commands, consumed = framing.parse_message(buf)
    assert consumed == len(buf) and len(commands) == 1
    assert framing.parse_message(buf[:-1]) == (Incomplete(1), 0)  # not yet ended: wait


@pytest.mark.parametrize("text_bytes", [MAX_LINE_BYTES, MAX_LINE_BYTES + 1])
def test_a_line_one_past_the_limit_is_refused_ended_or_not(text_bytes):
    for buf in (line_of(text_bytes) + b"\n", line_of(text_bytes)):
        with pytest.raises(ProtocolError) as err:
            framing.parse_message(buf)
        assert err.value.code == -363
        assert str(MAX_LINE_BYTES) in err.value.message


@pytest.mark.parametrize("text_bytes,ok", [(MAX_LINE_BYTES - 1, True), (MAX_LINE_BYTES, False)])
def test_a_quoted_string_counts_towards_the_line(text_bytes, ok):
    head = b'CONF:NAME "'
    buf = head + b"q" * (text_bytes - len(head) - 1) + b'"'
    assert len(buf) == text_bytes
    if ok:
        commands, consumed = framing.parse_message(buf + b"\n")
        assert consumed == len(buf) + 1
    else:
        with pytest.raises(ProtocolError) as err:
            framing.parse_message(buf + b"\n")
        assert err.value.code == -363


@pytest.mark.parametrize("text_bytes", [MAX_LINE_BYTES - 1, MAX_LINE_BYTES])
def test_the_verdict_is_the_same_however_the_line_arrives(text_bytes):
    """Fed in reads of 1000 bytes (the buffer growing), a line is refused exactly when it is
    refused whole, and never before its limit is reached."""
    full = line_of(text_bytes) + b"\n"
    verdict = None
    for end in range(1000, len(full) + 1000, 1000):
        try:
            out, consumed = framing.parse_message(full[:end])
        except ProtocolError as exc:
            verdict = "refused"
            assert exc.code == -363 and min(end, len(full)) >= MAX_LINE_BYTES
            break
        if consumed:
            verdict = "parsed"
            break
    assert verdict == ("parsed" if text_bytes < MAX_LINE_BYTES else "refused")


@pytest.mark.parametrize("text_bytes", [MAX_LINE_BYTES - 1, MAX_LINE_BYTES])
def test_a_reply_line_has_the_same_limit(text_bytes):
    buf = b"1," + b"2" * (text_bytes - 2) + b"\n"
    if text_bytes < MAX_LINE_BYTES:
        _, consumed = framing.parse_reply(buf)
        assert consumed == len(buf)
    else:
        with pytest.raises(ProtocolError):
            framing.parse_reply(buf)


# --- protocol blocks: MAX_BLOCK_BYTES ----------------------------------------------------------


@pytest.mark.parametrize("size", [MAX_BLOCK_BYTES - 1, MAX_BLOCK_BYTES])
def test_a_block_up_to_the_limit_is_encoded_and_parsed(size):
    payload = bytes(size)
    block = framing.encode_block(payload)
    got, end = framing.parse_block(block)
    assert got == payload and end == len(block)


def test_a_block_one_past_the_limit_is_refused_at_either_end():
    with pytest.raises(ValueError, match=str(MAX_BLOCK_BYTES)):
        framing.encode_block(bytes(MAX_BLOCK_BYTES + 1))
    digits = str(MAX_BLOCK_BYTES + 1).encode()
    header = b"#" + str(len(digits)).encode() + digits
    with pytest.raises(ProtocolError) as err:
        framing.parse_block(header)  # refused from the header, before the payload arrives
    assert err.value.code == -223
    digits = str(MAX_BLOCK_BYTES).encode()
    header = b"#" + str(len(digits)).encode() + digits
    assert framing.parse_block(header) == Incomplete(MAX_BLOCK_BYTES)  # at it: waits for it


# --- contracts.limits: check_size and run_samples ----------------------------------------------


@settings(max_examples=300, deadline=None)
@given(st.integers(0, 2**70), st.integers(-2, 2))
def test_check_size_at_limit_minus_one_limit_and_plus_one(limit, offset):
    count = limit + offset
    if count <= limit:
        assert check_size("field", count, limit, "things", "fix it") == count
    else:
        with pytest.raises(LimitError) as err:
            check_size("field", count, limit, "things", "fix it")
        assert f"{count:,}" in str(err.value) and f"{limit:,}" in str(err.value)
        assert str(err.value).startswith("field: ") and str(err.value).endswith("fix it")


@settings(max_examples=300, deadline=None)
@given(st.integers(-10**6, 10**20), st.integers(-3, 10**9))
def test_run_samples_is_the_whole_periods_rounded_up(duration_ns, period_ns):
    period = max(period_ns, 1)
    expected = 0 if duration_ns <= 0 else next(
        n for n in (duration_ns // period, duration_ns // period + 1) if n * period >= duration_ns)
    assert run_samples(duration_ns, period_ns) == expected


@pytest.mark.parametrize("duration_ns,period_ns,samples", [
    (45_000 * 7 - 1, 45_000, 7), (45_000 * 7, 45_000, 7), (45_000 * 7 + 1, 45_000, 8),
    (0, 45_000, 0), (1, 45_000, 1), (10**30 + 1, 10**15, 10**15 + 1)])
def test_run_samples_at_a_period_edge(duration_ns, period_ns, samples):
    assert run_samples(duration_ns, period_ns) == samples


# --- TOML files: MAX_TOML_BYTES, MAX_TOML_DEPTH -------------------------------------------------

KIND = Kind(noun="the scene file", what="a scene")


@pytest.mark.parametrize("size,ok", [(MAX_TOML_BYTES - 1, True), (MAX_TOML_BYTES, True),
                                     (MAX_TOML_BYTES + 1, False)])
def test_a_toml_file_at_its_size_limit(tmp_path, size, ok):
    path = tmp_path / "big.toml"
    body = b'a = 1\n#'
    path.write_bytes(body + b"x" * (size - len(body) - 1) + b"\n")
    assert path.stat().st_size == size
    if ok:
        assert parse(read_text(path, KIND), str(path), KIND) == {"a": 1}
    else:
        with pytest.raises(TomlError, match="larger than 16 MiB"):
            read_text(path, KIND)


def nested(levels_of_arrays: int) -> str:
    return "a = " + "[" * levels_of_arrays + "1" + "]" * levels_of_arrays + "\n"


def nested_tables(levels: int) -> str:
    return "[" + ".".join(f"t{i}" for i in range(levels)) + "]\nx = 1\n"


@pytest.mark.parametrize("depth", [MAX_TOML_DEPTH - 1, MAX_TOML_DEPTH, MAX_TOML_DEPTH + 1])
def test_toml_nesting_at_its_limit(depth):
    """The document itself is a level: ``a = [1]`` is 2 deep, ``[t0]`` with a key is 2."""
    for text in (nested(depth - 1), nested_tables(depth - 1)):
        if depth <= MAX_TOML_DEPTH:
            assert parse(text, "f.toml", KIND)
        else:
            with pytest.raises(TomlError, match=f"deeper than {MAX_TOML_DEPTH}"):
                parse(text, "f.toml", KIND)


# --- HDF5 inputs: external raw data with its offset, integer ranges -----------------------------


class Refused(Exception):
    pass


def refuse(field, message):
    return Refused(f"{field}: {message}")


@pytest.mark.parametrize("offset", [0, 1, 4096, 10**6 + 3])
@pytest.mark.parametrize("short_by,ok", [(1, False), (0, True), (-1, True)])
def test_external_raw_data_is_checked_with_its_offset(tmp_path, offset, short_by, ok):
    """The raw file must hold offset + the data's bytes: one byte short is refused (HDF5 would
    read zeros), exactly enough or more is taken."""
    nbytes = 64 * 8
    raw = tmp_path / "raw.bin"
    raw.write_bytes(b"\1" * (offset + nbytes - short_by))
    with h5py.File(tmp_path / "f.h5", "w") as f:
        f.create_dataset("d", shape=(64,), dtype="<i8", external=[("raw.bin", offset, nbytes)])
    with h5py.File(tmp_path / "f.h5", "r") as f:
        if ok:
            hdf5_inputs.check_dataset(f["d"], "/d", refuse)
        else:
            with pytest.raises(Refused, match="shorter than its data"):
                hdf5_inputs.check_dataset(f["d"], "/d", refuse)


@settings(max_examples=200, deadline=None)
@given(st.integers(-2**40, 2**40), st.integers(0, 2**40), st.integers(-1, 1))
def test_as_int_at_both_ends_of_its_range(lo, width, offset):
    hi = lo + width
    for value in (lo + offset, hi + offset):
        if lo <= value <= hi:
            assert hdf5_inputs.as_int(np.int64(value), "f", refuse, lo, hi) == value
        else:
            with pytest.raises(Refused, match=rf"outside \[{lo}, {hi}\]"):
                hdf5_inputs.as_int(np.int64(value), "f", refuse, lo, hi)


@pytest.mark.parametrize("dtype", [np.int8, np.uint8, np.int32, np.int64])
def test_int_array_at_its_dtypes_ends(dtype):
    info = np.iinfo(dtype)
    ends = np.array([int(info.min), int(info.max)], dtype=np.int64 if dtype != np.uint64
                    else np.uint64)
    assert hdf5_inputs.int_array(ends, "f", refuse, dtype).tolist() == [info.min, info.max]
    if dtype != np.int64:
        for bad in (int(info.min) - 1, int(info.max) + 1):
            with pytest.raises(Refused, match="outside"):
                hdf5_inputs.int_array(np.array([bad], dtype=np.int64), "f", refuse, dtype)
    lo, hi = int(info.min) + 5, int(info.max) - 5
    for value, good in ((lo - 1, False), (lo, True), (hi, True), (hi + 1, False)):
        if good:
            hdf5_inputs.int_array(np.array([value]), "f", refuse, dtype, lo, hi)
        else:
            with pytest.raises(Refused):
                hdf5_inputs.int_array(np.array([value]), "f", refuse, dtype, lo, hi)


# --- a sweep: its points, its journal's lines, its connect deadline ---------------------------


def sweep_module():
    from dmdbench.workflows import sweep
    return sweep


@pytest.mark.parametrize("lengths,ok", [
    ([MAX_SWEEP_POINTS - 1, 1, 1, 1, 1, 1], True), ([MAX_SWEEP_POINTS, 1, 1, 1, 1, 1], True),
    ([MAX_SWEEP_POINTS + 1, 1, 1, 1, 1, 1], False), ([1000, 1000, 1, 1, 1, 1], True),
    ([1000, 1000, 1, 1, 1, 2], False), ([1, 1, 1, 1, 1, 0], True)])
def test_a_sweeps_points_at_the_limit(lengths, ok):
    sweep = sweep_module()
    lengths = lengths[:len(sweep.SPEC_KEYS)] + [1] * (len(sweep.SPEC_KEYS) - len(lengths))
    if ok:
        assert sweep.check_sweep_size("s.toml", lengths) == math.prod(lengths)
    else:
        with pytest.raises(ValueError, match=f"{MAX_SWEEP_POINTS:,} points"):
            sweep.check_sweep_size("s.toml", lengths)


@pytest.mark.parametrize("line_bytes", [MAX_JOURNAL_LINE_BYTES - 1, MAX_JOURNAL_LINE_BYTES,
                                        MAX_JOURNAL_LINE_BYTES + 1])
def test_a_journal_line_at_its_limit(tmp_path, line_bytes):
    """A line of at most MAX_JOURNAL_LINE_BYTES (its line end included) is read whole; one
    byte more is read past, never held, and the next line still read."""
    sweep = sweep_module()
    path = tmp_path / "points.jsonl"
    long_line = b"x" * (line_bytes - 1) + b"\n"
    path.write_bytes(long_line + b"next\n")
    with open(path, "rb") as fh:
        lines = list(sweep._journal_lines(fh))
    if line_bytes <= MAX_JOURNAL_LINE_BYTES:
        assert lines == [(long_line, True), (b"next\n", True)]
    else:
        assert lines == [(None, True), (b"next\n", True)]


@pytest.mark.parametrize("seconds,ok", [
    (MAX_SCHEDULER_CONNECT_S - 1e-9, True), (MAX_SCHEDULER_CONNECT_S, True),
    (math.nextafter(MAX_SCHEDULER_CONNECT_S, math.inf), False),
    (MAX_SCHEDULER_CONNECT_S + 1, False), (1e-9, True), (0.0, False), (-1.0, False),
    (math.inf, False), (math.nan, False)])
def test_the_connect_deadline_at_its_bounds(seconds, ok):
    sweep = sweep_module()
    if ok:
        assert sweep.check_connect_timeout(seconds) == seconds
    else:
        with pytest.raises(ValueError):
            sweep.check_connect_timeout(seconds)


def test_this_file_names_every_bound_of_the_protocol_and_files():
    """The bounds this file tests, each at the bound; a new MAX_* in contracts/limits.py shows
    up here until it is tested at its bound (here or in the file the list names)."""
    import dmdbench.contracts.limits as limits
    tested_here = {"MAX_LINE_BYTES", "MAX_BLOCK_BYTES", "MAX_TOML_BYTES", "MAX_TOML_DEPTH",
                   "MAX_SWEEP_POINTS", "MAX_JOURNAL_LINE_BYTES", "MAX_SCHEDULER_CONNECT_S"}
    elsewhere = {"MAX_MEDIAN": "tests/controller/test_median_bounds.py",
                 "MEDIAN_WINDOW_VALUES": "tests/controller/test_median_bounds.py"}
    elsewhere |= {name: "tests/contracts/test_limits_at_the_bound.py" for name in (
        "MAX_BITS", "MAX_PROGRAM_STEPS", "MAX_PROGRAM_UNITS", "MAX_PERIOD_NS", "MAX_PHASE_NS",
        "MAX_SEQUENCE_BYTES", "MAX_SCENE_FRAMES", "MAX_RUN_SAMPLES", "MAX_TRAJECTORY_STEPS",
        "MAX_INPUT_BYTES", "MAX_JITTER_SLOT_FRACTION", "MAX_FETCH_SAMPLES")}
    names = {n for n in dir(limits) if n.startswith("MAX_") or n == "MEDIAN_WINDOW_VALUES"}
    assert names == tested_here | set(elsewhere)
    root = REPO_ROOT
    for name, where in elsewhere.items():
        assert name in (root / where).read_text()


# --- strict TOML numbers: gt, ge, le, inf and the integer widths --------------------------------


def number_verdict(number, value) -> bool:
    try:
        number.check(value, "f.toml", "key", KIND)
    except TomlError:
        return False
    return True


@pytest.mark.parametrize("bound", [0.0, 1.0, -3.5, 45_000.0, 1e12])
def test_number_bounds_at_the_bound(bound):
    from dmdbench.contracts.strict_toml import Number

    below, above = math.nextafter(bound, -math.inf), math.nextafter(bound, math.inf)
    for value, gt, ge, le in ((below, False, False, True), (bound, False, True, True),
                              (above, True, True, False)):
        assert number_verdict(Number(gt=bound), value) is gt
        assert number_verdict(Number(ge=bound), value) is ge
        assert number_verdict(Number(le=bound), value) is le
    if bound.is_integer():
        b = int(bound)
        for value, gt, ge, le in ((b - 1, False, False, True), (b, False, True, True),
                                  (b + 1, True, True, False)):
            assert number_verdict(Number(gt=bound, integer=True), value) is gt
            assert number_verdict(Number(ge=bound, integer=True), value) is ge
            assert number_verdict(Number(le=bound, integer=True), value) is le


def test_inf_keeps_its_sign_without_a_lower_bound():
    """``inf = True`` takes +inf only: -inf is refused even where no bound would refuse it."""
    from dmdbench.contracts.strict_toml import Number

    assert number_verdict(Number(inf=True), math.inf)
    assert not number_verdict(Number(inf=True), -math.inf)
    assert not number_verdict(Number(inf=True), math.nan)
    assert not number_verdict(Number(), math.inf)
    assert not number_verdict(Number(le=5.0, inf=True), math.inf)  # a bound still applies
    assert parse("x = -inf\n", "f.toml", KIND)["x"] == -math.inf  # tomllib reads it signed


@pytest.mark.parametrize("bits,ok", [(62, True), (63, True), (64, False)])
def test_an_integer_key_at_its_width(bits, ok):
    from dmdbench.contracts.strict_toml import Number

    for value in (2**bits - 1, -(2**bits - 1)):
        assert number_verdict(Number(integer=True), value) is ok


@pytest.mark.parametrize("bits,ok", [(999, True), (1000, True), (1001, False)])
def test_an_integer_given_for_a_float_at_its_width(bits, ok):
    from dmdbench.contracts.strict_toml import Number

    assert number_verdict(Number(), 2**bits - 1) is ok


# --- protocol texts: a command's label (80 characters), an error's text (400) -------------------


@pytest.mark.parametrize("length", [79, 80, 81, 200])
def test_a_commands_label_is_cut_at_80_characters(length):
    from dmdbench.contracts.protocol.framing import Command

    arg = "x" * (length - len("CONF:NAME? "))
    label = Command("CONF:NAME", True, (arg,)).label()
    full = f"CONF:NAME? {arg}"
    assert len(full) == length and label == full[:80]
    assert Command("SEQ:FRAME", False, ("3",), b"abc").label() == "SEQ:FRAME 3,#<3 bytes>"
    assert Command("*RST", False).label() == "*RST"
    assert Command("SEQ:FRAME", False, (), b"").label() == "SEQ:FRAME #<0 bytes>"


@pytest.mark.parametrize("extra", [-1, 0, 1, 300])
def test_an_errors_text_is_cut_at_400_characters(extra):
    from dmdbench.contracts.protocol.spec import error_text

    head = error_text(-222) + "; "
    message = "m" * (400 - len(head) + extra)
    detail = framing.error_detail(-222, message)
    assert detail == (head + message)[:400] and len(detail) == min(400, len(head + message))
    assert framing.error_detail(-222, "") == error_text(-222)  # no "; " without a message
    assert framing.error_detail(-222, 'a "b"\nc 5 µs') == error_text(-222) + "; a 'b' c 5 us"
    assert framing.parse_error(framing.encode_error(-222, 'say "x"')) == \
        framing.ErrorReply(-222, error_text(-222) + "; say 'x'")


def test_a_reply_line_is_ascii_with_its_terminator():
    assert framing.encode_line("45 µs") == b"45 ?s\n"
    assert framing.encode_line("") == b"\n"
    assert framing.encode_line("1,2") == b"1,2\n"


@pytest.mark.parametrize("buf,start,after", [(b"abc\ndef", 0, 4), (b"abc\ndef", 3, 4),
                                             (b"abc\ndef", 4, 7), (b"abc", 0, 3),
                                             (b"\n", 0, 1), (b"a\n\n", 2, 3)])
def test_a_refused_line_is_dropped_through_its_line_end(buf, start, after):
    """consumed = the bytes through the next line end at or after ``start``; without one,
    the whole buffer, and the rest of the line discarded as it arrives."""
    assert framing._skip_line(buf, start) == after
    with pytest.raises(ProtocolError) as err:
        framing._refuse(buf, start, -102, "bad")
    assert err.value.consumed == after
    assert err.value.discard == (b"\n" not in buf[start:])
    assert (err.value.code, err.value.message) == (-102, "bad")


@pytest.mark.parametrize("pending", [MAX_LINE_BYTES - 2, MAX_LINE_BYTES - 1, MAX_LINE_BYTES])
def test_a_bad_unit_waits_for_its_line_end_only_below_the_limit(pending):
    """_bad: Incomplete while the line has no end and is shorter than MAX_LINE_BYTES; at the
    limit refused at once, the rest discarded."""
    buf = b"x" * pending
    if pending < MAX_LINE_BYTES:
        assert framing._bad(buf, 0, -102, "bad", 0) == Incomplete(1)
    else:
        with pytest.raises(ProtocolError) as err:
            framing._bad(buf, 0, -102, "bad", 0)
        assert err.value.consumed == pending and err.value.discard
    ended = buf + b"\n"  # its end here: refused through it whatever its length
    with pytest.raises(ProtocolError) as err:
        framing._bad(ended, 0, -102, "bad", 0)
    assert err.value.consumed == pending + 1 and not err.value.discard
