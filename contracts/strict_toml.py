"""Strict TOML, for scene specs (sequences/scene.py) and bench configs (bench/config.py) alike:
read a file safely, parse it, and check every table's keys and every value's type and range.

    SCENE = Kind(SceneError, "the scene file", "a scene", file_field="<file>", ...)
    text = read_text(path, SCENE)               # a regular UTF-8 file of <= MAX_TOML_BYTES
    root = Table(parse(text, str(path), SCENE), "", str(path), SCENE)
    seq = root.table("sequence", required=True)
    frames = seq.integer("frames", ge=1)        # or seq.get("frames", Number(integer=True, ge=1))
    seq.finish()                                # "unknown key; allowed here: ..."

Every error is ``kind.error(file, dotted_field, message)``, a TomlError whose text is
``file: dotted.field: message`` and whose message says what is allowed. A number is checked
(its type, its size in bits, that it is finite, its bounds) before it is converted, so no input
overflows or turns into inf; a file nested too deeply for the parser is an error like any other.
"""

from __future__ import annotations

import errno
import os
import stat
import tomllib
from dataclasses import dataclass

from dmdbench.contracts.limits import MAX_TOML_BYTES, MAX_TOML_DEPTH

NONE = "none"
"""The string an optional quantity takes for "no value" (no photon budget, no bandwidth...)."""
REQUIRED = object()
"""The default of a key that must be given."""
_MAX_FLOAT_BITS = 1000  # an integer of more bits is beyond any float
_MAX_INT_BITS = 63  # later arithmetic is int64
_MAX_SHOWN = 100  # characters of a bad value quoted in an error


class TomlError(ValueError):
    """A TOML file that cannot be used: ``file``, dotted ``field`` and ``message``."""

    def __init__(self, file, field: str, message: str):
        self.file = str(file)
        self.field = field
        self.message = message
        super().__init__(f"{self.file}: {field}: {message}")


@dataclass(frozen=True)
class Kind:
    """What the files are, for their errors: the error class, ``noun`` ("cannot read the scene
    file: ..."), ``what`` ("...: a scene is a TOML file"), the field named for file and TOML
    errors, and whether a value that is not finite is told "must be a finite number (...)"."""

    error: type[TomlError] = TomlError
    noun: str = "the file"
    what: str = "this"
    file_field: str = "file"
    toml_field: str = "file"
    say_finite: bool = False


def read_text(path, kind: Kind, source: str | None = None) -> str:
    """The text of the regular file ``path`` (UTF-8, universal newlines, at most
    MAX_TOML_BYTES); ``source`` names it in errors (default the path). A directory, a FIFO or a
    device is refused without being read (nor waited on)."""
    source = str(path) if source is None else source
    max_bytes = MAX_TOML_BYTES

    def refused(message: str) -> TomlError:
        return kind.error(source, kind.file_field, message)

    try:
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | os.O_CLOEXEC)
    except OSError as exc:
        raise refused(f"cannot read {kind.noun}: {exc.strerror or exc}") from None
    try:
        mode = os.fstat(fd).st_mode
        if not stat.S_ISREG(mode):
            why = os.strerror(errno.EISDIR) if stat.S_ISDIR(mode) else "not a regular file"
            raise refused(f"cannot read {kind.noun}: {why}")
        with os.fdopen(fd, "rb", closefd=False) as fh:
            data = fh.read(max_bytes + 1)
    except OSError as exc:
        raise refused(f"cannot read {kind.noun}: {exc.strerror or exc}") from None
    finally:
        os.close(fd)
    if len(data) > max_bytes:
        raise refused(f"larger than {max_bytes >> 20} MiB: {kind.what} is a TOML text file")
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise refused(f"not UTF-8 text (byte {exc.object[exc.start]:#04x} at offset "
                      f"{exc.start}): {kind.what} is a TOML file") from None
    return text.replace("\r\n", "\n").replace("\r", "\n")


