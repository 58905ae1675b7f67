"""``dmdbench sweep``: the full product of a spec's lists, each point one run through the chain,
on Dask's distributed scheduler (a LocalCluster here, or any scheduler by address).

A point is what ``dmdbench tradeoff`` runs for one (encoding, plane time, budget): a fresh
EmulatedWorld with its own seeded Generator (``tradeoff.point_hardware``), then
``run_with_controller``. Where it runs, why its answers do not depend on the workers, what is
never lost (the journal, ``--resume``, one writer per folder, the rows' digests and checks) and
the outputs (points.jsonl, results.h5, summary.json and .png, spec.toml): docs/sweep.md.

Notes
-----
A point's parameters:

    sequence, plane_time_us, config, photons, encoding, seed, median

Its Generator is ``default_rng(point_seed(...))`` of what names its noise (``noise_seed``: the
sequence, the config, the encoding, the plane time, the budget and the seed, as ``tradeoff``
names the same point; dmdbench.workflows.points); the row records ``point_seed``, and
``dmdbench run --config C --seed <point_seed>`` (budget ``none``) reproduces it. Sequences are
rendered or loaded once per worker process (``_sequence``, cached by path), never shipped with a
task; bench configs are loaded once on the client (they are small).
"""

from __future__ import annotations

import functools
import hashlib
import itertools
import json
import math
import os
import stat
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from dmdbench.contracts.files import (
    atomic_path,
    claim_folder,
    open_regular,
    refuse_busy_folder,
    refuse_existing,
    refuse_non_folder,
    write_bytes,
)
from dmdbench.contracts.limits import (
    MAX_JOURNAL_LINE_BYTES,
    MAX_SCHEDULER_CONNECT_S,
    MAX_SWEEP_POINTS,
    SCHEDULER_CONNECT_S,
)
from dmdbench.contracts.strict_toml import Kind, Number, Table, TomlError, parse, read_text
from dmdbench.output_files import json_safe, to_json, write_json
from dmdbench.workflows.points import point_key, point_seed

FORMAT = "dmdbench.sweep"
FORMAT_VERSION = 2
"""2: a point's plane time is plane_time_us and its encoding encoding (1: pattern_time_us,
pattern), a row's pattern time (U plane times) pattern_time_us (1: pattern_period_us)."""
JOURNAL = "points.jsonl"
RESULTS = "results.h5"
SUMMARY = "summary.json"
FIGURE = "summary.png"
SPEC_COPY = "spec.toml"
OUTPUT_NAMES = (JOURNAL, RESULTS, SUMMARY, FIGURE, SPEC_COPY)
PARAMETERS = ("sequence", "plane_time_us", "config", "photons", "encoding", "seed", "median")
"""A point's parameters, in the order of the product (the table's row order)."""
XYR = ("x", "y", "r")
WRITE_EVERY_S = 10.0
"""results.h5 is rewritten from the journal at most this often while a sweep runs."""
IN_FLIGHT = 2000
"""Points submitted to the scheduler at a time (more are submitted as they finish)."""
SYNC_EVERY_S = 1.0
"""The journal is fsynced at most this often (every row is flushed to the kernel at once)."""
VOLATILE = ("wall_s", "cpu_s", "worker")
"""Row fields that depend on where and when a point ran (everything else is reproducible)."""


class SweepSpecError(TomlError):
    """A sweep spec that cannot be used (file, field and the fix)."""


SPEC = Kind(SweepSpecError, "the sweep spec", "a sweep spec")
UNAVAILABLE = {"gate_delays_us": "gating is not in this version of dmdbench; remove the key",
               "pattern_times_us": "it is plane_times_us now (DMD 2's tick; a bitplanes:k "
                                   "pattern takes 2^k − 1 of them): rename the key",
               "patterns": "it is encodings now: rename the key"}


SPEC_KEYS = ("sequences", "plane_times_us", "configs", "photons", "encodings", "seeds", "median")
"""The spec's lists, one per entry of PARAMETERS, in the same order."""


@dataclass(frozen=True)
class SweepSpec:
    """The lists of a ``[sweep]`` table (defaults: fig5, plane times 45 and 166 µs, ideal, no
    budget, seed 0, dithered, the run's default filter) and where the file is."""

    source: str
    text: str
    sequences: tuple[str, ...] = ("fig5",)
    plane_times_us: tuple[float, ...] = (45.0, 166.0)
    configs: tuple[str, ...] = ("ideal",)
    photons: tuple[float | None, ...] = (None,)
    encodings: tuple[str, ...] = ("dithered",)
    seeds: tuple[int, ...] = (0,)
    median: tuple[int | None, ...] = (None,)  # None: the run's default filter (RunSettings)

    @property
    def folder(self) -> Path:
        return Path(self.source).parent

    def lists(self) -> tuple[tuple, ...]:
        """The lists of the product, in the order of SPEC_KEYS."""
        return tuple(getattr(self, key) for key in SPEC_KEYS)

    @property
    def size(self) -> int:
        """Points of the product, from the lists' lengths (nothing is built)."""
        return math.prod(len(values) for values in self.lists())

    def points(self) -> list[dict]:
        """Every point of the product, in order (PARAMETERS); refused beyond
        MAX_SWEEP_POINTS before any is built."""
        check_sweep_size(self.source, [len(values) for values in self.lists()])
        return [dict(zip(PARAMETERS, values, strict=True))
                for values in itertools.product(*self.lists())]

    def resolve(self, name: str) -> str:
        """A preset name as it is; a file path relative to the spec's folder."""
        return resolve_name(self.folder, name)


