"""What hand-made mutants of contracts/files.py (issue 30) showed untested: a flag lost in
combination. A file another writer puts at a claimed path before the commit is kept, with
``force`` as without it (force replaces the file that was there when claimed, not one that came
later); the claim's own earlier commit is replaced by its next one."""

from __future__ import annotations

import os

import pytest
from dmdbench.contracts.files import OutputClaim

pytestmark = pytest.mark.mutation  # found by hand-made mutants (issue 30)


def _another_writer(path, data: bytes) -> None:
    """What a writer that ignores the lock does: a new file put at ``path`` (a new inode)."""
    tmp = path.with_name(path.name + ".other")
    tmp.write_bytes(data)
    os.replace(tmp, path)


def _commit(claim: OutputClaim, data: bytes) -> None:
    tmp = claim.temporary()
    tmp.write_bytes(data)
    try:
        claim.commit(tmp)
    finally:
        tmp.unlink(missing_ok=True)


@pytest.mark.parametrize("exists,force", [(False, False), (False, True), (True, True)])
@pytest.mark.parametrize("meanwhile", [False, True])
def test_a_file_written_meanwhile_is_kept_with_force_or_without(tmp_path, exists, force,
                                                                meanwhile):
    path = tmp_path / "run.h5"
    if exists:
        path.write_bytes(b"earlier")
    claim = OutputClaim(path, force).acquire()
    try:
        if meanwhile:
            _another_writer(path, b"theirs")
            with pytest.raises(FileExistsError, match="another writer|appeared"):
                _commit(claim, b"ours")
            assert path.read_bytes() == b"theirs"
        else:
            _commit(claim, b"ours")
            assert path.read_bytes() == b"ours"
            _commit(claim, b"ours again")  # its own earlier commit: replaced
            assert path.read_bytes() == b"ours again"
    finally:
        claim.release()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run.h5"]


@pytest.mark.parametrize("force", [False, True])
def test_a_file_that_appears_while_the_lock_is_taken_is_checked_again(tmp_path, monkeypatch,
                                                                      force):
    """Between the first look and the lock another writer may put a file there: without
    force the claim is refused at once (before any work), with force it is the file the
    commit replaces."""
    path = tmp_path / "run.h5"
    take = OutputClaim._take_lock

    def appears_first(self):
        _another_writer(path, b"theirs")
        take(self)

    monkeypatch.setattr(OutputClaim, "_take_lock", appears_first)
    if not force:
        with pytest.raises(FileExistsError, match="pass --force"):
            OutputClaim(path, force).acquire()
        assert path.read_bytes() == b"theirs"
        return
    claim = OutputClaim(path, force).acquire()
    try:
        _commit(claim, b"ours")
    finally:
        claim.release()
    assert path.read_bytes() == b"ours"


@pytest.mark.parametrize("flags", [os.O_WRONLY, os.O_RDWR, os.O_WRONLY | os.O_CREAT,
                                   os.O_RDONLY])
def test_open_regular_names_a_folder_whatever_the_flags(tmp_path, flags):
    """A folder at the path is refused as not a regular file (FileExistsError naming it),
    opened for reading (fstat sees it) or for writing (the kernel answers EISDIR)."""
    from dmdbench.contracts.files import open_regular

    folder = tmp_path / "run.h5"
    folder.mkdir()
    with pytest.raises(FileExistsError, match=r"is not a regular file \(a folder\)"):
        open_regular(folder, flags)
