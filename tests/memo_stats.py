"""Memoised functions under mutmut's stats run: every test that uses a cached result is
counted as a test of the code that made it.

mutmut runs a mutant only against the tests its stats run saw calling the mutated function.
A function behind ``functools.cache`` (the moment patterns, a rendered preset) runs once per
process, so the stats run credits only the first test that filled the cache: the dithering's
mutants were run against 8 tests, none of which looks at the grey weights, and survived.

During the stats run (MUTANT_UNDER_TEST is "stats") ``install`` wraps each module-level
memoised function of the project: the first call for a key runs it and keeps the set of
functions it hit; a later call for the same key (a cache hit) adds that set to the test's
hits. The caches are emptied when the wrapper goes in, so no fill is lost to collection.
A fixture of session or module scope is the same case (its set-up runs for the first test
that asks for it): ``fixture_setup`` keeps the hits of each set-up and ``credit`` adds them to
every test that uses the fixture. tests/conftest.py calls these from pytest's hooks.
Nothing changes outside the stats run: the mutants themselves run with the plain caches
(each mutant's process fills them afresh with the mutated code).
"""

from __future__ import annotations

import functools
import sys
from collections.abc import Callable, Iterable
from contextlib import contextmanager, nullcontext

PACKAGES = ("contracts", "bench", "controller", "sequences", "dmdbench")


def replaying(cached: Callable, hits: Callable[[], set]) -> Callable:
    """``cached`` (a functools.cache function) whose cache hits add the hits of its fill to
    ``hits()``, the set of functions the running test has called."""
    fills: dict = {}

    @functools.wraps(cached)
    def call(*args, **kwargs):
        key = (args, tuple(sorted(kwargs.items())))
        seen = hits()
        if key in fills:
            seen |= fills[key]
            return cached(*args, **kwargs)
        with capture(hits, fills, key):
            return cached(*args, **kwargs)

    def cache_clear():
        fills.clear()
        cached.cache_clear()

    call.cache_clear = cache_clear
    call.cache_info = cached.cache_info
    call.replaying = True
    return call


def memoised(modules: Iterable) -> list[tuple[object, str, Callable]]:
    """(module, name, function) of every module-level functools.cache function defined in
    ``modules``."""
    out = []
    for module in modules:
        for name, value in list(vars(module).items()):
            if (callable(value) and hasattr(value, "cache_clear") and hasattr(value, "__wrapped__")
                    and getattr(value, "__module__", None) == module.__name__
                    and not getattr(value, "replaying", False)):
                out.append((module, name, value))
    return out


def project_modules() -> list:
    return [m for name, m in list(sys.modules.items())
            if m is not None and name.split(".")[0] in PACKAGES]


def install(hits: Callable[[], set]) -> list[str]:
    """Wrap every memoised function of the loaded project modules (and every reference to it
    that another module imported); returns their dotted names."""
    modules = project_modules()
    names = []
    for module, name, fn in memoised(modules):
        fn.cache_clear()
        wrapper = replaying(fn, hits)
        for other in modules:
            for attr, value in list(vars(other).items()):
                if value is fn:
                    setattr(other, attr, wrapper)
        names.append(f"{module.__name__}.{name}")
    return names


@contextmanager
def capture(hits: Callable[[], set], into: dict, key) -> None:
    """Run the block with the running test's hits set aside; ``into[key]`` gets the hits the
    block made, and the test keeps them too."""
    seen = hits()
    before = set(seen)
    seen.clear()
    try:
        yield
    finally:
        into[key] = set(seen)
        seen |= before


class FixtureCredit:
    """The hits of each shared fixture's set-up, credited to every test that uses it."""

    def __init__(self, hits: Callable[[], set]):
        self.hits = hits
        self.by_fixture: dict[int, set] = {}

    def setup(self, fixturedef):
        """A context for pytest_fixture_setup: function-scoped fixtures run for every test and
        need nothing."""
        if fixturedef.scope == "function":
            return nullcontext()
        return capture(self.hits, self.by_fixture, id(fixturedef))

    def credit(self, name2fixturedefs: dict) -> None:
        """Add the set-up hits of every fixture a test uses (pytest's name2fixturedefs)."""
        seen = self.hits()
        for defs in name2fixturedefs.values():
            for fixturedef in defs:
                seen |= self.by_fixture.get(id(fixturedef), set())