def resolve_name(folder: Path, name: str, presets=None) -> str:
    """A sequence or config preset name as it is; a file path relative to ``folder``.
    ``presets``: the preset names, when the caller has them already (``preset_names``)."""
    if name in (preset_names() if presets is None else presets) or os.path.isabs(name):
        return name
    return str((Path(folder) / name).resolve())


def preset_names() -> frozenset[str]:
    """The names of the sequence and bench config presets."""
    from dmdbench.bench.config import list_configs
    from dmdbench.sequences.sequence_file import list_presets

    return frozenset(list_presets()) | frozenset(list_configs())


def check_sweep_size(source: str, lengths: list[int]) -> int:
    """The number of points of lists of these lengths (SPEC_KEYS' order), from the lengths
    alone; SweepSpecError naming the lists, their lengths and the bound beyond
    MAX_SWEEP_POINTS, before anything of the product is built."""
    size = math.prod(lengths)
    if size > MAX_SWEEP_POINTS:
        factors = " × ".join(f"{key} {n:,}" for key, n in zip(SPEC_KEYS, lengths, strict=True)
                             if n > 1)
        raise SPEC.error(source, "sweep", f"{size:,} points ({factors}), more than the limit "
                                          f"of {MAX_SWEEP_POINTS:,} points a sweep; shorten "
                                          "these lists or split the sweep into several specs")
    return size


def load_spec(path) -> SweepSpec:
    """Read and check a sweep spec (strict: unknown keys, bad types and ranges are errors;
    its size is checked from the lists' lengths first; names are put in their one spelling
    before duplicates are looked for)."""
    source = str(path)
    text = read_text(path, SPEC)
    root = Table(parse(text, source, SPEC), "", source, SPEC)
    table = root.table("sweep", required=True)
    root.finish()
    for key, why in UNAVAILABLE.items():
        if key in table.data:
            raise table.error(key, why)
    check_sweep_size(source, [_length(table, key) for key in SPEC_KEYS])
    folder, presets = Path(source).parent, preset_names()

    def identity(name: str) -> str:
        return _file_identity(folder, name, presets)

    spec = SweepSpec(
        source, text,
        sequences=_strings(table, "sequences", SweepSpec.sequences, identity=identity),
        plane_times_us=_plane_times(table),
        configs=_strings(table, "configs", SweepSpec.configs, identity=identity),
        photons=_numbers(table, "photons", SweepSpec.photons, Number(gt=0, optional=True)),
        encodings=_encodings(table),
        seeds=_numbers(table, "seeds", SweepSpec.seeds, Number(ge=0, integer=True)),
        median=_numbers(table, "median", SweepSpec.median, Number(ge=1, integer=True)))
    table.finish()
    return spec


def _length(table: Table, key: str) -> int:
    """The length of the list at ``key`` as written (its default's when absent; 1 for a value
    that is not a list, which its own check refuses)."""
    value = table.raw(key) if table.has(key) else getattr(SweepSpec, key)
    return len(value) if isinstance(value, list | tuple) else 1


def _plane_times(table: Table) -> tuple[float, ...]:
    """plane_times_us, each a plane time the DMD can show; two that are the same whole ns
    are one time given twice."""
    from dmdbench.contracts.patterns.bitplanes import plane_time_ns

    times = _numbers(table, "plane_times_us", SweepSpec.plane_times_us, Number(gt=0),
                     unique=False)
    ns = []
    for i, t in enumerate(times):
        try:
            ns.append(plane_time_ns(t))
        except ValueError as exc:
            raise table.error(f"plane_times_us[{i}]", str(exc)) from None
    return _unique(table, "plane_times_us", times, ns)


def _encodings(table: Table) -> tuple[str, ...]:
    """encodings, each in its one spelling (canonical_encoding), so that two spellings of one
    choice are a duplicate, not two points."""
    given = _strings(table, "encodings", SweepSpec.encodings, unique=False)
    names = []
    for i, name in enumerate(given):
        try:
            names.append(canonical_encoding(name))
        except ValueError as exc:
            raise table.error(f"encodings[{i}]", str(exc)) from None
    _unique(table, "encodings", list(given), names)
    return tuple(names)


def canonical_encoding(name: str) -> str:
    """The one spelling of an encoding (ValueError naming the choices if it is none):
    without blanks, in lower case, a strategy alone as the encoding that shows it (moments1 →
    dithered, moments2 → moments2+dithered), ``moments1+E`` as ``E``, ``bitplanes:04`` as
    ``bitplanes:4``."""
    from dmdbench.contracts.patterns.bitplanes import parse_encoding
    from dmdbench.contracts.patterns.strategies import (
        encoding_name,
        pattern_name,
        split_encoding_name,
    )

    text = "".join(str(name).split()).lower()
    strategy, encoding = split_encoding_name(pattern_name(text))
    kind, bits = parse_encoding(encoding)
    return encoding_name(strategy, kind if kind in ("dithered", "grey") else f"{kind}:{bits}")


def _file_identity(folder: Path, name: str, presets) -> str:
    """What a sequence or config name stands for: a preset's name, or the file it resolves to
    (so ``disk.toml`` and ``./disk.toml`` are one input)."""
    resolved = resolve_name(folder, name, presets)
    return os.path.realpath(resolved) if os.sep in resolved else resolved


def _strings(table: Table, key: str, default: tuple[str, ...], *, unique: bool = True,
             identity=None) -> tuple[str, ...]:
    if not table.has(key):
        return default
    value = table.raw(key)
    if (not isinstance(value, list) or not value
            or not all(isinstance(v, str) and v for v in value)):
        raise table.error(key, f"must be a non-empty list of strings, got {value!r}")
    if not unique:
        return tuple(value)
    return _unique(table, key, value, [identity(v) for v in value] if identity else None)


