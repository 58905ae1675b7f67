"""HDF5 features that can hide a file's data, checked before a reader takes a dataset.

HDF5 reads some datasets as fill values, or fails with an opaque message, when what they
point at is not there: a virtual dataset whose source file or dataset is missing reads as
zeros (a sequence of dark frames); raw data kept in external files reads as zeros where the
files are short or missing; an external link leads into another file; a soft link may lead
nowhere or back to itself ("too many links"); a dataset compressed with a filter this HDF5
lacks fails with "can't open directory .../plugin". ``get_checked`` resolves what can be
resolved (a soft link to a dataset in the same file, a virtual dataset whose sources are all
there, a filter that the optional ``hdf5plugin`` package provides) and refuses the rest with
``error(field, message)``, the message naming what is missing and the fix.

The sequence reader (sequences.sequence_file) and the run-file reader (controller.run_file)
take every dataset through it.

Nothing a file holds is trusted for being there: ``read_text`` reads a text attribute (or a
scalar string dataset) with its size bounded before HDF5 allocates it and its bytes decoded
strictly as UTF-8 (``decode_text``, which the sweep journal's lines use too); ``as_int`` and
``int_array`` range-check integers before any cast (no wrap-around to int32, no
OverflowError); ``unstored_reads_lit`` says when chunks never written read as light (a
non-zero fill value), so a reader checks a /bbox against them too. ``open_failure`` words
HDF5's refusal to open a file (in use by another writer, truncated, damaged) with its fix.
"""

from __future__ import annotations

import functools
import os
import re
import struct
from collections.abc import Callable
from pathlib import Path

import h5py
import numpy as np
from dmdbench.contracts.limits import MAX_TOML_BYTES

Refuse = Callable[[str, str], Exception]
"""``error(field, message)``: the reader's own exception (it names the file)."""

_REWRITE = "or write the file again with its data in it (h5repack, h5copy)"


def get_checked(f: h5py.File, name: str, error: Refuse):
    """The object at ``name`` (a path in ``f`` without the leading /), or None when absent;
    a dataset is checked readable (``check_dataset``). Raises ``error`` for a link that
    leaves the file or leads nowhere."""
    node, field = f, ""
    for part in name.strip("/").split("/"):
        field += "/" + part
        link = node.get(part, getlink=True) if isinstance(node, h5py.Group) else None
        if link is None:
            return None
        if isinstance(link, h5py.ExternalLink):
            raise error(field, f"is an external link to {link.filename}:{link.path}; dmdbench "
                               "reads only data stored in the file itself: copy it in "
                               f"{_REWRITE}")
        try:
            node = node.get(part)
        except (KeyError, RuntimeError, OSError) as exc:  # a loop: "too many links"
            target = link.path if isinstance(link, h5py.SoftLink) else part
            raise error(field, f"is a soft link to {target} that cannot be followed "
                               f"({_reason(exc)}); point it at a dataset, {_REWRITE}") from None
        if node is None:
            target = link.path if isinstance(link, h5py.SoftLink) else part
            raise error(field, f"is a soft link to {target}, which does not exist; point it "
                               f"at a dataset, {_REWRITE}")
    if isinstance(node, h5py.Dataset):
        check_dataset(node, field, error)
    return node


def check_dataset(ds: h5py.Dataset, field: str, error: Refuse) -> None:
    """Refuse a dataset whose data HDF5 would fill in or fail to decode: a virtual dataset
    with a missing source, external raw data missing or short, a filter not available."""
    if ds.is_virtual:
        for source in ds.virtual_sources():
            _check_source(ds.file, source.file_name, source.dset_name, field, error)
    for file_name, offset, size in ds.external or ():
        path = _find(ds.file, file_name.decode() if isinstance(file_name, bytes) else file_name)
        wanted = min(size, ds.size * ds.dtype.itemsize)
        if path is None or os.path.getsize(path) < offset + wanted:
            why = "is missing" if path is None else "is shorter than its data"
            raise error(field, f"keeps its data in the external file {file_name!s}, which "
                               f"{why} (HDF5 would read zeros): put it next to the file, "
                               f"{_REWRITE}")
    plist = ds.id.get_create_plist()
    for i in range(plist.get_nfilters()):
        code, _flags, _values, name = plist.get_filter(i)
        if not _filter_available(code):
            label = name.decode(errors="replace") if isinstance(name, bytes) else str(name)
            raise error(field, f"is compressed with the HDF5 filter {label!r} (id {code}), "
                               "which this HDF5 cannot decode: pip install hdf5plugin, or "
                               "write it again with gzip (h5repack -f GZIP=4)")


