"""What every sub-command does with its outputs: refuse to overwrite, and write strict JSON.

Refusals come before any work, so a long run never ends in an error about its output.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np


def refuse_existing(paths, force: bool) -> None:
    """Raise FileExistsError naming the first existing path, unless ``force`` (None paths are
    skipped: an optional output not asked for)."""
    for path in paths:
        if path and Path(path).exists() and not force:
            raise FileExistsError(f"{path} exists; pass --force to overwrite it")


def refuse_non_folder(out) -> None:
    """Raise FileExistsError when the output folder ``out`` exists as something else (a
    file), before any work is done; --force never replaces it."""
    if Path(out).exists() and not Path(out).is_dir():
        raise FileExistsError(f"{out} exists and is not a folder: give -o a folder")


def json_safe(obj):
    """A JSON-safe copy: NaN and inf become None (strict JSON has no NaN), numpy scalars become
    Python numbers, tuples become lists."""
    if isinstance(obj, dict):
        return {k: json_safe(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [json_safe(v) for v in obj]
    if isinstance(obj, float | np.floating):
        return float(obj) if math.isfinite(obj) else None
    if isinstance(obj, np.integer | np.bool_):
        return obj.item()
    return obj


def to_json(obj) -> str:
    """Strict JSON (NaN and inf as null), indented one space."""
    return json.dumps(json_safe(obj), indent=1, allow_nan=False)