def _numbers(table: Table, key: str, default: tuple, rule: Number, *,
             unique: bool = True) -> tuple:
    if not table.has(key):
        return default
    value = table.raw(key)
    if not isinstance(value, list) or not value:
        raise table.error(key, f"must be a non-empty list, each {rule.allowed}, got {value!r}")
    checked = [rule.check(v, table.file, f"{table.field(key)}[{i}]", table.kind)
               for i, v in enumerate(value)]
    return _unique(table, key, checked) if unique else tuple(checked)


def _unique(table: Table, key: str, values: list, identities: list | None = None) -> tuple:
    """``values`` as a tuple; an error naming the first two entries that are one value (by
    ``identities`` when given: the same time in ns, pattern or file)."""
    seen: dict = {}
    for i, ident in enumerate(values if identities is None else identities):
        if ident in seen:
            j = seen[ident]
            same = (f"{values[j]!r} twice" if values[i] == values[j] else
                    f"{values[j]!r} and {values[i]!r}, which are the same ({ident!r})")
            raise table.error(key, f"lists {same} (entries {j} and {i}); give each once")
        seen[ident] = i
    return tuple(values)


# -- one point (runs on a worker) ---------------------------------------------------------------


@functools.lru_cache(maxsize=8)
def _sequence(name_or_path: str):
    """A sequence rendered or loaded once per worker process (presets are cached by
    sequences.sequence_file too); its G products are cached with it by the bench."""
    from dmdbench.sequences.sequence_file import load_sequence

    return load_sequence(name_or_path)


@functools.lru_cache(maxsize=32)
def _encoding(name: str):
    """The PlaneEncoding of an encoding name, or of a strategy alone (moments2: its dithered
    encoding)."""
    from dmdbench.contracts.patterns.strategies import pattern_name, plan_for

    return plan_for(pattern_name(name))


def compute_point(task: dict) -> dict:
    """One point through the one chain (``tradeoff.point_hardware`` + ``run_with_controller``)
    as a row; an exception becomes the row's ``error`` (the sweep goes on)."""
    t0, c0 = time.perf_counter(), time.process_time()
    row = row_head(task)
    try:
        row.update(_measure(task, row["point_seed"]))
        row["error"] = None
    except Exception as exc:  # a bad input fails its point, never the sweep
        row.update(failed_figures(f"{type(exc).__name__}: {exc}"))
    row["wall_s"] = time.perf_counter() - t0
    row["cpu_s"] = time.process_time() - c0
    row["worker"] = _worker_address()
    return row


def row_head(task: dict) -> dict:
    """What a row says of its point before any figure: the parameters, the key, the seed and
    the digests of the inputs it is made from (checked on --resume)."""
    params = task["params"]
    return {**params, "key": point_key(params), "point_seed": noise_seed(params),
            **{name: task.get(name) for name in DIGESTS}}


def noise_seed(params: dict) -> int:
    """The point's seed: ``point_seed`` of what names its noise, as ``tradeoff`` names the same
    point (``tradeoff.Point.params``: the filter, ``median``, draws nothing), so a sweep row
    and a tradeoff row of one point are the same run."""
    from dmdbench.workflows.tradeoff import Point

    point = Point(canonical_encoding(params["encoding"]), float(params["plane_time_us"]),
                  params["photons"], 0.0, int(params["seed"]))
    return point_seed(point.params(params["sequence"], params["config"]))


def _measure(task: dict, seed: int) -> dict:
    """The point's figures from the one point engine (``tradeoff.run_point``), with the
    point's own seed; a point that cannot run raises (its row gets the error)."""
    from dmdbench.controller.settings import RunSettings
    from dmdbench.workflows.tradeoff import Point, check_config_encodings, inner_for, run_point

    params, backend, config = task["params"], task["backend"], task["config"]
    seq = _sequence(task["sequence_path"])
    enc = _encoding(params["encoding"])
    check_config_encodings(config, [params["encoding"]])  # strategies and encodings alike
    inner = inner_for(seq, enc, backend)
    point = Point(enc.name, float(params["plane_time_us"]), params["photons"], 0.0,
                  int(params["seed"]))
    row = run_point(seq, enc, point, inner, settings=RunSettings(median=params["median"]),
                    config=config, backend=backend, noise_seed=seed)
    return {"pattern_time_us": row["pattern_time_us"],
            "frame_rate_hz": row["frame_rate_hz"],
            "centroids": row["centroids"], "valid_centroids": row["valid_centroids"],
            "rmse_px": {k: row["rmse_px"][k] for k in XYR},
            "rmse_raw_px": {k: row["rmse_raw_px"][k] for k in XYR},
            "max_error_px": row["max_error_px"]}


def failed_figures(error: str) -> dict:
    """The figures of a point that produced none, and its error."""
    nan = float("nan")
    return {"pattern_time_us": nan, "frame_rate_hz": nan, "centroids": 0,
            "valid_centroids": 0, "rmse_px": dict.fromkeys(XYR, nan),
            "rmse_raw_px": dict.fromkeys(XYR, nan), "max_error_px": nan, "error": error}


def _worker_address() -> str:
    """The Dask worker running this point, or ``local`` outside one."""
    try:
        from distributed import get_worker

        return str(get_worker().address)
    except (ImportError, ValueError):
        return "local"


# -- the plan, the journal ----------------------------------------------------------------------


DIGESTS = ("sequence_sha256", "config_sha256")
"""The row fields that say which inputs a point was made from (SHA-256, hex)."""


