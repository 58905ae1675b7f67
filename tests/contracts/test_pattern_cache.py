"""contracts.patterns.cache: the dithered moment patterns kept on disk between processes.

What it expects: the dithered patterns from the disk cache = the ones made; made once; a
truncated, foreign or wrong-shaped file is made again and replaced; off with
`DMDBENCH_CACHE_DIR=off` and under mutmut; an unwritable cache is skipped; the key follows
moments.py
"""

from __future__ import annotations

import numpy as np
import pytest
from dmdbench.contracts.patterns import cache, moments


@pytest.fixture
def made():
    calls = []

    def make(n):
        calls.append(n)
        return moments._dithered(n)

    return make, calls


@pytest.fixture(scope="module")
def fresh():
    return moments._dithered(256)


def test_the_kept_patterns_are_the_ones_made_and_are_made_once(tmp_path, monkeypatch, made,
                                                                fresh):
    monkeypatch.setenv(cache.CACHE_ENV, str(tmp_path))
    monkeypatch.delenv("MUTANT_UNDER_TEST", raising=False)
    make, calls = made
    first = cache.load_or_make(256, make)
    second = cache.load_or_make(256, make)
    assert calls == [256]  # the second came from the file
    for got in (first, second):
        np.testing.assert_array_equal(got[0], fresh[0])
        np.testing.assert_array_equal(got[1], fresh[1])
        assert got[0].dtype == np.uint8 and got[1].dtype == np.int32
    (path,) = tmp_path.glob("moment-patterns-*.npz")
    assert path.name == f"moment-patterns-{cache.key(256)}.npz"
    assert not list(tmp_path.glob("*.tmp"))


@pytest.mark.parametrize("content", [b"", b"not a zip", b"PK\x03\x04truncated"])
def test_a_file_that_is_not_the_patterns_is_made_again_and_replaced(tmp_path, monkeypatch, made,
                                                                     content):
    monkeypatch.setenv(cache.CACHE_ENV, str(tmp_path))
    monkeypatch.delenv("MUTANT_UNDER_TEST", raising=False)
    path = tmp_path / f"moment-patterns-{cache.key(256)}.npz"
    path.write_bytes(content)
    make, calls = made
    binary, _ = cache.load_or_make(256, make)
    assert calls == [256] and binary.shape == (3, 768, 1024)
    cache.load_or_make(256, make)
    assert calls == [256]  # replaced by a good one


def test_a_file_of_the_wrong_arrays_is_made_again(tmp_path, monkeypatch, made):
    monkeypatch.setenv(cache.CACHE_ENV, str(tmp_path))
    monkeypatch.delenv("MUTANT_UNDER_TEST", raising=False)
    path = tmp_path / f"moment-patterns-{cache.key(256)}.npz"
    np.savez(path, binary=np.zeros((3, 768, 128), np.uint8), grey_weights=np.zeros((2, 5)))
    make, calls = made
    cache.load_or_make(256, make)
    assert calls == [256]


def test_off_under_mutation_testing_and_when_asked(tmp_path, monkeypatch, made):
    make, calls = made
    monkeypatch.setenv(cache.CACHE_ENV, str(tmp_path))
    monkeypatch.setenv("MUTANT_UNDER_TEST",
                       "dmdbench.contracts.patterns.moments.x_upsample__mutmut_1")
    assert cache.cache_dir() is None
    cache.load_or_make(256, make)
    monkeypatch.delenv("MUTANT_UNDER_TEST")
    monkeypatch.setenv(cache.CACHE_ENV, "off")
    cache.load_or_make(256, make)
    assert calls == [256, 256] and not list(tmp_path.iterdir())


def test_an_unwritable_cache_is_skipped(tmp_path, monkeypatch, made):
    blocker = tmp_path / "file"
    blocker.write_text("")
    monkeypatch.setenv(cache.CACHE_ENV, str(blocker / "below"))  # a file where a folder goes
    monkeypatch.delenv("MUTANT_UNDER_TEST", raising=False)
    make, calls = made
    binary, _ = cache.load_or_make(256, make)
    assert calls == [256] and binary.shape == (3, 768, 1024)


def test_the_key_follows_the_code_and_the_default_place(tmp_path, monkeypatch):
    monkeypatch.delenv(cache.CACHE_ENV, raising=False)
    monkeypatch.delenv("MUTANT_UNDER_TEST", raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    assert cache.cache_dir() == tmp_path / "dmdbench"
    assert cache.key(256) != cache.key(128)
    before = cache.key(256)
    original = cache.Path.read_bytes
    monkeypatch.setattr(cache.Path, "read_bytes",
                        lambda self: original(self) + (b"#" if self.name == "moments.py" else b""))
    assert cache.key(256) != before  # an edited moments.py makes a new file
