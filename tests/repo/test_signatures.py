"""Every function of the application (dmdbench/) and the controller (controller/) takes at most
MAX_PARAMETERS parameters (``self``/``cls`` not counted, ``*args`` and ``**kwargs`` one each):
options that travel together are one object (RunSettings, RunOptions, tradeoff.Grid,
sweep.Cluster, pipeline.Reconstruction), never a long list passed down a chain."""

from __future__ import annotations

import ast
import pathlib

import pytest

from tests.paths import REPO_ROOT

ROOT = REPO_ROOT
MAX_PARAMETERS = 8


def parameter_counts(source: str) -> dict[str, int]:
    """{function name with its line: parameters} of every function in ``source``."""
    out = {}
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
            a = node.args
            names = [x.arg for x in a.posonlyargs + a.args + a.kwonlyargs]
            if names and names[0] in ("self", "cls"):
                names = names[1:]
            out[f"{node.name}:{node.lineno}"] = (len(names) + (a.vararg is not None)
                                                 + (a.kwarg is not None))
    return out


def test_the_count_counts_every_kind_of_parameter():
    source = ("def f(a, /, b, *args, c, d=1, **kw): pass\n"
              "class K:\n    def m(self, x): pass\n")
    assert parameter_counts(source) == {"f:1": 6, "m:3": 1}


def _files(package: str) -> list[pathlib.Path]:
    """The package's own .py files, found where it is imported from: the application
    (dmdbench/ less the four packages, which the wheel's layout puts inside it: mutmut's
    copy) or the controller."""
    import importlib

    import dmdbench

    folder = pathlib.Path(importlib.import_module(f"dmdbench.{package}").__file__).parent \
        if package != "dmdbench" else pathlib.Path(dmdbench.__file__).parent
    inside = {folder / name for name in dmdbench.SUBPACKAGES}
    return sorted(p for p in folder.rglob("*.py") if not any(d in p.parents for d in inside))


@pytest.mark.parametrize("package", ["dmdbench", "controller"])
def test_no_function_takes_more_than_eight_parameters(package):
    files = _files(package)
    assert len(files) > 10
    long = [f"{path}:{name} takes {n}" for path in files
            for name, n in parameter_counts(path.read_text()).items() if n > MAX_PARAMETERS]
    assert not long, "\n".join(long)