def tasks_for(spec: SweepSpec, configs: dict, backend: str = "opencl") -> list[dict]:
    """One task per point: its parameters and key, where its sequence is (a worker loads it
    once), its bench config (``configs``: name -> BenchConfig loaded at the edge; ideal -> None)
    and the digests of both (``DIGESTS``)."""
    from dmdbench.bench.config import given_config

    loaded, config_sha = {}, {}
    for name in spec.configs:
        cfg = given_config(configs[name], f"configs[{name!r}]")
        loaded[name] = None if cfg is None or cfg.is_ideal else cfg
        config_sha[name] = config_digest(loaded[name])
    paths = {name: spec.resolve(name) for name in spec.sequences}
    sequence_sha = {name: sequence_digest(path) for name, path in paths.items()}
    return [{"params": p, "key": point_key(p), "sequence_path": paths[p["sequence"]],
             "config": loaded[p["config"]], "backend": backend,
             "sequence_sha256": sequence_sha[p["sequence"]],
             "config_sha256": config_sha[p["config"]]} for p in spec.points()]


def task_key(task: dict) -> str:
    """The point key of a task (computed once, by ``tasks_for``: a sweep of 10^6 points would
    hash its parameters again at every write of the results)."""
    return task.get("key") or point_key(task["params"])


def sequence_digest(name_or_path: str) -> str:
    """The SHA-256 (hex) of what a sequence is made from: a preset's scene file, or the bytes
    of the scene .toml or sequence .h5 file (read as a regular file, never waited on)."""
    from dmdbench.sequences.sequence_file import PRESETS_DIR, list_presets

    path = PRESETS_DIR / f"{name_or_path}.toml" if name_or_path in list_presets() \
        else Path(name_or_path)
    fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | os.O_CLOEXEC)  # an input: links followed
    with os.fdopen(fd, "rb") as fh:
        if not stat.S_ISREG(os.fstat(fd).st_mode):
            raise ValueError(f"{path}: not a regular file: a sequence is a scene .toml or a "
                             "sequence .h5 file")
        return hashlib.file_digest(fh, "sha256").hexdigest()


def config_digest(config) -> str:
    """The SHA-256 (hex) of a bench config as loaded (its TOML form; the ideal bench: of the
    word), so that an edited config file, or a preset changed in code, is a changed input."""
    text = "ideal" if config is None else config.to_toml()
    return hashlib.sha256(text.encode()).hexdigest()


class Journal:
    """``points.jsonl``: one row per finished point, appended as it arrives (one ``write`` of
    the whole line: in the kernel at once) on a descriptor opened once, as a regular file only
    (``open_regular``); read back line by line, each line at most MAX_JOURNAL_LINE_BYTES,
    decoded strictly and its row checked (``check_row``)."""

    def __init__(self, path: Path):
        self.path = Path(path)
        self._fd: int | None = None
        self._synced = 0.0

    def rows(self, wanted=None) -> tuple[dict[str, dict], list[str]]:
        """The last good row of each key (of the keys in ``wanted`` only, when given) and one
        line for each line that is not a good row (``FILE line N: field: why``); a last line
        cut by a kill (no line end) is neither."""
        out: dict[str, dict] = {}
        problems: list[str] = []
        if not os.path.lexists(self.path):
            return out, problems
        with os.fdopen(open_regular(self.path, os.O_RDONLY), "rb") as fh:
            for number, (data, ended) in enumerate(_journal_lines(fh), start=1):
                row, why = journal_row(data)
                if why is not None:
                    if ended:
                        problems.append(f"{self.path} line {number}: {why}")
                elif wanted is None or row["key"] in wanted:
                    out[row["key"]] = row
        return out, problems

    def drop_torn_line(self) -> str | None:
        """End the journal at its last whole line before rows are appended: a last line cut
        by a kill is removed (a whole row only missing its line end is ended instead), so the
        next row starts a line of its own. Returns a line saying what was dropped, or None."""
        if not os.path.lexists(self.path):
            return None
        fd = open_regular(self.path, os.O_RDWR)
        try:
            size = os.fstat(fd).st_size
            start = _last_line_start(fd, size)
            if start == size:
                return None
            tail = os.pread(fd, MAX_JOURNAL_LINE_BYTES + 1, start)
            _, why = journal_row(tail if size - start <= MAX_JOURNAL_LINE_BYTES else None)
            if why is None:
                os.pwrite(fd, b"\n", size)
                return None
            os.ftruncate(fd, start)
            return (f"{self.path}: its last line was cut off ({size - start} bytes without a "
                    f"line end: {why}); dropped")
        finally:
            os.close(fd)

    def open_for_append(self) -> None:
        self._fd = open_regular(self.path, os.O_WRONLY | os.O_APPEND | os.O_CREAT)

    def append(self, row: dict) -> None:
        line = json.dumps(json_safe(row), allow_nan=False, separators=(",", ":")) + "\n"
        data = memoryview(line.encode())
        while data:  # a killed client or Ctrl-C loses nothing written here
            data = data[os.write(self._fd, data):]
        if time.monotonic() - self._synced > SYNC_EVERY_S:  # and on disk, now and then
            os.fsync(self._fd)
            self._synced = time.monotonic()

    def close(self) -> None:
        if self._fd is not None:
            try:
                os.fsync(self._fd)
            finally:
                os.close(self._fd)
                self._fd = None


def _journal_lines(fh):
    """(bytes, ended) for each line of ``fh``: the line (None when it is longer than
    MAX_JOURNAL_LINE_BYTES: its rest is read past, never held) and whether a line end ends it."""
    while True:
        data = fh.readline(MAX_JOURNAL_LINE_BYTES + 1)
        if not data:
            return
        if len(data) <= MAX_JOURNAL_LINE_BYTES:
            yield data, data.endswith(b"\n")
            continue
        while data and not data.endswith(b"\n"):
            data = fh.readline(MAX_JOURNAL_LINE_BYTES)
        yield None, bool(data)


