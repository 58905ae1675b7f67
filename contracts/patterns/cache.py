"""The dithered moment patterns kept on disk, so that a process does not dither them again.

Dithering S1–S3 (Floyd–Steinberg over 768 × 768 mirrors, three times) takes most of a second,
in every process that runs the bench. The result depends only on the code that makes it and
the numerical libraries, so it is kept in one file per version of them:

    <cache dir>/moment-patterns-<key>.npz      binary (packed bits), grey_weights (int32),
                                               digest (sha256 of the key and both arrays)

``key`` hashes the source of contracts/patterns/moments.py and contracts/geometry.py, the
numpy and scipy versions and N: a change to any of them makes a new file. The cache dir is
``$DMDBENCH_CACHE_DIR`` (an absolute path; ``off``, ``false``, ``0``, ``no`` or ``none``, in
any case, turn the cache off; a relative path is refused), else ``$XDG_CACHE_HOME/dmdbench``
(when absolute), else ``~/.cache/dmdbench``.

Nothing in the cache is trusted for being there (the file name is predictable, and a cache
dir in /tmp is open to every local user):

- the folder is used only if it is a real folder (not a symbolic link), owned by this user and
  not writable by group or others; otherwise the patterns are made without it, and a
  CacheWarning says why, once per folder and process;
- a file is read only if it is a regular file of this user of at most MAX_FILE_BYTES; its zip
  members and their .npy headers are checked (names, declared sizes, shapes and dtypes)
  before any array is allocated, and each member is read to its expected size only;
- the digest of the key and the arrays read must be the one stored: a file of another version,
  a corrupted one or one edited after it was written is made again and replaced.

Any failure to read means "make it again", never an error; a cache that cannot be written is
skipped (the next process dithers again). Files are written through contracts.files (a
temporary of the writer's own, committed whole), so a reader never sees half a file and two
writers never mix.

Mutation testing (mutmut sets MUTANT_UNDER_TEST) turns the cache off: a mutant changes the
code at run time, not the source file the key hashes, and must dither afresh.
"""

from __future__ import annotations

import hashlib
import io
import os
import stat
import warnings
import zipfile
from importlib import metadata
from pathlib import Path

import numpy as np
from dmdbench.contracts import geometry
from dmdbench.contracts.files import atomic_path

