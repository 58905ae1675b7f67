"""The committed mutation results (benchmarks/mutation_results.jsonl, benchmarks/mutation.py):
a function's digest follows its source (and the module statements and same-module helpers it
uses), the tests' digest follows the tests that ran it, a mutant whose digests match is not
run again, and the table's arithmetic; mutmut's tree is the wheel's layout, the results are
keyed by import names, and a record is carried over a rename only where it was current and
the program is the same. No mutmut run: mutmut's store is written by hand.

What it expects: the committed mutation results: digests, seeding mutmut's store, merging, the
table's arithmetic (no mutmut run)
"""

from __future__ import annotations

import importlib.util
import json
import os
import subprocess
import sys
import time
import tomllib
from pathlib import Path

import pytest

from tests.paths import REPO_ROOT

# not_under_mutants: reads the sources that mutmut's copy has rewritten
pytestmark = pytest.mark.not_under_mutants

ROOT = REPO_ROOT


def _load(name: str, path: Path):
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    return module


mutation = _load("mutation", ROOT / "benchmarks" / "mutation.py")
mutmut = pytest.importorskip("mutmut")  # mutmut_unchecked imports mutmut's CLI
unchecked = _load("mutmut_unchecked_for_tests", ROOT / "benchmarks" / "mutmut_unchecked.py")

SOURCE = '''
LIMIT = 10


def helper(x):
    return x + 1


def uses_helper(x):
    # a comment
    return helper(x) * 2


def alone(x):
    return x - 1


def uses_limit(x):
    return x < LIMIT


class Box:
    def size(self):
        return self.inner()

    def inner(self):
        return 3
'''


def digests(source: str) -> dict[str, str]:
    return mutation.function_digests(source)


def test_function_names_are_mutmuts():
    from mutmut.mutation.file_mutation import compute_function_hashes

    for path in ("contracts/limits.py", "controller/plausibility.py", "controller/dsp.py"):
        source = (ROOT / path).read_text()
        assert set(digests(source)) == set(compute_function_hashes(source))
    assert set(digests(SOURCE)) == {"x_helper", "x_uses_helper", "x_alone", "x_uses_limit",
                                    "x\u01c1Box\u01c1size", "x\u01c1Box\u01c1inner"}


def test_a_digest_changes_with_its_functions_source_only():
    before = digests(SOURCE)
    after = digests(SOURCE.replace("return x - 1", "return x - 2"))
    assert after["x_alone"] != before["x_alone"]
    for other in set(before) - {"x_alone"}:
        assert after[other] == before[other], other
    # a comparison flipped, an argument renamed: each a new digest
    assert digests(SOURCE.replace("x < LIMIT", "x <= LIMIT"))["x_uses_limit"] != \
        before["x_uses_limit"]
    assert digests(SOURCE.replace("def alone(x):\n    return x - 1",
                                  "def alone(y):\n    return y - 1"))["x_alone"] != \
        before["x_alone"]


def test_comments_and_layout_do_not_change_a_digest():
    before = digests(SOURCE)
    after = digests(SOURCE.replace("# a comment", "# another comment")
                    .replace("return helper(x) * 2", "return helper(x)*2"))
    assert after == before


def test_a_helper_a_method_or_a_module_constant_changes_its_users_digests():
    before = digests(SOURCE)
    helper = digests(SOURCE.replace("return x + 1", "return x + 2"))
    assert helper["x_uses_helper"] != before["x_uses_helper"]
    assert helper["x_alone"] == before["x_alone"]  # it names no helper
    method = digests(SOURCE.replace("return 3", "return 4"))
    assert method["x\u01c1Box\u01c1size"] != before["x\u01c1Box\u01c1size"]
    constant = digests(SOURCE.replace("LIMIT = 10", "LIMIT = 11"))
    assert all(constant[k] != before[k] for k in before)  # every function sees the module


def write_tests(root: Path, files: dict[str, str]) -> None:
    for rel, text in files.items():
        (root / rel).parent.mkdir(parents=True, exist_ok=True)
        (root / rel).write_text(text)


def test_the_tests_digest_follows_the_tests_that_ran(tmp_path):
    write_tests(tmp_path, {"tests/test_a.py": "from tests.shared import Y\n\n\n"
                                              "def test_1(): assert Y\n",
                           "tests/test_b.py": "def test_2(): pass\n",
                           "tests/shared.py": "Y = 2\n",
                           "tests/other.py": "Z = 3\n",
                           "tests/conftest.py": "\n"})
    names = ["tests/test_a.py::test_1"]
    first = mutation.tests_digest(names, tmp_path)
    assert mutation.tests_digest(list(reversed(names + names)), tmp_path) == first
    write_tests(tmp_path, {"tests/test_b.py": "def test_2(): assert 1\n"})  # not run by it
    assert mutation.tests_digest(names, tmp_path) == first
    write_tests(tmp_path, {"tests/other.py": "Z = 4\n"})  # a helper it does not import
    assert mutation.tests_digest(names, tmp_path) == first
    write_tests(tmp_path, {"tests/test_a.py": "from tests.shared import Y\n\n\n"
                                              "def test_1(): assert Y == 2\n"})
    second = mutation.tests_digest(names, tmp_path)
    assert second != first
    assert mutation.tests_digest(names + ["tests/test_b.py::test_2"], tmp_path) != second
    write_tests(tmp_path, {"tests/conftest.py": "X = 1\n"})  # set-up every test runs under
    third = mutation.tests_digest(names, tmp_path)
    assert third != second
    write_tests(tmp_path, {"tests/shared.py": "Y = 3\n"})  # a helper it imports
    assert mutation.tests_digest(names, tmp_path) != third
    assert mutation.tests_digest([], tmp_path) != mutation.tests_digest(names, tmp_path)


PYPROJECT = '[tool.pytest.ini_options]\nmarkers = ["oracle: from elsewhere", "hard: edges"]\n'

TEST_BEFORE = '''"""The test before the move."""
import pytest
from tests.fakes import Fake
from dmdbench.contracts.limits import check_size


@pytest.mark.parametrize("n", [1, 2])
def test_small(n, tmp_path):
    assert check_size(n) == Fake().echo(n)
'''