def _last_line_start(fd: int, size: int, chunk: int = 1 << 16) -> int:
    """The offset just after the last line end of the file (0 if it has none)."""
    end = size
    while end > 0:
        begin = max(0, end - chunk)
        at = os.pread(fd, end - begin, begin).rfind(b"\n")
        if at >= 0:
            return begin + at + 1
        end = begin
    return 0


def journal_row(data: bytes | None) -> tuple[dict | None, str | None]:
    """(row, None) for a journal line holding a good row, else (None, why): too long, not
    UTF-8, not a JSON object, or a field that is missing or wrong (``check_row``)."""
    if data is None:
        return None, f"longer than {MAX_JOURNAL_LINE_BYTES:,} bytes, not a row"
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        return None, (f"not UTF-8 text (byte {exc.object[exc.start]:#04x} at column "
                      f"{exc.start + 1})")
    try:
        row = json.loads(text, parse_constant=_no_constant)
    except RecursionError:  # [[[[... deeper than the parser's stack
        return None, "not a JSON row (nested too deeply)"
    except ValueError as exc:
        return None, f"not a JSON row ({str(exc)[:80]})"
    why = check_row(row)
    return (row, None) if why is None else (None, why)


def _no_constant(name: str):
    raise ValueError(f"{name} is not a number a row holds (rows write null)")


def _is_number(v) -> bool:
    # a test of a row's JSON value (True or False), not a check that raises
    return isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)


def _is_int(v, low: int) -> bool:
    # a test of a row's JSON value (True or False), not a check that raises
    return isinstance(v, int) and not isinstance(v, bool) and v >= low


def _hex64(v) -> bool:
    return isinstance(v, str) and len(v) == 64 and all(c in "0123456789abcdef" for c in v)


_ROW_RULES = (
    *((name, "a string", lambda v: isinstance(v, str)) for name in ("sequence", "config",
                                                                      "encoding", "worker")),
    ("plane_time_us", "a number > 0", lambda v: _is_number(v) and v > 0),
    ("photons", "a number > 0 or null", lambda v: v is None or _is_number(v) and v > 0),
    ("seed", "an integer >= 0", lambda v: _is_int(v, 0)),
    ("median", "an integer >= 1, or null (the run's default filter)",
     lambda v: v is None or _is_int(v, 1)),
    *((name, "an integer >= 0", lambda v: _is_int(v, 0)) for name in ("centroids",
                                                                       "valid_centroids")),
    *((name, "a number or null", lambda v: v is None or _is_number(v))
      for name in ("pattern_time_us", "frame_rate_hz", "max_error_px", "wall_s", "cpu_s")),
    *((name, "{x, y, r}, each a number or null", lambda v: isinstance(v, dict) and all(
        c in v and (v[c] is None or _is_number(v[c])) for c in XYR))
      for name in ("rmse_px", "rmse_raw_px")),
    ("error", "a string or null", lambda v: v is None or isinstance(v, str)),
    ("key", "a SHA-256 in hex", _hex64),
    ("point_seed", "an integer >= 0", lambda v: _is_int(v, 0)),
)
"""(field, what it must be, the test) of every field a journal row must have; the digests
(DIGESTS) may be absent (a row of an earlier version: its inputs are unknown, so it is
computed again)."""


def check_row(row) -> str | None:
    """What is wrong with a journal row read back, as ``field: why`` (None: a good row): a
    field missing or of the wrong kind, a digest that is not one, a key or point_seed that is
    not the one of the row's parameters (an edited or damaged row)."""
    if not isinstance(row, dict):
        return f"not a JSON object but {type(row).__name__}"
    for name, what, good in _ROW_RULES:
        if name not in row:
            return f"{name}: missing"
        if not good(row[name]):
            return f"{name}: must be {what}, got {_short(row[name])}"
    for name in DIGESTS:
        if row.get(name) is not None and not _hex64(row[name]):
            return f"{name}: must be a SHA-256 in hex, got {_short(row[name])}"
    params = {p: row[p] for p in PARAMETERS}
    if row["key"] != point_key(params):
        return "key: not the one of the row's parameters (the row was edited or is damaged)"
    if row["point_seed"] != noise_seed(params):
        return "point_seed: not the one of the row's parameters"
    if row["valid_centroids"] > row["centroids"]:
        return f"valid_centroids: {row['valid_centroids']} of {row['centroids']} centroids"
    return None


def _short(value) -> str:
    text = json.dumps(value) if not isinstance(value, str) else repr(value)
    return text if len(text) <= 40 else text[:37] + "..."


def check_outputs(out, *, force: bool = False, resume: bool = False) -> None:
    """Refuse outputs in ``out`` that are not regular files (a symbolic link, a FIFO: even with
    ``force`` or ``resume``), and existing ones unless ``force`` (start over) or ``resume``."""
    refuse_existing([Path(out) / name for name in OUTPUT_NAMES], force or resume)


def preflight(spec: SweepSpec, out, *, force: bool = False, resume: bool = False) -> None:
    """Before any work: refuse an output folder that is a file or that another writer holds
    now, its outputs as ``check_outputs`` does, and sequences that are neither a preset nor an
    existing file."""
    refuse_non_folder(out)
    refuse_busy_folder(out)
    check_outputs(out, force=force, resume=resume)
    check_sequences(spec)