CACHE_ENV = "DMDBENCH_CACHE_DIR"
OFF_WORDS = ("off", "false", "0", "no", "none")
"""Values of $DMDBENCH_CACHE_DIR (any case) that turn the cache off."""
_SHAPE = (3, geometry.DMD_ROWS, geometry.DMD_COLS)
_MEMBERS = {  # member -> (dtype, shape) as written by _save
    "binary.npy": (np.dtype(np.uint8), (3, geometry.DMD_ROWS, geometry.DMD_COLS // 8)),
    "grey_weights.npy": (np.dtype("<i4"), _SHAPE),
    "digest.npy": (np.dtype("<U64"), ()),
}
_NPY_HEADER_MAX = 4096  # an .npy header is 128 bytes here; a longer one is not ours
MAX_FILE_BYTES = 64 << 20
"""Largest cache file read (the patterns compress to about 1 MB; uncompressed, 10 MB)."""


class CacheWarning(UserWarning):
    """The pattern cache is not used (a folder that is not safe to trust)."""


def cache_dir() -> Path | None:
    """Where the patterns are kept, or None when the cache is off; ValueError for a relative
    $DMDBENCH_CACHE_DIR (it would depend on the working directory)."""
    value = os.environ.get(CACHE_ENV, "").strip()
    if value.lower() in OFF_WORDS or os.environ.get("MUTANT_UNDER_TEST"):
        return None
    if value:
        if not os.path.isabs(value):
            raise ValueError(f"{CACHE_ENV}={value!r} is a relative path: give an absolute "
                             f"folder, or {CACHE_ENV}=off to turn the pattern cache off")
        return Path(value)
    base = os.environ.get("XDG_CACHE_HOME", "")
    if not os.path.isabs(base):  # the XDG rule: a relative value is ignored
        base = Path.home() / ".cache"
    return Path(base) / "dmdbench"


def key(n: int) -> str:
    """The version of the patterns: the code that makes them, the libraries, N."""
    here = Path(__file__).resolve().parent
    digest = hashlib.sha256()
    for path in (here / "moments.py", here.parent / "geometry.py"):
        digest.update(path.read_bytes())
    for lib in ("numpy", "scipy"):
        digest.update(f"{lib}={metadata.version(lib)};".encode())
    digest.update(f"n={n}".encode())
    return digest.hexdigest()[:20]


def content_digest(version: str, packed: np.ndarray, weights: np.ndarray) -> str:
    """sha256 of the key and the two arrays as stored (shape, dtype and bytes)."""
    digest = hashlib.sha256(f"dmdbench moment patterns {version};".encode())
    for array in (packed, weights):
        array = np.ascontiguousarray(array)
        digest.update(f"{array.dtype.str}{array.shape};".encode())
        digest.update(array.tobytes())
    return digest.hexdigest()


# -- the folder ------------------------------------------------------------------------------

_WARNED: set[str] = set()


def _warn_once(folder: Path, why: str) -> None:
    if str(folder) not in _WARNED:
        _WARNED.add(str(folder))
        warnings.warn(f"pattern cache {folder} not used: {why}; the patterns are made without "
                      f"it (set {CACHE_ENV} to a folder of your own, or to off)", CacheWarning,
                      stacklevel=3)


def unsafe_reason(folder: Path) -> str | None:
    """Why ``folder`` may not hold the cache (None: it may): not a real folder, a symbolic
    link, another user's, or writable by group or others."""
    try:
        st = os.lstat(folder)
    except FileNotFoundError:
        return None  # made below, by this user, 0700
    except OSError as exc:
        return f"cannot be examined ({exc.strerror or exc})"
    if stat.S_ISLNK(st.st_mode):
        return "it is a symbolic link"
    if not stat.S_ISDIR(st.st_mode):
        return "it is not a folder"
    if st.st_uid != os.getuid():
        return f"it belongs to another user (uid {st.st_uid})"
    if st.st_mode & (stat.S_IWGRP | stat.S_IWOTH):
        return f"others may write into it (mode {stat.S_IMODE(st.st_mode):o})"
    return None


def _usable_folder() -> Path | None:
    """The cache folder when it is on and safe to trust (made, 0700, when missing)."""
    folder = cache_dir()
    if folder is None:
        return None
    why = unsafe_reason(folder)
    if why is None and not folder.exists():
        try:
            folder.mkdir(mode=0o700, parents=True)
        except FileExistsError:
            pass  # another process made it meanwhile: examined again below
        except OSError:
            return None  # cannot make it: patterns made without a cache, nothing to say
        why = unsafe_reason(folder)
    if why is not None:
        _warn_once(folder, why)
        return None
    return folder


# -- reading: every size and shape checked before it is allocated -----------------------------

def _read_bounded(path: Path) -> bytes:
    """The bytes of ``path``: a regular file of this user, at most MAX_FILE_BYTES."""
    fd = os.open(path, os.O_RDONLY | os.O_NOFOLLOW | os.O_NONBLOCK | os.O_CLOEXEC)
    with os.fdopen(fd, "rb") as fh:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode) or st.st_uid != os.getuid():
            raise ValueError(f"{path}: not a regular file of this user")
        if st.st_size > MAX_FILE_BYTES:
            raise ValueError(f"{path}: {st.st_size} bytes, more than a pattern file holds")
        data = fh.read(MAX_FILE_BYTES + 1)
    if len(data) > MAX_FILE_BYTES:
        raise ValueError(f"{path}: grew while it was read")
    return data


def _member(archive: zipfile.ZipFile, name: str) -> np.ndarray:
    """One .npy member, its declared size and header checked before its data is read."""
    dtype, shape = _MEMBERS[name]
    info = archive.getinfo(name)
    if info.file_size > dtype.itemsize * int(np.prod(shape)) + _NPY_HEADER_MAX:
        raise ValueError(f"{name}: declares {info.file_size} bytes")
    with archive.open(info) as fh:
        version = np.lib.format.read_magic(fh)
        read_header = (np.lib.format.read_array_header_1_0 if version == (1, 0)
                       else np.lib.format.read_array_header_2_0)
        got_shape, fortran, got_dtype = read_header(fh, max_header_size=_NPY_HEADER_MAX)
        if got_shape != shape or got_dtype != dtype or fortran or got_dtype.hasobject:
            raise ValueError(f"{name}: {got_dtype} {got_shape}, expected {dtype} {shape}")
        want = dtype.itemsize * int(np.prod(shape))
        data = fh.read(want + 1)  # the member may not hold more than its header declares
    if len(data) != want:
        raise ValueError(f"{name}: {len(data)} bytes of data, expected {want}")
    return np.frombuffer(data, dtype=dtype).reshape(shape)


def _load(path: Path, version: str):
    """(binary, weights) from a cache file; ValueError (or any other) when it is not exactly
    the patterns of ``version``."""
    with zipfile.ZipFile(io.BytesIO(_read_bounded(path))) as archive:
        if sorted(archive.namelist()) != sorted(_MEMBERS):
            raise ValueError(f"{path}: members {archive.namelist()}")
        packed, weights, stored = (_member(archive, name) for name in _MEMBERS)
    if str(stored[()]) != content_digest(version, packed, weights):
        raise ValueError(f"{path}: the digest does not match its content")
    binary = geometry.unpack_binary(packed).astype(np.uint8)
    return binary, weights.astype(np.int32)  # native, writable copies


def _save(path: Path, binary: np.ndarray, weights: np.ndarray, version: str) -> None:
    packed = geometry.pack_binary(binary)
    weights = np.ascontiguousarray(weights, dtype="<i4")
    digest = np.array(content_digest(version, packed, weights), dtype="<U64")
    with atomic_path(path, force=True) as tmp, open(tmp, "xb") as fh:
        np.savez_compressed(fh, binary=packed, grey_weights=weights, digest=digest)


def load_or_make(n: int, make):
    """(binary (3, 768, 1024) uint8, grey_weights (3, 768, 1024) int32): from the cache, or
    ``make(n)`` and kept there."""
    folder = _usable_folder()
    version = key(n)
    path = None if folder is None else folder / f"moment-patterns-{version}.npz"
    if path is not None and os.path.lexists(path):
        try:
            return _load(path, version)
        except Exception:  # noqa: BLE001 - whatever is wrong with it, it is made again below
            pass
    binary, weights = make(n)
    if path is not None:
        try:
            _save(path, binary, weights, version)
        except OSError:
            pass  # a read-only or full disk, another writer at work: the next process dithers
    return binary, weights
