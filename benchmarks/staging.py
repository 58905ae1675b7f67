"""The wheel's layout in a folder: dmdbench/ with contracts/, sequences/, bench/ and
controller/ inside it, as pyproject.toml's package-dir installs them. Tools that find modules
by their files (import-linter's graph, mutmut's mutant names) read this layout; the checkout
keeps the four folders beside dmdbench/ (docs/DESIGN.md).

    python benchmarks/staging.py DEST            # writes DEST/dmdbench
    python benchmarks/staging.py --lint-imports  # import-linter's contracts on a staged copy

(plain ``lint-imports`` in the checkout cannot see the four folders inside ``dmdbench`` and
says "module dmdbench.contracts does not exist": run it through this.)

``stage_with`` adds other paths of the checkout beside it (tests/, docs/, ...), for a tool that
runs the tests on the staged tree (benchmarks/mutation.py stages mutmut's tree so).
"""

from __future__ import annotations

import shutil
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SUBPACKAGES = ("contracts", "sequences", "bench", "controller")
_SKIP = shutil.ignore_patterns("__pycache__", "*.pyc")


def stage(dest: Path, root: Path = ROOT) -> Path:
    """Copy ``root``'s dmdbench/ and its four sibling packages into ``dest``/dmdbench (replacing
    what was there); returns ``dest``."""
    dest = Path(dest)
    target = dest / "dmdbench"
    if target.exists():
        shutil.rmtree(target)
    shutil.copytree(root / "dmdbench", target, ignore=_SKIP)
    for name in SUBPACKAGES:
        shutil.copytree(root / name, target / name, ignore=_SKIP)
    return dest


def stage_with(dest: Path, extra, root: Path = ROOT) -> Path:
    """``stage`` plus each path of ``extra`` (relative to ``root``: folders and files, each
    replacing what ``dest`` had under its name); returns ``dest``. Files are copied with their
    modification times (a tool that compares them, as mutmut does, sees an unchanged file as
    unchanged); a name ``root`` lacks is skipped."""
    dest = stage(dest, root)
    for rel in extra:
        source, target = Path(root) / rel, dest / rel
        if not source.exists():
            continue
        if target.is_dir() and not target.is_symlink():
            shutil.rmtree(target)
        elif target.exists():
            target.unlink()
        if source.is_dir():
            shutil.copytree(source, target, ignore=_SKIP)
        else:
            target.parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(source, target)
    return dest


def repo_path(staged: str) -> str:
    """The checkout's path of a staged file: ``dmdbench/bench/x.py`` -> ``bench/x.py``."""
    parts = Path(staged).parts
    if len(parts) > 2 and parts[0] == "dmdbench" and parts[1] in SUBPACKAGES:
        return str(Path(*parts[1:]))
    return str(Path(staged))


def staged_path(path: str) -> str:
    """The staged path of a checkout file: ``bench/x.py`` -> ``dmdbench/bench/x.py``."""
    parts = Path(path).parts
    if parts and parts[0] in SUBPACKAGES:
        return str(Path("dmdbench", *parts))
    return str(Path(path))


def lint_imports() -> int:
    """``lint-imports`` with pyproject.toml's contracts on a staged copy (a temporary folder);
    returns its exit status, its report printed."""
    import os
    import subprocess
    import tempfile

    exe = shutil.which("lint-imports") or str(Path(sys.executable).with_name("lint-imports"))
    with tempfile.TemporaryDirectory() as folder:
        stage(Path(folder))
        env = {**os.environ, "PYTHONPATH": folder}
        return subprocess.run([exe, "--config", str(ROOT / "pyproject.toml")], cwd=folder,
                              env=env).returncode


def main(argv=None) -> int:
    import argparse

    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    what = parser.add_mutually_exclusive_group(required=True)
    what.add_argument("dest", nargs="?", type=Path, help="the folder to write DEST/dmdbench in")
    what.add_argument("--lint-imports", action="store_true",
                      help="import-linter's contracts on a staged copy")
    args = parser.parse_args(argv)
    if args.lint_imports:
        return lint_imports()
    print(stage(args.dest) / "dmdbench")
    return 0


if __name__ == "__main__":
    sys.exit(main())
