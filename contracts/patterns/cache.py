"""The dithered moment patterns kept on disk, so that a process does not dither them again.

Dithering S1–S3 (Floyd–Steinberg over 768 × 768 mirrors, three times) takes most of a second,
in every process that runs the bench. The result depends only on the code that makes it and
the numerical libraries, so it is kept in one file per version of them:

    <cache dir>/moment-patterns-<key>.npz      binary (packed bits), grey_weights (int32)

``key`` hashes the source of contracts/patterns/moments.py and contracts/geometry.py, the
numpy and scipy versions and N: a change to any of them makes a new file. The cache dir is
``$DMDBENCH_CACHE_DIR``, else ``$XDG_CACHE_HOME/dmdbench``, else ``~/.cache/dmdbench``;
``DMDBENCH_CACHE_DIR=off`` turns the cache off. A file that cannot be read or does not hold
what it should is made again; a cache that cannot be written is skipped (nothing fails).
Files are written to a temporary name and renamed, so a reader never sees half a file.

Mutation testing (mutmut sets MUTANT_UNDER_TEST) turns the cache off: a mutant changes the
code at run time, not the source file the key hashes, and must dither afresh.
"""

from __future__ import annotations

import hashlib
import os
import tempfile
import zipfile
from importlib import metadata
from pathlib import Path

import numpy as np

from contracts import geometry

CACHE_ENV = "DMDBENCH_CACHE_DIR"
_SHAPE = (3, geometry.DMD_ROWS, geometry.DMD_COLS)


def cache_dir() -> Path | None:
    """Where the patterns are kept, or None when the cache is off."""
    value = os.environ.get(CACHE_ENV, "")
    if value == "off" or os.environ.get("MUTANT_UNDER_TEST"):
        return None
    if value:
        return Path(value)
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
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


def _path(n: int) -> Path | None:
    where = cache_dir()
    return None if where is None else where / f"moment-patterns-{key(n)}.npz"


def _load(path: Path):
    with np.load(path, allow_pickle=False) as data:
        binary = geometry.unpack_binary(data["binary"]).astype(np.uint8)
        weights = np.asarray(data["grey_weights"])
    if binary.shape != _SHAPE or weights.shape != _SHAPE or weights.dtype != np.int32:
        raise ValueError(f"{path}: not the moment patterns")
    return binary, weights


def _save(path: Path, binary: np.ndarray, weights: np.ndarray) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=path.stem, suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            np.savez_compressed(f, binary=geometry.pack_binary(binary), grey_weights=weights)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def load_or_make(n: int, make):
    """(binary (3, 768, 1024) uint8, grey_weights (3, 768, 1024) int32): from the cache, or
    ``make(n)`` and kept there."""
    path = _path(n)
    if path is not None and path.is_file():
        try:
            return _load(path)
        except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile):
            pass  # unreadable or not ours: made again below, and replaced
    binary, weights = make(n)
    if path is not None:
        try:
            _save(path, binary, weights)
        except OSError:
            pass  # a read-only or full disk: the next process dithers again
    return binary, weights
