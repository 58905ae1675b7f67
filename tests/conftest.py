"""Suite-wide set-up: the fixtures tests of several packages take (the hard cases' ``hc`` and
``patterns``, ``fig5``, ``ideal_config``, ``g_builds``), and, active only in mutmut's stats run
(MUTANT_UNDER_TEST is "stats"), a result computed once and shared, by a memoised function or a
fixture of session or module scope, credited to every test that uses it (tests/memo_stats.py
says why)."""

from __future__ import annotations

import os

import pytest

from tests import memo_stats, scenes
from tests.hard_cases_helpers import hc, patterns  # noqa: F401 (fixtures of the hard cases)


def _stats_run() -> bool:
    return os.environ.get("MUTANT_UNDER_TEST") == "stats"


def _mutmut_hits() -> set:
    import mutmut

    return mutmut.state()._stats


_FIXTURES = memo_stats.FixtureCredit(_mutmut_hits)


@pytest.fixture(scope="module")
def fig5():
    """The fig5 preset, loaded once per test module."""
    from dmdbench.sequences import load_sequence

    return load_sequence("fig5")


@pytest.fixture
def ideal_config():
    """The ``ideal`` bench config (bench/configs/ideal.toml): every effect off."""
    from dmdbench.bench.config import load_config

    return load_config("ideal")


@pytest.fixture
def g_builds(monkeypatch):
    """The shape (P, H, W) of each G built during the test, in order (tests/scenes.py's
    count_g_builds patches the builders)."""
    return scenes.count_g_builds(monkeypatch)


@pytest.hookimpl(tryfirst=True)
def pytest_runtest_setup(item):
    # before each test, so that a module a test imports late is covered too
    if _stats_run():
        memo_stats.install(_mutmut_hits)


@pytest.hookimpl(hookwrapper=True)
def pytest_fixture_setup(fixturedef, request):
    if not _stats_run():
        yield
        return
    with _FIXTURES.setup(fixturedef):
        yield


@pytest.hookimpl(tryfirst=True)
def pytest_runtest_call(item):
    if _stats_run():
        _FIXTURES.credit(item._fixtureinfo.name2fixturedefs)
