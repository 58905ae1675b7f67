"""Red team, class "trusted input from disk" (issue 28): nothing a file holds is trusted for
being there. Generated members of each kind of bad input, not only the issue's examples:

- pattern cache files corrupted at random, crafted headers, zip bombs, edited arrays with the
  old digest, folders that are links, another user's or writable by others, "off" spelt in
  any case, relative paths;
- text attributes of random bytes (sequence files' format / packing / scene, run files'
  status, config), fixed or variable length, and attributes too long to read;
- integers of random widths and values in /bbox and writer_pid;
- a /bbox with a non-zero fill value.
"""

from __future__ import annotations

import io
import os
import shutil
import tracemalloc
import warnings
import zipfile

import dmdbench.controller.run_file as run_file
import h5py
import numpy as np
import pytest
from dmdbench.contracts import geometry
from dmdbench.contracts.hdf5_inputs import MAX_TEXT_BYTES, int_array, read_text
from dmdbench.contracts.patterns import cache
from dmdbench.controller.run_file import RunFileError, RunWriter, read_run
from dmdbench.sequences import measure
from dmdbench.sequences.sequence_file import (
    Sequence,
    SequenceFileError,
    read_sequence,
    write_sequence,
)
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

FAST = settings(max_examples=20, deadline=None,
                suppress_health_check=[HealthCheck.function_scoped_fixture])

# -- the pattern cache -------------------------------------------------------------------------

_RNG = np.random.default_rng(28)
PATTERNS = (_RNG.integers(0, 2, cache._SHAPE, dtype=np.uint8),
            np.broadcast_to(np.arange(geometry.DMD_COLS, dtype=np.int32), cache._SHAPE).copy())
"""Stand-ins for S1–S3 (the cache keeps whatever it is given): made in no time."""


class Maker:
    def __init__(self):
        self.calls = 0

    def __call__(self, n):
        self.calls += 1
        return PATTERNS[0].copy(), PATTERNS[1].copy()


@pytest.fixture
def cache_in(tmp_path, monkeypatch):
    folder = tmp_path / "cache"
    monkeypatch.setenv(cache.CACHE_ENV, str(folder))
    monkeypatch.delenv("MUTANT_UNDER_TEST", raising=False)
    cache._WARNED.clear()
    return folder


def _cache_file(folder):
    return folder / f"moment-patterns-{cache.key(256)}.npz"


def _same(got):
    np.testing.assert_array_equal(got[0], PATTERNS[0])
    np.testing.assert_array_equal(got[1], PATTERNS[1])


@pytest.fixture(scope="module")
def good_bytes(tmp_path_factory):
    folder = tmp_path_factory.mktemp("good")
    with pytest.MonkeyPatch.context() as mp:  # module scope: no monkeypatch fixture
        mp.setenv(cache.CACHE_ENV, str(folder))
        mp.delenv("MUTANT_UNDER_TEST", raising=False)  # mutmut's runs turn the cache off
        cache.load_or_make(256, Maker())
    return _cache_file(folder).read_bytes()


