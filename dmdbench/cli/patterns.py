"""``dmdbench patterns -o DIR``: the binary S1–S3 patterns as PNG, NPY and ALP bytes."""

from __future__ import annotations

from dmdbench.cli import arguments


def add_parser(sub) -> None:
    p = sub.add_parser("patterns", help="export the binary S1–S3 patterns (PNG, NPY, ALP bytes)")
    arguments.add_output(p, "folder to write into")
    arguments.add_force(p)
    p.set_defaults(func=main)


def main(args) -> int:
    from dmdbench.bench.pattern_dmd import export_patterns
    from dmdbench.contracts.patterns import moment_patterns

    for path in export_patterns(moment_patterns(), args.output, force=args.force):
        print(path)
    return 0