def parse(text: str, source: str, kind: Kind) -> dict:
    """``tomllib.loads(text)``, its errors as ``kind.error`` naming ``source``; arrays and
    tables nested deeper than MAX_TOML_DEPTH are refused alike, whether the parser gave up
    (RecursionError) or not, so nothing after it walks a structure that deep."""
    too_deep = kind.error(source, kind.toml_field, f"arrays or tables nested deeper than "
                                                   f"{MAX_TOML_DEPTH} levels; flatten them")
    try:
        data = tomllib.loads(text)
    except ValueError as exc:  # TOMLDecodeError, or an integer of > 4300 digits
        raise kind.error(source, kind.toml_field, f"not valid TOML: {exc}") from None
    except RecursionError:
        raise too_deep from None
    if _depth(data) > MAX_TOML_DEPTH:
        raise too_deep
    return data


def _depth(data) -> int:
    """Levels of nested lists and dicts in ``data`` (a dict alone: 1), without recursion."""
    deepest, stack = 0, [(data, 1)]
    while stack:
        node, level = stack.pop()
        deepest = max(deepest, level)
        children = node.values() if isinstance(node, dict) else node
        stack.extend((c, level + 1) for c in children if isinstance(c, dict | list))
    return deepest


def bounds_text(what: str, gt=None, ge=None, le=None) -> str:
    """``"a number > 0 and <= 1e+09"``: ``what`` and its bounds."""
    parts = [f"> {gt:g}" if gt is not None else "", f">= {ge:g}" if ge is not None else "",
             f"<= {le:g}" if le is not None else ""]
    bounds = " and ".join(p for p in parts if p)
    return f"{what} {bounds}".strip() if bounds else what


def _shown(value) -> str:
    text = repr(value)
    return text if len(text) <= _MAX_SHOWN else text[: _MAX_SHOWN - 3] + "..."


@dataclass(frozen=True)
class Number:
    """A number within bounds (``gt``, ``ge``, ``le``); ``integer``: no decimal point, as int;
    ``optional``: ``"none"`` is None; ``inf``: +inf is allowed too."""

    gt: float | None = None
    ge: float | None = None
    le: float | None = None
    integer: bool = False
    optional: bool = False
    inf: bool = False

    @property
    def allowed(self) -> str:
        base = "an integer" if self.integer else "a number or inf" if self.inf else "a number"
        text = bounds_text(base, self.gt, self.ge, self.le)
        return text + ' or "none"' if self.optional else text

    def check(self, value, file, field: str, kind: Kind):
        """``value`` as int, float or None (optional), or ``kind.error``."""
        allowed = self.allowed
        finite = (f"a finite number ({allowed})" if kind.say_finite and not self.integer
                  else allowed)
        if self.optional and value == NONE:
            return None
        # int or float, and the error names the TOML file and key (kind.error): not check_int
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise kind.error(file, field, f"must be {allowed}, got {_shown(value)}")
        if isinstance(value, int):
            bits = value.bit_length()
            if bits > (_MAX_INT_BITS if self.integer else _MAX_FLOAT_BITS):
                raise kind.error(file, field, f"must be {finite}, got an integer of {bits} bits")
        elif self.integer:
            raise kind.error(file, field, f"must be {allowed} (no decimal point), got {value!r}")
        elif value != value or (value in (float("inf"), -float("inf"))
                                and not (self.inf and value > 0)):
            raise kind.error(file, field, f"must be {finite}, got {value}")
        if ((self.gt is not None and not value > self.gt)
                or (self.ge is not None and not value >= self.ge)
                or (self.le is not None and not value <= self.le)):
            got = value if self.integer else format(value, "g")
            raise kind.error(file, field, f"must be {allowed}, got {got}")
        return int(value) if self.integer else float(value)


@dataclass(frozen=True)
class Numbers:
    """A list of ``n`` numbers, each a ``Number``; ``what`` overrides the allowed text."""

    n: int
    each: Number = Number()
    what: str | None = None

    @property
    def allowed(self) -> str:
        if self.what is not None:
            return self.what
        bounds = bounds_text("", self.each.gt, self.each.ge, self.each.le)
        return f"a list of {self.n} numbers" + (f", each {bounds}" if bounds else "")

    def check(self, value, file, field: str, kind: Kind) -> tuple:
        if not isinstance(value, list | tuple) or len(value) != self.n:
            raise kind.error(file, field, f"must be {self.allowed}, got {_shown(value)}")
        return tuple(self.each.check(v, file, f"{field}[{i}]", kind) for i, v in enumerate(value))