# moved to tests/contracts/, its helper to tests/helpers/: the imports follow, a registered
# marker, a docstring and a comment are new; the code is the same
TEST_AFTER = '''"""The test after the move: another docstring."""
from dmdbench.contracts.limits import check_size

import pytest
from tests.helpers.fakes import Fake

pytestmark = pytest.mark.oracle


@pytest.mark.hard
@pytest.mark.parametrize("n", [1, 2])
def test_small(n, tmp_path):
    # a comment
    assert check_size(n) == Fake().echo(n)
'''

FAKES = "class Fake:\n    def echo(self, n):\n        return n\n"
CONFTEST = ("import pytest\n\n\n@pytest.fixture\ndef used(tmp_path):\n    return 1\n\n\n"
            "@pytest.fixture\ndef unused():\n    return 2\n")


def moved_case(root: Path, after: bool, test: str | None = None, conftest: str = CONFTEST,
               fakes: str = FAKES) -> list[str]:
    """The tests before or after the move under ``root``; returns the node ids."""
    for rel in ("tests/test_small.py", "tests/fakes.py", "tests/contracts/test_limits_small.py",
                "tests/helpers/fakes.py"):
        (root / rel).unlink(missing_ok=True)
    where = "tests/contracts/test_limits_small.py" if after else "tests/test_small.py"
    write_tests(root, {"pyproject.toml": PYPROJECT, "tests/conftest.py": conftest,
                       where: test or (TEST_AFTER if after else TEST_BEFORE),
                       ("tests/helpers/fakes.py" if after else "tests/fakes.py"): fakes})
    return [f"{where}::test_small[1]", f"{where}::test_small[2]"]


def test_a_moved_but_unchanged_test_file_keeps_its_tests_digest(tmp_path):
    before = mutation.tests_digest(moved_case(tmp_path, after=False), tmp_path)
    assert mutation.tests_digest(moved_case(tmp_path, after=True), tmp_path) == before
    # a fixture the test does not ask for, and a helper moved with it, change nothing either
    names = moved_case(tmp_path, after=True,
                       conftest=CONFTEST.replace("return 2", "return 3"))
    assert mutation.tests_digest(names, tmp_path) == before


@pytest.mark.parametrize("change", [
    {"test": TEST_AFTER.replace("== Fake()", "!= Fake()")},             # the test's body
    {"test": TEST_AFTER.replace("[1, 2]", "[1, 3]")},                    # its parameters
    {"test": TEST_AFTER.replace("n, tmp_path", "n, used")},              # a fixture it asks for
    {"test": TEST_AFTER.replace("pytest.mark.oracle", "pytest.mark.skip")},  # pytest's own mark
    {"fakes": FAKES.replace("return n", "return n + 0")},                # a helper it imports
    {"conftest": CONFTEST + "\n\ndef pytest_runtest_setup(item):\n    pass\n"},  # a hook
])
def test_an_edited_test_changes_its_tests_digest(tmp_path, change):
    before = mutation.tests_digest(moved_case(tmp_path, after=True), tmp_path)
    assert mutation.tests_digest(moved_case(tmp_path, after=True, **change), tmp_path) != before


def test_a_fixture_the_test_uses_counts_where_it_is_defined(tmp_path):
    test = TEST_AFTER.replace("n, tmp_path", "n, used")
    before = mutation.tests_digest(moved_case(tmp_path, after=True, test=test), tmp_path)
    names = moved_case(tmp_path, after=True, test=test,
                       conftest=CONFTEST.replace("return 1", "return 4"))
    assert mutation.tests_digest(names, tmp_path) != before


def test_the_report_digests_each_functions_tests_once(tmp_path, monkeypatch):
    """--no-run took minutes: a tests digest per mutant, each reading every test file."""
    names = moved_case(tmp_path, after=True)
    calls = []
    real = mutation.tests_digest_of
    monkeypatch.setattr(mutation, "tests_digest_of",
                        lambda n, tree: calls.append(1) or real(n, tree))
    digests = mutation.DigestsOfTests({"m.x_f": names}, tmp_path)
    assert len({digests("m.x_f") for _ in range(50)}) == 1 and len(calls) == 1
    assert digests("m.x_f") == mutation.tests_digest(names, tmp_path)


class FakeMeta:
    """mutmut's SourceFileMutationData as seed_from_committed uses it."""

    def __init__(self, path: Path, codes: dict[str, int | None]):
        self.path, self.exit_code_by_key, self.saved = path, dict(codes), 0

    def save(self):
        self.saved += 1


def committed_line(function: str, module: str, source: str, tests: str,
                   codes: dict[str, int]) -> dict:
    return {"function": function, "module": module, "commit": "abc1234", "source": source,
            "tests": tests, "mutants": {mutation.mutant_number(m): c for m, c in codes.items()},
            "survivors": {}}


def seeding_case(tmp_path, monkeypatch, source=SOURCE):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "pkg").mkdir()
    (tmp_path / "pkg" / "mod.py").write_text(source)
    write_tests(tmp_path, {"tests/test_mod.py": "def test_x(): pass\n"})
    tests = {"pkg.mod.x_alone": {"tests/test_mod.py::test_x"}}
    names = [f"pkg.mod.x_alone__mutmut_{i}" for i in (1, 2, 3)]
    return Path("pkg/mod.py"), tests, names


def test_an_unchanged_mutant_takes_its_committed_verdict_and_is_not_run(tmp_path, monkeypatch):
    path, tests, names = seeding_case(tmp_path, monkeypatch)
    d = digests(SOURCE)["x_alone"]
    t = mutation.tests_digest(tests["pkg.mod.x_alone"], tmp_path)
    records = {"pkg.mod.x_alone": committed_line("pkg.mod.x_alone", "pkg.mod", d, t,
                                                 {names[0]: 1, names[1]: 0})}
    meta = FakeMeta(path, dict.fromkeys(names))
    left = unchecked.seed_from_committed([(meta, n, None) for n in names], records, tests,
                                         tmp_path)
    assert [n for _, n, _ in left] == [names[2]]  # the one the committed line lacks
    assert meta.exit_code_by_key == {names[0]: 1, names[1]: 0, names[2]: None}
    assert meta.saved == 1


