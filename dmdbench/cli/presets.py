"""``dmdbench presets [--json]``: the built-in scene presets, one line each."""

from __future__ import annotations

import json

from dmdbench.cli import arguments


def add_parser(sub) -> None:
    p = sub.add_parser("presets", help="list the built-in scene presets, each with what it shows")
    arguments.add_json(p, "print the names as a JSON list")
    p.set_defaults(func=main)


def main(args) -> int:
    described = preset_descriptions()
    if args.json:  # the names alone, as scripts have read them
        print(json.dumps(list(described)))
        return 0
    width = max(map(len, described), default=0)
    print("\n".join(f"{name:<{width}}  {text}" for name, text in described.items()))
    return 0


def preset_descriptions() -> dict[str, str]:
    """{preset name: its scene's own ``[sequence] description``, else the first line of the
    TOML's leading comment}, in name order."""
    import tomllib

    from dmdbench.sequences.sequence_file import PRESETS_DIR, list_presets

    out = {}
    for name in list_presets():
        text = (PRESETS_DIR / f"{name}.toml").read_text(encoding="utf-8")
        described = tomllib.loads(text).get("sequence", {}).get("description")
        out[name] = described or _first_comment(text, name)
    return out


def _first_comment(text: str, name: str) -> str:
    """The leading comment's first line without its "# name —" prefix ("" if none)."""
    for line in text.splitlines():
        if line.startswith("#"):
            return line.lstrip("# ").removeprefix(name).lstrip(" —-:")
        if line.strip():
            break
    return ""