def check_sequences(spec: SweepSpec) -> None:
    """Refuse sequences that are neither a preset nor an existing file."""
    from dmdbench.sequences.sequence_file import list_presets

    for i, name in enumerate(spec.sequences):
        if name not in list_presets() and not Path(spec.resolve(name)).is_file():
            raise SPEC.error(spec.source, f"sweep.sequences[{i}]",
                             f"{name!r} is neither a preset ({', '.join(list_presets())}) nor "
                             "a scene .toml or sequence .h5 file (relative to the spec)")


# -- the driver ---------------------------------------------------------------------------------


def open_client(workers: int | None = None, scheduler: str | None = None,
                connect_timeout_s: float = SCHEDULER_CONNECT_S):
    """A distributed Client: on ``scheduler`` (tcp://HOST:PORT: checked, and reached within
    ``connect_timeout_s`` whatever listens there, by ``dmdbench.scheduler``), or on a new
    LocalCluster of ``workers`` single-threaded processes (default the core count) listening
    on 127.0.0.1 only, without a dashboard. Closing the client closes its own cluster."""
    import logging

    from distributed import Client, LocalCluster

    if scheduler:
        from dmdbench.scheduler import reach_scheduler, scheduler_address

        address = scheduler_address(scheduler)
        check_connect_timeout(connect_timeout_s)
        deadline = time.monotonic() + connect_timeout_s
        reach_scheduler(address, connect_timeout_s)
        return Client(address, timeout=f"{max(deadline - time.monotonic(), 1.0):.3f}s")
    n = workers or os.cpu_count() or 1
    cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                           host="127.0.0.1", dashboard_address="127.0.0.1:0",
                           silence_logs=logging.ERROR)
    client = Client(cluster)
    client._dmdbench_cluster = cluster  # closed with the client (close_client)
    return client


def check_connect_timeout(seconds) -> float:
    """A connect deadline: a finite number of seconds > 0 and at most MAX_SCHEDULER_CONNECT_S."""
    if not (_is_number(seconds) and 0 < seconds <= MAX_SCHEDULER_CONNECT_S):
        raise ValueError(f"--connect-timeout-s {seconds!r}: give a number of seconds > 0 and "
                         f"<= {MAX_SCHEDULER_CONNECT_S:g}")
    return float(seconds)


def close_client(client) -> None:
    cluster = getattr(client, "_dmdbench_cluster", None)  # optional: set on the clients we start
    client.close()
    if cluster is not None:
        cluster.close()


def execute(client, tasks: list[dict], on_row, fn=compute_point,
            in_flight: int = IN_FLIGHT) -> None:
    """Submit the tasks, at most ``in_flight`` at a time (a sweep of 10^5 points is never one
    graph on the scheduler), and hand each row to ``on_row`` as its point finishes (in any
    order). A worker that dies mid-point has its point rescheduled on another by the scheduler
    (up to distributed's ``allowed-failures``); a point that still cannot finish is a failed
    row."""
    from distributed import as_completed

    pending = iter(tasks)
    given: dict[str, dict] = {}  # key -> task
    live: dict[str, object] = {}  # key -> future, submitted and not yet handed on
    running = as_completed()

    def submit_next() -> None:
        task = next(pending, None)
        if task is not None:
            key = f"dmdbench-point-{task_key(task)}"
            given[key] = task
            live[key] = client.submit(fn, task, key=key, retries=0)
            running.add(live[key])

    for _ in range(in_flight):
        submit_next()
    try:
        for future in running:
            try:
                row = future.result()
            except Exception as exc:  # KilledWorker, a lost scheduler, an unpicklable task
                row = {**row_head(given[future.key]),
                       **failed_figures(f"{type(exc).__name__}: {exc}"),
                       "wall_s": float("nan"), "cpu_s": float("nan"), "worker": ""}
            del given[future.key], live[future.key]
            future.release()
            on_row(row)
            submit_next()
    finally:
        running.clear()
        if live:  # interrupted: the points still queued or running stop
            client.cancel(list(live.values()))


@dataclass(frozen=True)
class Cluster:
    """Where a sweep's points run: an open distributed ``client``; else the scheduler at
    ``scheduler`` (tcp://HOST:PORT), reached within ``connect_timeout_s``; else a new
    LocalCluster of ``workers`` single-threaded processes (None: one per core)."""

    workers: int | None = None
    scheduler: str | None = None
    connect_timeout_s: float = SCHEDULER_CONNECT_S
    client: object = None


def run_sweep(spec: SweepSpec, out, *, configs: dict, cluster: Cluster | None = None,
              backend: str = "opencl", resume: bool = False, force: bool = False,
              progress=None) -> dict:
    """The sweep of ``spec`` into ``out``; only points without a good row made from the same
    inputs in the journal run when ``resume``. Returns ``{"points": rows in spec order,
    "summary": ..., "computed": n}``. ``cluster``: where the points run (a Cluster; None: a
    LocalCluster of one worker per core, ``open_client``). ``progress(line)`` gets the
    progress lines and what the journal said (default: a bar, and the lines, on stderr).

    The folder's claim is held from before the first check to the end (``claim_folder``: a
    second writer is refused at once, naming this one's pid); nothing in the folder changes
    until the client is open, so a sweep that fails to start leaves it as it was (a folder it
    made is removed)."""
    out = Path(out)
    say = progress or _stderr_line
    with claim_folder(out):
        check_outputs(out, force=force, resume=resume)
        check_sequences(spec)
        tasks = tasks_for(spec, configs, backend)
        journal = Journal(out / JOURNAL)
        latest = resumed_rows(journal, tasks, say) if resume else {}
        todo = [t for t in tasks if _to_compute(t, latest)]
        cluster = cluster or Cluster()
        client = cluster.client
        own = client is None and bool(todo)
        if own:
            client = open_client(cluster.workers, cluster.scheduler, cluster.connect_timeout_s)
        try:
            return _sweep(spec, out, journal, (tasks, todo, latest), client,
                          start_over=force and not resume, progress=progress)
        finally:
            if own:
                close_client(client)