@pytest.mark.parametrize("change", ["source", "tests", "no line"])
def test_a_mutant_whose_function_or_tests_changed_is_run_again(tmp_path, monkeypatch, change):
    path, tests, names = seeding_case(tmp_path, monkeypatch)
    d = digests(SOURCE)["x_alone"]
    t = mutation.tests_digest(tests["pkg.mod.x_alone"], tmp_path)
    records = {"pkg.mod.x_alone": committed_line("pkg.mod.x_alone", "pkg.mod", d, t,
                                                 dict.fromkeys(names, 1))}
    if change == "source":
        (tmp_path / "pkg" / "mod.py").write_text(SOURCE.replace("x - 1", "x - 3"))
    elif change == "tests":
        write_tests(tmp_path, {"tests/test_mod.py": "def test_x(): assert True\n"})
    else:
        records = {}
    meta = FakeMeta(path, dict.fromkeys(names))
    left = unchecked.seed_from_committed([(meta, n, None) for n in names], records, tests,
                                         tmp_path)
    assert [n for _, n, _ in left] == names
    assert meta.exit_code_by_key == dict.fromkeys(names) and meta.saved == 0


def test_matching_verdict_compares_both_digests():
    rec = committed_line("m.x_f", "m", "s1", "t1", {"m.x_f__mutmut_4": 0})
    assert mutation.matching_verdict(rec, "m.x_f__mutmut_4", "s1", "t1") == 0
    assert mutation.matching_verdict(rec, "m.x_f__mutmut_4", "s1", None) == 0  # tests unknown
    assert mutation.matching_verdict(rec, "m.x_f__mutmut_4", "s2", "t1") is None
    assert mutation.matching_verdict(rec, "m.x_f__mutmut_4", "s1", "t2") is None
    assert mutation.matching_verdict(rec, "m.x_f__mutmut_5", "s1", "t1") is None
    assert mutation.matching_verdict(None, "m.x_f__mutmut_4", "s1", "t1") is None


def test_a_remeasured_function_keeps_verdicts_only_with_its_digests():
    old = committed_line("m.x_f", "m", "s1", "t1", {"m.x_f__mutmut_1": 0, "m.x_f__mutmut_2": 1})
    old["survivors"] = {"1": "+ x"}
    new = committed_line("m.x_f", "m", "s1", "t1", {"m.x_f__mutmut_1": 1})
    merged = mutation.merge_record(old, new)
    assert merged["mutants"] == {"1": 1, "2": 1} and merged["survivors"] == {}
    other = committed_line("m.x_f", "m", "s2", "t1", {"m.x_f__mutmut_1": 1})
    assert mutation.merge_record(old, other) == other
    unreached = committed_line("m.x_f", "m", "s1", "t1", {"m.x_f__mutmut_2": None,
                                                          "m.x_f__mutmut_3": None})
    assert mutation.merge_record(old, unreached)["mutants"] == {"1": 0, "2": 1, "3": None}


# --- the table, from committed lines of a real module ---

MODULE, PATH = "dmdbench.contracts.limits", Path("contracts/limits.py")


def table_case(tmp_path, monkeypatch, codes_by_function: dict[str, list[int]],
               equivalents: str = "", measured_on: dict[str, str] | None = None):
    """Committed lines for contracts/limits.py's functions with their real source digests
    (or those of ``measured_on``), and no mutants/ (a fresh clone)."""
    source_digests = {**mutation.module_digests(PATH), **(measured_on or {})}
    records = {}
    for short, codes in codes_by_function.items():
        function = f"{MODULE}.{short}"
        line = committed_line(function, MODULE, source_digests[short], "t",
                              {f"{function}__mutmut_{i + 1}": c for i, c in enumerate(codes)})
        line["survivors"] = {str(i + 1): f"--- a\n+++ b\n-    old\n+    mutated {short} {i + 1}"
                             for i, c in enumerate(codes) if c in mutation.SURVIVED}
        records[function] = line
    results = tmp_path / "results.jsonl"
    mutation.save_results(records, results)
    eq = tmp_path / "equivalent.toml"
    eq.write_text(equivalents)
    monkeypatch.setattr(mutation, "EQUIVALENT_FILE", eq)
    return mutation.report({MODULE: PATH}, mutants_dir=tmp_path / "no-mutants",
                           results_path=results)


def brute_row(codes: list[int], equivalent: int) -> dict:
    killed = sum(1 for c in codes if c in (1, 3, 37, 36, 24, 152, 255) or c < 0)
    survived = sum(1 for c in codes if c in (0, 5, 33)) - equivalent
    return {"mutants": len(codes), "killed": killed, "survived": survived,
            "equivalent": equivalent, "score": round(killed / (killed + survived), 4)}


def test_the_table_counts_what_the_committed_lines_hold(tmp_path, monkeypatch):
    functions = sorted(mutation.module_digests(PATH))[:2]
    codes = {functions[0]: [1, 1, 0, 24, -11, 33, 1], functions[1]: [0, 1, 3, 37, 5]}
    out = table_case(tmp_path, monkeypatch, codes)
    row = out["modules"][MODULE]
    expected = brute_row(codes[functions[0]] + codes[functions[1]], 0)
    assert {k: row[k] for k in expected} == expected
    assert row["timeout"] == 1 and row["crashed"] == 1 and row["no_tests"] == 2
    assert row["not_checked"] == 0 and row["at"] == ["abc1234"]
    assert out["killed"] == expected["killed"] and out["score"] == expected["score"]
    assert len(out["survivors"]) == expected["survived"]