class Table:
    """One TOML table under validation (``path``: its dotted name, "" for the root): typed
    getters that check each value and record which keys are known, then ``finish``."""

    def __init__(self, data: dict, path: str, file: str, kind: Kind):
        self.data, self.path, self.file, self.kind = data, path, str(file), kind
        self.known: list[str] = []

    def field(self, key: str) -> str:
        return f"{self.path}.{key}" if self.path else key

    def error(self, key: str, message: str) -> TomlError:
        return self.kind.error(self.file, self.field(key), message)

    def has(self, key: str) -> bool:
        self.known.append(key)
        return key in self.data

    def raw(self, key: str, default=REQUIRED, what: str = "a value"):
        """The value as parsed (``default`` when absent; an error when required)."""
        self.known.append(key)
        if key in self.data:
            return self.data[key]
        if default is REQUIRED:
            raise self.error(key, f"required key is missing ({what})")
        return default

    def get(self, key: str, rule: Number | Numbers, default=REQUIRED):
        """The value of ``key`` (or ``default`` when absent: None, or checked as a value is)
        checked against ``rule``."""
        value = self.raw(key, default, rule.allowed)
        return None if value is None else rule.check(value, self.file, self.field(key),
                                                      self.kind)

    def number(self, key: str, default=REQUIRED, *, gt=None, ge=None, le=None) -> float:
        return self.get(key, Number(gt=gt, ge=ge, le=le), default)

    def integer(self, key: str, default=REQUIRED, *, ge=None, le=None) -> int:
        return self.get(key, Number(ge=ge, le=le, integer=True), default)

    def vector(self, key: str, n: int, default=REQUIRED, *, gt=None, ge=None) -> tuple:
        return self.get(key, Numbers(n, Number(gt=gt, ge=ge)), default)

    def choice(self, key: str, choices, default=REQUIRED) -> str:
        what = "one of " + ", ".join(f'"{c}"' for c in choices)
        value = self.raw(key, default, what)
        if not isinstance(value, str) or value not in choices:
            raise self.error(key, f"must be {what}, got {_shown(value)}")
        return value

    def string(self, key: str, default=REQUIRED) -> str:
        value = self.raw(key, default, "a string")
        if not isinstance(value, str):
            raise self.error(key, f"must be a string, got {_shown(value)}")
        return value

    def points(self, key: str, min_count: int) -> tuple[tuple[float, float], ...]:
        what = f"a list of at least {min_count} [x, y] points"
        value = self.raw(key, REQUIRED, what)
        if not isinstance(value, list) or len(value) < min_count:
            raise self.error(key, f"must be {what}, got {_shown(value)}")
        pair = Numbers(2, what="an [x, y] pair of numbers")
        return tuple(pair.check(p, self.file, self.field(f"{key}[{i}]"), self.kind)
                     for i, p in enumerate(value))

    def table(self, key: str, required: bool = False) -> Table | None:
        value = self.raw(key, REQUIRED if required else None, "a table")
        if value is None:
            return None
        if not isinstance(value, dict):
            raise self.error(key, f"must be a table ([{self.field(key)}]), got {_shown(value)}")
        return Table(value, self.field(key), self.file, self.kind)

    def finish(self, allowed=None, *, noun: str = "key", where: str = " here") -> None:
        """Refuse keys that no getter asked for, or (given) that are not in ``allowed``:
        ``unknown key; allowed here: a, b`` (``allowed`` named in its order)."""
        names = list(allowed) if allowed is not None else sorted(set(self.known))
        unknown = sorted(set(self.data) - set(names))
        if unknown:
            raise self.error(unknown[0], f"unknown {noun}; allowed{where}: "
                                         f"{', '.join(names) or 'none'}")
