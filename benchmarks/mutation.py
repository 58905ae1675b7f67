"""Mutation testing of the product modules: mutmut 3, with results committed between machines.

    python benchmarks/mutation.py --json [--modules dmdbench.contracts.geometry,controller.dsp]
                                         [--max-minutes 60] [--max-children 2] [--no-run]
                                         [--record] [--again] [--changed]
    python benchmarks/mutation.py --carry-over OLD NEW [--stats FILE] [--old-stats FILE]

The modules, the tests run against each mutant and the worker set-up are mutmut's
``[tool.mutmut]`` table in pyproject.toml, at the checkout's paths (``only_mutate``: the core
physics and firmware modules and four more; every product module is the goal, and the table
says why it waits). Not in it, on purpose: the OpenCL C kernels (mutmut mutates Python;
tests/bench/test_compute.py and tests/sequences/test_raster.py check the kernels against the
numpy reference at their limits), and error-message text (lines starting with ``raise`` are
not mutated; the conditions that raise are).

mutmut runs on the wheel's layout, never on the checkout: it names a mutant's module after its
file's path (``bench/optics/blur.py`` would be ``bench.optics.blur``), while the tests import
``dmdbench.bench.optics.blur``. Each run first writes the stage, build/mutation/ (git-ignored):
dmdbench/ with the four packages inside (benchmarks/staging.py), tests/, benchmarks/, docs/,
README.md, and pyproject.toml with the table at the staged paths (``source_paths`` dmdbench/).
mutmut runs there and keeps its store in build/mutation/mutants/ between runs (the copies keep
the checkout's modification times, by which mutmut re-makes a changed file's mutants).

After a run the verdicts go into benchmarks/mutation_results.jsonl (committed; one line per
function: its mutmut name, ``dmdbench.bench.optics.blur.x_blur``, its digests, the commit,
each mutant's exit code, survivors' diffs), and a run gives every mutant whose function's
source and tests digests match its line the committed verdict instead of running it
(benchmarks/mutmut_unchecked.py): a fresh clone runs only what changed. ``--no-run`` reports
from the committed results and the stage's mutants/ without running anything; ``--record``
(with it) writes the stage's verdicts into the committed results first.

``--modules`` takes dotted import names or prefixes of them, with or without the leading
``dmdbench.`` (``contracts.timeline`` is its files); without it every module runs. A run tests
only the mutants without a result in mutants/ (benchmarks/mutmut_unchecked.py): those of
functions whose code or tests changed, the survivors a new test file may kill, and those a
run cut off did not reach. So runs add up: a module at a time is fine, and a run stopped by
``--max-minutes`` (the rest stays "not checked") goes on where it stopped next time.
``--again`` re-tests every mutant of the modules.

A record's tests digest is of what the tests are, not where they sit (tests_digest_of: each
test node's id inside its file and its file's content, imports by module name, with the
helpers it imports and the conftest fixtures it asks for): moving or renaming a test file
keeps it, editing a test changes it.

``--changed`` re-tests what a change touched: a run in which the mutants of functions whose
source or tests digest differs from the committed record, or that have none, are tested (the
rest take the committed verdicts), scored alone: exit 1 below 90 %, what ``--max-minutes``
left unchecked reported, not failed. ``--changed --no-run`` lists those functions.

``--carry-over OLD NEW`` runs nothing: it rewrites to NEW's digests each committed record that
was current at commit OLD (its source digest and its tests digest are OLD's; the tests that
ran a function come from mutmut's stats: NEW's, ``--stats``, by default the stage's, and
OLD's, ``--old-stats``, or else NEW's followed back to OLD's files by content and git's rename
detection) where NEW is the same program (the function's digest context equal after
``canonical_tree``, every test it was measured with at NEW with the same content, wherever it
sits), and marks it ``carried_over`` (killed verdicts only where NEW has tests more); it
prints how many it carried and why it did not carry the rest. For a commit that renamed
imports or moved tests.

Output (``--json``): ``{"modules": {name: {"killed", "survived", "equivalent", "score", ...}},
"killed", "survived", "equivalent", "score", "survivors": [...]}``, every surviving mutant with
its diff. killed counts the mutants a test failed on, timed out on or whose test process died
of a signal (``timeout`` and ``crashed`` say how many of them); survived
counts those every test passed and those no selected test runs ("no tests"); equivalent are
the survivors argued in benchmarks/mutation_equivalent.toml (mutant name, the mutated line as
mutmut shows it, and why no test can tell it apart): an entry whose line no longer matches the
mutant is reported under ``stale_equivalents`` and counts as a survivor.
score = killed / (killed + survived). Exit status 0 when every selected module was fully
checked and scores >= 90 %, else 1.

Cost and when to run it: every product module would be 37 530 mutants (mutmut's count at
28dc627; the core modules alone were ~6000), days on 2 cores from nothing; after a change only
the touched functions are re-tested, and a fresh clone takes the committed verdicts of the
rest. Before the first mutant mutmut runs the whole test selection twice (its stats, then a
clean run). It is not part of the pytest suite; .ci/run runs a subset (the blur and the
clock); run the rest before merging changes to the modules above (docs/testing.md).
"""
from __future__ import annotations

import argparse
import ast
import contextlib
import fnmatch
import functools
import hashlib
import json
import os
import signal
import subprocess
import sys
import time
import tomllib
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import staging  # noqa: E402  (benchmarks/staging.py: the wheel's layout)

ROOT = Path(__file__).resolve().parents[1]
STAGE = ROOT / "build" / "mutation"  # mutmut's tree: the wheel's layout (git-ignored)
STAGED_BESIDE = ("tests", "benchmarks", "docs", "README.md")  # what the tests read beside it
EQUIVALENT_FILE = ROOT / "benchmarks" / "mutation_equivalent.toml"
RESULTS_FILE = ROOT / "benchmarks" / "mutation_results.jsonl"
MEASURED_AT = "measured-at"  # in mutants/: the commit the last run started at
TO_TEST = "to-test.json"  # in mutants/: the mutants the last run set out to test (--changed)
DIGEST_HEX = 16  # 64 bits of sha256: a collision among a few thousand functions is ~1e-12
GOAL = 0.90
FAILED = {1, 3, 37}  # a test failed, pytest's internal error, caught by a type check
TIMEOUT = {36, 24, 152, 255}  # mutmut's timeout codes (SIGXCPU); -24 is a signal, below
SURVIVED = {0, 5, 33}  # every test passed; no test runs the mutant


def is_killed(code: int) -> bool:
    """A test failed, the tests timed out, or the test process died of a signal (a negative
    code: SIGSEGV or SIGABRT from a broken OpenCL launch, SIGHUP sent to itself, ...)."""
    return code in FAILED or code in TIMEOUT or code < 0


def mutmut_config() -> dict:
    """pyproject.toml's ``[tool.mutmut]``, its paths those of the checkout."""
    return tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["mutmut"]


def staged_mutmut_config(cfg: dict | None = None) -> dict:
    """The table as mutmut reads it in the stage: the one source path dmdbench/ and every
    pattern of ``only_mutate`` and ``do_not_mutate`` at its staged path
    (``bench/optics/blur.py`` -> ``dmdbench/bench/optics/blur.py``); the rest unchanged."""
    out = dict(mutmut_config() if cfg is None else cfg)
    out["source_paths"] = ["dmdbench"]
    for key in ("only_mutate", "do_not_mutate"):
        if key in out:
            out[key] = [staging.staged_path(p) for p in out[key]]
    return out


def _toml_value(value) -> str:
    """A TOML value of the kinds the table holds (JSON's strings, numbers, booleans and
    arrays of them are TOML's too)."""
    if isinstance(value, list):
        return "[\n" + "".join(f"    {_toml_value(v)},\n" for v in value) + "]"
    return json.dumps(value, ensure_ascii=False)


def staged_pyproject(text: str) -> str:
    """pyproject.toml's text with its ``[tool.mutmut]`` table replaced by the staged one
    (every other table as it is: tests read some)."""
    lines = text.splitlines(keepends=True)
    start = next(i for i, line in enumerate(lines) if line.strip() == "[tool.mutmut]")
    end = next((i for i in range(start + 1, len(lines)) if lines[i].startswith("[")),
               len(lines))
    table = staged_mutmut_config(tomllib.loads(text)["tool"]["mutmut"])
    body = "".join(f"{key} = {_toml_value(value)}\n" for key, value in table.items())
    return "".join([*lines[:start], "[tool.mutmut]\n",
                    "# written by benchmarks/mutation.py from the checkout's table, at the "
                    "wheel's layout\n", body, "\n", *lines[end:]])


