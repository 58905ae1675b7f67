"""What the sub-commands do with their outputs besides refusing to overwrite them
(contracts.files): strict JSON, written atomically.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from dmdbench.contracts.files import write_bytes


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


def write_json(path, obj, force: bool = False) -> Path:
    """``to_json(obj)`` and a line end to ``path``, atomically (contracts.files)."""
    return write_bytes(path, (to_json(obj) + "\n").encode(), force)