def test_an_argued_equivalent_leaves_the_score_and_a_stale_one_does_not(tmp_path, monkeypatch):
    short = sorted(mutation.module_digests(PATH))[0]
    name = f"{MODULE}.{short}__mutmut_2"
    argued = f'[[equivalent]]\nmutant = "{name}"\nchange = "mutated {short} 2"\nreason = "r"\n'
    out = table_case(tmp_path, monkeypatch, {short: [1, 0, 1, 1]}, argued)
    assert {k: out["modules"][MODULE][k] for k in ("killed", "survived", "equivalent")} == \
        {"killed": 3, "survived": 0, "equivalent": 1}
    assert out["modules"][MODULE]["score"] == 1.0
    stale = argued.replace(f"mutated {short} 2", "some older line")
    out = table_case(tmp_path, monkeypatch, {short: [1, 0, 1, 1]}, stale)
    assert out["modules"][MODULE]["survived"] == 1 and out["modules"][MODULE]["score"] == 0.75
    assert [s["mutant"] for s in out["stale_equivalents"]] == [name]


def test_a_line_of_changed_source_counts_as_not_checked(tmp_path, monkeypatch):
    short = sorted(mutation.module_digests(PATH))[0]
    out = table_case(tmp_path, monkeypatch, {short: [1, 1, 0]},
                     measured_on={short: "0" * mutation.DIGEST_HEX})
    row = out["modules"][MODULE]
    assert row["mutants"] == 3 and row["not_checked"] == 3 and row["score"] is None


def test_record_then_report_round_trip(tmp_path, monkeypatch):
    """mutants/ as mutmut leaves it (a .meta and the stats) -> committed lines -> the table
    of a fresh clone (no mutants/) gives the same figures."""
    from mutmut.mutation.file_mutation import compute_function_hashes

    source = (ROOT / PATH).read_text()
    hashes = compute_function_hashes(source)
    shorts = sorted(hashes)[:2]
    mutants_dir = tmp_path / "mutants"
    staged = Path("dmdbench") / PATH  # mutmut's store is of the stage's files
    (mutants_dir / staged).parent.mkdir(parents=True)
    codes = {f"{MODULE}.{shorts[0]}__mutmut_1": 1, f"{MODULE}.{shorts[0]}__mutmut_2": 0,
             f"{MODULE}.{shorts[1]}__mutmut_1": 1, f"{MODULE}.{shorts[1]}__mutmut_2": None}
    meta = {"exit_code_by_key": codes, "hash_by_function_name": hashes}
    (mutants_dir / f"{staged}.meta").write_text(json.dumps(meta))
    write_tests(mutants_dir, {"tests/test_l.py": "def test_1(): pass\n"})
    stats = {"tests_by_mangled_function_name": {f"{MODULE}.{s}": ["tests/test_l.py::test_1"]
                                                for s in shorts}}
    (mutants_dir / "mutmut-stats.json").write_text(json.dumps(stats))
    monkeypatch.setattr(mutation, "mutant_diff", lambda name, path: "+    changed")
    results = tmp_path / "results.jsonl"
    assert mutation.record_results({MODULE: PATH}, mutants_dir, results) == 2
    lines = [json.loads(x) for x in results.read_text().splitlines()]
    assert [x["mutants"] for x in lines] == [{"1": 1, "2": 0}, {"1": 1, "2": None}]
    assert lines[0]["survivors"] == {"2": "+    changed"}
    here = mutation.report({MODULE: PATH}, mutants_dir=mutants_dir, results_path=results)
    clone = mutation.report({MODULE: PATH}, mutants_dir=tmp_path / "none",
                            results_path=results)
    for key in ("killed", "survived", "score"):
        assert here["modules"][MODULE][key] == clone["modules"][MODULE][key]
    # the unrun mutant is in the committed line too: a fresh clone counts it as not checked
    assert here["modules"][MODULE]["not_checked"] == clone["modules"][MODULE]["not_checked"] == 1
    assert clone["modules"][MODULE]["mutants"] == 4
    # a function whose source changed since mutmut measured it is not recorded
    meta["hash_by_function_name"] = {**hashes, shorts[0]: "changed"}
    (mutants_dir / f"{staged}.meta").write_text(json.dumps(meta))
    results.unlink()
    assert mutation.record_results({MODULE: PATH}, mutants_dir, results) == 1


# --- the wheel's layout: mutmut's names are the import names ---


def test_module_names_are_import_names_and_modules_takes_both_spellings():
    files = mutation.module_files()
    assert files["dmdbench.bench.optics.blur"] == Path("bench/optics/blur.py")
    assert all(name.startswith("dmdbench.") for name in files)
    assert all((ROOT / path).is_file() for path in files.values())
    old = mutation.select(files, "bench.optics.blur,contracts.timeline.clock")
    new = mutation.select(files, "dmdbench.bench.optics.blur,dmdbench.contracts.timeline.clock")
    assert list(old) == list(new) == ["dmdbench.bench.optics.blur",
                                      "dmdbench.contracts.timeline.clock"]
    prefix = mutation.select(files, "contracts.timeline")
    assert prefix == mutation.select(files, "dmdbench.contracts.timeline")
    assert "dmdbench.contracts.timeline.clock" in prefix and len(prefix) > 1
    assert all(n.startswith("dmdbench.contracts.timeline") for n in prefix)
    with pytest.raises(SystemExit):
        mutation.select(files, "bench.no_such_module")