def stage_for_mutmut(dest: Path = STAGE) -> Path:
    """mutmut's tree at ``dest``: dmdbench/ with the four packages inside (the wheel's layout,
    benchmarks/staging.py), tests/, benchmarks/, docs/, README.md and pyproject.toml with the
    staged ``[tool.mutmut]``. mutmut's store, ``dest``/mutants, is kept: mutmut re-makes the
    mutants of a file whose modification time changed, and the copies keep the checkout's."""
    staging.stage_with(dest, STAGED_BESIDE)
    (dest / "pyproject.toml").write_text(staged_pyproject((ROOT / "pyproject.toml").read_text()),
                                         encoding="utf-8")
    return dest


def import_name(path: str) -> str:
    """The dotted name a checkout file is imported as: ``bench/optics/blur.py`` ->
    ``dmdbench.bench.optics.blur`` (mutmut's name of the staged file)."""
    return staging.staged_path(path)[:-3].replace("/", ".").removesuffix(".__init__")


def module_files() -> dict[str, Path]:
    """{dotted import name: checkout path} of every file mutmut mutates
    (``dmdbench.bench.optics.blur``: ``bench/optics/blur.py``)."""
    cfg = mutmut_config()
    out = {}
    for base in cfg["source_paths"]:
        for path in sorted((ROOT / base).rglob("*.py")):
            rel = path.relative_to(ROOT).as_posix()
            if (any(fnmatch.fnmatch(rel, pattern) for pattern in cfg["only_mutate"])
                    and not any(fnmatch.fnmatch(rel, p) for p in cfg.get("do_not_mutate", []))):
                out[import_name(rel)] = Path(rel)
    return out


def full_name(name: str) -> str:
    """A dotted name as imported: ``bench.optics.blur`` -> ``dmdbench.bench.optics.blur``
    (a name already under dmdbench, or of no package of it, as it is)."""
    return f"dmdbench.{name}" if name.split(".")[0] in staging.SUBPACKAGES else name


def select(modules: dict[str, Path], wanted: str | None) -> dict[str, Path]:
    """The modules ``wanted`` names (comma-separated; a name or a prefix of names, with or
    without the leading ``dmdbench.``)."""
    if not wanted:
        return modules
    out = {}
    for item in (w.strip() for w in wanted.split(",") if w.strip()):
        item = full_name(item)
        hits = {n: p for n, p in modules.items() if n == item or n.startswith(item + ".")}
        if not hits:
            raise SystemExit(f"mutation.py: --modules: {item!r} is none of {', '.join(modules)}")
        out.update(hits)
    return out


def _interrupted(signum, frame):
    """SIGTERM as a Ctrl-C: run_mutmut stops mutmut's session, then the script ends."""
    raise KeyboardInterrupt(f"signal {signum}")


def _stop_group(proc: subprocess.Popen) -> None:
    """Stop mutmut and its workers (its session): SIGINT, then SIGKILL after a minute."""
    if proc.poll() is not None:
        return
    os.killpg(proc.pid, signal.SIGINT)
    try:
        proc.wait(timeout=60)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()


def run_mutmut(modules: dict[str, Path], max_minutes: float | None, max_children: int,
               again: bool = False) -> dict:
    """``mutmut run`` on the modules' mutants that have no result (``again``: on all of
    them), stopped after ``max_minutes``, in the stage (``stage_for_mutmut``, written afresh
    first): mutmut names a mutant by its file's path, and the tests import the staged
    dmdbench/ by the same names."""
    stage = stage_for_mutmut()
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1",
               POCL_CACHE_DIR=os.environ.get("POCL_CACHE_DIR", str(ROOT / ".pocl-cache")))
    globs = [f"{name}.*" for name in modules]
    # mutmut re-tests every mutant a name matches; benchmarks/mutmut_unchecked.py narrows the
    # names to the mutants without a result, so that a run cut off goes on where it stopped
    runner = ["-m", "mutmut"] if again else [str(ROOT / "benchmarks" / "mutmut_unchecked.py")]
    cmd = [sys.executable, *runner, "run", "--max-children", str(max_children), *globs]
    t0 = time.monotonic()
    log = stage / "mutants" / "mutmut-run.log"  # mutmut's own output, for when it fails
    log.parent.mkdir(exist_ok=True)
    # the commit the run measures (mutmut copies the tree now): what record_results writes
    (stage / "mutants" / MEASURED_AT).write_text(git_commit() + "\n")
    with open(log, "w") as out:
        proc = subprocess.Popen(cmd, cwd=stage, env=env, stdout=out, stderr=subprocess.STDOUT,
                                start_new_session=True)
        # mutmut runs in its own session (its workers are killed as a group), so a Ctrl-C or
        # a SIGTERM (``timeout``, a CI's cancel) to this script must stop it too: never left
        # running on its own, testing mutants for hours
        previous = signal.signal(signal.SIGTERM, _interrupted)
        try:
            proc.wait(timeout=None if max_minutes is None else max_minutes * 60)
            stopped = False
        except subprocess.TimeoutExpired:
            _stop_group(proc)
            stopped = True
        except KeyboardInterrupt:
            _stop_group(proc)
            raise
        finally:
            signal.signal(signal.SIGTERM, previous)
    if proc.returncode not in (0, None) and not stopped:
        tail = log.read_text(errors="replace").replace("\r", "\n").splitlines()
        sys.stderr.write("\n".join(line for line in tail[-60:] if line.strip()) + "\n")
        raise SystemExit(f"mutation.py: mutmut run failed (exit {proc.returncode}); "
                         f"its output is in {log}")
    return {"command": " ".join(cmd[1:]), "minutes": (time.monotonic() - t0) / 60,
            "stopped_at_time_limit": stopped}


# --- the committed results (benchmarks/mutation_results.jsonl) --------------------------------
# One JSON line per mutated function: its mutmut name, a digest of its source and of the tests
# that ran it, the commit it was measured at, and each mutant's exit code (survivors with their
# diff). A run seeds mutmut's own store from the lines whose digests still match
# (mutmut_unchecked.py), so a fresh clone re-tests only the mutants whose function or tests
# changed.


def _sha(parts) -> str:
    h = hashlib.sha256()
    for part in parts:
        h.update(part.encode("utf-8"))
        h.update(b"\0")
    return h.hexdigest()[:DIGEST_HEX]


def _mangle(name: str, class_name: str) -> str:
    """mutmut's name of a function: x_name, or xǁClassǁname for a method."""
    return f"x\u01c1{class_name}\u01c1{name}" if class_name else f"x_{name}"


def _units(tree: ast.Module) -> tuple[dict[str, ast.AST], dict[str, str], list[ast.stmt]]:
    """({mangled name: function node}, {mangled name: its class ('' for none)}, the module's
    other top-level statements: imports, constants, class bodies' assignments)."""
    nodes, owner, rest = {}, {}, []

    def visit(stmts, class_name=""):
        for node in stmts:
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                key = _mangle(node.name, class_name)
                nodes[key], owner[key] = node, class_name
            elif isinstance(node, ast.ClassDef):
                rest.append(ast.ClassDef(node.name, node.bases, node.keywords, [],
                                         node.decorator_list))
                visit(node.body, f"{class_name}.{node.name}" if class_name else node.name)
            else:
                rest.append(node)

    visit(tree.body)
    return nodes, owner, rest


def _references(node: ast.AST, class_name: str, nodes: dict[str, ast.AST]) -> set[str]:
    """The module's functions ``node`` names: f(...), a class's methods through its name,
    self.m(...) in a method."""
    out = set()
    top_classes = {k.split("\u01c1")[1] for k in nodes if k.startswith("x\u01c1")}
    for sub in ast.walk(node):
        if isinstance(sub, ast.Name):
            if f"x_{sub.id}" in nodes:
                out.add(f"x_{sub.id}")
            if sub.id in top_classes:
                out |= {k for k in nodes if k.startswith(f"x\u01c1{sub.id}\u01c1")}
        elif (isinstance(sub, ast.Attribute) and isinstance(sub.value, ast.Name)
              and sub.value.id in ("self", "cls") and class_name
              and _mangle(sub.attr, class_name) in nodes):
            out.add(_mangle(sub.attr, class_name))
    return out


