"""contracts.hdf5_inputs.read_text bounds a variable-length text attribute from the object's
own header (its heap id: length, collection, index, confirmed against that collection), so a
large file is not scanned; where the header does not hold it (dense attribute storage), the
scan of the file's heap bounds it as before.

What it expects: for attributes of a file larger than the text limit (so that its size alone
does not bound them), of several lengths and beside other attributes, the header's length is
the string's own length (len of the text written), found without scanning the file; an
attribute beyond the limit is refused before it is read, from the header alone; with dense
attribute storage (20 attributes, libver latest) the text is read through the scan; a heap
id whose collection does not hold an object of that length is not taken.
"""

from __future__ import annotations

import h5py
import numpy as np
import pytest
from dmdbench.contracts import hdf5_inputs
from dmdbench.contracts.hdf5_inputs import MAX_TEXT_BYTES, read_text


class Refused(Exception):
    def __init__(self, field, message):
        super().__init__(f"{field}: {message}")


def _large(path, attrs: dict, **file_options):
    """A file larger than MAX_TEXT_BYTES (an uncompressed dataset), ``attrs`` on it."""
    with h5py.File(path, "w", **file_options) as f:
        ds = f.create_dataset("frames", shape=(MAX_TEXT_BYTES + (1 << 20),), dtype=np.uint8)
        ds[-1] = 1  # written: the file holds the whole dataset
        for key, value in attrs.items():
            ds.attrs[key] = value
    return path


@pytest.fixture
def no_scan(monkeypatch):
    def refuse(*args):
        raise AssertionError("the file was scanned")

    monkeypatch.setattr(hdf5_inputs, "_find_all", refuse)


@pytest.mark.parametrize("length", [1, 7, 18, 255, 4096, 100_000])
def test_a_text_attribute_of_a_large_file_is_bounded_from_its_header(tmp_path, no_scan,
                                                                     length):
    text = "abcdefghij" * (length // 10) + "z" * (length % 10)
    path = _large(tmp_path / "f.h5", {"before": "x" * 33, "packing": text, "n": 3,
                                      "after": "y"})
    with h5py.File(path) as f:
        assert f.id.get_filesize() > MAX_TEXT_BYTES
        assert hdf5_inputs._header_string_size(f["frames"], "packing") == len(text)
        assert read_text(f["frames"], "packing", Refused) == text
        assert read_text(f["frames"], "after", Refused) == "y"


def test_a_text_beyond_the_limit_is_refused_from_the_header(tmp_path, no_scan):
    path = _large(tmp_path / "f.h5", {"scene": "#" * (MAX_TEXT_BYTES + 8)})
    with h5py.File(path) as f, pytest.raises(Refused, match="more than the limit"):
        read_text(f["frames"], "scene", Refused)


def test_dense_attribute_storage_is_bounded_by_the_scan(tmp_path, monkeypatch):
    attrs = {f"a{i:02d}": f"value {i}" for i in range(20)}
    path = _large(tmp_path / "f.h5", attrs, libver="latest")
    scanned = []
    real = hdf5_inputs._find_all

    def counted(*args):
        scanned.append(args)
        return real(*args)

    monkeypatch.setattr(hdf5_inputs, "_find_all", counted)
    hdf5_inputs._large_heap_objects.cache_clear()
    with h5py.File(path) as f:
        assert hdf5_inputs._header_string_size(f["frames"], "a07") is None
        assert read_text(f["frames"], "a07", Refused) == "value 7"
    assert scanned


@pytest.mark.parametrize("held", [set(), {(999, 1), (5, 7)}])
def test_a_heap_id_not_confirmed_by_its_collection_is_not_taken(tmp_path, monkeypatch, held):
    """A collection holding no object, or only objects of other lengths or indices than
    the heap id's (5 bytes at index 7, 999 at 1, for "uint8" at index 1): not taken."""
    path = _large(tmp_path / "f.h5", {"packing": "uint8"})
    monkeypatch.setattr(hdf5_inputs, "_heap_sizes", lambda fd, at, size: held)
    with h5py.File(path) as f:
        assert hdf5_inputs._header_string_size(f["frames"], "packing") is None
        assert read_text(f["frames"], "packing", Refused) == "uint8"  # through the scan