def _check_source(f: h5py.File, file_name: str, dset_name: str, field: str,
                  error: Refuse) -> None:
    """One source of a virtual dataset must exist, with its dataset."""
    if file_name == ".":
        if not isinstance(f.get(dset_name), h5py.Dataset):
            raise error(field, f"is a virtual dataset whose source {dset_name} is not in the "
                               f"file (HDF5 would read fill values): {_REWRITE}")
        return
    path = _find(f, file_name)
    missing = path is None
    if not missing:
        try:
            with h5py.File(path, "r") as src:
                missing = not isinstance(src.get(dset_name), h5py.Dataset)
        except OSError:
            missing = True
    if missing:
        where = "is missing" if path is None else f"has no dataset {dset_name}"
        raise error(field, f"is a virtual dataset whose source file {file_name} {where} "
                           "(HDF5 would read fill values: dark frames); put the source next "
                           f"to the file, {_REWRITE}")


def _find(f: h5py.File, file_name: str) -> Path | None:
    """Where HDF5 looks for a file a dataset names: as given (absolute, or from the working
    directory), or next to the file that names it."""
    given = Path(file_name)
    for path in (given, Path(f.filename).parent / given):
        if path.is_file():
            return path
    return None


def _filter_available(code: int) -> bool:
    if h5py.h5z.filter_avail(code):
        return True
    try:  # the optional package of the common third-party filters registers them on import
        import hdf5plugin  # noqa: F401
    except ImportError:
        return False
    return bool(h5py.h5z.filter_avail(code))


def _reason(exc: Exception) -> str:
    text = str(exc)
    return "it leads back to itself" if "too many links" in text else text


# -- text: bounded before it is read, decoded strictly ------------------------------------------

MAX_TEXT_BYTES = MAX_TOML_BYTES
"""Largest text attribute or string dataset read (a scene's or a run's TOML text)."""


def decode_text(raw: bytes, field: str, error: Refuse) -> str:
    """``raw`` as UTF-8, strictly; ``error(field, ...)`` naming the first bad byte."""
    try:
        return bytes(raw).decode("utf-8")
    except UnicodeDecodeError as exc:
        bad = raw[exc.start:exc.start + 1].hex()
        raise error(field, f"is not UTF-8 text (byte 0x{bad} at offset {exc.start}): write "
                           "it again as UTF-8") from None


def read_text(node, name: str, error: Refuse, *, field: str | None = None,
              max_bytes: int = MAX_TEXT_BYTES) -> str | None:
    """The text attribute ``name`` of ``node`` (a file, group or dataset), None when absent;
    its size is checked from what the file declares (a fixed-length string's storage, a
    variable-length one's global heap) before HDF5 reads it, and its bytes are decoded
    strictly. ``error(field, message)`` for anything else (not text, not one string, too
    long, not UTF-8); ``field`` defaults to ``attr <name>``."""
    field = field or f"attr {name}"
    if name not in node.attrs:
        return None
    attr = node.attrs.get_id(name)
    raw = _read_string(attr.get_type(), attr.shape, node.file, field, error, max_bytes,
                       lambda out, mtype: attr.read(out, mtype=mtype), name, list(node.attrs),
                       node=node)
    return decode_text(raw, field, error)


def read_text_dataset(ds: h5py.Dataset, field: str, error: Refuse, *,
                      max_bytes: int = MAX_TEXT_BYTES) -> str:
    """A scalar string dataset (a run's /config) as ``read_text`` reads an attribute."""
    raw = _read_string(ds.id.get_type(), ds.shape, ds.file, field, error, max_bytes,
                       lambda out, mtype: ds.id.read(h5py.h5s.ALL, h5py.h5s.ALL, out,
                                                     mtype=mtype))
    return decode_text(raw, field, error)


