"""Writing files, one way for every writer: claim the outputs before any work, refuse to
overwrite without ``force``, and commit atomically (a reader sees the old file or the whole new
one, never a part).

    with claim_outputs([out / "a.h5", out / "b.png"], force):  # before any work
        with atomic_path(out / "a.h5", force) as tmp:            # write tmp as you like
            with h5py.File(tmp, "x") as f:
                ...
        ...                                                      # the same for b.png
    # here a.h5 is the new file, synced to disk; on an exception tmp is gone, a.h5 untouched

The rules, for every output:

- Only a regular file (or nothing) is ever replaced: a folder, a symbolic link (to anything),
  a FIFO, a socket or a device is refused, even with ``force``, before any work and again at
  the commit.
- A claim is held from before the work to the commit: ``claim_outputs`` (or ``atomic_path`` /
  ``OutputClaim`` alone) locks each path against every other writer, in this process or
  another (an ``flock`` on a hidden ``.<name>.lock`` next to it, removed on release), so two
  writers of one path at once cannot both proceed: the second is refused at once with
  ``OutputBusy``, naming the path and the holder's pid. Creating the lock also proves the
  folder writable, so an output that cannot be written is found before the first byte of any
  output is.
- Each writer writes a temporary of its own (``.<name>.<pid>.<random>.tmp``, in the same
  folder), synced, then committed: where nothing was at the path when it was claimed, by
  ``os.link`` (which never replaces: if something appeared meanwhile, the writer fails with
  FileExistsError and that thing is kept); where a regular file was, with ``force``, by
  ``os.replace`` only if it is still that same file.
- A failed writer leaves nothing behind: its temporary, its lock and any folder its claim
  created are removed.
"""

from __future__ import annotations

import contextvars
import errno
import fcntl
import os
import stat
import uuid
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path


class OutputBusy(FileExistsError):
    """Another writer (this process or another) holds the claim on an output path."""


def refuse_existing(paths, force: bool) -> None:
    """FileExistsError naming the first path that exists, unless ``force``; and, even with
    ``force``, for a path that exists and is not a regular file. None paths are skipped (an
    optional output not asked for)."""
    for path in paths:
        if path:
            _existing(Path(path), force)


def _existing(path: Path, force: bool) -> tuple[int, int] | None:
    """(st_dev, st_ino) of the regular file at ``path`` (None: nothing there), after the
    checks of ``refuse_existing``."""
    try:
        st = os.lstat(path)
    except (FileNotFoundError, NotADirectoryError):
        return None
    if not stat.S_ISREG(st.st_mode):
        raise FileExistsError(f"{path} exists and is not a regular file ({_kind(st.st_mode)}); "
                              "it is never replaced, not even with --force: give another path")
    if not force:
        raise FileExistsError(f"{path} exists; pass --force to overwrite it")
    return st.st_dev, st.st_ino


def _kind(mode: int) -> str:
    for test, name in ((stat.S_ISDIR, "a folder"), (stat.S_ISLNK, "a symbolic link"),
                       (stat.S_ISFIFO, "a FIFO"), (stat.S_ISCHR, "a character device"),
                       (stat.S_ISBLK, "a block device"), (stat.S_ISSOCK, "a socket")):
        if test(mode):
            return name
    return "not a file"


def refuse_non_folder(out) -> None:
    """FileExistsError when the output folder ``out`` exists as something else (a file), before
    any work is done; --force never replaces it."""
    if Path(out).exists() and not Path(out).is_dir():
        raise FileExistsError(f"{out} exists and is not a folder: give -o a folder")


_HELD: contextvars.ContextVar[dict] = contextvars.ContextVar("dmdbench_output_claims")


def _held() -> dict:
    """{absolute path: OutputClaim} of the claims this context (thread, task) holds."""
    try:
        return _HELD.get()
    except LookupError:
        held: dict = {}
        _HELD.set(held)
        return held


def held_claim(path) -> OutputClaim | None:
    """The claim this context holds on ``path`` (``claim_outputs``), or None."""
    return _held().get(Path(os.path.abspath(path)))


