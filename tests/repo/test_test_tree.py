"""The test tree's own rules: mutmut's test selection is the default one less the files marked
``not_under_mutants``, and no test module imports another.

What it expects: pyproject.toml's ``pytest_add_cli_args_test_selection`` selects, for every set
of registered markers a test may carry, exactly what the default ``addopts`` selects unless the
set holds ``not_under_mutants`` (pytest keeps the last ``-m``, so the selection must repeat the
default's exclusions: it deselects 4 slow and hardware tests); and no module under tests/
imports a ``test_*`` module (shared code lives in the helper modules and conftest.py), checked
on the syntax tree of every file, function-local imports included.
"""

from __future__ import annotations

import ast
import itertools
import shlex
import tomllib

import pytest
from _pytest.mark.expression import Expression

from tests.paths import REPO_ROOT, TESTS

MARKER = "not_under_mutants"


def _pytest_tables() -> tuple[dict, dict]:
    tool = tomllib.loads((REPO_ROOT / "pyproject.toml").read_text(encoding="utf-8"))["tool"]
    return tool["pytest"]["ini_options"], tool["mutmut"]


def _last_m(args: list[str]) -> str:
    """The ``-m`` expression pytest applies to ``args``: the last one given."""
    values = [args[i + 1] for i, a in enumerate(args[:-1]) if a == "-m"]
    assert values, args
    return values[-1]


def test_mutmuts_selection_is_the_default_less_the_marked_files():
    ini, mutmut = _pytest_tables()
    selection = mutmut["pytest_add_cli_args_test_selection"]
    assert selection[0] == "tests" and not any(a.startswith("--ignore") for a in selection)
    names = [m.split(":")[0] for m in ini["markers"]]
    assert MARKER in names
    default = Expression.compile(_last_m(shlex.split(ini["addopts"])))
    # addopts comes first on pytest's command line, the selection after it
    chosen = Expression.compile(_last_m(shlex.split(ini["addopts"]) + selection))
    for n in range(len(names) + 1):
        for marks in itertools.combinations(names, n):
            expected = default.evaluate(marks.__contains__) and MARKER not in marks
            assert chosen.evaluate(marks.__contains__) == expected, marks


def imported_test_modules(source: str, package: str) -> list[str]:
    """The ``test_*`` modules that ``source`` imports (a module of the dotted ``package``;
    relative imports resolved against it), in order."""
    found = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = package.split(".")
            base = base[:len(base) - node.level + 1] if node.level else []
            module = ".".join([*base, *([node.module] if node.module else [])])
            names = [module, *(f"{module}.{a.name}" for a in node.names)]
        else:
            continue
        found += [n for n in names if any(p.startswith("test_") for p in n.split("."))]
    return found


@pytest.mark.parametrize("source, expected", [
    ("from tests.controller.test_dsp import x", ["tests.controller.test_dsp",
                                                  "tests.controller.test_dsp.x"]),
    ("def f():\n    import tests.test_a as a", ["tests.test_a"]),
    ("from . import test_b", ["tests.app.test_b"]),
    ("from ..repo.test_c import y", ["tests.repo.test_c", "tests.repo.test_c.y"]),
    ("from tests.fakes import FakeClock\nimport pytest", []),
])
def test_the_import_finder_sees_every_form(source, expected):
    assert imported_test_modules(source, "tests.app") == expected


def test_no_test_module_imports_another():
    files = sorted(TESTS.rglob("*.py"))
    assert len(files) > 100  # the whole tree, not an empty glob
    offenders = {}
    for path in files:
        package = ".".join(path.relative_to(REPO_ROOT).parent.parts)
        hits = imported_test_modules(path.read_text(encoding="utf-8"), package)
        if hits:
            offenders[str(path.relative_to(REPO_ROOT))] = hits
    assert not offenders