def test_the_stage_is_the_wheels_layout_with_the_table_mutmut_reads_there(tmp_path,
                                                                           monkeypatch):
    from mutmut.configuration import _load_config
    from mutmut.utils.format_utils import get_mutant_name

    stage = mutation.stage_for_mutmut(tmp_path / "stage")
    blur = stage / "dmdbench" / "bench" / "optics" / "blur.py"
    assert blur.read_bytes() == (ROOT / "bench/optics/blur.py").read_bytes()
    # mutmut re-makes a file's mutants by modification time: the copy keeps the checkout's
    assert blur.stat().st_mtime_ns == (ROOT / "bench/optics/blur.py").stat().st_mtime_ns
    for beside in mutation.STAGED_BESIDE:
        assert (stage / beside).exists(), beside
    assert not (stage / "bench").exists()
    staged = tomllib.loads((stage / "pyproject.toml").read_text())
    here = tomllib.loads((ROOT / "pyproject.toml").read_text())
    assert {k: v for k, v in staged.items() if k != "tool"} == \
        {k: v for k, v in here.items() if k != "tool"}
    assert {k: v for k, v in staged["tool"].items() if k != "mutmut"} == \
        {k: v for k, v in here["tool"].items() if k != "mutmut"}
    table, checkout = staged["tool"]["mutmut"], here["tool"]["mutmut"]
    assert table["source_paths"] == ["dmdbench"]
    assert table["only_mutate"] == [f"dmdbench/{p}" if p.split("/")[0] in
                                    ("contracts", "sequences", "bench", "controller") else p
                                    for p in checkout["only_mutate"]]
    assert {k: v for k, v in table.items() if k not in ("source_paths", "only_mutate")} == \
        {k: v for k, v in checkout.items() if k not in ("source_paths", "only_mutate")}
    # mutmut, in the stage, mutates exactly module_files() and names them as they are imported
    monkeypatch.chdir(stage)
    cfg = _load_config()
    mutated = {p.as_posix() for p in Path("dmdbench").rglob("*.py") if cfg.should_mutate(p)}
    files = mutation.module_files()
    assert mutated == {f"dmdbench/{p}" if not str(p).startswith("dmdbench/") else str(p)
                       for p in map(str, files.values())}
    assert {get_mutant_name(Path(p), "x_f").removesuffix(".x_f") for p in mutated} == set(files)


def test_the_committed_results_and_equivalents_are_keyed_by_import_names():
    files = mutation.module_files()
    records = mutation.load_results()
    assert records
    for function, rec in records.items():
        assert rec["function"] == function and function.startswith(rec["module"] + ".x")
        assert rec["module"].startswith("dmdbench."), function
    for mutant in mutation.load_equivalents():
        module = mutation.function_of(mutant).rpartition(".")[0]
        assert module.rsplit(".", 1)[0] in files or module in files, mutant


# --- the same program modulo the rename (canonical_tree) ---

OLD_MODULE = '''
"""A module."""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

import bench.emulator
from contracts.limits import MAX_RUN_SAMPLES, check_size
from contracts import timeline

LIMIT = 10


def f(x):
    # a comment
    return bench.emulator.g(x) < LIMIT and timeline.h(check_size(x), np, math, dataclass)


def lazy():
    from sequences.raster import raster
    return raster(MAX_RUN_SAMPLES)
'''

NEW_MODULE = '''
"""A module."""
from __future__ import annotations

import math
from dataclasses import dataclass

import dmdbench.bench.emulator
import numpy as np
from dmdbench.contracts import timeline
from dmdbench.contracts.limits import (
    MAX_RUN_SAMPLES,
    check_size,
)

LIMIT = 10


def f(x):
    return dmdbench.bench.emulator.g(x) < LIMIT and timeline.h(check_size(x), np, math,
                                                              dataclass)


def lazy():
    from dmdbench.sequences.raster import raster
    return raster(MAX_RUN_SAMPLES)
'''

OLD_TEST = '''
import pytest
from contracts.limits import check_size
import contracts.timeline.clock


def test_small():
    assert check_size(3) == 3


def test_clock():
    assert contracts.timeline.clock.Clock(1).period_ns > 0
'''

NEW_TEST = '''
import dmdbench.contracts.timeline.clock
import pytest
from dmdbench.contracts.limits import check_size


def test_small():
    assert check_size(3) == 3


def test_clock():
    assert dmdbench.contracts.timeline.clock.Clock(1).period_ns > 0
'''


def test_a_rename_and_an_import_reorder_are_the_same_program():
    assert mutation.canonical_dump(OLD_MODULE) == mutation.canonical_dump(NEW_MODULE)
    assert mutation.canonical_digests(OLD_MODULE) == mutation.canonical_digests(NEW_MODULE)
    assert mutation.function_digests(OLD_MODULE) != mutation.function_digests(NEW_MODULE)
    assert mutation.canonical_dump(OLD_TEST) == mutation.canonical_dump(NEW_TEST)
    # from dmdbench import <pkg> is import <pkg>; an import <pkg> beside import <pkg>.sub
    assert mutation.canonical_dump("from dmdbench import bench, api\nbench.x(api)\n") == \
        mutation.canonical_dump("from dmdbench import api\nimport bench\nbench.x(api)\n")
    assert mutation.canonical_dump("import bench\nimport bench.emulator\n") == \
        mutation.canonical_dump("import dmdbench.bench.emulator\n")


@pytest.mark.parametrize("old, new", [
    (OLD_MODULE, NEW_MODULE.replace("LIMIT = 10", "LIMIT = 11")),           # a constant
    (OLD_MODULE, NEW_MODULE.replace("g(x) < LIMIT", "g(x) <= LIMIT")),      # a comparison
    (OLD_TEST, NEW_TEST.replace("period_ns > 0", "period_ns >= 0")),        # in a test
    (OLD_TEST, NEW_TEST + "\n\ndef test_more():\n    assert check_size(4) == 4\n"),
    (OLD_MODULE, NEW_MODULE.replace("import math\n", "")),                  # an import less
    (OLD_MODULE, NEW_MODULE.replace("from dmdbench.contracts import timeline",
                                    "from dmdbench.sequences import timeline")),
    (OLD_TEST, NEW_TEST.replace("import pytest\n", "import pytest\nimport os\n")),
])
def test_any_other_change_is_another_program(old, new):
    assert mutation.canonical_dump(old) != mutation.canonical_dump(new)


def test_a_changed_function_differs_and_its_neighbours_do_not():
    old = mutation.canonical_digests(OLD_MODULE)
    new = mutation.canonical_digests(NEW_MODULE.replace("raster(MAX_RUN_SAMPLES)",
                                                        "raster(MAX_RUN_SAMPLES + 1)"))
    assert old["x_lazy"] != new["x_lazy"] and old["x_f"] == new["x_f"]


# --- carrying a record over the rename ---