class OutputClaim:
    """The claim on one output path (see the module docstring): ``acquire()`` before the work,
    ``temporary()`` for the writer, ``commit(tmp)`` at the end, ``release()`` always."""

    def __init__(self, path, force: bool = False):
        self.path = Path(os.path.abspath(path))
        self.force = force
        self.seen: tuple[int, int] | None = None  # the regular file there when claimed
        self._fd: int | None = None
        self._lock = self.path.with_name(f".{self.path.name}.lock")
        self._made: list[Path] = []  # folders this claim created (removed unless committed)
        self.committed = False

    def acquire(self) -> OutputClaim:
        self.seen = _existing(self.path, self.force)
        self._make_folder()
        try:
            self._take_lock()
            self.seen = _existing(self.path, self.force)  # as it is now that it is ours
        except BaseException:
            self.release()
            raise
        return self

    def _make_folder(self) -> None:
        missing = []
        folder = self.path.parent
        while not folder.exists() and folder != folder.parent:
            missing.append(folder)
            folder = folder.parent
        for folder in reversed(missing):
            try:
                folder.mkdir()
            except FileExistsError:
                continue
            self._made.append(folder)

    def _take_lock(self) -> None:
        while True:
            try:
                fd = os.open(self._lock, os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW | os.O_NONBLOCK
                             | os.O_CLOEXEC, 0o644)
            except OSError as exc:
                raise _cannot_write(self.path, exc) from None
            try:
                if not stat.S_ISREG(os.fstat(fd).st_mode):
                    raise FileExistsError(f"{self._lock} is not a regular file: remove it")
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                holder = os.pread(fd, 32, 0).decode(errors="replace").strip() or "?"
                os.close(fd)
                raise OutputBusy(f"{self.path} is being written by another writer (pid "
                                 f"{holder}) right now: wait for it to finish or give another "
                                 "path") from None
            except BaseException:
                os.close(fd)
                raise
            try:  # the lock file we hold may have been released and removed meanwhile
                now = os.stat(self._lock)
            except FileNotFoundError:
                now = None
            st = os.fstat(fd)
            if now is not None and (now.st_dev, now.st_ino) == (st.st_dev, st.st_ino):
                os.ftruncate(fd, 0)
                os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
                self._fd = fd
                return
            os.close(fd)

    def temporary(self) -> Path:
        """A fresh temporary path next to the output, this writer's own (not created)."""
        return self.path.with_name(f".{self.path.name}.{os.getpid()}."
                                   f"{uuid.uuid4().hex[:12]}.tmp")

    def commit(self, tmp) -> None:
        """Sync ``tmp`` and put it at the path (see the module docstring); FileExistsError
        (``tmp`` kept for the caller to remove) if the path changed since the claim."""
        _fsync(tmp, os.O_RDONLY)
        now = _existing(self.path, True)
        if now is not None and now != self.seen:
            raise FileExistsError(f"{self.path} was written by another writer meanwhile; it "
                                  "is kept, and this output was not written")
        if now is None:
            _link_no_replace(Path(tmp), self.path)
        else:  # the file claimed with force, or this claim's own earlier commit
            os.replace(tmp, self.path)
        self.committed = True
        self.seen = _existing(self.path, True)  # ours now: a later commit may replace it
        try:
            _fsync(self.path.parent, os.O_RDONLY | os.O_DIRECTORY)  # the rename itself
        except OSError:
            pass  # a file system that cannot sync a folder: the file itself is synced

    def release(self) -> None:
        """Drop the lock (and its file); remove the folders the claim made if nothing was
        committed into them. Safe to call twice."""
        held = _held()
        if held.get(self.path) is self:
            del held[self.path]
        if self._fd is not None:
            try:
                os.unlink(self._lock)
            except OSError:
                pass
            os.close(self._fd)
            self._fd = None
        if not self.committed:
            for folder in reversed(self._made):
                try:
                    folder.rmdir()
                except OSError:
                    break
        self._made = []


def _cannot_write(path: Path, exc: OSError) -> OSError:
    return type(exc)(exc.errno, f"{path}: cannot write into {path.parent}: "
                                f"{exc.strerror or exc}")


def _link_no_replace(tmp: Path, path: Path) -> None:
    """``tmp`` becomes ``path`` only if nothing is there (os.link), then ``tmp`` goes."""
    try:
        os.link(tmp, path)
    except FileExistsError:
        raise FileExistsError(f"{path} appeared while this output was being written (another "
                              "writer?); it is kept, and this output was not written") from None
    except OSError as exc:
        if exc.errno not in (errno.EPERM, errno.EOPNOTSUPP, errno.EXDEV, errno.EMLINK):
            raise
        if os.path.lexists(path):  # a file system without hard links: check, then rename
            raise FileExistsError(f"{path} appeared while this output was being written") \
                from None
        os.rename(tmp, path)
        return
    os.unlink(tmp)


@contextmanager
def claim_outputs(paths, force: bool) -> Iterator[list[OutputClaim]]:
    """Claim every output (None entries skipped) before any work: each refused as
    ``refuse_existing`` refuses it, locked against other writers and its folder proven
    writable, before any byte of any of them is written; released when the block ends.
    ``atomic_path`` inside the block uses these claims."""
    claims: list[OutputClaim] = []
    try:
        for path in paths:
            if path and held_claim(path) is None:
                claims.append(OutputClaim(path, force).acquire())
                _held()[claims[-1].path] = claims[-1]
        yield claims
    finally:
        for claim in reversed(claims):
            claim.release()


