"""One validator for scenes, whether they come from TOML or are built in Python.

Each scene class (the shapes, the paths, SceneObject, Scene) names the rule of each of its
fields in ``RULES``; the TOML reader (sequences.scene) checks a key with that rule, and the
class checks the same rule when it is made in Python (``check_fields`` in ``__post_init__``),
so ``Disk(radius_px=-5)`` and ``radius_px = -5`` in a scene file give the same SceneError,
naming the field.
"""

from __future__ import annotations

import numbers
from dataclasses import dataclass

import numpy as np
from dmdbench.contracts.strict_toml import Kind, Number, Numbers, TomlError

PYTHON_SOURCE = "<python>"
"""What a SceneError names as the file of a scene built in Python."""


class SceneError(TomlError):
    """A scene spec that cannot be rendered: ``file``, dotted ``field`` and ``message``."""


SCENE = Kind(SceneError, "the scene file", "a scene", file_field="<file>", toml_field="<toml>",
             say_finite=True)
"""How contracts.strict_toml names a scene's errors."""


@dataclass(frozen=True)
class Choice:
    """One of ``options`` (strings)."""

    options: tuple[str, ...]

    @property
    def allowed(self) -> str:
        return "one of " + ", ".join(f'"{c}"' for c in self.options)

    def check(self, value, file, field: str, kind: Kind) -> str:
        if not isinstance(value, str) or value not in self.options:
            what = ", ".join(f'"{c}"' for c in self.options)
            raise kind.error(file, field, f"must be one of {what}, got {value!r}")
        return value


@dataclass(frozen=True)
class Text:
    """Any string."""

    allowed = "a string"

    def check(self, value, file, field: str, kind: Kind) -> str:
        if not isinstance(value, str):
            raise kind.error(file, field, f"must be a string, got {value!r}")
        return value


@dataclass(frozen=True)
class Points:
    """At least ``min_count`` [x, y] points."""

    min_count: int

    @property
    def allowed(self) -> str:
        return f"a list of at least {self.min_count} [x, y] points"

    def check(self, value, file, field: str, kind: Kind) -> tuple:
        what = f"a list of at least {self.min_count} [x, y] points"
        if not isinstance(value, list | tuple) or len(value) < self.min_count:
            raise kind.error(file, field, f"must be {what}, got {value!r}")
        pair = Numbers(2, what="an [x, y] pair of numbers")
        return tuple(pair.check(p, file, f"{field}[{i}]", kind) for i, p in enumerate(value))


def size_px() -> Number:
    """A shape's size: > 0 and at most MAX_SIZE_PX (~40 fields across, far below overflow)."""
    return Number(gt=0, le=MAX_SIZE_PX)


MAX_SIZE_PX = 10_000
"""Largest shape size (px)."""
ANY = Number()
"""Any finite number."""


def check_fields(obj, source: str = PYTHON_SOURCE) -> None:
    """Check (and normalise: tuples of floats, ints) every field of ``obj`` that its class's
    ``RULES`` names, with the same rules as the TOML reader; SceneError naming
    ``Class.field`` otherwise. A field whose value is None is optional and left alone."""
    for name, rule in type(obj).RULES.items():
        value = getattr(obj, name)
        if value is None:
            continue
        checked = rule.check(_plain(value), source, f"{type(obj).__name__}.{name}", SCENE)
        object.__setattr__(obj, name, checked)


def from_table(table, cls, **defaults):
    """``cls`` made from a TOML table's keys, each checked by the rule ``cls.RULES`` names for
    it (the error names the TOML field); a key that is absent takes ``defaults[key]``, else the
    class's own default, else is required."""
    from dataclasses import MISSING, fields

    from dmdbench.contracts.strict_toml import REQUIRED

    own = {f.name: f.default for f in fields(cls) if f.default is not MISSING}
    values = {key: table.get(key, rule, defaults.get(key, own.get(key, REQUIRED)))
              for key, rule in cls.RULES.items()}
    return cls(**{k: v for k, v in values.items() if v is not None or k in own})


def _plain(value):
    """numpy scalars and arrays as the Python numbers and lists the rules take."""
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, list | tuple):
        return type(value)(_plain(v) for v in value)
    if isinstance(value, numbers.Integral) and not isinstance(value, bool | int):
        return int(value)
    return value
