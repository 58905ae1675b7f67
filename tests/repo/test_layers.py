"""The layers point down (docs/DESIGN.md): checked by import-linter's contract in pyproject.toml,
and by a plain scan of the sources, so that a lazy import inside a function counts too."""

from __future__ import annotations

import ast
import importlib.util
import os
import pathlib
import re
import shutil
import subprocess
import sys

import pytest

from tests.paths import REPO_ROOT

# not_under_mutants: checks the source tree, which mutmut's trampolined copy is not
pytestmark = pytest.mark.not_under_mutants

ROOT = REPO_ROOT
# package -> the top-level packages it may import (its own included)
ALLOWED = {
    "contracts": {"contracts"},
    "sequences": {"sequences", "contracts"},
    "bench": {"bench", "sequences", "contracts"},
    "controller": {"controller", "sequences", "contracts"},
    "dmdbench": {"dmdbench", "controller", "bench", "sequences", "contracts"},
}


def _staging():
    spec = importlib.util.spec_from_file_location("staging", ROOT / "benchmarks" / "staging.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_import_linter_contract_is_kept(tmp_path):
    """import-linter reads the modules from their files, so it runs on the wheel's layout
    (benchmarks/staging.py), where bench/ and the rest sit inside dmdbench/."""
    exe = shutil.which("lint-imports") or str(pathlib.Path(sys.executable).with_name(
        "lint-imports"))
    _staging().stage(tmp_path)
    env = {**os.environ, "PYTHONPATH": str(tmp_path)}
    done = subprocess.run([exe, "--config", str(ROOT / "pyproject.toml")], cwd=tmp_path,
                          capture_output=True, text=True, timeout=300, env=env)
    assert done.returncode == 0, done.stdout + done.stderr
    assert "2 kept, 0 broken" in done.stdout  # the layers, and no cycle between modules
    assert "No cycles between the modules of a package" in done.stdout


def test_the_application_layer_names_every_module_of_dmdbench():
    """A module of dmdbench/ left out of the contract's top layer would be checked by nothing."""
    import tomllib

    config = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["importlinter"]
    layers = next(c for c in config["contracts"] if c["type"] == "layers")["layers"]
    listed = {name.strip() for name in layers[0].split(":")}
    present = {p.stem for p in (ROOT / "dmdbench").iterdir()
               if p.name != "__init__.py" and (p.suffix == ".py" or (p / "__init__.py").is_file())}
    assert listed == present


def _layer(module: str, names=()) -> set[str]:
    """The layers a module path names: ``dmdbench.bench.x`` is bench, ``dmdbench.api`` the
    application (dmdbench), ``from dmdbench import bench`` bench."""
    parts = module.split(".")
    if parts[0] != "dmdbench":
        return {parts[0]}
    if len(parts) > 1:
        return {parts[1] if parts[1] in ALLOWED else "dmdbench"}
    return {n if n in ALLOWED else "dmdbench" for n in names} or {"dmdbench"}


def _imported_packages(path: pathlib.Path) -> set[tuple[int, str]]:
    tree = ast.parse(path.read_text(), str(path))
    found = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found |= {(node.lineno, layer) for a in node.names for layer in _layer(a.name)}
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            found |= {(node.lineno, layer)
                      for layer in _layer(node.module, [a.name for a in node.names])}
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


def test_one_installed_name_and_every_package_folder_listed():
    """pyproject's package list installs everything inside dmdbench (no top-level name that
    another distribution also installs) and names every package folder of the five, never
    benchmarks/ or tests/."""
    import tomllib

    config = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    listed = set(config["packages"])
    assert {p.split(".")[0] for p in listed} == {"dmdbench"}
    folders = set()
    for top in ALLOWED:
        for init in (ROOT / top).rglob("__init__.py"):
            rel = init.parent.relative_to(ROOT).parts
            folders.add(".".join(rel if top == "dmdbench" else ("dmdbench", *rel)))
    assert listed == folders
    assert {f"dmdbench.{name}": name for name in set(ALLOWED) - {"dmdbench"}} == \
        config["package-dir"]


def test_the_wheel_installs_one_top_level_name(tmp_path):
    """``pip show -f dmdbench``'s files, from the wheel pip builds: everything under
    dmdbench/ (the package data too), nothing else at the top."""
    import zipfile

    # built from a copy: setuptools leaves build/ beside the sources it builds
    src = tmp_path / "src"
    shutil.copytree(ROOT, src, ignore=shutil.ignore_patterns(
        ".git", ".venv", "build", "mutants", "__pycache__", ".pocl-cache", ".hypothesis",
        "*.egg-info", "*.h5", "compare-out", "tradeoff-out"))
    done = subprocess.run([sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", str(src),
                           "-w", str(tmp_path)], capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stdout + done.stderr
    (wheel,) = tmp_path.glob("dmdbench-*.whl")
    names = zipfile.ZipFile(wheel).namelist()
    dist_info = "-".join(wheel.name.split("-")[:2]) + ".dist-info"
    assert {n.split("/")[0] for n in names} == {"dmdbench", dist_info}
    for data in ("dmdbench/bench/compute/integer.cl", "dmdbench/sequences/raster.cl",
                 "dmdbench/sequences/presets/fig5.toml", "dmdbench/bench/configs/paper.toml",
                 "dmdbench/controller/firmware/controller.py"):
        assert data in names


OLD_NAME = re.compile(r"(?:^|\\n|[\"'(])\s*(?:from|import) (?:contracts|bench|controller|sequences)"
                      r"\b", re.M)


def test_nothing_imports_a_package_by_its_old_top_level_name():
    """In a checkout, ``import controller`` still finds the folder (a second copy of the
    module, beside dmdbench.controller); installed, it fails. Code and code in strings (a
    child process's script) use the dmdbench.* names. tests/repo/test_mutation_results.py is left
    out: it checks that the mutation digests read the old and the new names alike."""
    found = []
    for path in sorted(ROOT.rglob("*.py")):
        rel = path.relative_to(ROOT)
        if rel.parts[0] in (".venv", "build", "mutants") or rel.name == "test_mutation_results.py":
            continue
        for m in OLD_NAME.finditer(path.read_text()):
            found.append(f"{rel}: {m.group(0).strip()!r}")
    assert not found, "\n".join(found)