def function_digests(source: str) -> dict[str, str]:
    """{mutmut's function name: digest} of every function and method in ``source``. A digest
    covers the function's syntax tree (comments and layout do not count, as in mutmut's own
    hash), the module's top-level statements (a constant, an import) and, transitively, every
    function of the same module it names, so a change in a helper it calls re-tests its
    mutants too. A function of another module it calls is not seen (as in mutmut): ``--again``."""
    return _tree_digests(ast.parse(source))


def _tree_digests(tree: ast.Module) -> dict[str, str]:
    nodes, owner, rest = _units(tree)
    module_part = _sha(ast.dump(stmt) for stmt in rest)
    dumped = {key: ast.dump(node) for key, node in nodes.items()}
    refs = {key: _references(node, owner[key], nodes) for key, node in nodes.items()}
    out = {}
    for key in nodes:
        seen, todo = {key}, [key]
        while todo:
            for ref in refs[todo.pop()] - seen:
                seen.add(ref)
                todo.append(ref)
        out[key] = _sha([module_part, *(f"{k}:{dumped[k]}" for k in sorted(seen))])
    return out


def _test_file(test_name: str) -> str:
    return test_name.split("::")[0]


# --- the tests digest: what the tests are, not where they sit ---------------------------------
# A record's tests digest covers, for each test node that ran the function (mutmut's stats give
# the node ids), the node's id inside its file (``test_f[3]``, ``TestX::test_f``) and its file's
# content digest (file_tests_digest): the file's syntax tree with docstrings dropped and imports
# canonicalised, the same of every module of tests/ it imports (transitively), and of the
# conftest.py files pytest applies to it (its folder's and those above, within tests/): their
# hooks and set-up, and of their fixtures only those the file's functions ask for by name.
# Every part is named by its module name, never by its path. So moving or renaming a test
# file or a helper, re-sorting or re-writing its imports (``from tests.fakes import X`` for
# ``from fakes import X``), its comments, layout, docstrings and the markers pyproject
# registers (``pytestmark = pytest.mark.oracle``: where a test came from, or a selection, which
# the node list already is) change no digest; a change to a test's code, its parameters, a
# fixture it uses, a conftest hook, a helper it imports, the set of tests that ran the
# function, or a test's name does. Not covered: data files the tests read (as before), and
# tests/'s __init__.py files.

TESTS_DIGEST_VERSION = "tests-v2"  # in every digest: never equal to a digest of the old kind


class FolderTree:
    """The test files of a folder as tests_digest reads them (the stage, a checkout)."""

    def __init__(self, root: Path):
        self.root = Path(root).resolve()

    def read(self, path: str) -> bytes | None:
        try:
            return (self.root / path).read_bytes()
        except (FileNotFoundError, IsADirectoryError, NotADirectoryError):
            return None

    @functools.cached_property
    def test_files(self) -> list[str]:
        return sorted(p.relative_to(self.root).as_posix()
                      for p in (self.root / "tests").rglob("*.py"))


def _strip_docstrings(tree: ast.AST) -> None:
    for node in ast.walk(tree):
        if isinstance(node, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef)):
            body = node.body
            if (body and isinstance(body[0], ast.Expr) and isinstance(body[0].value, ast.Constant)
                    and isinstance(body[0].value.value, str)):
                node.body = body[1:] or [ast.Pass()]


def _module_name(path: str) -> str:
    """A module's name without its folder: tests/app/fakes.py -> fakes."""
    p = Path(path)
    return p.parent.name if p.name == "__init__.py" else p.stem


def _resolve_test_import(module: str | None, level: int, here: str,
                         files: set[str]) -> str | None:
    """The file of tests/ an import names from the file ``here`` (None: not one of them)."""
    dotted = (module or "").replace(".", "/")
    if level:
        base = Path(here).parent
        for _ in range(level - 1):
            base = base.parent
        roots = [base.as_posix()]
    else:
        roots = ["", "tests", Path(here).parent.as_posix()]  # rootdir, tests/ on sys.path, beside
    for folder in roots:
        stem = f"{folder}/{dotted}".strip("/") if dotted else folder
        for candidate in (f"{stem}.py", f"{stem}/__init__.py"):
            if candidate in files and candidate != here and not candidate.endswith("/__init__.py"):
                return candidate
    return None


class _TestImports(ast.NodeTransformer):
    """Imports of tests/'s modules by module name alone (``from tests.app.fakes import X``,
    ``from ..fakes import X``, ``from fakes import X`` -> ``from fakes import X``; ``from tests
    import fakes`` -> ``import fakes``); the files they name are collected in ``found``."""

    def __init__(self, here: str, files: set[str]):
        self.here, self.files, self.found = here, files, set()

    def _file(self, module, level=0):
        path = _resolve_test_import(module, level, self.here, self.files)
        if path is not None:
            self.found.add(path)
        return path

    def visit_Import(self, node):
        names = []
        for a in node.names:
            path = self._file(a.name)
            names.append(ast.alias(_module_name(path) if path else a.name, a.asname))
        return ast.Import(names)

    def visit_ImportFrom(self, node):
        path = self._file(node.module, node.level)
        if path is not None:
            return ast.ImportFrom(_module_name(path), node.names, 0)
        out = []
        for a in node.names:  # from tests import fakes: the module is the name imported
            sub = self._file(f"{node.module}.{a.name}" if node.module else a.name, node.level)
            out.append(ast.Import([ast.alias(_module_name(sub), a.asname or a.name)]) if sub
                       else ast.ImportFrom(node.module, [a], node.level))
        return out


def selection_markers(tree) -> frozenset[str]:
    """The markers the tree's pyproject.toml registers (oracle, slow, not_under_mutants, ...):
    they say where a test came from or select it; which tests ran is the node list itself,
    so tests_digest leaves them out of a test file (pytest's own marks, parametrize, skipif,
    usefixtures, ..., count)."""
    cache = tree.__dict__
    if "_markers" not in cache:
        data = tree.read("pyproject.toml")
        cfg = tomllib.loads(data.decode("utf-8")) if data is not None else {}
        listed = cfg.get("tool", {}).get("pytest", {}).get("ini_options", {}).get("markers", [])
        cache["_markers"] = frozenset(m.split(":")[0].split("(")[0].strip() for m in listed)
    return cache["_markers"]


def _is_selection_mark(node: ast.AST, markers) -> bool:
    """``pytest.mark.X`` or ``pytest.mark.X(...)`` for X a registered marker."""
    if isinstance(node, ast.Call):
        node = node.func
    return (isinstance(node, ast.Attribute) and node.attr in markers
            and isinstance(node.value, ast.Attribute) and node.value.attr == "mark"
            and isinstance(node.value.value, ast.Name) and node.value.value.id == "pytest")


def _strip_selection_marks(tree: ast.Module, markers) -> None:
    """Drop the registered markers from decorators and from the module's ``pytestmark``."""
    for node in ast.walk(tree):
        if isinstance(node, (ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef)):
            node.decorator_list = [d for d in node.decorator_list
                                   if not _is_selection_mark(d, markers)]
    body = []
    for stmt in tree.body:
        if (isinstance(stmt, ast.Assign) and len(stmt.targets) == 1
                and isinstance(stmt.targets[0], ast.Name) and stmt.targets[0].id == "pytestmark"):
            if _is_selection_mark(stmt.value, markers):
                continue
            if isinstance(stmt.value, (ast.List, ast.Tuple)):
                stmt.value.elts = [e for e in stmt.value.elts
                                   if not _is_selection_mark(e, markers)]
                if not stmt.value.elts:
                    continue
        body.append(stmt)
    tree.body = body


def _canonical_test_stmts(tree, path: str) -> list[tuple[ast.stmt, set[str]]] | None:
    """One file of tests/ as canonical statements (docstrings and registered markers dropped,
    imports of tests/'s modules by module name, canonical_tree), each with the files of
    tests/ it imports; None for no such file (a cache per tree object)."""
    cache = tree.__dict__.setdefault("_test_stmts", {})
    if path not in cache:
        data = tree.read(path)
        if data is None:
            cache[path] = None
            return None
        parsed = ast.parse(data)
        _strip_docstrings(parsed)
        _strip_selection_marks(parsed, selection_markers(tree))
        parsed = canonical_tree(parsed)  # the rename, one name an import, sorted runs
        files, out = set(tree.test_files), []
        for stmt in parsed.body:
            imports = _TestImports(path, files)
            done = imports.visit(stmt)
            out += [(node, imports.found) for node in (done if isinstance(done, list)
                                                       else [done])]
        cache[path] = out
    return cache[path]


