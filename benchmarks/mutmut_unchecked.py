"""``mutmut run`` on the named mutants that have no result yet (benchmarks/mutation.py).

    cd build/mutation && python ../../benchmarks/mutmut_unchecked.py run --max-children 2 \
        'dmdbench.sequences.raster.*'

It runs where mutmut does, in benchmarks/mutation.py's stage (the wheel's layout, whose
pyproject.toml has the staged ``[tool.mutmut]``); the committed results it reads are the
checkout's.

mutmut re-tests every mutant a name matches, even one it already has a result for; only a
run without names resumes. mutation.py names its modules, so without this a run cut off by
``--max-minutes`` would start again from the fastest mutants next time and never reach the
slowest. This runs mutmut's own ``run`` with its list of mutants narrowed, after mutmut has
made the mutants and reset those whose function or tests changed, to the ones with no result:
the mutants of changed code, the survivors a new test file may kill, and those a cut-off run
did not reach. Of those, a mutant whose function's source and tests have the digests of its
line in the committed results (benchmarks/mutation_results.jsonl) takes the committed verdict
instead of being run: so a fresh clone runs only what changed since the results were measured.
mutation.py's ``--again`` re-tests every mutant of the modules instead. The mutants left to
run are noted in mutants/to-test.json, which mutation.py ``--changed`` scores.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

# as ``python -m mutmut`` has it: the working directory first, not benchmarks/
sys.path[0] = os.getcwd()

import mutmut.__main__ as mutmut_cli  # noqa: E402

sys.path.append(str(Path(__file__).resolve().parent))
import mutation  # noqa: E402  (benchmarks/mutation.py: the committed results)


def seed_from_committed(mutants, records, tests_by_function, tests_root) -> list:
    """Give each mutant without a result the committed verdict (benchmarks/mutation_results
    .jsonl) when its function's source and tests have the digests it was measured with;
    returns the mutants still without a result. The seeded verdicts are saved in mutmut's
    store (the module's .meta), so mutmut's own report shows them."""
    digests_by_path, left, dirty = {}, [], {}
    tests_of = mutation.DigestsOfTests(tests_by_function, tests_root)
    for data, name, result in mutants:
        if result is not None:
            continue
        function = mutation.function_of(name)
        path = str(data.path)
        if path not in digests_by_path:
            digests_by_path[path] = mutation.function_digests(
                Path(path).read_text(encoding="utf-8"))
        source = digests_by_path[path].get(function.rpartition(".")[2])
        tests = tests_of(function)
        code = (None if source is None
                else mutation.matching_verdict(records.get(function), name, source, tests))
        if code is None:
            left.append((data, name, result))
        else:
            data.exit_code_by_key[name] = code
            dirty[path] = data
    for data in dirty.values():
        data.save()
    return left


def _only_unchecked(collect):
    def collect_unchecked(*, mutant_names):
        from mutmut.configuration import get_mutants_dir
        from mutmut.state import state

        mutants, by_path = collect(mutant_names=mutant_names)
        unchecked = [m for m in mutants if m[2] is None]
        left = seed_from_committed(unchecked, mutation.load_results(),
                                   state().tests_by_mangled_function_name, get_mutants_dir())
        print(f"    {len(unchecked) - len(left)} of {len(unchecked)} mutants without a result "
              f"take the committed verdict (digests unchanged); {len(left)} to run")
        # the mutants this run tests, for mutation.py --changed to score (mutants/to-test.json)
        mutation.save_to_test(Path(get_mutants_dir()), [name for _, name, _ in left])
        return left, by_path
    return collect_unchecked


def main(argv: list[str]) -> None:
    if not hasattr(mutmut_cli, "collect_source_file_mutation_data"):
        raise SystemExit("mutmut_unchecked.py: this mutmut has no "
                         "collect_source_file_mutation_data (mutmut 3.10 has); run "
                         "benchmarks/mutation.py --again, which re-tests every mutant")
    mutmut_cli.collect_source_file_mutation_data = _only_unchecked(
        mutmut_cli.collect_source_file_mutation_data)
    mutmut_cli.cli(argv, prog_name="mutmut")


if __name__ == "__main__":
    main(sys.argv[1:])