def resumed_rows(journal: Journal, tasks: list[dict], say) -> dict[str, dict]:
    """The journal's good rows of the spec's points made from the inputs the points have now
    (the same digests); says which lines are not good rows and which points' inputs changed
    (those are computed again)."""
    wanted = {task_key(t): t for t in tasks}
    rows, problems = journal.rows(wanted)
    for line in problems[:MAX_SAID]:
        say(f"{line}; row skipped (a point without a good row is computed again)")
    if len(problems) > MAX_SAID:
        say(f"{journal.path}: {len(problems) - MAX_SAID} more lines that are not good rows")
    changed: dict[str, int] = {}
    for key, row in list(rows.items()):
        was = [f"{field.removesuffix('_sha256')} {row[field.removesuffix('_sha256')]!r}"
               for field in DIGESTS if row.get(field) != wanted[key][field]]
        if was:
            del rows[key]
            for what in was:
                changed[what] = changed.get(what, 0) + 1
    if changed:
        say(f"{journal.path}: {', '.join(f'{n} rows of {what}' for what, n in changed.items())}"
            " were made from other inputs (the file changed since, or the row predates input "
            "digests); computed again")
    return rows


MAX_SAID = 10
"""Journal lines that are not good rows said one by one (the rest as a count)."""


def _to_compute(task: dict, rows: dict) -> bool:
    row = rows.get(task_key(task))
    return row is None or bool(row.get("error"))  # failed points are tried again


def _sweep(spec: SweepSpec, out: Path, journal: Journal, work: tuple, client, *,
           start_over: bool, progress) -> dict:
    """The sweep once it can start: the folder's outputs replaced (``start_over``) or the
    journal's torn last line dropped, the points of ``todo`` computed and appended, the
    results written from every row (``latest``, updated) even when interrupted; ``work`` is
    (every task, the tasks to compute, the rows there are)."""
    tasks, todo, latest = work
    if start_over:
        for name in OUTPUT_NAMES:
            (out / name).unlink(missing_ok=True)
    torn = journal.drop_torn_line()
    if torn:
        (progress or _stderr_line)(torn)
    write_bytes(out / SPEC_COPY, spec.text.encode(), force=True)
    bar = Progress(len(tasks), len(tasks) - len(todo), progress)
    last_write = [time.monotonic()]

    def on_row(row: dict) -> None:
        journal.append(row)
        latest[row["key"]] = row
        bar.update(row)
        if time.monotonic() - last_write[0] > WRITE_EVERY_S:
            write_results(spec, _ordered(tasks, latest), out)
            last_write[0] = time.monotonic()

    journal.open_for_append()
    try:
        if todo:
            execute(client, todo, on_row)
    finally:
        journal.close()
        bar.close()
        rows = _ordered(tasks, latest)
        write_results(spec, rows, out)
    summary = summarize(rows)
    write_json(out / SUMMARY, {"format": FORMAT, "spec": spec.source, "groups": summary},
               force=True)
    from dmdbench.figures import save_png, sweep_figure

    save_png(sweep_figure(summary), out / FIGURE)
    return {"points": rows, "summary": summary, "computed": len(todo)}


def _stderr_line(line: str) -> None:
    print(line, file=sys.stderr, flush=True)


def _ordered(tasks: list[dict], rows: dict) -> list[dict]:
    """The rows there are, in the spec's product order."""
    keys = (task_key(t) for t in tasks)
    return [rows[k] for k in keys if k in rows]


class Progress:
    """A progress bar on stderr (a line per point when stderr is not a terminal), or the
    ``progress(line)`` callback."""

    def __init__(self, total: int, done: int, progress=None):
        self.total, self.done, self.failed = total, done, 0
        self.progress, self.t0 = progress, time.monotonic()
        self.tty = progress is None and sys.stderr.isatty()

    def update(self, row: dict) -> None:
        self.done += 1
        self.failed += bool(row.get("error"))
        r = row["rmse_px"]["r"]
        what = (f"failed: {row['error']}" if row.get("error")
                else f"RMSE r {r:.3f} px" if r is not None and math.isfinite(r) else "no RMSE")
        line = (f"[{self.done}/{self.total}] {row['sequence']} {row['plane_time_us']:g} µs "
                f"{row['config']} {row['encoding']} seed {row['seed']}: {what}")
        if self.progress is not None:
            self.progress(line)
        elif self.tty:
            width = 30
            filled = int(width * self.done / max(self.total, 1))
            sys.stderr.write(f"\r[{'#' * filled}{'.' * (width - filled)}] {self.done}/"
                             f"{self.total} points, {self.failed} failed, "
                             f"{time.monotonic() - self.t0:.0f} s ")
            sys.stderr.flush()
        else:
            print(line, file=sys.stderr, flush=True)

    def close(self) -> None:
        if self.tty:
            sys.stderr.write("\n")


# -- results ------------------------------------------------------------------------------------

COLUMNS = (*PARAMETERS, "pattern_time_us", "frame_rate_hz", "centroids", "valid_centroids",
           *(f"rmse_px_{c}" for c in XYR), *(f"rmse_raw_px_{c}" for c in XYR), "max_error_px",
           "wall_s", "cpu_s", "worker", "error", "key", "point_seed", "sequence_sha256",
           "config_sha256")