def _test_tree(tree, path: str) -> tuple[str, set[str]] | None:
    """(the canonical dump of one file of tests/, the files of tests/ it imports) or None."""
    stmts = _canonical_test_stmts(tree, path)
    if stmts is None:
        return None
    module = ast.Module([node for node, _ in stmts], [])
    _sorted_imports(module)
    return ast.dump(module), set().union(*(found for _, found in stmts))


def _is_fixture(node: ast.AST) -> bool:
    if not isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
        return False
    for d in node.decorator_list:
        d = d.func if isinstance(d, ast.Call) else d
        if (isinstance(d, ast.Attribute) and d.attr == "fixture") or (
                isinstance(d, ast.Name) and d.id == "fixture"):
            return True
    return False


def _words(nodes) -> set[str]:
    """The fixtures ``nodes`` may ask for: their functions' argument names, and the strings
    given to ``usefixtures`` and ``getfixturevalue``."""
    out = set()
    for node in nodes:
        for sub in ast.walk(node):
            if isinstance(sub, ast.arg):
                out.add(sub.arg)
            elif (isinstance(sub, ast.Call) and isinstance(sub.func, ast.Attribute)
                  and sub.func.attr in ("usefixtures", "getfixturevalue")):
                out.update(a.value for a in sub.args
                           if isinstance(a, ast.Constant) and isinstance(a.value, str))
    return out


def _conftest_parts(tree, path: str):
    """(its set-up: hooks, helpers, constants, plain imports; {fixture name: [(its dump, the
    files it imports)]}) of one conftest.py; a name imported from a module of tests/ into
    it (``from tests.hard_cases_helpers import hc``) is a fixture of that name."""
    base, fixtures = [], {}
    for node, found in _canonical_test_stmts(tree, path) or []:
        if _is_fixture(node):
            fixtures.setdefault(node.name, []).append((ast.dump(node), found, node))
        elif isinstance(node, ast.ImportFrom) and found:
            for a in node.names:
                one = ast.ImportFrom(node.module, [a], node.level)
                fixtures.setdefault(a.asname or a.name, []).append((ast.dump(one), found, one))
        else:
            base.append((ast.dump(node), found))
    return base, fixtures


def _conftests_of(tree, path: str) -> list[str]:
    """The conftest.py files pytest applies to ``path``: its folder's and those above it,
    within tests/."""
    files, out = set(tree.test_files), []
    folder = Path(path).parent
    while folder.parts and folder.parts[0] == "tests":
        candidate = (folder / "conftest.py").as_posix()
        if candidate in files and candidate != path:
            out.append(candidate)
        folder = folder.parent
    return out


def file_tests_digest(tree, path: str) -> str:
    """Digest of one test file as it runs: its canonical tree (_test_tree); of the conftest.py
    files pytest applies to it, their set-up and the fixtures its functions name
    (transitively); and the canonical trees of the modules of tests/ these import
    (transitively). Each part by module name, so a file or helper that moved keeps its
    digest. 'absent' for no such file."""
    cache = tree.__dict__.setdefault("_test_digests", {})
    if path in cache:
        return cache[path]
    own = _test_tree(tree, path)
    if own is None:
        cache[path] = "absent"
        return "absent"
    parts, helpers = [], set(own[1])
    fixtures: dict[str, list] = {}
    for conftest in _conftests_of(tree, path):
        base, defined = _conftest_parts(tree, conftest)
        for dump, found in base:
            parts.append(f"conftest:{dump}")
            helpers |= found
        for name, units in defined.items():
            fixtures.setdefault(name, []).extend(units)
    words = _words(node for node, _ in _canonical_test_stmts(tree, path))
    used: set[str] = set()
    todo = sorted(words & set(fixtures))
    while todo:
        name = todo.pop()
        if name in used:
            continue
        used.add(name)
        for dump, found, node in fixtures[name]:
            parts.append(f"fixture {name}:{dump}")
            helpers |= found
            todo += sorted((_words([node]) & set(fixtures)) - used)
    seen, stack = set(helpers), sorted(helpers)
    while stack:
        for dep in sorted(_test_tree(tree, stack.pop())[1] - seen):
            seen.add(dep)
            stack.append(dep)
    parts += [f"{_module_name(f)}:{_test_tree(tree, f)[0]}" for f in seen - {path}]
    cache[path] = _sha([TESTS_DIGEST_VERSION, own[0], "|", *sorted(parts)])
    return cache[path]


def tests_digest_of(test_names, tree) -> str:
    """tests_digest over ``tree`` (FolderTree, GitTree or the like: ``read(path)`` and
    ``test_files``): each node's id inside its file and its file's file_tests_digest."""
    nodes = sorted({f"{n.partition('::')[2]}@{file_tests_digest(tree, _test_file(n))}"
                    for n in set(test_names)})
    return _sha([TESTS_DIGEST_VERSION, *nodes])


@functools.cache
def _folder_tree(root: Path, stamp: tuple) -> FolderTree:
    return FolderTree(root)


def _tests_stamp(root: Path) -> tuple:
    """The modification times and sizes of tests/'s files: a new version of one is a new tree."""
    out = []
    for p in sorted((root / "tests").rglob("*.py")):
        st = p.stat()
        out.append((p.as_posix(), st.st_mtime_ns, st.st_size))
    return tuple(out)


def tests_digest(test_names, tests_root: Path) -> str:
    """Digest of the tests that ran a function, read from the folder ``tests_root`` (whose
    tests/ they are): tests_digest_of. The folder's files are read and digested once per
    version of them."""
    root = Path(tests_root).resolve()
    return tests_digest_of(test_names, _folder_tree(root, _tests_stamp(root)))


class DigestsOfTests:
    """tests_digest of many functions over one folder, its files read once (a report)."""

    def __init__(self, tests_by_function: dict, tests_root: Path):
        self.tests_by_function, self.tree = tests_by_function, FolderTree(tests_root)
        self._done: dict[str, str] = {}

    def __call__(self, function: str) -> str:
        if function not in self._done:
            self._done[function] = tests_digest_of(self.tests_by_function.get(function, ()),
                                                   self.tree)
        return self._done[function]


def _tests_digest(test_names, helpers, file_sha) -> str:
    """The first kind of tests digest, which records measured before the tests moved have:
    the tests' names (their paths), the bytes of their files and of every helper module of
    tests/ (``file_sha(path)``: sha256 of a file's bytes, 'absent' for none). Kept to check
    that such a record was current before carrying it (carry_record)."""
    names = sorted(set(test_names))
    files = sorted({_test_file(n) for n in names})
    return _sha([*names, "|", *(f"{f}={file_sha(f)}" for f in files),
                 "|", *(f"{f}={file_sha(f)}" for f in sorted(helpers))])


def is_test_helper(path: str) -> bool:
    """A file of tests/ that the first kind of tests digest counts for every test."""
    p = Path(path)
    return p.parts[:1] == ("tests",) and p.suffix == ".py" and not p.name.startswith("test_")


def mutant_number(mutant: str) -> str:
    return mutant.partition("__mutmut_")[2]


def function_of(mutant: str) -> str:
    """dmdbench.contracts.protocol.framing.x_read_line for ...x_read_line__mutmut_3."""
    return mutant.partition("__mutmut_")[0]


def load_results(path: Path = RESULTS_FILE) -> dict[str, dict]:
    """{function name: its line} of the committed results (empty when there are none)."""
    if not path.exists():
        return {}
    out = {}
    for line in path.read_text(encoding="utf-8").splitlines():
        if line.strip():
            rec = json.loads(line)
            out[rec["function"]] = rec
    return out


def save_results(records: dict[str, dict], path: Path = RESULTS_FILE) -> None:
    """Write the lines sorted by function, one per line (a re-measured function changes one
    line of the diff), through a temporary file so a stopped write leaves the old file."""
    tmp = path.with_suffix(".tmp")
    with open(tmp, "w", encoding="utf-8") as out:
        for name in sorted(records):
            out.write(json.dumps(records[name], sort_keys=True, ensure_ascii=False) + "\n")
    os.replace(tmp, path)


