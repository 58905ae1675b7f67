"""Mutation testing of the core: mutmut 3 over the modules that hold the physics and arithmetic.

    python benchmarks/mutation.py --json [--modules contracts.geometry,controller.dsp]
                                         [--max-minutes 60] [--max-children 2] [--no-run]

The modules, the tests run against each mutant and the worker set-up are mutmut's
``[tool.mutmut]`` table in pyproject.toml (``only_mutate``: contracts/geometry.py,
contracts/timeline/, the host code of bench/compute/ and its numpy reference, the OpenCL
raster's host code sequences/raster.py, contracts/patterns/ (patterns, dithering,
bit-planes), bench/pattern_dmd/dmd.py (the DMD 2 schedule), the effect stages
bench/optics/blur.py, bench/pmt/stages.py, bench/effects/timing.py, controller/dsp.py,
controller/run_file.py, and the firmware's segmentation, triple assembly, clock and block
DSP, controller/firmware/{segment,triples,schedule,pipeline}.py). Not in it, on purpose:
the OpenCL C kernels (mutmut mutates Python; tests/test_compute.py and tests/test_raster.py
check the kernels against the numpy reference at their limits, e.g. the 16-bit lane flush),
and error-message text (lines starting with ``raise`` are not mutated; the conditions that
raise are).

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

Cost and when to run it: the whole set is ~6000 mutants (1400 of them the firmware's), many
hours on 2 cores from a cold ``mutants/``; after a change only the touched functions are
re-tested. It is not part of the pytest suite; .ci/run runs a fast subset (the blur and the
clock, a few minutes); run the rest before merging changes to the modules above
(docs/testing.md).
"""

from __future__ import annotations

import argparse
import fnmatch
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
            if any(fnmatch.fnmatch(rel, pattern) for pattern in cfg["only_mutate"]):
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


def report(modules: dict[str, Path]) -> dict:
    os.chdir(ROOT)  # mutmut's helpers read pyproject.toml and mutants/ from here
    equivalents = load_equivalents()
    per_module, survivors, stale = {}, [], []
    for name, path in modules.items():
        meta = ROOT / "mutants" / f"{path}.meta"
        codes = json.loads(meta.read_text())["exit_code_by_key"] if meta.exists() else {}
        row = dict.fromkeys(("killed", "survived", "equivalent", "timeout", "crashed",
                             "no_tests", "not_checked"), 0)
        for mutant, code in sorted(codes.items()):
            if code is None:
                row["not_checked"] += 1
            elif is_killed(code):
                row["killed"] += 1
                row["timeout"] += code in TIMEOUT or code == -24
                row["crashed"] += code < 0 and code != -24
            elif code in SURVIVED:
                diff = mutant_diff(mutant, path)
                entry = equivalents.get(mutant)
                if entry and entry["change"].strip() in added_lines(diff):
                    row["equivalent"] += 1
                    continue
                if entry:
                    stale.append({"mutant": mutant, "listed_change": entry["change"],
                                  "diff": diff})
                row["survived"] += 1
                row["no_tests"] += code in (5, 33)
                survivors.append({"mutant": mutant, "module": name,
                                  "status": "no tests" if code in (5, 33) else "survived",
                                  "diff": diff})
            else:  # suspicious, interrupted, skipped: not a verdict
                row["not_checked"] += 1
        if meta.exists() and not codes:
            continue  # nothing to mutate (a package __init__)
        if not codes:
            row["not_checked"] = None  # never generated: run without --no-run first
        checked = row["killed"] + row["survived"]
        row["score"] = round(row["killed"] / checked, 4) if checked else None
        per_module[name] = row
    killed = sum(r["killed"] for r in per_module.values())
    survived = sum(r["survived"] for r in per_module.values())
    out = {"modules": per_module, "killed": killed, "survived": survived,
           "equivalent": sum(r["equivalent"] for r in per_module.values()),
           "timeout": sum(r["timeout"] for r in per_module.values()),
           "crashed": sum(r["crashed"] for r in per_module.values()),
           "not_checked": sum(r["not_checked"] or 0 for r in per_module.values()),
           "score": round(killed / (killed + survived), 4) if killed + survived else None,
           "goal": GOAL, "survivors": survivors}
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
    parser.add_argument("--no-run", action="store_true", help="only report mutants/ as it is")
    parser.add_argument("--again", action="store_true",
                        help="re-test every mutant of the modules, not only those without a "
                             "result")
    args = parser.parse_args(argv)
    modules = select(module_files(), args.modules)
    run = None if args.no_run else run_mutmut(modules, args.max_minutes, args.max_children,
                                                  args.again)
    result = report(modules)
    if run:
        result["run"] = run
    if args.json:
        print(json.dumps(result, indent=2))
    else:
        for name, r in result["modules"].items():
            score = "   -  " if r["score"] is None else f"{100 * r['score']:5.1f}%"
            print(f"{name:32s} {score}  killed {r['killed']:4d}  survived {r['survived']:3d}  "
                  f"equivalent {r['equivalent']:3d}  not checked {r['not_checked']}")
        total = "-" if result["score"] is None else f"{100 * result['score']:.1f}%"
        print(f"{'all':32s} {total}  killed {result['killed']}  survived {result['survived']}"
              f"  equivalent {result['equivalent']}  not checked {result['not_checked']}")
        for s in result["survivors"]:
            print(f"\n{s['mutant']} ({s['status']}):\n{s['diff']}")
    complete = all(r["not_checked"] == 0 for r in result["modules"].values())
    good = all(r["score"] is not None and r["score"] >= GOAL
               for r in result["modules"].values())
    return 0 if complete and good else 1


if __name__ == "__main__":
    sys.exit(main())
