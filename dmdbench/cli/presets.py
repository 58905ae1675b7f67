"""``dmdbench presets [--json]``: the built-in scene presets."""

from __future__ import annotations

import json

from dmdbench.cli import arguments


def add_parser(sub) -> None:
    p = sub.add_parser("presets", help="list the built-in scene presets")
    arguments.add_json(p, "print the names as a JSON list")
    p.set_defaults(func=main)


def main(args) -> int:
    from sequences.sequence_file import list_presets

    names = list_presets()
    print(json.dumps(names) if args.json else "\n".join(names))
    return 0