def matching_verdict(rec: dict | None, mutant: str, source_digest: str,
                     tests_dig: str | None) -> int | None:
    """The committed exit code of ``mutant`` when its function's source and tests digests are
    those it was measured with (``tests_dig`` None: not known here, not compared), else None."""
    if rec is None or rec["source"] != source_digest:
        return None
    if tests_dig is not None and rec["tests"] != tests_dig:
        return None
    return rec["mutants"].get(mutant_number(mutant))


def git_commit(path: Path | None = None) -> str:
    """HEAD's short hash, '+' when ``path`` differs from it in the working tree."""
    def git(*args):
        return subprocess.run(["git", *args], cwd=ROOT, capture_output=True, text=True).stdout

    head = git("rev-parse", "--short", "HEAD").strip() or "unknown"
    dirty = path is not None and git("status", "--porcelain", "--", str(path)).strip()
    return head + ("+" if dirty else "")


def measured_commit(mutants_dir: Path, path: Path) -> str:
    """The commit the last run started at (mutants/measured-at), '+' when ``path`` differs
    from HEAD now; HEAD when no run left it."""
    at = mutants_dir / MEASURED_AT
    now = git_commit(path)
    return at.read_text().strip() + ("+" if now.endswith("+") else "") if at.exists() else now


def module_digests(path: Path) -> dict[str, str]:
    return function_digests((ROOT / path).read_text(encoding="utf-8"))


def _meta_file(mutants_dir: Path, path: Path) -> Path:
    """mutmut's store of a checkout file's mutants, at its staged path."""
    return Path(mutants_dir) / f"{staging.staged_path(str(path))}.meta"


def merge_record(old: dict | None, new: dict) -> dict:
    """A function re-measured with the same digests keeps the verdicts the new run did not
    reach; with other digests the old verdicts are dropped."""
    if old and old["source"] == new["source"] and old["tests"] == new["tests"]:
        merged = dict(old, commit=new["commit"])
        merged["mutants"] = {**old["mutants"], **{k: c for k, c in new["mutants"].items()
                                                   if c is not None or k not in old["mutants"]}}
        merged["survivors"] = {k: v for k, v in {**old.get("survivors", {}),
                                                   **new.get("survivors", {})}.items()
                               if merged["mutants"].get(k) in SURVIVED}
        return merged
    return new


def record_results(modules: dict[str, Path], mutants_dir: Path | None = None,
                   results_path: Path = RESULTS_FILE) -> int:
    """Write mutants/'s verdicts of ``modules`` into the committed results; returns how many
    functions were written. Every mutant mutmut made is written, those without a verdict as
    null, so the table of a fresh clone knows what was not reached. A function whose source
    changed since mutmut measured it (its hash in the .meta against mutmut's hash of the
    source now) is left out."""
    from mutmut.mutation.file_mutation import compute_function_hashes

    mutants_dir = mutants_dir or STAGE / "mutants"
    stats_file = mutants_dir / "mutmut-stats.json"
    if not stats_file.exists():
        return 0
    tests_by_function = json.loads(stats_file.read_text())["tests_by_mangled_function_name"]
    records = load_results(results_path)
    tests_of = DigestsOfTests(tests_by_function, mutants_dir)
    written = 0
    for name, path in modules.items():
        meta_file = _meta_file(mutants_dir, path)
        if not meta_file.exists():
            continue
        meta = json.loads(meta_file.read_text())
        source = (ROOT / path).read_text(encoding="utf-8")
        mutmut_now, digests = compute_function_hashes(source), function_digests(source)
        by_function: dict[str, dict[str, int]] = {}
        for mutant, code in meta["exit_code_by_key"].items():
            by_function.setdefault(function_of(mutant), {})[mutant] = code
        commit = measured_commit(mutants_dir, path)
        for function, codes in by_function.items():
            short = function.rpartition(".")[2]
            if short not in digests or meta["hash_by_function_name"].get(short) != \
                    mutmut_now.get(short):
                continue  # changed since it was measured: its verdicts are of older code
            new = {"function": function, "module": name, "commit": commit,
                   "source": digests[short],
                   "tests": tests_of(function),
                   "mutants": {mutant_number(m): c for m, c in sorted(codes.items())},
                   "survivors": {mutant_number(m): mutant_diff(m, path)
                                 for m, c in codes.items() if c in SURVIVED}}
            records[function] = merge_record(records.get(function), new)
            written += 1
    save_results(records, results_path)
    return written


# --- carrying the committed results over a rename (benchmarks/mutation.py --carry-over) -------
# A record's digests are of the code and the tests it was measured on, byte for byte where the
# tests are concerned. A commit that only renames (be04202: ``contracts`` imported as
# ``dmdbench.contracts``, ruff re-sorting the imports) changes every digest though the program is
# the same. carry_over rewrites a record's digests to NEW's only where (a) they are OLD's (the
# record was current at OLD) and (b) what they cover is the same program at OLD and NEW once
# canonical_tree has written both the same way.


def _unprefixed(name: str) -> str:
    """``dmdbench.bench.x`` -> ``bench.x`` (the four packages' old names); others unchanged."""
    parts = name.split(".")
    if len(parts) > 1 and parts[0] == "dmdbench" and parts[1] in staging.SUBPACKAGES:
        return ".".join(parts[1:])
    return name


class _Renamed(ast.NodeTransformer):
    """Imports one name each, the four packages by their old names; ``dmdbench.bench`` as an
    expression is ``bench`` where an ``import dmdbench...`` binds the name dmdbench."""

    def __init__(self, binds_dmdbench: bool):
        self.binds_dmdbench = binds_dmdbench

    def visit_Import(self, node):
        return [ast.Import([ast.alias(_unprefixed(a.name), a.asname)]) for a in node.names]

    def visit_ImportFrom(self, node):
        if node.level or not node.module:
            return [ast.ImportFrom(node.module, [a], node.level) for a in node.names]
        out = []
        for a in node.names:
            if node.module == "dmdbench" and a.name in staging.SUBPACKAGES:
                out.append(ast.Import([ast.alias(a.name, a.asname)]))  # binds the same name
            else:
                out.append(ast.ImportFrom(_unprefixed(node.module), [a], 0))
        return out

    def visit_Attribute(self, node):
        self.generic_visit(node)
        if (self.binds_dmdbench and isinstance(node.value, ast.Name)
                and node.value.id == "dmdbench" and node.attr in staging.SUBPACKAGES):
            return ast.Name(node.attr, node.ctx)
        return node


def _import_run(run: list[ast.stmt]) -> list[ast.stmt]:
    """A run of consecutive imports as an unordered set: sorted, each once, and ``import p``
    left out where an ``import p.sub`` of the run binds ``p`` too."""
    plain = {a.name for node in run if isinstance(node, ast.Import) for a in node.names
             if a.asname is None}
    kept = {}
    for node in run:
        if isinstance(node, ast.Import) and node.names[0].asname is None and any(
                other.startswith(node.names[0].name + ".") for other in plain):
            continue
        kept[ast.dump(node)] = node
    return [kept[k] for k in sorted(kept)]


def _sorted_imports(tree: ast.AST) -> None:
    for node in ast.walk(tree):
        for field, value in ast.iter_fields(node):
            if not (isinstance(value, list) and value and isinstance(value[0], ast.stmt)):
                continue
            out, run = [], []
            for stmt in value:
                if isinstance(stmt, (ast.Import, ast.ImportFrom)):
                    run.append(stmt)
                    continue
                out += _import_run(run) + [stmt]
                run = []
            setattr(node, field, out + _import_run(run))


def canonical_tree(tree: ast.Module) -> ast.Module:
    """``tree`` written the same way before and after the rename: in imports, ``dmdbench.<pkg>``
    is ``<pkg>`` and ``from dmdbench import <pkg>`` is ``import <pkg>`` (for the four packages),
    one name an import, each run of consecutive imports an unordered set, an ``import <pkg>``
    that an ``import <pkg>.sub`` makes redundant dropped, and ``dmdbench.<pkg>.x`` in code
    ``<pkg>.x``. Comments and layout are not in a syntax tree; everything else counts (a
    string that names a module is a string: a test whose strings were renamed differs)."""
    binds = any(isinstance(n, ast.Import) and any(
        a.asname is None and a.name.split(".")[0] == "dmdbench" for a in n.names)
        for n in ast.walk(tree))
    tree = _Renamed(binds).visit(tree)
    _sorted_imports(tree)
    return tree


def canonical_dump(source: str | bytes) -> str:
    """A module's canonical syntax tree (canonical_tree), dumped: equal for two sources that
    differ only by the rename, the order of their imports, comments and layout."""
    return ast.dump(canonical_tree(ast.parse(source)))