class FakeTree:
    """A commit's files, as carry_record reads a GitTree."""

    def __init__(self, commit: str, files: dict[str, str]):
        self.commit = commit
        self.files = {k: v.encode() for k, v in files.items() if v is not None}
        self.helpers = [p for p in self.files if mutation.is_test_helper(p)]
        self.test_files = sorted(p for p in self.files
                                 if p.startswith("tests/") and p.endswith(".py"))

    def short(self):
        return self.commit

    def read(self, path):
        return self.files.get(path)

    def sha(self, path):
        import hashlib

        data = self.read(path)
        return "absent" if data is None else hashlib.sha256(data).hexdigest()


NAMES = ["tests/test_mod.py::test_small", "tests/test_mod.py::test_clock"]


def trees(old=None, new=None):
    """OLD and NEW: the module and its test before and after the rename, with ``old`` and
    ``new``'s files instead where given."""
    base = {"tests/conftest.py": "X = 1\n"}
    return (FakeTree("old1234", {**base, "bench/mod.py": OLD_MODULE,
                                 "tests/test_mod.py": OLD_TEST, **(old or {})}),
            FakeTree("new5678", {**base, "bench/mod.py": NEW_MODULE,
                                 "tests/test_mod.py": NEW_TEST, **(new or {})}))


def record_at(tree, function="x_f"):
    source = mutation.function_digests(tree.read("bench/mod.py"))[function]
    tests = mutation._tests_digest(NAMES, tree.helpers, tree.sha)
    return {"function": f"dmdbench.bench.mod.{function}", "module": "dmdbench.bench.mod",
            "commit": tree.commit, "source": source, "tests": tests,
            "mutants": {"1": 1, "2": 0}, "survivors": {"2": "--- bench/mod.py\n+ x"}}


def test_a_record_current_at_old_is_carried_to_new_digests():
    old, new = trees()
    rec = record_at(old)
    assert mutation.carry_record(rec, old, new, NAMES, then=old) == []
    assert rec["source"] == mutation.function_digests(NEW_MODULE)["x_f"]
    assert rec["tests"] == mutation.tests_digest_of(NAMES, new)
    assert rec["carried_over"]["from"] == "old1234" and rec["carried_over"]["to"] == "new5678"
    assert rec["mutants"] == {"1": 1, "2": 0} and rec["commit"] == "old1234"


@pytest.mark.parametrize("new, names, expect", [
    ({"bench/mod.py": NEW_MODULE.replace("g(x) < LIMIT", "g(x) <= LIMIT")}, NAMES,
     "its code differs"),
    ({"tests/test_mod.py": NEW_TEST.replace("== 3", "!= 3")}, NAMES,
     "tests differ between old1234 and new5678: tests/test_mod.py changed or new since "
     "old1234"),
    ({"tests/conftest.py": "X = 2\n"}, NAMES, "tests/test_mod.py changed or new"),
    ({"tests/test_mod.py": NEW_TEST + "\ndef test_new():\n    pass\n"}, NAMES,
     "tests differ"),
    ({"bench/mod.py": None, "bench/mod/__init__.py": NEW_MODULE}, NAMES,
     "its module's file is not at the same path in old1234 and new5678"),
    ({}, None, "tests digest not verifiable"),
    ({}, NAMES[:1], "tests digest not old1234's"),  # not the tests it was measured with
])
def test_a_record_is_not_carried_when_a_check_fails(new, names, expect):
    old, new = trees(new=new)
    rec = record_at(old)
    before = dict(rec)
    why = mutation.carry_record(rec, old, new, names, then=old)
    assert any(expect in reason for reason in why), why
    assert rec == before


def test_a_record_stale_at_old_is_not_carried():
    measured, _ = trees()
    rec = record_at(measured)
    old, new = trees(old={"bench/mod.py": OLD_MODULE.replace("LIMIT = 10", "LIMIT = 9")},
                     new={"bench/mod.py": NEW_MODULE.replace("LIMIT = 10", "LIMIT = 9")})
    assert any("source digest not old1234's" in r
               for r in mutation.carry_record(dict(rec), old, new, NAMES, then=measured))
    # a helper of tests/ changed between the measurement and OLD: stale
    then = FakeTree("then999", {**{k: v.decode() for k, v in measured.files.items()},
                                "tests/conftest.py": "X = 0\n"})
    rec = record_at(then)
    old, new = trees()
    why = mutation.carry_record(dict(rec), old, new, NAMES, then=then)
    assert why == ["tests digest not old1234's (tests/conftest.py changed since then999)"]


def git(root: Path, *args) -> str:
    env = {**os.environ, "GIT_AUTHOR_NAME": "t", "GIT_AUTHOR_EMAIL": "t@t",
           "GIT_COMMITTER_NAME": "t", "GIT_COMMITTER_EMAIL": "t@t"}
    return subprocess.run(["git", *args], cwd=root, env=env, check=True, capture_output=True,
                          text=True).stdout.strip()


