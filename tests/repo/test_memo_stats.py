"""tests/memo_stats.py: under mutmut's stats run, a cached result or a shared fixture is
credited to every test that uses it, not only to the test that computed it.

What it expects: mutmut's stats run credits a memoised result or a shared (session, module)
fixture to every test that uses it, not only to the one that made it (tests/conftest.py,
tests/memo_stats.py: the dithering's mutants were run against 8 tests and survived)
"""

from __future__ import annotations

import functools
import sys
import types
from types import SimpleNamespace

from tests import memo_stats


def _traced(hits: set, calls: list):
    """A memoised function whose body 'hits' two functions, the way mutmut's trampolines
    record a call."""

    @functools.cache
    def make(n):
        calls.append(n)
        hits.update({f"make_{n}", "helper"})
        return n * 10

    return make


def test_a_cache_hit_credits_the_functions_its_fill_called():
    hits, calls = set(), []
    make = memo_stats.replaying(_traced(hits, calls), lambda: hits)
    hits.add("earlier")  # what the first test had hit before it filled the cache
    assert make(1) == 10
    assert hits == {"earlier", "make_1", "helper"}
    hits.clear()  # the next test
    assert make(1) == 10
    assert calls == [1]  # a cache hit: the body did not run again
    assert hits == {"make_1", "helper"}
    hits.clear()
    assert make(2) == 20 and hits == {"make_2", "helper"}
    assert make(n=3) == 30 and make(n=3) == 30 and calls == [1, 2, 3]


def test_clearing_the_cache_runs_the_body_again_and_records_it_afresh():
    hits, calls = set(), []
    make = memo_stats.replaying(_traced(hits, calls), lambda: hits)
    make(1)
    make.cache_clear()
    hits.clear()
    make(1)
    assert calls == [1, 1] and hits == {"make_1", "helper"}
    assert make.cache_info().currsize == 1


def test_install_wraps_every_reference_empties_the_cache_and_leaves_others_alone(monkeypatch):
    hits, calls = set(), []
    maker = types.ModuleType("dmdbench.contracts._memo_maker")
    maker.make = _traced(hits, calls)
    maker.make.__module__ = maker.__name__
    maker.plain = lambda n: n
    user = types.ModuleType("dmdbench.bench._memo_user")
    user.make = maker.make  # `from contracts._memo_maker import make`
    outside = types.ModuleType("numpy_like")  # not the project's: never touched
    outside.make = maker.make
    for m in (maker, user, outside):
        monkeypatch.setitem(sys.modules, m.__name__, m)
    maker.make(1)  # filled before the stats run began (at collection)
    assert maker.make.cache_info().currsize == 1
    original = maker.make

    names = memo_stats.install(lambda: hits)

    assert "dmdbench.contracts._memo_maker.make" in names
    assert maker.make is user.make and maker.make is not original
    assert outside.make is original and maker.plain(4) == 4
    assert original.cache_info().currsize == 0
    hits.clear()
    maker.make(1)
    assert calls == [1, 1] and hits == {"make_1", "helper"}
    hits.clear()
    user.make(1)
    assert hits == {"make_1", "helper"}
    again = memo_stats.install(lambda: hits)
    assert "dmdbench.contracts._memo_maker.make" not in again  # once only


def test_a_shared_fixture_credits_its_setup_to_every_test_that_uses_it():
    hits: set = set()
    credit = memo_stats.FixtureCredit(lambda: hits)
    shared = SimpleNamespace(scope="session")
    per_test = SimpleNamespace(scope="function")
    hits.add("first test so far")
    with credit.setup(shared):
        hits.add("made by the fixture")
    with credit.setup(per_test):
        hits.add("made per test")
    assert hits == {"first test so far", "made by the fixture", "made per test"}
    hits.clear()  # a later test that uses the shared fixture, whose set-up does not run again
    credit.credit({"patterns": [shared], "tmp_path": [per_test]})
    assert hits == {"made by the fixture"}
    hits.clear()
    credit.credit({"tmp_path": [per_test]})
    assert hits == set()


def test_the_project_memoises_the_moment_patterns_where_install_finds_them():
    # the case that made this necessary: the dithering ran once per process
    import dmdbench.contracts.patterns.moments as moments
    found = {f"{m.__name__}.{n}" for m, n, _ in memo_stats.memoised([moments])}
    # (under mutmut's stats run it is already wrapped, and found no more)
    assert ("dmdbench.contracts.patterns.moments._build_moment_patterns" in found
            or getattr(moments._build_moment_patterns, "replaying", False))