def canonical_digests(source: str | bytes) -> dict[str, str]:
    """function_digests of the canonical tree: what each function's digest covers, compared
    across the rename."""
    return _tree_digests(canonical_tree(ast.parse(source)))


class GitTree:
    """The files of one commit of the checkout, read with git (cached)."""

    def __init__(self, commit: str, root: Path = ROOT):
        self.root = root
        self.commit = self._git("rev-parse", "--verify", "--quiet", f"{commit}^{{commit}}")
        self.commit = self.commit.decode().strip() if self.commit else None
        self._files: dict[str, bytes | None] = {}

    def _git(self, *args) -> bytes | None:
        done = subprocess.run(["git", *args], cwd=self.root, capture_output=True)
        return done.stdout if done.returncode == 0 else None

    def short(self) -> str:
        return self.commit[:7] if self.commit else "?"

    def read(self, path: str) -> bytes | None:
        if path not in self._files:
            self._files[path] = self._git("cat-file", "blob", f"{self.commit}:{path}")
        return self._files[path]

    @functools.cached_property
    def test_files(self) -> list[str]:
        listed = self._git("ls-tree", "-r", "--name-only", self.commit, "--", "tests") or b""
        return [p for p in listed.decode().splitlines() if p.endswith(".py")]

    @functools.cached_property
    def helpers(self) -> list[str]:
        return [p for p in self.test_files if is_test_helper(p)]

    def sha(self, path: str) -> str:
        data = self.read(path)
        return "absent" if data is None else hashlib.sha256(data).hexdigest()


def _module_path(module: str, tree) -> str | None:
    """The checkout path of an import name in ``tree`` (a module or a package's __init__)."""
    stem = staging.repo_path(module.replace(".", "/") + ".py")[:-3]
    for path in (f"{stem}.py", f"{stem}/__init__.py"):
        if tree.read(path) is not None:
            return path
    return None


def _differing(paths, a, b) -> list[str]:
    return sorted(p for p in set(paths) if a.sha(p) != b.sha(p))


def _renames(old, new) -> dict[str, str]:
    """{NEW's path: OLD's} of the files of tests/ git sees renamed (or copied) between the two
    commits (``git diff -M``); {} where either is not a commit of a checkout."""
    if not (getattr(old, "commit", None) and getattr(new, "commit", None)
            and hasattr(old, "_git")):
        return {}
    listed = old._git("diff", "-M", "-C", "--name-status", old.commit, new.commit, "--",
                      "tests") or b""
    out = {}
    for line in listed.decode().splitlines():
        parts = line.split("\t")
        if parts[0][:1] in "RC" and len(parts) == 3:
            out[parts[2]] = parts[1]
    return out


def follow_moves(new_names, old, new) -> tuple[list[str], dict[str, str], list[str]]:
    """Follow the test nodes ``new_names`` of commit NEW back to OLD by content: a file stays
    where OLD has it with the same content (file_tests_digest), else it is OLD's file of the
    same content that git sees renamed to it, else OLD's one file of the same content.
    Returns (OLD's names of the nodes so found, {NEW's file: OLD's} of those that moved,
    NEW's files that OLD has in none of these ways: new, or changed)."""
    renames = _renames(old, new)
    by_content: dict[str, list[str]] = {}
    for f in old.test_files:
        if Path(f).name.startswith("test_"):
            by_content.setdefault(file_tests_digest(old, f), []).append(f)
    moved, lost = {}, []
    for f in sorted({_test_file(n) for n in new_names}):
        digest = file_tests_digest(new, f)
        same = by_content.get(digest, [])
        if f in same:
            continue
        if renames.get(f) in same:
            moved[f] = renames[f]
        elif len(same) == 1:
            moved[f] = same[0]
        else:
            lost.append(f)
    names = []
    for n in new_names:
        f, sep, rest = n.partition("::")
        if f not in lost:
            names.append(f"{moved.get(f, f)}{sep}{rest}")
    return names, moved, lost


def carry_record(rec: dict, old, new, names: list[str] | None, then=None,
                 old_names: list[str] | None = None) -> list[str]:
    """Carry one committed record from commit ``old`` to ``new`` (GitTree or the like):
    returns the reasons it is not carried (then ``rec`` is as it was), or [] after rewriting
    its digests to ``new``'s and adding ``carried_over``. ``names`` are the test nodes that
    ran the function at NEW (mutmut's stats), None where unknown; ``old_names`` those at OLD
    (stats of OLD), else NEW's followed back to OLD by content (follow_moves); ``then`` is
    the commit it was measured at, to say what changed when its tests digest is not
    ``old``'s.

    Carried when (a) the record is current at OLD (its source digest OLD's, its tests digest
    OLD's of either kind over ``old_names``: so these are the tests it was measured with) and
    (b) its function's digest context is the same at NEW after canonical_tree, and every
    test of OLD is at NEW with the same content, wherever it sits. Where NEW also has tests
    OLD did not run on it (added, or changed), only the killed verdicts are carried (the
    test that failed is still there, unchanged); its survivors become not checked, for a run
    to re-test against the new tests (``carried_over`` says ``killed_only``)."""
    reasons = []
    short = rec["function"].rpartition(".")[2]
    old_path, new_path = _module_path(rec["module"], old), _module_path(rec["module"], new)
    if old_path is None or new_path is None or old_path != new_path:
        return [f"its module's file is not at the same path in {old.short()} and {new.short()}"]
    if names is None:
        return ["tests digest not verifiable: no list of the tests that ran it "
                "(mutmut's stats, --stats)"]
    old_src, new_src = old.read(old_path), new.read(new_path)
    found, moved, lost = follow_moves(names, old, new)
    derived = old_names is None
    old_names = found if derived else old_names
    # (a) current at OLD: its source digest, and its tests digest over OLD's tests
    if function_digests(old_src).get(short) != rec["source"]:
        reasons.append(f"source digest not {old.short()}'s (its code changed before it)")
    if rec["tests"] not in (_tests_digest(old_names, old.helpers, old.sha),
                            tests_digest_of(old_names, old)):
        changed = []
        if then is not None and getattr(then, "commit", None):
            files = sorted({_test_file(n) for n in old_names} | set(then.helpers)
                           | set(old.helpers))
            changed = _differing(files, then, old)
        if derived and lost:  # the tests followed back are not those it was measured with
            reasons.append(f"tests differ between {old.short()} and {new.short()}: "
                           f"{', '.join(lost)} changed or new since {old.short()}")
        else:
            reasons.append(f"tests digest not {old.short()}'s"
                           + (f" ({', '.join(changed)} changed since {then.short()})"
                              if changed else ""))
    # (b) the same program at OLD and NEW, modulo the rename and the tests' places
    if canonical_digests(old_src).get(short) != canonical_digests(new_src).get(short):
        reasons.append(f"its code differs between {old.short()} and {new.short()} beyond "
                       "the rename")
    missing = sorted({_test_file(n) for n in set(old_names) - set(found)})
    if missing:
        reasons.append(f"tests differ between {old.short()} and {new.short()}: "
                       f"{', '.join(missing)} not at {new.short()} with the same content")
    if reasons:
        return reasons
    back = {n: f"{moved.get(_test_file(n), _test_file(n))}::{n.partition('::')[2]}"
            for n in names if _test_file(n) not in lost}
    added = sorted(n for n in names if n not in back or back[n] not in set(old_names))
    # (c) NEW's digests
    rec["source"] = function_digests(new_src)[short]
    rec["tests"] = tests_digest_of(names, new)
    rec["carried_over"] = {
        "from": old.short(), "to": new.short(), "moved_test_files": len(moved),
        "why": f"current at {old.short()}, and {new.short()} is the same program: the "
               "function's digest context equal after benchmarks/mutation.py's "
               "canonical_tree, its tests at OLD all at NEW with the same content wherever "
               "they sit (tests_digest_of)"}
    if added:
        rec["mutants"] = {k: c if c is not None and is_killed(c) else None
                          for k, c in rec["mutants"].items()}
        rec["survivors"] = {}
        rec["carried_over"]["killed_only"] = (
            f"{len(added)} test nodes at {new.short()} ran it that it was not measured with "
            f"({', '.join(sorted({_test_file(n) for n in added})[:6])}"
            + (", ..." if len({_test_file(n) for n in added}) > 6 else "")
            + "): its killed verdicts carried, the rest not checked")
    return []


