"""The layers point down (docs/DESIGN.md): checked by import-linter's contract in pyproject.toml,
and by a plain scan of the sources, so that a lazy import inside a function counts too."""

from __future__ import annotations

import ast
import pathlib
import shutil
import subprocess
import sys

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
# package -> the top-level packages it may import (its own included)
ALLOWED = {
    "contracts": {"contracts"},
    "sequences": {"sequences", "contracts"},
    "bench": {"bench", "sequences", "contracts"},
    "controller": {"controller", "sequences", "contracts"},
    "dmdbench": {"dmdbench", "controller", "bench", "sequences", "contracts"},
}


def test_import_linter_contract_is_kept():
    exe = shutil.which("lint-imports") or str(pathlib.Path(sys.executable).with_name(
        "lint-imports"))
    done = subprocess.run([exe, "--config", str(ROOT / "pyproject.toml")], cwd=ROOT,
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stdout + done.stderr
    assert "2 kept, 0 broken" in done.stdout  # the layers, and no cycle between modules
    assert "No cycles between the modules of a package" in done.stdout


def _imported_packages(path: pathlib.Path) -> set[tuple[int, str]]:
    tree = ast.parse(path.read_text(), str(path))
    found = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found |= {(node.lineno, a.name.split(".")[0]) for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            found.add((node.lineno, node.module.split(".")[0]))
    return found


@pytest.mark.parametrize("package", sorted(ALLOWED))
def test_no_module_imports_a_layer_above_it_not_even_lazily(package):
    own = set(ALLOWED)
    bad = []
    for path in sorted((ROOT / package).rglob("*.py")):
        for line, top in _imported_packages(path):
            if top in own and top not in ALLOWED[package]:
                bad.append(f"{path.relative_to(ROOT)}:{line} imports {top}")
    assert not bad, "\n".join(bad)


def test_the_firmware_is_written_against_the_ports_only():
    """controller/ never reaches into bench physics (nor bench into the controller)."""
    for path in (ROOT / "controller").rglob("*.py"):
        assert all(top != "bench" for _, top in _imported_packages(path)), path


def test_only_the_five_layers_are_installed():
    """pyproject's package list: contracts, sequences, bench, controller, dmdbench and their
    sub-packages, never benchmarks/ or tests/ (a wheel built from it holds only those)."""
    import tomllib

    find_packages = pytest.importorskip("setuptools").find_packages
    config = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    packages = find_packages(str(ROOT), include=config["packages"]["find"]["include"])
    assert {p.split(".")[0] for p in packages} == set(ALLOWED)
    assert {"dmdbench.cli", "contracts.protocol", "bench.serve"} <= set(packages)
