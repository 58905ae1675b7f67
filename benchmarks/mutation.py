"""Mutation testing of every product module: mutmut 3, with results committed between machines.

    python benchmarks/mutation.py --json [--modules contracts.geometry,controller.dsp]
                                         [--max-minutes 60] [--max-children 2] [--no-run]
                                         [--record] [--again]

The modules, the tests run against each mutant and the worker set-up are mutmut's
``[tool.mutmut]`` table in pyproject.toml (``only_mutate``: all of contracts/, sequences/,
bench/, controller/ and dmdbench/, less ``do_not_mutate``: dmdbench/cli/, the progress bar and
the console's launcher, argument parsing and printing). Not in it, on purpose: the OpenCL C
kernels (mutmut mutates Python; tests/test_compute.py and tests/test_raster.py check the
kernels against the numpy reference at their limits), and error-message text (lines starting
with ``raise`` are not mutated; the conditions that raise are).

After a run the verdicts go into benchmarks/mutation_results.jsonl (committed; one line per
function: its digests, the commit, each mutant's exit code, survivors' diffs), and a run gives
every mutant whose function's source and tests digests match its line the committed verdict
instead of running it (benchmarks/mutmut_unchecked.py): a fresh clone runs only what changed.
``--no-run`` reports from the committed results and mutants/ without running anything;
``--record`` (with it) writes mutants/'s verdicts into the committed results first.

``--modules`` takes dotted names or prefixes of them (``contracts.timeline`` is its three files);
without it every module runs. mutmut keeps its results in ``mutants/`` (ignored by git); a run
tests only the mutants without a result there (benchmarks/mutmut_unchecked.py): those of
functions whose code or tests changed, the survivors a new test file may kill, and those a
run cut off did not reach. So runs add up: a module at a time is fine, and a run stopped by
``--max-minutes`` (the rest stays "not checked") goes on where it stopped next time.
``--again`` re-tests every mutant of the modules; ``--no-run`` only reports what
``mutants/`` holds.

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

Cost and when to run it: the whole set is 37 530 mutants (mutmut's count at 28dc627; the core
modules alone were ~6000), days on 2 cores from nothing; after a change only the touched
functions are re-tested, and a fresh clone takes the committed verdicts of the rest. It is
not part of the pytest suite; .ci/run runs a fast subset (the blur and the
clock, a few minutes); run the rest before merging changes to the modules above
(docs/testing.md).
"""

from __future__ import annotations

import argparse
import ast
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

ROOT = Path(__file__).resolve().parents[1]
EQUIVALENT_FILE = ROOT / "benchmarks" / "mutation_equivalent.toml"
RESULTS_FILE = ROOT / "benchmarks" / "mutation_results.jsonl"
MEASURED_AT = "measured-at"  # in mutants/: the commit the last run started at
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
    return tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["mutmut"]


def module_files() -> dict[str, Path]:
    """{dotted module name: source path} of every file mutmut mutates."""
    cfg = mutmut_config()
    out = {}
    for base in cfg["source_paths"]:
        for path in sorted((ROOT / base).rglob("*.py")):
            rel = path.relative_to(ROOT).as_posix()
            if (any(fnmatch.fnmatch(rel, pattern) for pattern in cfg["only_mutate"])
                    and not any(fnmatch.fnmatch(rel, p) for p in cfg.get("do_not_mutate", []))):
                name = rel[:-3].replace("/", ".").removesuffix(".__init__")
                out[name] = Path(rel)
    return out


def select(modules: dict[str, Path], wanted: str | None) -> dict[str, Path]:
    if not wanted:
        return modules
    out = {}
    for item in (w.strip() for w in wanted.split(",") if w.strip()):
        hits = {n: p for n, p in modules.items() if n == item or n.startswith(item + ".")}
        if not hits:
            raise SystemExit(f"mutation.py: --modules: {item!r} is none of {', '.join(modules)}")
        out.update(hits)
    return out


def run_mutmut(modules: dict[str, Path], max_minutes: float | None, max_children: int,
               again: bool = False) -> dict:
    """``mutmut run`` on the modules' mutants that have no result (``again``: on all of
    them), stopped after ``max_minutes``."""
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1",
               POCL_CACHE_DIR=os.environ.get("POCL_CACHE_DIR", str(ROOT / ".pocl-cache")))
    globs = [f"{name}.*" for name in modules]
    # mutmut re-tests every mutant a name matches; benchmarks/mutmut_unchecked.py narrows the
    # names to the mutants without a result, so that a run cut off goes on where it stopped
    runner = ["-m", "mutmut"] if again else [str(ROOT / "benchmarks" / "mutmut_unchecked.py")]
    cmd = [sys.executable, *runner, "run", "--max-children", str(max_children), *globs]
    t0 = time.monotonic()
    log = ROOT / "mutants" / "mutmut-run.log"  # mutmut's own output, for when it fails
    log.parent.mkdir(exist_ok=True)
    # the commit the run measures (mutmut copies the tree now): what record_results writes
    (ROOT / "mutants" / MEASURED_AT).write_text(git_commit() + "\n")
    with open(log, "w") as out:
        proc = subprocess.Popen(cmd, cwd=ROOT, env=env, stdout=out, stderr=subprocess.STDOUT,
                                start_new_session=True)
        try:
            proc.wait(timeout=None if max_minutes is None else max_minutes * 60)
            stopped = False
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGINT)
            try:
                proc.wait(timeout=60)
            except subprocess.TimeoutExpired:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait()
            stopped = True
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
    tree = ast.parse(source)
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