def _stats(path: Path | None) -> dict:
    """mutmut's {function: test nodes} from its stats file ({} for none)."""
    if path is None or not Path(path).exists():
        return {}
    return json.loads(Path(path).read_text())["tests_by_mangled_function_name"]


def _named(stats: dict, function: str):
    return stats.get(function, stats.get(_unprefixed(function)))


def carry_over(old: str, new: str, stats_file: Path | None = None,
               results_path: Path = RESULTS_FILE, root: Path = ROOT,
               old_stats: Path | None = None) -> dict:
    """Carry every committed record from commit ``old`` to ``new`` of the git checkout
    ``root`` (carry_record) and write the results; returns the summary: how many were
    carried, how many not and why. ``stats_file``: mutmut's stats at NEW (which tests ran
    each function; default the stage's); ``old_stats``: at OLD (default: found by following
    the test files back, follow_moves)."""
    old_tree, new_tree = GitTree(old, root), GitTree(new, root)
    for given, tree in ((old, old_tree), (new, new_tree)):
        if tree.commit is None:
            raise SystemExit(f"mutation.py: --carry-over: {given!r} is no commit")
    stats_file = stats_file or STAGE / "mutants" / "mutmut-stats.json"
    tests_by_function, tests_at_old = _stats(stats_file), _stats(old_stats)
    records = load_results(results_path)
    measured = {}
    reasons: dict[str, int] = {}
    checks = {"source digest not": "source current at OLD", "tests digest not":
              "tests current at OLD", "its code differs": "code the same at NEW",
              "tests differ": "tests the same at NEW"}
    passed = dict.fromkeys(checks.values(), 0)
    carried = 0
    for function, rec in sorted(records.items()):
        if rec.get("carried_over", {}).get("to") == new_tree.short():
            carried += 1  # carried before: its digests are new's already
            continue
        at = rec.get("commit", "").rstrip("+")
        if at not in measured:
            measured[at] = GitTree(at, root) if at else None
        why = carry_record(rec, old_tree, new_tree, _named(tests_by_function, function),
                           measured[at],
                           _named(tests_at_old, function) if old_stats else None)
        carried += not why
        for reason in why:
            reasons[reason] = reasons.get(reason, 0) + 1
        if not any(r.startswith(("its module's file", "tests digest not verifiable"))
                   for r in why):
            for prefix, check in checks.items():
                passed[check] += not any(r.startswith(prefix) for r in why)
    save_results(records, results_path)
    return {"from": old_tree.short(), "to": new_tree.short(), "records": len(records),
            "carried": carried, "not_carried": len(records) - carried,
            "stats": str(stats_file) if tests_by_function else None,
            "old_stats": str(old_stats) if tests_at_old else None,
            "passed": {check.replace("OLD", old_tree.short()).replace("NEW", new_tree.short()):
                       n for check, n in passed.items()},
            "why_not": dict(sorted(reasons.items(), key=lambda kv: -kv[1]))}


# --- what a change touched (benchmarks/mutation.py --changed) ---------------------------------


def save_to_test(mutants_dir: Path, names: list[str]) -> None:
    """Note the mutants a run is about to test (mutmut_unchecked.py): those without a verdict
    in mutants/ and none committed with matching digests."""
    Path(mutants_dir, TO_TEST).write_text(json.dumps(sorted(names), indent=0) + "\n")


def changed_functions(modules: dict[str, Path], mutants_dir: Path | None = None,
                      results_path: Path = RESULTS_FILE) -> dict[str, str]:
    """{function: why it is re-tested} of the functions of ``modules`` whose committed record
    does not match: no record, its source digest or (where the stage has mutmut's stats) its
    tests digest not today's. Functions are those the committed records and mutants/ know;
    one mutmut has not made yet (a new function, a fresh clone) shows after a run."""
    mutants_dir = mutants_dir or STAGE / "mutants"
    records = load_results(results_path)
    stats_file = mutants_dir / "mutmut-stats.json"
    tests_of = _stage_digests(stats_file, mutants_dir) if stats_file.exists() else None
    out = {}
    for name, path in modules.items():
        digests = module_digests(path)
        known = {fn for fn, rec in records.items() if rec["module"] == name}
        meta_file = _meta_file(mutants_dir, path)
        if meta_file.exists():
            known |= {function_of(m) for m in json.loads(meta_file.read_text())
                      ["exit_code_by_key"]}
        for function in sorted(known):
            short, rec = function.rpartition(".")[2], records.get(function)
            if short not in digests:
                continue  # gone from the source
            if rec is None:
                out[function] = "no committed record"
            elif rec["source"] != digests[short]:
                out[function] = "source changed"
            elif tests_of is not None and rec["tests"] != tests_of(function):
                out[function] = "tests changed"
    return out


def changed_report(result: dict, mutants_dir: Path | None = None,
                   results_path: Path = RESULTS_FILE) -> dict:
    """The score of the mutants the last run set out to test (mutants/to-test.json): killed,
    survived (less the argued equivalents), and not checked where the time cap stopped it
    (reported, not failed). ``result`` is report()'s table, for the survivors' diffs."""
    mutants_dir = mutants_dir or STAGE / "mutants"
    to_test_file = mutants_dir / TO_TEST
    names = json.loads(to_test_file.read_text()) if to_test_file.exists() else []
    equivalents = load_equivalents()
    codes: dict[str, int | None] = {}
    for meta_file in mutants_dir.rglob("*.py.meta"):
        codes.update(json.loads(meta_file.read_text())["exit_code_by_key"])
    survivors = {s["mutant"]: s for s in result.get("survivors", [])}
    row = dict.fromkeys(("mutants", "killed", "survived", "equivalent", "not_checked"), 0)
    left, failed = [], []
    for name in names:
        row["mutants"] += 1
        code = codes.get(name)
        if code is None or not (is_killed(code) or code in SURVIVED):
            row["not_checked"] += 1
            left.append(name)
        elif is_killed(code):
            row["killed"] += 1
        elif name in equivalents and name not in survivors:
            row["equivalent"] += 1
        else:
            row["survived"] += 1
            failed.append(survivors.get(name, {"mutant": name}))
    checked = row["killed"] + row["survived"]
    row["score"] = round(row["killed"] / checked, 4) if checked else None
    row["survivors"] = failed
    row["not_checked_mutants"] = left
    return row


def load_equivalents() -> dict[str, dict]:
    if not EQUIVALENT_FILE.exists():
        return {}
    data = tomllib.loads(EQUIVALENT_FILE.read_text())
    return {e["mutant"]: e for e in data.get("equivalent", [])}


@contextlib.contextmanager
def _in(folder: Path):
    before = Path.cwd()
    os.chdir(folder)
    try:
        yield
    finally:
        os.chdir(before)


def mutant_diff(name: str, path: Path) -> str:
    """mutmut's diff of a mutant of the checkout file ``path``, read from the stage's mutants/
    (mutmut's helpers read pyproject.toml and mutants/ from the working directory)."""
    from mutmut.mutation.diff_apply import get_diff_for_mutant

    try:
        with _in(STAGE):
            return get_diff_for_mutant(name, path=staging.staged_path(str(path)))
    except Exception as exc:  # a mutant of an older source: report, do not stop the report
        return f"(no diff: {type(exc).__name__}: {exc})"


def added_lines(diff: str) -> list[str]:
    return [line[1:].strip() for line in diff.splitlines()
            if line.startswith("+") and not line.startswith("+++")]


def mutant_verdicts(name: str, path: Path, records: dict[str, dict],
                    mutants_dir: Path) -> dict[str, tuple[int | None, str | None]]:
    """{mutant: (exit code or None, the commit it was measured at)} of one module: the
    mutants mutmut made in ``mutants_dir`` when it has them (its verdict, else the committed
    one whose digests match), else the committed mutants of the functions the source still
    has with the digest they were measured at (the tests' digest is compared where mutmut's
    stats say which tests run each function)."""
    digests = module_digests(path)
    stats_file = mutants_dir / "mutmut-stats.json"
    tests_of = None
    if stats_file.exists():
        tests_of = _stage_digests(stats_file, mutants_dir)
    meta_file = _meta_file(mutants_dir, path)
    if meta_file.exists():
        universe = json.loads(meta_file.read_text())["exit_code_by_key"]
    else:
        universe = {f"{fn}__mutmut_{k}": None for fn, rec in records.items()
                    if rec["module"] == name for k in rec["mutants"]}
    out = {}
    for mutant, code in universe.items():
        function = function_of(mutant)
        short = function.rpartition(".")[2]
        rec = records.get(function)
        if code is not None:  # measured here; the commit is the committed line's if it agrees
            committed = (rec is not None and rec["source"] == digests.get(short)
                         and rec["mutants"].get(mutant_number(mutant)) == code)
            out[mutant] = (code, rec["commit"] if committed else "mutants/")
            continue
        tests_dig = None if tests_of is None else tests_of(function)
        verdict = (None if short not in digests
                   else matching_verdict(rec, mutant, digests[short], tests_dig))
        out[mutant] = (verdict, rec["commit"] if verdict is not None else None)
    return out