@settings(max_examples=10, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_a_cache_file_corrupted_anywhere_gives_the_right_patterns(cache_in, good_bytes, data):
    blob = bytearray(good_bytes)
    for _ in range(data.draw(st.integers(1, 8), label="flips")):
        at = data.draw(st.integers(0, len(blob) - 1), label="offset")
        blob[at] ^= data.draw(st.integers(1, 255), label="xor")
    cut = data.draw(st.sampled_from([None, 0, 22, len(blob) // 2, len(blob) - 1]), label="cut")
    cache_in.mkdir(mode=0o700, exist_ok=True)
    _cache_file(cache_in).write_bytes(bytes(blob[:cut]))
    make = Maker()
    _same(cache.load_or_make(256, make))  # never a traceback, never wrong patterns
    _same(cache.load_or_make(256, Maker()))  # and what is there now is good


def _npz(members: dict) -> bytes:
    out = io.BytesIO()
    with zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as archive:
        for name, data in members.items():
            archive.writestr(name, data)
    return out.getvalue()


def _npy(array=None, *, shape=None, dtype=None) -> bytes:
    out = io.BytesIO()
    if array is not None:
        np.lib.format.write_array(out, array)
    else:  # a header alone, declaring what is not there
        header = {"descr": np.dtype(dtype).str, "fortran_order": False, "shape": shape}
        np.lib.format.write_array_header_1_0(out, header)
    return out.getvalue()


def _edited(good_bytes, **arrays) -> bytes:
    """The good file with some arrays replaced and its digest kept (an edit after the write)."""
    with np.load(io.BytesIO(good_bytes)) as data:
        members = {name: data[name] for name in data.files}
    members.update(arrays)
    return _npz({f"{name}.npy": _npy(a) for name, a in members.items()})


def _shifted_s2(good_bytes):
    with np.load(io.BytesIO(good_bytes)) as data:
        packed = data["binary"].copy()
    packed[1] = np.roll(packed[1], 4, axis=1)
    return packed


CRAFTED = {
    "S2 shifted, digest kept": lambda good: _edited(good, binary=_shifted_s2(good)),
    "binary all zero, digest kept": lambda good: _edited(
        good, binary=np.zeros((3, 768, 128), np.uint8)),
    "weights edited, digest kept": lambda good: _edited(
        good, grey_weights=PATTERNS[1] + 1),
    "another version's digest": lambda good: _edited(good, digest=np.array("0" * 64)),
    "a header declaring (10^6, 768, 128)": lambda good: _npz({
        "binary.npy": _npy(shape=(10**6, 768, 128), dtype=np.uint8),
        "grey_weights.npy": _npy(shape=cache._SHAPE, dtype="<i4"),
        "digest.npy": _npy(np.array("0" * 64))}),
    "an object array": lambda good: _npz({
        "binary.npy": _npy(shape=(3, 768, 128), dtype=object),
        "grey_weights.npy": b"", "digest.npy": b""}),
    "a zip bomb": lambda good: _npz({
        "binary.npy": _npy(shape=(3, 768, 128), dtype=np.uint8) + bytes(64 << 20),
        "grey_weights.npy": b"", "digest.npy": b""}),
    "an extra member": lambda good: _npz({"binary.npy": b"", "grey_weights.npy": b"",
                                          "digest.npy": b"", "more.npy": b""}),
    "not a zip": lambda good: b"\x93NUMPY" + bytes(100),
}


@pytest.mark.parametrize("kind", CRAFTED)
def test_a_crafted_or_edited_cache_file_is_made_again_without_allocating(cache_in, good_bytes,
                                                                         kind):
    blob = CRAFTED[kind](good_bytes)
    cache_in.mkdir(mode=0o700)
    _cache_file(cache_in).write_bytes(blob)
    make = Maker()
    tracemalloc.start()
    try:
        got = cache.load_or_make(256, make)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    _same(got)
    assert make.calls == 1, kind
    assert peak < 80 << 20, f"{kind}: {peak / 2**20:.0f} MiB"  # patterns ~13 MB, nothing declared
    assert cache.load_or_make(256, Maker()) is not None and make.calls == 1


def _unsafe(kind, tmp_path):
    target = tmp_path / "elsewhere"
    target.mkdir(mode=0o700)
    folder = tmp_path / "cache"
    if kind == "symlink":
        folder.symlink_to(target)
    elif kind == "group-writable":
        folder.mkdir()
        folder.chmod(0o770)
    elif kind == "world-writable":
        folder.mkdir()
        folder.chmod(0o1777)
    elif kind == "another user's":
        if os.getuid() != 0:
            pytest.skip("only root can give a folder to another user")
        folder.mkdir(mode=0o700)
        os.chown(folder, 4242, 4242)
    elif kind == "a file":
        folder.write_bytes(b"")
    return folder, target


@pytest.mark.parametrize("kind", ["symlink", "group-writable", "world-writable",
                                  "another user's", "a file"])
def test_an_untrustworthy_cache_folder_is_not_used_and_said_once(tmp_path, monkeypatch, kind):
    folder, target = _unsafe(kind, tmp_path)
    monkeypatch.setenv(cache.CACHE_ENV, str(folder))
    monkeypatch.delenv("MUTANT_UNDER_TEST", raising=False)
    cache._WARNED.clear()
    planted = folder / _cache_file(folder).name  # a file someone else could have put there
    real_folder = folder.is_dir() and not folder.is_symlink()
    if real_folder:
        planted.write_bytes(b"planted")
    make = Maker()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        _same(cache.load_or_make(256, make))
        _same(cache.load_or_make(256, make))
    assert make.calls == 2  # computed without it, each time
    said = [w for w in caught if issubclass(w.category, cache.CacheWarning)]
    assert len(said) == 1 and str(folder) in str(said[0].message)
    assert not list(target.glob("moment-patterns-*.npz"))  # nothing written through a link
    if real_folder:
        assert planted.read_bytes() == b"planted"  # nor replaced


@given(word=st.sampled_from(cache.OFF_WORDS).flatmap(
    lambda w: st.tuples(*(st.sampled_from([c.lower(), c.upper()]) for c in w)).map("".join)),
    pad=st.sampled_from(["", " ", "\t"]))
@settings(max_examples=30, deadline=None)
def test_off_in_any_case_turns_the_cache_off_and_makes_no_folder(word, pad):
    old = dict(os.environ)
    try:
        os.environ.pop("MUTANT_UNDER_TEST", None)
        os.environ[cache.CACHE_ENV] = pad + word + pad
        assert cache.cache_dir() is None
        assert not os.path.exists(word)
    finally:
        os.environ.clear()
        os.environ.update(old)


@pytest.mark.parametrize("value", ["cache", "./cache", "~/cache", "OFFF", "../x"])
def test_a_relative_cache_path_is_refused_naming_the_variable(monkeypatch, tmp_path, value):
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv(cache.CACHE_ENV, value)
    monkeypatch.delenv("MUTANT_UNDER_TEST", raising=False)
    with pytest.raises(ValueError, match=cache.CACHE_ENV) as caught:
        cache.load_or_make(256, Maker())
    assert "\n" not in str(caught.value) and not list(tmp_path.iterdir())


def test_a_good_cache_is_read_back_and_written_without_leftovers(cache_in):
    make = Maker()
    _same(cache.load_or_make(256, make))
    _same(cache.load_or_make(256, make))
    assert make.calls == 1
    assert sorted(p.name for p in cache_in.iterdir()) == [_cache_file(cache_in).name]
    assert (cache_in.stat().st_mode & 0o077) == 0  # made for this user only


# -- sequence files -----------------------------------------------------------------------------

def _small_sequence() -> Sequence:
    frames = np.zeros((3, geometry.DMD_ROWS, geometry.DMD_COLS), np.uint8)
    frames[:, 300:340, 400:460] = 1
    packed = geometry.pack_binary(frames)
    bbox = measure.lit_bbox(packed, "alp_binary_topdown")
    truth = measure.truth_centroids(packed, "alp_binary_topdown", bbox)
    return Sequence(packed, "alp_binary_topdown", 45_000, truth, bbox, "[scene]\n", "t")


@pytest.fixture(scope="module")
def sequence_path(tmp_path_factory):
    path = tmp_path_factory.mktemp("seq") / "s.h5"
    write_sequence(path, _small_sequence())
    return path


def _edit_sequence(tmp_path, sequence_path, edit):
    path = tmp_path / "s.h5"
    shutil.copyfile(sequence_path, path)
    with h5py.File(path, "r+") as f:
        edit(f)
    return path


TEXT_FIELDS = {"format": ("attr format", lambda f: f),
               "scene": ("attr scene", lambda f: f),
               "packing": ("/frames attr packing", lambda f: f["frames"])}


@FAST
@given(field=st.sampled_from(sorted(TEXT_FIELDS)), raw=st.binary(min_size=1, max_size=40),
       variable=st.booleans())
def test_random_bytes_in_a_text_attribute_are_read_strictly_or_refused_naming_it(
        tmp_path, sequence_path, field, raw, variable):
    label, node = TEXT_FIELDS[field]
    if variable:  # HDF5 keeps a variable-length string up to its first NUL
        raw = raw.split(b"\0")[0] or b"x"
    dtype = h5py.string_dtype("utf-8") if variable else None
    value = np.array(raw, dtype=dtype) if variable else np.bytes_(raw)

    def edit(f):
        del node(f).attrs[field]
        node(f).attrs.create(field, value, dtype=dtype)

    path = _edit_sequence(tmp_path, sequence_path, edit)
    try:
        seq = read_sequence(path)
    except SequenceFileError as exc:
        assert exc.field == label and "\n" not in str(exc)
        return
    assert field == "scene" and seq.scene == raw.rstrip(b"\0").decode("utf-8")


@pytest.mark.parametrize("variable", [True, False])
def test_a_text_attribute_beyond_the_limit_is_refused_before_it_is_read(tmp_path,
                                                                        sequence_path,
                                                                        variable):
    text = "#" * (MAX_TEXT_BYTES + 8)

    def edit(f):
        del f.attrs["scene"]
        if variable:
            f.attrs["scene"] = text
        else:
            f.attrs.create("scene", np.bytes_(text.encode()))

    if not variable:  # a fixed-length attribute that large needs the dense attribute storage
        path = tmp_path / "s.h5"
        shutil.copyfile(sequence_path, path)
        with h5py.File(path, "r") as src, h5py.File(tmp_path / "big.h5", "w",
                                                   libver="latest") as dst:
            for name in src:
                src.copy(name, dst)
            for key, value in src.attrs.items():
                dst.attrs[key] = value
            edit(dst)
        path = tmp_path / "big.h5"
    else:
        path = _edit_sequence(tmp_path, sequence_path, edit)
    tracemalloc.start()
    try:
        with pytest.raises(SequenceFileError, match="limit") as caught:
            read_sequence(path)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert caught.value.field == "attr scene" and peak < MAX_TEXT_BYTES


@FAST
@given(dtype=st.sampled_from(["<i1", "<i2", "<i4", "<i8", "<u1", "<u2", "<u4", "<u8", "<f8"]),
       value=st.one_of(st.integers(-2**64, 2**64), st.sampled_from([2**31, 2**40, -1, 1025])),
       at=st.tuples(st.integers(0, 2), st.integers(0, 3)))
def test_bbox_values_of_any_width_are_range_checked_before_the_cast(tmp_path, sequence_path,
                                                                    dtype, value, at):
    seq = _small_sequence()
    box = seq.bbox.astype(np.float64 if dtype == "<f8" else np.int64)
    info = np.finfo(dtype) if dtype == "<f8" else np.iinfo(dtype)
    if not info.min <= value <= info.max:
        return  # not representable in this width: nothing to store
    box[at] = value

    def edit(f):
        del f["bbox"]
        f.create_dataset("bbox", data=box.astype(dtype))

    path = _edit_sequence(tmp_path, sequence_path, edit)
    try:
        got = read_sequence(path)
    except SequenceFileError as exc:
        assert exc.field == "/bbox" and "\n" not in str(exc)
        assert str(int(float(np.asarray(value, dtype).item()))) in str(exc) or "lit" in str(exc)
        return
    np.testing.assert_array_equal(got.bbox, box.astype(np.int64))  # exactly what is stored


def test_a_bbox_is_checked_against_a_non_zero_fill_value(tmp_path, sequence_path):
    def refill(f, keep_bbox):
        frames = f["frames"]
        data, chunks, packing = frames[()], frames.chunks, frames.attrs["packing"]
        del f["frames"]
        new = f.create_dataset("frames", shape=data.shape, dtype=np.uint8, chunks=chunks,
                               compression="gzip", fillvalue=0x10)
        new.attrs["packing"] = packing
        for k in range(len(data)):  # only the lit bands stored, as the writer does
            new[k, 288:352] = data[k, 288:352]
        if not keep_bbox:
            del f["bbox"], f["truth"]

    plain = read_sequence(_edit_sequence(tmp_path, sequence_path,
                                         lambda f: refill(f, keep_bbox=False)))
    (tmp_path / "s.h5").unlink()
    try:
        boxed = read_sequence(_edit_sequence(tmp_path, sequence_path,
                                             lambda f: refill(f, keep_bbox=True)))
    except SequenceFileError as exc:
        assert exc.field == "/bbox" and "lit mirrors" in str(exc)
        return
    np.testing.assert_allclose(boxed.truth_centroid_grid, plain.truth_centroid_grid)


# -- run files ----------------------------------------------------------------------------------

def _run_file(path):
    with RunWriter(path, config_toml="[run]\n", patterns_binary=np.zeros((3, 2, 8)),
                   patterns_scale=np.array([1.0, 256.0, 256.0])) as w:
        w.append(intensities=[1.0, 2.0, 3.0])
    return path


@pytest.fixture(scope="module")
def run_path(tmp_path_factory):
    return _run_file(tmp_path_factory.mktemp("run") / "run.h5")


@FAST
@given(field=st.sampled_from(["status", "status_reason", "format", "writer_host", "config"]),
       raw=st.binary(min_size=1, max_size=40), variable=st.booleans())
def test_random_bytes_in_a_run_files_text_are_read_strictly_or_refused_naming_it(
        tmp_path, run_path, field, raw, variable):
    path = tmp_path / "run.h5"
    shutil.copyfile(run_path, path)
    if variable:  # HDF5 keeps a variable-length string up to its first NUL
        raw = raw.split(b"\0")[0] or b"x"
    dtype = h5py.string_dtype("utf-8") if variable else None
    value = np.array(raw, dtype=dtype) if variable else np.bytes_(raw)
    with h5py.File(path, "r+") as f:
        if field == "config":
            del f["config"]
            f.create_dataset("config", data=value, dtype=dtype)
        else:
            del f.attrs[field]
            f.attrs.create(field, value, dtype=dtype)
    label = "/config" if field == "config" else f"attrs.{field}"
    try:
        run = read_run(path)
    except RunFileError as exc:
        assert exc.field == label and "\n" not in str(exc), str(exc)
        return
    text = raw.rstrip(b"\0").decode("utf-8")
    assert (run.config if field == "config" else run.attrs[field]) == text or field == "status"


@FAST
@given(dtype=st.sampled_from(["<i1", "<i2", "<i4", "<i8", "<u1", "<u2", "<u4", "<u8", "<f8",
                              "missing", "text"]),
       value=st.integers(-2**64, 2**64))
def test_a_running_files_writer_pid_is_never_signalled_out_of_range(tmp_path, run_path,
                                                                    monkeypatch, dtype, value):
    path = tmp_path / "run.h5"
    shutil.copyfile(run_path, path)
    with h5py.File(path, "r+") as f:
        f.attrs["status"] = "running"
        del f.attrs["writer_pid"]
        if dtype == "text":
            f.attrs["writer_pid"] = str(value)
        elif dtype != "missing":
            kind = np.finfo(dtype) if dtype == "<f8" else np.iinfo(dtype)
            value = min(max(value, int(kind.min)), int(kind.max))
            f.attrs.create("writer_pid", np.asarray(value).astype(dtype))
    signalled = []

    def kill(pid, sig):
        signalled.append(pid)
        raise ProcessLookupError

    monkeypatch.setattr(run_file.os, "kill", kill)
    run = read_run(path)  # never OverflowError, never a traceback
    assert all(1 <= pid <= run_file.MAX_PID for pid in signalled)
    assert run.status == "aborted" and run.attrs["status_reason"]


def test_int_array_never_wraps_whatever_the_width():
    def error(field, message):
        return ValueError(f"{field}: {message}")

    for dtype in ("<i8", "<u8", "<f8"):
        with pytest.raises(ValueError, match="outside"):
            int_array(np.array([[0, 2**40, 0, 1024]], dtype=dtype), "/bbox", error, np.int32)
    with pytest.raises(ValueError, match="whole"):
        int_array(np.array([0.5, np.nan]), "/bbox", error, np.int32)
    assert int_array(np.array([2**31 - 1], "<u8"), "x", error, np.int32).tolist() == [2**31 - 1]


def test_read_text_refuses_non_text_naming_the_field(tmp_path):
    with h5py.File(tmp_path / "a.h5", "w") as f:
        f.attrs["n"] = 5
        f.attrs["many"] = np.array(["a", "b"], dtype=h5py.string_dtype())
        for name in ("n", "many"):
            with pytest.raises(ValueError, match=f"attr {name}: must be one text string"):
                read_text(f, name, lambda field, msg: ValueError(f"{field}: {msg}"))
        assert read_text(f, "absent", lambda field, msg: ValueError(msg)) is None