def test_carry_over_reads_the_commits_with_git_and_writes_the_results(tmp_path):
    repo = tmp_path / "repo"
    write_tests(repo, {"bench/mod.py": OLD_MODULE, "tests/test_mod.py": OLD_TEST,
                       "tests/conftest.py": "X = 1\n", "tests/data/__init__.py": ""})
    git(repo, "init", "-q")
    git(repo, "add", ".")
    git(repo, "commit", "-qm", "old")
    old = git(repo, "rev-parse", "--short=7", "HEAD")
    # the tests digest a commit's files give is the one its checkout gives
    tree = mutation.GitTree(old, repo)
    assert mutation.tests_digest_of(NAMES, tree) == mutation.tests_digest(NAMES, repo)
    assert mutation._tests_digest(NAMES, tree.helpers, tree.sha) != \
        mutation.tests_digest(NAMES, repo)  # the first kind is another digest
    records = {}
    for function in ("x_f", "x_lazy"):
        rec = record_at(FakeTree(old, {p: (repo / p).read_text() for p in
                                       ("bench/mod.py", "tests/test_mod.py", "tests/conftest.py",
                                        "tests/data/__init__.py")}), function)
        records[rec["function"]] = rec
    write_tests(repo, {"bench/mod.py": NEW_MODULE.replace("raster(MAX_RUN_SAMPLES)",
                                                          "raster(MAX_RUN_SAMPLES - 1)"),
                       "tests/test_mod.py": NEW_TEST})
    git(repo, "commit", "-qam", "new")
    new = git(repo, "rev-parse", "--short=7", "HEAD")
    results, stats = tmp_path / "results.jsonl", tmp_path / "stats.json"
    mutation.save_results(records, results)
    stats.write_text(json.dumps({"tests_by_mangled_function_name": {
        "bench.mod.x_f": NAMES, "dmdbench.bench.mod.x_lazy": NAMES}}))  # either name
    summary = mutation.carry_over(old, new, stats, results, root=repo)
    assert summary["carried"] == 1 and summary["not_carried"] == 1
    assert list(summary["why_not"]) == [f"its code differs between {old} and {new} beyond the "
                                        "rename"]
    assert summary["passed"] == {f"source current at {old}": 2, f"tests current at {old}": 2,
                                 f"code the same at {new}": 1, f"tests the same at {new}": 2}
    after = mutation.load_results(results)
    assert after["dmdbench.bench.mod.x_f"]["carried_over"]["to"] == new
    assert after["dmdbench.bench.mod.x_f"]["source"] == \
        mutation.function_digests((repo / "bench/mod.py").read_text())["x_f"]
    assert after["dmdbench.bench.mod.x_f"]["tests"] == mutation.tests_digest(NAMES, repo)
    assert after["dmdbench.bench.mod.x_lazy"] == records["dmdbench.bench.mod.x_lazy"]
    # run again: the carried one is counted, nothing else changes
    assert mutation.carry_over(old, new, stats, results, root=repo)["carried"] == 1
    assert mutation.load_results(results) == after


# --- carrying a record over a move of its tests ---


def moved_repo(tmp_path):
    """A checkout whose commit OLD has the test at tests/test_small.py and NEW has it moved
    to tests/contracts/ with its helper moved to tests/helpers/ (TEST_BEFORE, TEST_AFTER):
    (repo, OLD, NEW, NEW's node ids, the record of x_f measured at OLD)."""
    repo = tmp_path / "repo"
    names = moved_case(repo, after=False)
    write_tests(repo, {"bench/mod.py": NEW_MODULE})
    git(repo, "init", "-q")
    git(repo, "add", ".")
    git(repo, "commit", "-qm", "old")
    old = git(repo, "rev-parse", "--short=7", "HEAD")
    tree = mutation.GitTree(old, repo)
    rec = {"function": "dmdbench.bench.mod.x_f", "module": "dmdbench.bench.mod",
           "commit": old, "source": mutation.function_digests(NEW_MODULE)["x_f"],
           "tests": mutation._tests_digest(names, tree.helpers, tree.sha),  # the first kind
           "mutants": {"1": 1, "2": 0, "3": 24}, "survivors": {"2": "+ x"}}
    git(repo, "rm", "-q", "tests/test_small.py", "tests/fakes.py")
    new_names = moved_case(repo, after=True)
    git(repo, "add", ".")
    git(repo, "commit", "-qm", "the move")
    return repo, old, git(repo, "rev-parse", "--short=7", "HEAD"), new_names, rec


def carry_moved(tmp_path, repo, old, new, names, rec):
    results, stats = tmp_path / "results.jsonl", tmp_path / "stats.json"
    mutation.save_results({rec["function"]: rec}, results)
    stats.write_text(json.dumps({"tests_by_mangled_function_name": {rec["function"]: names}}))
    summary = mutation.carry_over(old, new, stats, results, root=repo)
    return summary, mutation.load_results(results)[rec["function"]]


def test_a_record_carried_over_a_move_is_marked_carried_over(tmp_path):
    repo, old, new, names, rec = moved_repo(tmp_path)
    summary, after = carry_moved(tmp_path, repo, old, new, names, rec)
    assert summary["carried"] == 1, summary
    assert after["carried_over"]["from"] == old and after["carried_over"]["to"] == new
    assert after["carried_over"]["moved_test_files"] == 1
    assert "killed_only" not in after["carried_over"]
    assert after["tests"] == mutation.tests_digest(names, repo)  # today's kind, NEW's files
    assert after["mutants"] == rec["mutants"] and after["survivors"] == rec["survivors"]


def test_a_record_whose_moved_test_was_edited_is_not_carried(tmp_path):
    repo, old, new, names, rec = moved_repo(tmp_path)
    moved_case(repo, after=True, test=TEST_AFTER.replace("== Fake()", "!= Fake()"))
    git(repo, "commit", "-qam", "an edit")
    edited = git(repo, "rev-parse", "--short=7", "HEAD")
    summary, after = carry_moved(tmp_path, repo, old, edited, names, rec)
    assert summary["carried"] == 0 and after == rec
    assert list(summary["why_not"]) == [
        f"tests differ between {old} and {edited}: tests/contracts/test_limits_small.py "
        f"changed or new since {old}"]


def test_a_test_added_since_carries_only_the_killed_verdicts(tmp_path):
    repo, old, new, names, rec = moved_repo(tmp_path)
    write_tests(repo, {"tests/app/test_more.py": "def test_more():\n    assert True\n"})
    git(repo, "add", ".")
    git(repo, "commit", "-qm", "a test more")
    more = git(repo, "rev-parse", "--short=7", "HEAD")
    names = names + ["tests/app/test_more.py::test_more"]
    summary, after = carry_moved(tmp_path, repo, old, more, names, rec)
    assert summary["carried"] == 1
    assert after["mutants"] == {"1": 1, "2": None, "3": 24} and after["survivors"] == {}
    assert "tests/app/test_more.py" in after["carried_over"]["killed_only"]
    assert after["tests"] == mutation.tests_digest(names, repo)


# --- re-testing what a change touched (--changed) ---