@functools.cache
def _stage_digests(stats_file: Path, mutants_dir: Path) -> DigestsOfTests:
    """The tests digests of the functions mutmut's stats name, over the stage's tests, each
    computed once per report (a digest per mutant read every test file each time: --no-run
    took minutes)."""
    return DigestsOfTests(_stats(stats_file), mutants_dir)


def survivor_diff(mutant: str, path: Path, records: dict[str, dict]) -> str:
    rec = records.get(function_of(mutant))
    stored = rec and rec.get("survivors", {}).get(mutant_number(mutant))
    return stored or mutant_diff(mutant, path)


def tally(verdicts: dict[str, tuple[int | None, str | None]], name: str, path: Path,
          records: dict[str, dict], equivalents: dict[str, dict]):
    """(the module's row, its survivors, its stale equivalents) from its verdicts."""
    row = dict.fromkeys(("mutants", "killed", "survived", "equivalent", "timeout", "crashed",
                         "no_tests", "not_checked"), 0)
    survivors, stale, commits = [], [], set()
    for mutant, (code, commit) in sorted(verdicts.items()):
        row["mutants"] += 1
        if code is None or not (is_killed(code) or code in SURVIVED):
            row["not_checked"] += 1  # no verdict, or suspicious, interrupted, skipped
            continue
        commits.add(commit)
        if is_killed(code):
            row["killed"] += 1
            row["timeout"] += code in TIMEOUT or code == -24
            row["crashed"] += code < 0 and code != -24
            continue
        diff = survivor_diff(mutant, path, records)
        entry = equivalents.get(mutant)
        if entry and entry["change"].strip() in added_lines(diff):
            row["equivalent"] += 1
            continue
        if entry:
            stale.append({"mutant": mutant, "listed_change": entry["change"], "diff": diff})
        row["survived"] += 1
        row["no_tests"] += code in (5, 33)
        survivors.append({"mutant": mutant, "module": name,
                          "status": "no tests" if code in (5, 33) else "survived",
                          "diff": diff})
    checked = row["killed"] + row["survived"]
    row["score"] = round(row["killed"] / checked, 4) if checked else None
    row["at"] = sorted(commits)
    return row, survivors, stale


def report(modules: dict[str, Path], mutants_dir: Path | None = None,
           results_path: Path = RESULTS_FILE) -> dict:
    """The table of ``modules`` from the committed results and what ``mutants_dir`` holds.
    A module with no mutant known (never measured, nothing committed) has ``mutants`` 0 and
    ``score`` None; a package ``__init__`` with nothing to mutate is left out."""
    mutants_dir = mutants_dir or STAGE / "mutants"
    records, equivalents = load_results(results_path), load_equivalents()
    per_module, survivors, stale = {}, [], []
    for name, path in modules.items():
        verdicts = mutant_verdicts(name, path, records, mutants_dir)
        if not verdicts and _meta_file(mutants_dir, path).exists():
            continue  # nothing to mutate (a package __init__)
        row, module_survivors, module_stale = tally(verdicts, name, path, records,
                                                    equivalents)
        per_module[name] = row
        survivors += module_survivors
        stale += module_stale
    out = {"modules": per_module, "survivors": survivors, "goal": GOAL}
    for key in ("mutants", "killed", "survived", "equivalent", "timeout", "crashed",
                "not_checked"):
        out[key] = sum(r[key] for r in per_module.values())
    checked = out["killed"] + out["survived"]
    out["score"] = round(out["killed"] / checked, 4) if checked else None
    if stale:
        out["stale_equivalents"] = stale
    return out


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true", help="print the report as JSON")
    parser.add_argument("--modules", help="comma-separated dotted module names or prefixes")
    parser.add_argument("--max-minutes", type=float, default=None,
                        help="stop mutmut after this long (default: no limit)")
    parser.add_argument("--max-children", type=int, default=2, help="parallel mutant workers")
    parser.add_argument("--no-run", action="store_true",
                        help="run nothing: report the committed results and mutants/")
    parser.add_argument("--record", action="store_true",
                        help="with --no-run: write mutants/'s verdicts into the committed "
                             "results first (a run always does)")
    parser.add_argument("--again", action="store_true",
                        help="re-test every mutant of the modules, not only those without a "
                             "result")
    parser.add_argument("--changed", action="store_true",
                        help="re-test what the change touched: the mutants of the functions "
                             "whose source or tests digest differs from the committed record "
                             "or that have none (within --max-minutes); exit 1 when those "
                             "re-tested score below 90 %%; what the cap left is reported")
    parser.add_argument("--carry-over", nargs=2, metavar=("OLD", "NEW"),
                        help="run nothing: rewrite the committed records current at commit OLD "
                             "to NEW's digests where NEW is the same program modulo the rename")
    parser.add_argument("--stats", type=Path,
                        help="with --carry-over: mutmut's stats at NEW (which tests ran each "
                             "function; default: the stage's mutants/mutmut-stats.json)")
    parser.add_argument("--old-stats", type=Path,
                        help="with --carry-over: mutmut's stats at OLD (default: the tests "
                             "that ran at NEW, followed back to OLD's files)")
    args = parser.parse_args(argv)
    if args.carry_over:
        summary = carry_over(*args.carry_over, stats_file=args.stats,
                             old_stats=args.old_stats)
        print(json.dumps(summary, indent=2))
        return 0
    modules = select(module_files(), args.modules)
    if args.changed and args.no_run:  # what a run would re-test, from what is here
        touched = changed_functions(modules)
        print(json.dumps({"functions": len(touched), "changed": touched,
                          "tests_compared": (STAGE / "mutants" / "mutmut-stats.json").exists()},
                         indent=2, ensure_ascii=False))
        return 0
    if args.changed:
        (STAGE / "mutants" / TO_TEST).unlink(missing_ok=True)
    run = None if args.no_run else run_mutmut(modules, args.max_minutes, args.max_children,
                                                  args.again)
    if run or args.record:
        result_lines = record_results(modules)
    result = report(modules)
    if run:
        result["run"] = run
    if run or args.record:
        result["recorded_functions"] = result_lines
    if args.changed:
        result["changed"] = changed_report(result)
    if args.json:
        print(json.dumps(result, indent=2))
    else:
        for name, r in result["modules"].items():
            score = "   -  " if r["score"] is None else f"{100 * r['score']:5.1f}%"
            print(f"{name:40s} {score}  mutants {r['mutants']:4d}  killed {r['killed']:4d}  "
                  f"survived {r['survived']:3d}  equivalent {r['equivalent']:3d}  "
                  f"not checked {r['not_checked']}  at {','.join(r['at']) or '-'}")
        total = "-" if result["score"] is None else f"{100 * result['score']:.1f}%"
        print(f"{'all':40s} {total}  killed {result['killed']}  survived {result['survived']}"
              f"  equivalent {result['equivalent']}  not checked {result['not_checked']}")
        for s in result["survivors"]:
            print(f"\n{s['mutant']} ({s['status']}):\n{s['diff']}")
    if args.changed:
        row = result["changed"]
        if not args.json:
            score = "-" if row["score"] is None else f"{100 * row['score']:.1f}%"
            print(f"\nre-tested (--changed): {row['mutants']} mutants, killed {row['killed']}, "
                  f"survived {row['survived']}, equivalent {row['equivalent']}, not checked "
                  f"{row['not_checked']} (the time cap; not a failure): {score}")
        return 0 if row["score"] is None or row["score"] >= GOAL else 1
    complete = all(r["not_checked"] == 0 for r in result["modules"].values())
    good = all(r["score"] is not None and r["score"] >= GOAL
               for r in result["modules"].values())
    return 0 if complete and good else 1


if __name__ == "__main__":
    sys.exit(main())