"""The columns of results.h5's /points: photons NaN = none (the config's own flux, or the ideal
detector); median 0 = the run's default filter (RunSettings: a 400 µs span); error "" = the
point succeeded."""
_STRINGS = ("sequence", "config", "encoding", "worker", "error", "key", "sequence_sha256",
            "config_sha256")
_INTS = ("seed", "median", "centroids", "valid_centroids", "point_seed")


def flat(row: dict) -> dict:
    """A row with its {x, y, r} figures as separate columns."""
    out = {k: v for k, v in row.items() if not isinstance(v, dict)}
    for name in ("rmse_px", "rmse_raw_px"):
        for c in XYR:
            out[f"{name}_{c}"] = (row.get(name) or {}).get(c)
    return out


def write_results(spec: SweepSpec, rows: list[dict], out: Path) -> Path:
    """``results.h5``, atomically: root attrs (format, spec text), /points one column each."""
    import h5py

    path = Path(out) / RESULTS
    flats = [flat(r) for r in rows]
    with atomic_path(path, force=True) as tmp, h5py.File(tmp, "w") as f:
        f.attrs["format"] = FORMAT
        f.attrs["format_version"] = FORMAT_VERSION
        f.attrs["spec"] = spec.text
        f.attrs["points_total"] = spec.size
        group = f.create_group("points")
        for col in COLUMNS:
            values = [r.get(col) for r in flats]
            if col in _STRINGS:
                data = np.array(["" if v is None else str(v) for v in values],
                                dtype=h5py.string_dtype())
            elif col in _INTS:
                data = np.array([0 if v is None else int(v) for v in values], dtype=np.int64)
            else:
                data = np.array([np.nan if v is None else float(v) for v in values],
                                dtype=np.float64)
            group.create_dataset(col, data=data)
    return path


def read_results(path) -> list[dict]:
    """results.h5's /points as flat rows (the columns of COLUMNS)."""
    import h5py

    with h5py.File(path, "r") as f:
        cols = {k: f["points"][k][()] for k in f["points"]}
    n = len(next(iter(cols.values()))) if cols else 0
    out = []
    for i in range(n):
        row = {}
        for k, v in cols.items():
            x = v[i]
            row[k] = x.decode() if isinstance(x, bytes) else x.item()
        out.append(row)
    return out


def reproducible(row: dict) -> dict:
    """A row without the fields that depend on where and when it ran (VOLATILE), NaN as None
    (so that two runs of a point compare equal with ==)."""
    return json_safe({k: v for k, v in row.items() if k not in VOLATILE})


def summarize(rows: list[dict]) -> list[dict]:
    """Mean and spread over seeds of each (sequence, config, photons, encoding, median, time):
    n, failed, rate, rmse_px r mean/std/min/max, rmse_raw_px r mean/std."""
    groups: dict[tuple, list[dict]] = {}
    for r in rows:
        key = tuple(r[p] for p in PARAMETERS if p != "seed")
        groups.setdefault(key, []).append(r)
    out = []
    for key, members in groups.items():
        good = [m for m in members if not m.get("error")]
        r = _finite([m["rmse_px"]["r"] for m in good])
        raw = _finite([m["rmse_raw_px"]["r"] for m in good])
        rates = _finite([m["frame_rate_hz"] for m in good])
        out.append({**dict(zip([p for p in PARAMETERS if p != "seed"], key, strict=True)),
                    "seeds": len(members), "failed": len(members) - len(good),
                    "frame_rate_hz": float(rates[0]) if len(rates) else None,
                    "rmse_r_mean": _stat(np.mean, r), "rmse_r_std": _stat(_std, r),
                    "rmse_r_min": _stat(np.min, r), "rmse_r_max": _stat(np.max, r),
                    "rmse_raw_r_mean": _stat(np.mean, raw), "rmse_raw_r_std": _stat(_std, raw)})
    return out


def _finite(values) -> np.ndarray:
    a = np.array([np.nan if v is None else float(v) for v in values], dtype=np.float64)
    return a[np.isfinite(a)]


def _std(a: np.ndarray) -> float:
    return float(np.std(a, ddof=1)) if len(a) > 1 else 0.0


def _stat(fn, a: np.ndarray):
    return float(fn(a)) if len(a) else None


def json_report(result: dict) -> str:
    """``{"points": [...]}`` as strict JSON (NaN as null)."""
    return to_json({"points": result["points"]})


def format_summary(result: dict, out: Path) -> str:
    """One line per summary group, then where the files are."""
    lines = [f"{'sequence':<14}{'config':<10}{'encoding':<14}{'photons':>9}{'plane µs':>9}"
             f"{'rate Hz':>9}{'seeds':>6}{'RMSE r':>9}{'± std':>8}"]
    for g in result["summary"]:
        budget = "none" if g["photons"] is None else f"{g['photons']:.0e}"
        mean, std = g["rmse_r_mean"], g["rmse_r_std"]
        rate = g["frame_rate_hz"]
        lines.append(f"{g['sequence'][:13]:<14}{g['config'][:9]:<10}{g['encoding'][:13]:<14}"
                     f"{budget:>9}{g['plane_time_us']:>9g}"
                     f"{'-' if rate is None else f'{rate:.0f}':>9}{g['seeds']:>6}"
                     f"{'-' if mean is None else f'{mean:.3f}':>9}"
                     f"{'-' if std is None else f'{std:.3f}':>8}"
                     + (f"  ({g['failed']} failed)" if g["failed"] else ""))
    failed = sum(1 for r in result["points"] if r.get("error"))
    lines.append(f"\n{len(result['points'])} points ({result['computed']} computed now, "
                 f"{failed} failed): {out / RESULTS}, {out / SUMMARY}, {out / FIGURE}")
    return "\n".join(lines)

