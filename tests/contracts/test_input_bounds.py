"""What hand-made mutants of contracts/ (issue 30) showed untested: the bounds and terms the suite
did not look at, each tested at the bound or against a value computed another way. HDF5 text
strings of exactly their limit, an integer array whose lowest value alone is out of range,
external raw data declared longer than the dataset (H5F_UNLIMITED), a TOML list of exactly its
fewest points, a pattern cache file of exactly its size limit and a Fortran-ordered member."""

from __future__ import annotations

import io
import zipfile

import h5py
import numpy as np
import pytest
from dmdbench.contracts import hdf5_inputs
from dmdbench.contracts.limits import MAX_LINE_BYTES as MAX_LINE
from dmdbench.contracts.patterns import cache
from dmdbench.contracts.protocol import framing
from dmdbench.contracts.strict_toml import Kind, Table, TomlError

pytestmark = pytest.mark.mutation  # found by hand-made mutants (issue 30)


class Refused(Exception):
    pass


def refuse(field, message):
    return Refused(f"{field}: {message}")


# --- contracts/hdf5_inputs.py ---------------------------------------------------------------


@pytest.mark.parametrize("limit", [1, 7, 64])
def test_a_fixed_length_text_at_its_limit(tmp_path, limit):
    """A text of exactly ``max_bytes`` is read; one byte over is refused (attribute and
    scalar dataset alike)."""
    for size, ok in ((limit - 1, True), (limit, True), (limit + 1, False)):
        if size < 1:
            continue
        text = "é" * (size // 2) + "a" * (size % 2)  # UTF-8: size bytes
        assert len(text.encode()) == size
        path = tmp_path / f"t{limit}_{size}.h5"
        with h5py.File(path, "w") as f:
            f.attrs.create("name", np.bytes_(text.encode()))
            f.create_dataset("config", data=np.bytes_(text.encode()))
        with h5py.File(path, "r") as f:
            if ok:
                assert hdf5_inputs.read_text(f, "name", refuse, max_bytes=limit) == text
                assert hdf5_inputs.read_text_dataset(f["config"], "/config", refuse,
                                                     max_bytes=limit) == text
            else:
                with pytest.raises(Refused, match=f"declares {size:,} bytes"):
                    hdf5_inputs.read_text(f, "name", refuse, max_bytes=limit)
                with pytest.raises(Refused, match=f"declares {size:,} bytes"):
                    hdf5_inputs.read_text_dataset(f["config"], "/config", refuse,
                                                  max_bytes=limit)


@pytest.mark.parametrize("dtype", [np.int8, np.uint8, np.int16, np.int32])
@pytest.mark.parametrize("where", [0, 1, 4])
def test_int_array_checks_every_value_not_only_the_highest(dtype, where):
    """Any one value out of range refuses the array, the lowest as well as the highest, as a
    loop over the values says (arrays of several values: min and max differ)."""
    info = np.iinfo(dtype)
    for bad in (int(info.min) - 1, int(info.max) + 1):
        values = np.zeros(5, np.int64)
        values[where] = bad
        values[(where + 2) % 5] = 3 if bad < 0 else -3 if info.min < 0 else 0
        assert not all(info.min <= int(v) <= info.max for v in values)  # the brute force
        with pytest.raises(Refused, match=f"holds {bad}, outside"):
            hdf5_inputs.int_array(values, "f", refuse, dtype)
    lo, hi = max(int(info.min), -5) + 1, min(int(info.max), 100) - 1
    for bad in (lo - 1, hi + 1):
        values = np.array([lo, hi, bad, (lo + hi) // 2])
        with pytest.raises(Refused, match=f"holds {bad}, outside"):
            hdf5_inputs.int_array(values, "f", refuse, dtype, lo, hi)
    assert hdf5_inputs.int_array(np.array([lo, hi, lo]), "f", refuse, dtype, lo, hi).tolist() \
        == [lo, hi, lo]


@pytest.mark.parametrize("offset", [0, 3, 4096])
@pytest.mark.parametrize("declared", ["unlimited", "longer"])
def test_external_data_declared_longer_than_the_dataset(tmp_path, offset, declared):
    """An external segment may declare more than the dataset holds (H5F_UNLIMITED, the usual
    way to write one): the raw file needs offset + the dataset's own bytes, no more."""
    nbytes = 16 * 4
    size = h5py.h5f.UNLIMITED if declared == "unlimited" else nbytes + 1000
    for short_by, ok in ((1, False), (0, True), (-1, True)):
        raw = tmp_path / "raw.bin"
        raw.write_bytes(b"\2" * (offset + nbytes - short_by))
        path = tmp_path / "f.h5"
        with h5py.File(path, "w") as f:
            f.create_dataset("d", shape=(16,), dtype="<i4", external=[("raw.bin", offset, size)])
        with h5py.File(path, "r") as f:
            if ok:
                hdf5_inputs.check_dataset(f["d"], "/d", refuse)
            else:
                with pytest.raises(Refused, match="shorter than its data"):
                    hdf5_inputs.check_dataset(f["d"], "/d", refuse)


# --- contracts/strict_toml.py ---------------------------------------------------------------


@pytest.mark.parametrize("min_count", [1, 2, 3])
def test_points_at_their_fewest(min_count):
    """``points(key, n)`` takes n points or more and refuses n - 1."""
    for count in (min_count - 1, min_count, min_count + 1):
        pts = [[float(i), 2.0 * i] for i in range(count)]
        table = Table({"p": pts}, "", "f.toml", Kind())
        if count >= min_count:
            assert table.points("p", min_count) == tuple((float(i), 2.0 * i)
                                                          for i in range(count))
        else:
            with pytest.raises(TomlError, match=f"at least {min_count}"):
                table.points("p", min_count)


# --- contracts/patterns/cache.py ------------------------------------------------------------


def test_a_cache_file_at_its_size_limit(tmp_path):
    """A file of exactly MAX_FILE_BYTES is read whole; one byte more is refused unread."""
    path = tmp_path / "p.npz"
    for size, ok in ((cache.MAX_FILE_BYTES - 1, True), (cache.MAX_FILE_BYTES, True),
                     (cache.MAX_FILE_BYTES + 1, False)):
        with open(path, "wb") as fh:
            fh.truncate(size)  # sparse: no disk used
        if ok:
            assert len(cache._read_bounded(path)) == size
        else:
            with pytest.raises(ValueError, match="more than a pattern file holds"):
                cache._read_bounded(path)


def _archive(member: str, array: np.ndarray) -> zipfile.ZipFile:
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as z, z.open(member, "w") as fh:
        np.lib.format.write_array(fh, array, allow_pickle=False)
    return zipfile.ZipFile(io.BytesIO(buf.getvalue()))


def test_a_fortran_ordered_member_is_refused():
    """A member whose header says Fortran order holds its data column-major: read as the
    C-order bytes the cache writes it would be another array; refused, while the same array in
    C order reads back equal."""
    dtype, shape = cache._MEMBERS["binary.npy"]
    rng = np.random.default_rng(1)
    array = rng.integers(0, 256, shape, dtype=dtype)
    assert np.array_equal(cache._member(_archive("binary.npy", array), "binary.npy"), array)
    fortran = np.asfortranarray(array)
    assert np.lib.format.header_data_from_array_1_0(fortran)["fortran_order"]
    with pytest.raises(ValueError, match="expected"):
        cache._member(_archive("binary.npy", fortran), "binary.npy")


# --- contracts/protocol/framing.py ----------------------------------------------------------


def _open_quote(text_bytes: int) -> bytes:
    """A line's first ``text_bytes`` bytes: a header, then a string that is never closed."""
    head = b'CONF:NAME "'
    return head + b"q" * (text_bytes - len(head))


@pytest.mark.parametrize("text_bytes", [MAX_LINE - 2, MAX_LINE - 1, MAX_LINE, MAX_LINE + 1])
def test_an_open_string_counts_towards_the_line_as_it_arrives(text_bytes):
    """Inside a string not yet closed the line's limit holds as outside one: below the limit
    the parser waits for more, at the limit it refuses at once (-363), as it does a line
    without a string (tests/test_bounds_at_the_bound.py)."""
    buf = _open_quote(text_bytes)
    assert len(buf) == text_bytes
    plain = b"CONF:NAME " + b"a" * (text_bytes - 10)
    for line in (buf, plain):
        if text_bytes < MAX_LINE:
            assert framing.parse_message(line) == (framing.Incomplete(1), 0)
        else:
            with pytest.raises(framing.ProtocolError) as err:
                framing.parse_message(line)
            assert err.value.code == -363


@pytest.mark.parametrize("text_bytes", [MAX_LINE - 2, MAX_LINE - 1, MAX_LINE, MAX_LINE + 1])
def test_a_string_left_open_at_the_line_end_at_the_limit(text_bytes):
    """A string still open at the line's end: "unterminated string" (-102) when the line is
    within its limit, the limit's error (-363) from ``text_bytes`` = MAX_LINE_BYTES on (the
    terminator not counted, as for a line without a string)."""
    buf = _open_quote(text_bytes) + b"\n"
    with pytest.raises(framing.ProtocolError) as err:
        framing.parse_message(buf)
    assert err.value.code == (-102 if text_bytes < MAX_LINE else -363)
    plain = b"CONF:NAME " + b"a" * (text_bytes - 10) + b"\n"
    if text_bytes < MAX_LINE:
        assert framing.parse_message(plain)[1] == len(plain)
    else:
        with pytest.raises(framing.ProtocolError, match=str(MAX_LINE)):
            framing.parse_message(plain)
