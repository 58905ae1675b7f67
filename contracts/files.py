"""Writing files, one way for every writer: refuse to overwrite without ``force``, and replace
atomically (a reader sees the old file or the whole new one, never a part).

    refuse_existing([out / "a.h5", out / "b.png"], force)   # before any work
    with atomic_path(out / "a.h5", force) as tmp:            # write tmp as you like
        with h5py.File(tmp, "x") as f:
            ...
    # here a.h5 is the new file, synced to disk; on an exception tmp is gone, a.h5 untouched

Something that exists and is not a regular file (a folder, a link, a FIFO, a device) is never
replaced, even with ``force``.
"""

from __future__ import annotations

import os
import stat
import uuid
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path


def refuse_existing(paths, force: bool) -> None:
    """FileExistsError naming the first path that exists, unless ``force``; and, even with
    ``force``, for a path that exists and is not a regular file. None paths are skipped (an
    optional output not asked for)."""
    for path in paths:
        if not path:
            continue
        try:
            mode = os.lstat(path).st_mode
        except (FileNotFoundError, NotADirectoryError):
            continue
        if not stat.S_ISREG(mode):
            raise FileExistsError(f"{path} exists and is not a regular file; it is never "
                                  "replaced, not even with --force: give another path")
        if not force:
            raise FileExistsError(f"{path} exists; pass --force to overwrite it")


def refuse_non_folder(out) -> None:
    """FileExistsError when the output folder ``out`` exists as something else (a file), before
    any work is done; --force never replaces it."""
    if Path(out).exists() and not Path(out).is_dir():
        raise FileExistsError(f"{out} exists and is not a folder: give -o a folder")


@contextmanager
def atomic_path(path, force: bool = False) -> Iterator[Path]:
    """A temporary path next to ``path`` (its own name: ``.<name>.<pid>.<random>.tmp``) for the
    caller to create and write; when the block ends normally the file is synced to disk and
    renamed onto ``path`` (os.replace), and on an exception it is removed and ``path`` left as
    it was. ``path`` is refused first as ``refuse_existing`` refuses it, and again just before
    the rename. The file gets the process's usual permissions (not mkstemp's 0600)."""
    path = Path(path)
    refuse_existing([path], force)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.{uuid.uuid4().hex[:12]}.tmp")
    try:
        yield tmp
        _fsync(tmp, os.O_RDONLY)
        refuse_existing([path], force)  # anything that appeared meanwhile
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    try:
        _fsync(path.parent, os.O_RDONLY | os.O_DIRECTORY)  # the rename itself
    except OSError:
        pass  # a file system that cannot sync a folder: the file itself is synced


def write_bytes(path, data: bytes, force: bool = False) -> Path:
    """``data`` to ``path`` atomically (see atomic_path); returns the path."""
    with atomic_path(path, force) as tmp, open(tmp, "xb") as fh:
        fh.write(data)
    return Path(path)


def _fsync(path, flags: int) -> None:
    fd = os.open(path, flags)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)