def test_changed_functions_are_those_whose_digests_differ_or_have_no_record(tmp_path):
    shorts = sorted(mutation.module_digests(PATH))  # contracts/limits.py has three
    digests = mutation.module_digests(PATH)
    mutants_dir = tmp_path / "mutants"
    write_tests(mutants_dir, {"tests/test_x.py": "def test_x():\n    pass\n"})
    names = ["tests/test_x.py::test_x"]
    functions = [f"{MODULE}.{s}" for s in shorts]
    (mutants_dir / "mutmut-stats.json").write_text(json.dumps(
        {"tests_by_mangled_function_name": dict.fromkeys(functions, names)}))
    staged = mutation.staging.staged_path(str(PATH))
    (mutants_dir / staged).parent.mkdir(parents=True, exist_ok=True)
    (mutants_dir / f"{staged}.meta").write_text(json.dumps(
        {"exit_code_by_key": {f"{f}__mutmut_1": None for f in functions}}))
    t = mutation.tests_digest(names, mutants_dir)
    results = tmp_path / "results.jsonl"

    def changed(records):
        mutation.save_results(records, results)
        mutation._stage_digests.cache_clear()
        return mutation.changed_functions({MODULE: PATH}, mutants_dir, results)

    assert changed({functions[0]: committed_line(functions[0], MODULE, digests[shorts[0]], t,
                                                 {}),
                    functions[1]: committed_line(functions[1], MODULE, "0" * 16, t, {})}) == {
        functions[1]: "source changed", functions[2]: "no committed record"}
    stale_tests = {f: committed_line(f, MODULE, digests[s], "t", {})
                   for f, s in zip(functions, shorts, strict=True)}
    assert changed(stale_tests) == dict.fromkeys(functions, "tests changed")


def test_changed_scores_only_the_mutants_the_run_set_out_to_test(tmp_path, monkeypatch):
    mutants_dir = tmp_path / "mutants"
    (mutants_dir / "pkg").mkdir(parents=True)
    codes = {f"pkg.m.x_f__mutmut_{i}": c for i, c in enumerate([1, 1, 0, 0, None, 0, 1], 1)}
    (mutants_dir / "pkg" / "m.py.meta").write_text(json.dumps({"exit_code_by_key": codes}))
    mutation.save_to_test(mutants_dir, [f"pkg.m.x_f__mutmut_{i}" for i in (1, 2, 3, 4, 5)])
    eq = tmp_path / "equivalent.toml"
    eq.write_text('[[equivalent]]\nmutant = "pkg.m.x_f__mutmut_4"\nchange = "c"\nreason = "r"\n')
    monkeypatch.setattr(mutation, "EQUIVALENT_FILE", eq)
    table = {"survivors": [{"mutant": "pkg.m.x_f__mutmut_3", "diff": "+ y"}]}
    row = mutation.changed_report(table, mutants_dir)
    # 6 and 7 were not re-tested (their committed verdicts stood); 5 the cap did not reach
    assert {k: row[k] for k in ("mutants", "killed", "survived", "equivalent", "not_checked")} \
        == {"mutants": 5, "killed": 2, "survived": 1, "equivalent": 1, "not_checked": 1}
    assert row["score"] == round(2 / 3, 4) and row["not_checked_mutants"] == [
        "pkg.m.x_f__mutmut_5"]
    assert [s["mutant"] for s in row["survivors"]] == ["pkg.m.x_f__mutmut_3"]


@pytest.mark.parametrize("codes, status", [([1, 1, 1, 1, 1, 1, 1, 1, 1, 0], 0),
                                           ([1, 1, 1, 1, 1, 1, 1, 1, 0, 0], 1),
                                           ([1, None, None], 0)])  # the cap: reported only
def test_changed_exits_1_only_when_the_retested_mutants_score_below_90(tmp_path, monkeypatch,
                                                                      capsys, codes, status):
    stage = tmp_path / "stage"
    monkeypatch.setattr(mutation, "STAGE", stage)
    monkeypatch.setattr(mutation, "RESULTS_FILE", tmp_path / "results.jsonl")
    function = f"{MODULE}.{sorted(mutation.module_digests(PATH))[0]}"
    names = [f"{function}__mutmut_{i}" for i in range(1, len(codes) + 1)]

    def fake_run(modules, *args):
        mutants = stage / "mutants"
        meta = mutants / f"{mutation.staging.staged_path(str(PATH))}.meta"
        meta.parent.mkdir(parents=True, exist_ok=True)
        meta.write_text(json.dumps({"exit_code_by_key": dict(zip(names, codes, strict=True)),
                                    "hash_by_function_name": {}}))
        mutation.save_to_test(mutants, names)
        return {"command": "fake", "minutes": 0.0, "stopped_at_time_limit": None in codes}

    monkeypatch.setattr(mutation, "run_mutmut", fake_run)
    monkeypatch.setattr(mutation, "module_files", lambda: {MODULE: PATH})
    monkeypatch.setattr(mutation, "record_results", lambda modules: 0)
    monkeypatch.setattr(mutation, "mutant_diff", lambda name, path: "+ mutated")
    assert mutation.main(["--changed", "--json", "--modules", "contracts.limits"]) == status
    row = json.loads(capsys.readouterr().out)["changed"]
    assert row["not_checked"] == codes.count(None) and row["mutants"] == len(codes)


def test_stopping_mutmut_stops_its_whole_session(tmp_path):
    """run_mutmut starts mutmut in a session of its own; _stop_group ends it and the workers
    it forked (a SIGTERM to mutation.py once left two mutmut runs testing mutants alone for
    half an hour)."""
    pid_file = tmp_path / "worker.pid"
    code = ("import os, subprocess, sys, time\n"
            "w = subprocess.Popen([sys.executable, '-c', 'import time; time.sleep(120)'])\n"
            f"open({str(pid_file)!r}, 'w').write(str(w.pid))\n"
            "time.sleep(120)\n")
    proc = subprocess.Popen([sys.executable, "-c", code], start_new_session=True)
    for _ in range(200):
        if pid_file.exists() and pid_file.read_text():
            break
        time.sleep(0.05)
    worker = int(pid_file.read_text())
    mutation._stop_group(proc)
    assert proc.returncode is not None
    for _ in range(100):  # the worker, a child of the session, gets the SIGINT too
        try:
            os.kill(worker, 0)
        except ProcessLookupError:
            break
        time.sleep(0.05)
    else:
        pytest.fail(f"worker {worker} still runs")
    mutation._stop_group(proc)  # a stopped one: nothing to do
