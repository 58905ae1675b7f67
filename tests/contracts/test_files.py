"""contracts.files, the one way every writer replaces a file: refuse without force, never replace
what is not a regular file, a temporary of its own, synced and renamed, or removed on failure."""

from __future__ import annotations

import os
import stat

import pytest
from dmdbench.contracts.files import OutputBusy, atomic_path, refuse_existing, write_bytes


def test_a_new_file_appears_whole_with_the_usual_permissions(tmp_path):
    path = tmp_path / "out.bin"
    with atomic_path(path) as tmp:
        assert tmp.parent == tmp_path and tmp.name.startswith(".out.bin.") and not path.exists()
        tmp.write_bytes(b"new")
    assert path.read_bytes() == b"new" and os.listdir(tmp_path) == ["out.bin"]
    umask = os.umask(0)
    os.umask(umask)
    assert stat.S_IMODE(path.stat().st_mode) == 0o666 & ~umask


def test_an_existing_file_is_refused_without_force_and_replaced_with_it(tmp_path):
    path = tmp_path / "out.bin"
    path.write_bytes(b"old")
    with pytest.raises(FileExistsError, match=r"out\.bin exists; pass --force to overwrite it"):
        write_bytes(path, b"new")
    assert path.read_bytes() == b"old"
    write_bytes(path, b"new", force=True)
    assert path.read_bytes() == b"new" and os.listdir(tmp_path) == ["out.bin"]


def test_a_failed_write_leaves_the_old_file_and_no_temporary(tmp_path):
    path = tmp_path / "out.bin"
    path.write_bytes(b"old")
    with pytest.raises(RuntimeError), atomic_path(path, force=True) as tmp:
        tmp.write_bytes(b"half")
        raise RuntimeError("disk full")
    assert path.read_bytes() == b"old" and os.listdir(tmp_path) == ["out.bin"]


def test_two_writers_of_one_path_at_once_one_wins_the_other_is_refused(tmp_path):
    path = tmp_path / "out.bin"
    with atomic_path(path, force=True) as a:
        with pytest.raises(OutputBusy, match=rf"out\.bin is being written by another writer "
                                             rf"\(pid {os.getpid()}\)"):
            with atomic_path(path, force=True):
                pass
        a.write_bytes(b"a")
    assert path.read_bytes() == b"a" and os.listdir(tmp_path) == ["out.bin"]


def test_writers_one_after_the_other_each_get_their_own_temporary(tmp_path):
    path, seen = tmp_path / "out.bin", []
    for data in (b"a", b"b"):
        with atomic_path(path, force=True) as tmp:
            seen.append(tmp)
            tmp.write_bytes(data)
    assert seen[0] != seen[1] and path.read_bytes() == b"b"
    assert os.listdir(tmp_path) == ["out.bin"]


@pytest.mark.parametrize("make", ["folder", "link", "fifo"])
def test_what_is_not_a_regular_file_is_never_replaced_even_with_force(tmp_path, make):
    path = tmp_path / "out.bin"
    target = tmp_path / "target"
    target.write_bytes(b"precious")
    {"folder": path.mkdir, "link": lambda: path.symlink_to(target),
     "fifo": lambda: os.mkfifo(path)}[make]()
    for call in (lambda: refuse_existing([path], True), lambda: write_bytes(path, b"x", True)):
        with pytest.raises(FileExistsError, match="not a regular file"):
            call()
    assert target.read_bytes() == b"precious"
    assert sorted(os.listdir(tmp_path)) == ["out.bin", "target"]