def _read_string(htype, shape, f: h5py.File, field: str, error: Refuse, max_bytes: int,
                 read, name: str | None = None, names=(), node=None) -> bytes:
    """The bytes of one string (shape () or (1,)), fixed or variable length, bounded first
    (an attribute ``name`` of ``node`` from its own header, where it is found there)."""
    if not isinstance(htype, h5py.h5t.TypeStringID) or tuple(shape) not in ((), (1,)):
        raise error(field, f"must be one text string, got {_describe(htype, shape)}; write it "
                           "as a string")
    variable = htype.is_variable_str()
    size = htype.get_size()
    if variable:
        size = _header_string_size(node, name) if node is not None else None
        size = vlen_bound(f, name, names, max_bytes) if size is None else size
    if size > max_bytes:
        what = "holds a variable-length string of" if variable else "declares"
        raise error(field, f"{what} {size:,} bytes, more than the limit of {max_bytes:,} for "
                           "a text field: write it shorter (a TOML text is at most "
                           f"{MAX_TOML_BYTES >> 20} MiB)")
    if variable:
        out = np.empty(shape, dtype=object)
        read(out, h5py.h5t.py_create(h5py.string_dtype("ascii")))  # bytes, not decoded
    else:
        out = np.empty(shape, dtype=f"S{max(htype.get_size(), 1)}")
        read(out, htype)
    value = out.reshape(-1)[0]
    return value if isinstance(value, bytes) else bytes(value)


def _describe(htype, shape) -> str:
    kind = {h5py.h5t.INTEGER: "integer", h5py.h5t.FLOAT: "float", h5py.h5t.STRING: "string",
            h5py.h5t.COMPOUND: "compound", h5py.h5t.ENUM: "enum"}.get(htype.get_class(),
                                                                        "non-text")
    return f"{kind} data of shape {tuple(shape)}"


def vlen_bound(f: h5py.File, name: str | None, names=(), max_bytes: int = MAX_TEXT_BYTES) -> int:
    """An upper bound on the variable-length string ``name`` (an attribute's name among its
    node's ``names``; None: any string of the file) holds, without reading it: the file's size
    when it is small, else the size of the largest object of the file's global heap
    collections (where HDF5 keeps variable-length data, found by their "GCOL" signature) that
    may be this string's: an object larger than ``max_bytes`` is taken for another's only when
    the heap id that points at it is found, and ``name`` is not the nearest of ``names`` before
    it (an attribute's value follows its name, its datatype and its dataspace)."""
    size = f.id.get_filesize()
    if size <= max_bytes:
        return size
    try:
        st = os.stat(f.filename)
        key = (f.filename, st.st_ino, st.st_size, st.st_mtime_ns)
        bound = 0
        for object_size, owner in _large_heap_objects(*key, max_bytes):
            if name is None or owner is None or _nearest_name(owner, {name, *names}) == name:
                bound = max(bound, object_size)
        return bound
    except (OSError, ValueError):
        return size  # not a plain file on disk (a file object): the size bounds it


_HEAP_ID = struct.Struct("<IQI")  # a variable-length value: length, collection, index
_HEADER_BYTES = 1 << 16  # of an object header searched for an attribute's name
_AFTER_NAME = 512  # bytes after an attribute's name in which its value lies


def _header_string_size(node, name: str) -> int | None:
    """The length of the variable-length string attribute ``name`` of ``node``, read from
    the object's own header without reading the string: after the attribute's name (its
    datatype and dataspace between) its value is a heap id, (length, collection, index),
    taken only when that collection's object ``index`` has exactly that length (a chance
    match of 16 arbitrary bytes with a real collection's object and size is negligible).
    None where it is not found so (attributes in dense storage, a header continued
    elsewhere in the file, a file object): vlen_bound then bounds it from the whole heap.
    Cost: one read of the header's first 64 KiB, not a scan of the file (which took 5.8 s for
    a 6.5 GB uncompressed sequence file)."""
    try:
        f = node.file
        header = h5py.h5g.get_objinfo(f.id, (node.name or "/").encode()).objno[0]
        base, size = int(f.userblock_size), int(f.id.get_filesize())
        with open(f.filename, "rb", buffering=0) as fh:
            fd = fh.fileno()
            window = os.pread(fd, _HEADER_BYTES, base + int(header))
            needle = name.encode() + b"\0"
            at = window.find(needle)
            while at >= 0:
                start = at + len(needle)
                for p in range(start, min(start + _AFTER_NAME, len(window) - _HEAP_ID.size)):
                    length, collection, index = _HEAP_ID.unpack_from(window, p)
                    if (index and 0 < collection < size - _GCOL.size
                            and (length, index) in _heap_sizes(fd, base + collection, size)):
                        return length
                at = window.find(needle, at + 1)
    except (OSError, ValueError, TypeError, KeyError, struct.error):
        pass
    return None


