"""``mutmut run`` on the named mutants that have no result yet (benchmarks/mutation.py).

    python benchmarks/mutmut_unchecked.py run --max-children 2 'sequences.raster.*'

mutmut re-tests every mutant a name matches, even one it already has a result for; only a
run without names resumes. mutation.py names its modules, so without this a run cut off by
``--max-minutes`` would start again from the fastest mutants next time and never reach the
slowest. This runs mutmut's own ``run`` with its list of mutants narrowed, after mutmut has
made the mutants and reset those whose function or tests changed, to the ones with no result:
the mutants of changed code, the survivors a new test file may kill, and those a cut-off run
did not reach. mutation.py's ``--again`` re-tests every mutant of the modules instead.
"""

from __future__ import annotations

import os
import sys

# as ``python -m mutmut`` has it: the working directory first, not benchmarks/
sys.path[0] = os.getcwd()

import mutmut.__main__ as mutmut_cli  # noqa: E402


def _only_unchecked(collect):
    def collect_unchecked(*, mutant_names):
        mutants, by_path = collect(mutant_names=mutant_names)
        return [m for m in mutants if m[2] is None], by_path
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