def tests_digest(test_names, tests_root: Path) -> str:
    """Digest of the tests that ran a function: their names, the content of the files they
    live in, and every helper module of tests/ (conftest.py, shared fixtures and data makers,
    which any test may use). A missing file counts as its absence."""
    names = sorted(set(test_names))
    files = sorted({_test_file(n) for n in names})
    root = Path(tests_root).resolve()
    helpers = sorted(p.relative_to(root).as_posix() for p in (root / "tests").rglob("*.py")
                     if not p.name.startswith("test_"))
    return _sha([*names, "|", *(f"{f}={_file_sha(root / f)}" for f in files),
                 "|", *(f"{f}={_file_sha(root / f)}" for f in helpers)])


@functools.cache
def _file_sha_cached(path: Path, mtime_ns: int, size: int) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _file_sha(path: Path) -> str:
    """sha256 of a file's bytes ('absent' for none), read once per version of the file."""
    try:
        st = path.stat()
    except FileNotFoundError:
        return "absent"
    return _file_sha_cached(path, st.st_mtime_ns, st.st_size)


def mutant_number(mutant: str) -> str:
    return mutant.partition("__mutmut_")[2]


def function_of(mutant: str) -> str:
    """contracts.protocol.framing.x_read_line for ...x_read_line__mutmut_3."""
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

    mutants_dir = mutants_dir or ROOT / "mutants"
    stats_file = mutants_dir / "mutmut-stats.json"
    if not stats_file.exists():
        return 0
    tests_by_function = json.loads(stats_file.read_text())["tests_by_mangled_function_name"]
    records = load_results(results_path)
    written = 0
    for name, path in modules.items():
        meta_file = mutants_dir / f"{path}.meta"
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
                   "tests": tests_digest(tests_by_function.get(function, []), mutants_dir),
                   "mutants": {mutant_number(m): c for m, c in sorted(codes.items())},
                   "survivors": {mutant_number(m): mutant_diff(m, path)
                                 for m, c in codes.items() if c in SURVIVED}}
            records[function] = merge_record(records.get(function), new)
            written += 1
    save_results(records, results_path)
    return written


def load_equivalents() -> dict[str, dict]:
    if not EQUIVALENT_FILE.exists():
        return {}
    data = tomllib.loads(EQUIVALENT_FILE.read_text())
    return {e["mutant"]: e for e in data.get("equivalent", [])}


def mutant_diff(name: str, path: Path) -> str:
    from mutmut.mutation.diff_apply import get_diff_for_mutant

    try:
        return get_diff_for_mutant(name, path=path)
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
    tests_by_function = (json.loads(stats_file.read_text())["tests_by_mangled_function_name"]
                         if stats_file.exists() else None)
    meta_file = mutants_dir / f"{path}.meta"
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
        tests_dig = (None if tests_by_function is None
                     else tests_digest(tests_by_function.get(function, []), mutants_dir))
        verdict = (None if short not in digests
                   else matching_verdict(rec, mutant, digests[short], tests_dig))
        out[mutant] = (verdict, rec["commit"] if verdict is not None else None)
    return out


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
    os.chdir(ROOT)  # mutmut's helpers read pyproject.toml and mutants/ from here
    mutants_dir = mutants_dir or ROOT / "mutants"
    records, equivalents = load_results(results_path), load_equivalents()
    per_module, survivors, stale = {}, [], []
    for name, path in modules.items():
        verdicts = mutant_verdicts(name, path, records, mutants_dir)
        if not verdicts and (mutants_dir / f"{path}.meta").exists():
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
    args = parser.parse_args(argv)
    modules = select(module_files(), args.modules)
    run = None if args.no_run else run_mutmut(modules, args.max_minutes, args.max_children,
                                                  args.again)
    if run or args.record:
        result_lines = record_results(modules)
    result = report(modules)
    if run:
        result["run"] = run
    if run or args.record:
        result["recorded_functions"] = result_lines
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
    complete = all(r["not_checked"] == 0 for r in result["modules"].values())
    good = all(r["score"] is not None and r["score"] >= GOAL
               for r in result["modules"].values())
    return 0 if complete and good else 1


if __name__ == "__main__":
    sys.exit(main())