def _heap_sizes(fd: int, at: int, file_size: int) -> set:
    """{(size, index)} of the objects of the global heap collection at ``at`` (empty when
    there is none)."""
    if os.pread(fd, 4, at) != b"GCOL":
        return set()
    return {(object_size, index) for index, object_size in _collection_objects(fd, at,
                                                                                file_size)}


_GCOL = struct.Struct("<4sB3sQ")  # signature, version 1, reserved, collection size
_HEAP_OBJECT = struct.Struct("<HH4sQ")  # index (0: free space), refcount, reserved, size
_SCAN_BYTES = 1 << 20
_NAME_WINDOW = 256  # bytes before a heap id in which its attribute's name lies


@functools.lru_cache(maxsize=16)
def _large_heap_objects(path: str, _inode: int, size: int, _mtime_ns: int,
                        max_bytes: int) -> tuple:
    """((size, bytes before the heap id that points at it, or None), ...) for each global
    heap object of the file at ``path`` larger than ``max_bytes``; ``_inode`` and
    ``_mtime_ns`` key the cache to one version of the file. Read in blocks (not mapped), so
    scanning a large file costs no memory."""
    with open(path, "rb", buffering=0) as fh:
        fd = fh.fileno()
        large = [(object_size, at, index) for at in _find_all(fd, size, b"GCOL")
                 for index, object_size in _collection_objects(fd, at, size)
                 if object_size > max_bytes]
        return tuple((object_size, _before_heap_id(fd, size, at, index))
                     for object_size, at, index in large)


def _nearest_name(window: bytes, names) -> str | None:
    """The name (null-terminated) that ends last in ``window``, the longest on a tie."""
    ends = {n: window.rfind(n.encode() + b"\0") + len(n) for n in names
            if n.encode() + b"\0" in window}
    return max(ends, key=lambda n: (ends[n], len(n))) if ends else None


def _find_all(fd: int, size: int, needle: bytes):
    """Every offset of ``needle`` in the file, read block by block."""
    offset, tail = 0, b""
    while offset < size:
        block = tail + os.pread(fd, _SCAN_BYTES, offset)
        base = offset - len(tail)
        at = block.find(needle)
        while at >= 0:
            yield base + at
            at = block.find(needle, at + 1)
        offset += _SCAN_BYTES
        tail = block[-(len(needle) - 1):]  # a needle across two blocks


