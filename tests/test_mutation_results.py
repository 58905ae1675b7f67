"""The committed mutation results (benchmarks/mutation_results.jsonl, benchmarks/mutation.py):
a function's digest follows its source (and the module statements and same-module helpers it
uses), the tests' digest follows the tests that ran it, a mutant whose digests match is not
run again, and the table's arithmetic. No mutmut run: mutmut's store is written by hand."""

from __future__ import annotations

import importlib.util
import json
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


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
    write_tests(tmp_path, {"tests/test_a.py": "def test_1(): pass\n",
                           "tests/test_b.py": "def test_2(): pass\n",
                           "tests/conftest.py": "\n"})
    names = ["tests/test_a.py::test_1"]
    first = mutation.tests_digest(names, tmp_path)
    assert mutation.tests_digest(list(reversed(names + names)), tmp_path) == first
    write_tests(tmp_path, {"tests/test_b.py": "def test_2(): assert 1\n"})  # not run by it
    assert mutation.tests_digest(names, tmp_path) == first
    write_tests(tmp_path, {"tests/test_a.py": "def test_1(): assert 1\n"})
    second = mutation.tests_digest(names, tmp_path)
    assert second != first
    assert mutation.tests_digest(names + ["tests/test_b.py::test_2"], tmp_path) != second
    write_tests(tmp_path, {"tests/conftest.py": "X = 1\n"})  # a helper any test may use
    assert mutation.tests_digest(names, tmp_path) != second
    write_tests(tmp_path, {"tests/shared_data.py": "Y = 2\n"})
    assert mutation.tests_digest(names, tmp_path) != second
    assert mutation.tests_digest([], tmp_path) != mutation.tests_digest(names, tmp_path)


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

MODULE, PATH = "contracts.limits", Path("contracts/limits.py")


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
    (mutants_dir / PATH).parent.mkdir(parents=True)
    codes = {f"{MODULE}.{shorts[0]}__mutmut_1": 1, f"{MODULE}.{shorts[0]}__mutmut_2": 0,
             f"{MODULE}.{shorts[1]}__mutmut_1": 1, f"{MODULE}.{shorts[1]}__mutmut_2": None}
    meta = {"exit_code_by_key": codes, "hash_by_function_name": hashes}
    (mutants_dir / f"{PATH}.meta").write_text(json.dumps(meta))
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
    (mutants_dir / f"{PATH}.meta").write_text(json.dumps(meta))
    results.unlink()
    assert mutation.record_results({MODULE: PATH}, mutants_dir, results) == 1
