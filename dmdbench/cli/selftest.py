"""``dmdbench selftest [--hardware SPEC] [--json]``: check the instruments (workflows.selftest)."""

from __future__ import annotations

import json

from dmdbench.cli import arguments


def add_parser(sub) -> None:
    p = sub.add_parser("selftest", help="check the instruments: identity, timing, patterns, "
                                        "a known static scene")
    arguments.add_hardware(p)
    arguments.add_json(p, "print the checks as JSON")
    p.set_defaults(func=main)


def main(args) -> int:
    """Exit 0 when every check passes, 1 otherwise."""
    from dmdbench.workflows.selftest import format_table, run_selftest

    checks = run_selftest(args.hardware)
    if args.json:
        print(json.dumps({"hardware": args.hardware, "passed": all(c.passed for c in checks),
                          "checks": [c.as_dict() for c in checks]}, indent=2))
    else:
        print(format_table(checks))
    return 0 if all(c.passed for c in checks) else 1