def _collection_objects(fd: int, at: int, file_size: int) -> list[tuple[int, int]]:
    """(index, size) of each object of the collection at ``at`` ([] when it is not one)."""
    header = os.pread(fd, _GCOL.size, at)
    if len(header) < _GCOL.size:
        return []
    _sig, version, reserved, length = _GCOL.unpack(header)
    if version != 1 or reserved != b"\0\0\0" or not 16 <= length <= file_size - at:
        return []  # "GCOL" inside other data
    objects, pos, end = [], at + _GCOL.size, at + length
    while pos + _HEAP_OBJECT.size <= end:
        index, _refs, _reserved, object_size = _HEAP_OBJECT.unpack(
            os.pread(fd, _HEAP_OBJECT.size, pos))
        if index == 0:
            break  # the free space: the last entry
        objects.append((index, min(object_size, length)))  # an inconsistent size: bounded
        if object_size > end - pos:
            break
        pos += _HEAP_OBJECT.size + -(-object_size // 8) * 8
    return objects


def _before_heap_id(fd: int, size: int, collection: int, index: int) -> bytes | None:
    """The bytes before the first heap id (collection address, index) found in the file:
    where an attribute's variable-length value is stored, its name lies just before."""
    heap_id = struct.pack("<QI", collection, index)
    for at in _find_all(fd, size, heap_id):
        start = max(0, at - _NAME_WINDOW)
        return os.pread(fd, at - start, start)
    return None


# -- integers: range-checked before any cast ----------------------------------------------------

def as_int(value, field: str, error: Refuse, lo: int, hi: int) -> int | None:
    """An integer scalar read from a file as int, within [lo, hi]; None when ``value`` is
    None (absent). ``error`` for a non-integer (bool, float, text, an array of several)
    or one out of range; the check is made on the exact value (Python ints)."""
    if value is None:
        return None
    if isinstance(value, np.ndarray) and value.size == 1:
        value = value.reshape(-1)[0]
    if isinstance(value, bool | np.bool_) or not isinstance(value, int | np.integer):
        raise error(field, f"must be an integer, got {value!r}")
    number = int(value)  # exact for every numpy integer width
    if not lo <= number <= hi:
        raise error(field, f"is {number}, outside [{lo}, {hi}]")
    return number


def int_array(values, field: str, error: Refuse, dtype, lo: int | None = None,
              hi: int | None = None) -> np.ndarray:
    """An array read from a file as ``dtype`` (an integer dtype), every value whole and
    within [lo, hi] (default: the dtype's range) before the cast, so nothing wraps."""
    values = np.asarray(values)
    info = np.iinfo(dtype)
    lo = info.min if lo is None else max(lo, info.min)
    hi = info.max if hi is None else min(hi, info.max)
    if values.dtype.kind not in "iuf":
        raise error(field, f"must be integers, got {values.dtype}")
    if values.size:
        if values.dtype.kind == "f":
            whole = np.isfinite(values) & (values == np.round(values))
            if not whole.all():
                bad = values.reshape(-1)[np.argmin(whole.reshape(-1))]
                raise error(field, f"holds {bad!r}, not a whole number")
        low, high = values.min(), values.max()
        for bound in (low, high):
            if not lo <= int(bound) <= hi:
                raise error(field, f"holds {int(bound)}, outside [{lo}, {hi}] (a "
                                   f"{np.dtype(dtype)} value here)")
    return values.astype(dtype)


# -- what a reader must not assume -------------------------------------------------------------

def unstored_reads_lit(ds: h5py.Dataset) -> bool:
    """Whether chunks never written read as anything but 0 (a non-zero fill value): then a
    stored chunk index does not tell where the light is."""
    fill = ds.fillvalue
    try:
        return bool(np.any(np.asarray(fill) != 0))
    except (TypeError, ValueError):
        return True


_LOCKED = re.compile(r"unable to lock file", re.IGNORECASE)


def open_failure(path, exc: OSError) -> str | None:
    """HDF5's refusal to open ``path`` worded with its fix, for the causes that are not a
    damaged file (None for the others): a file another process holds open for writing."""
    if not _LOCKED.search(str(exc)):
        return None
    pid = lock_holder(path)
    who = f"pid {pid}" if pid else "its pid unknown"
    return (f"is in use by another process that holds it open for writing ({who}): wait for "
            "it to finish (or close it there), then read it again")


def lock_holder(path) -> int | None:
    """The pid of a process holding a lock on ``path`` (from /proc/locks), or None."""
    try:
        st = os.stat(path)
        with open("/proc/locks", encoding="ascii", errors="replace") as fh:
            lines = fh.read(1 << 20).splitlines()
    except OSError:
        return None
    for line in lines:
        fields = line.split()
        if "->" in fields:  # a waiter, not the holder
            continue
        for i, part in enumerate(fields):
            dev_ino = part.split(":")
            if len(dev_ino) == 3 and i >= 1 and fields[i - 1].isdigit():
                try:
                    major, minor, inode = (int(dev_ino[0], 16), int(dev_ino[1], 16),
                                           int(dev_ino[2]))
                except ValueError:
                    continue
                if inode == st.st_ino and os.makedev(major, minor) == st.st_dev:
                    return int(fields[i - 1])
    return None