@contextmanager
def atomic_path(path, force: bool = False) -> Iterator[Path]:
    """A temporary path next to ``path`` (its own name: ``.<name>.<pid>.<random>.tmp``) for the
    caller to create and write; when the block ends normally the file is synced to disk and
    committed onto ``path`` (see the module docstring), and on an exception it is removed and
    ``path`` left as it was. ``path`` is claimed for the block unless ``claim_outputs`` holds
    it already (then that claim, and its ``force``, apply). The file gets the process's usual
    permissions (not mkstemp's 0600)."""
    held = held_claim(path)
    claim = held or OutputClaim(path, force).acquire()
    tmp = claim.temporary()
    try:
        yield tmp
        claim.commit(tmp)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    finally:
        if held is None:
            claim.release()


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


# -- output folders: one writer at a time ------------------------------------------------------

FOLDER_WRITER = "dmdbench-writer"
"""The output folder's claim is the claim of this name inside it (the lock
``DIR/.dmdbench-writer.lock``; the name itself is never written): inside, every spelling of
the folder's path (relative, absolute, through a symbolic link) meets the same lock, and taking
it proves the folder writable."""


@contextmanager
def claim_folder(folder) -> Iterator[Path]:
    """Hold the claim on the output folder ``folder`` for the block: the same flock'd lock as a
    file output's (``OutputClaim``), so a second writer of the folder, in this process or
    another, is refused at once with ``OutputBusy`` naming the folder and the holder's pid, and
    a SIGKILLed holder's lock is free again. The folder (and any missing parent) is created;
    the ones this claim created are removed at the end if the block left nothing in them."""
    refuse_non_folder(folder)
    claim = OutputClaim(Path(folder) / FOLDER_WRITER)
    try:
        claim.acquire()
    except OutputBusy:
        raise _folder_busy(Path(folder)) from None
    except OSError as exc:
        if isinstance(exc, FileExistsError) or exc.errno is None:
            raise
        fix = ("it is a symbolic link: remove it" if exc.errno == errno.ELOOP
               else "make the folder writable, or give another folder")
        raise type(exc)(f"{folder}: cannot take the folder's writer lock "
                        f".{FOLDER_WRITER}.lock: {os.strerror(exc.errno)}; {fix}") from None
    try:
        yield claim.path.parent
    finally:
        claim.release()  # an empty folder it made goes: a failed start leaves nothing


def refuse_busy_folder(folder) -> None:
    """OutputBusy, naming the holder's pid, when another writer holds ``folder``'s claim now;
    nothing is created. The early check of a command that claims the folder later."""
    lock = Path(folder) / f".{FOLDER_WRITER}.lock"
    try:
        fd = os.open(lock, os.O_RDONLY | os.O_NOFOLLOW | os.O_NONBLOCK | os.O_CLOEXEC)
    except OSError:
        return  # no lock there: nobody holds it (claim_folder says why if it cannot take it)
    try:
        if stat.S_ISREG(os.fstat(fd).st_mode):
            # flock has no query: this shared lock is held for an instant, so a claim taken in
            # that instant is refused (never the reverse: two writers never both go on)
            fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
    except BlockingIOError:
        raise _folder_busy(Path(folder)) from None
    finally:
        os.close(fd)


def _folder_busy(folder: Path) -> OutputBusy:
    return OutputBusy(f"{folder} is being written by another dmdbench command (pid "
                      f"{_holder(folder / f'.{FOLDER_WRITER}.lock')}) right now: wait for it to "
                      "finish, or give another folder (--force and --resume are refused too)")


def _holder(lock: Path) -> str:
    """The pid written in a held lock file, or ``?``."""
    try:
        fd = os.open(lock, os.O_RDONLY | os.O_NOFOLLOW | os.O_NONBLOCK | os.O_CLOEXEC)
    except OSError:
        return "?"
    try:
        text = os.pread(fd, 32, 0).decode("ascii", errors="replace").strip()
    finally:
        os.close(fd)
    return text if text.isdecimal() else "?"


def open_regular(path, flags: int, mode: int = 0o644) -> int:
    """A file descriptor (``os.open`` ``flags``; with O_CREAT the file may be created) on the
    regular file at ``path``: a symbolic link there is never followed, a FIFO or a device never
    waited on, and anything but a regular file is refused (FileExistsError naming what it is)
    before a byte is read or written. The descriptor is blocking, as a plain open's."""
    try:
        fd = os.open(path, flags | os.O_NOFOLLOW | os.O_NONBLOCK | os.O_CLOEXEC, mode)
    except OSError as exc:  # ELOOP: a symbolic link; ENXIO: a FIFO without a reader, a device
        if exc.errno in (errno.ELOOP, errno.ENXIO, errno.EISDIR):
            raise _not_regular(path, os.lstat(path).st_mode) from None
        raise
    st = os.fstat(fd)
    if not stat.S_ISREG(st.st_mode):
        os.close(fd)
        raise _not_regular(path, st.st_mode)
    os.set_blocking(fd, True)
    return fd


def _not_regular(path, mode: int) -> FileExistsError:
    return FileExistsError(f"{path} is not a regular file ({_kind(mode)}); dmdbench reads and "
                           "writes only regular files there: remove it, or give another path")
