"""One run: sequence → bench → centroids → run file (DESIGN.md "Run").

``run_with_controller`` is the one path from a sequence to centroids: ``open_hardware(spec)`` and
the firmware ``Controller``, so the same code drives the emulated bench (``emulated://``, with
any bench config and seed) or the real instruments (serial URLs), with the controller's
corrections (dmdbench.corrections). Every command (run, compare, tradeoff, fidelity, selftest)
takes its light and its centroids from it. The tests compare it with an independent oracle
(tests/oracle.py), never with a second product path.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from dmdbench.bench.config import check_run_timing, given_config
from dmdbench.config_text import to_toml
from dmdbench.contracts.patterns import moment_patterns
from dmdbench.contracts.patterns.bitplanes import PlaneEncoding
from dmdbench.contracts.patterns.strategies import (
    ORIENTATION_STRATEGIES,
    as_encoding,
    strategy_encoding,
)
from dmdbench.contracts.units import us_to_ns
from dmdbench.controller.firmware import Controller
from dmdbench.controller.firmware.pipeline import SECOND_ORDER_STREAMS
from dmdbench.controller.run_file import RunWriter
from dmdbench.controller.settings import RunSettings
from dmdbench.corrections import corrections_table, dark_level_of_config, resolve_tau_ns
from dmdbench.metrics import truth_outside_field
from dmdbench.results import Block, TrackingStreams, filter_of, run_errors


@dataclass(repr=False)
class RunResult(TrackingStreams):
    """One run's streams and error figures, in memory (dmdbench.results: the interface it
    shares with a run file read back; ``summary()`` is what the CLI and compare print)."""

    path: Path | None
    pattern_time_us: float  # one pattern's whole exposure: U plane times (plane_time_us)
    frame_rate_hz: float
    schedule: np.ndarray
    intensities: np.ndarray
    centroid: np.ndarray
    centroid_filtered: np.ndarray
    valid: np.ndarray
    truth: np.ndarray
    errors: dict
    wall_s: float
    controller: dict | None = None  # the controller's RunReport (alignment counts, timings)
    corrections: dict | None = None  # background and deconvolution the controller applied
    saturated: np.ndarray | None = None  # (n,) bool per slot: the digitizer clipped it
    strategy: str = "moments1"  # the pattern strategy (contracts.patterns.strategies)
    second_order: dict | None = None  # moments2: orientation_deg, axes_px, orientation_valid,
    # truth_orientation_deg (the run file's streams)
    filter: dict | None = None  # the filter /centroid_filtered went through (filter_of)
    gate_delay_us: float = 0.0  # the detector integrated each slot from this after its trigger
    reason: np.ndarray | None = None  # (m,) uint8 controller.plausibility code per centroid
    centroid_time_ns: np.ndarray | None = None  # (m,) int64 mid time of each pass's window
    settings: RunSettings | None = None  # the settings of a run made by dmdbench.workflows.run
    plane_time_us: float | None = None  # DMD 2's tick: one plane's time
    attrs_extra: dict = field(default_factory=dict)  # encoding, config, seed, versions

    def invalid_reasons(self) -> dict[str, int]:
        """{reason name: passes} of the invalid centroids (controller.plausibility), most
        frequent first."""
        from dmdbench.controller.plausibility import REASONS

        codes = np.zeros(0, np.uint8) if self.reason is None else self.reason
        counts = np.bincount(codes, minlength=len(REASONS))
        return {REASONS[c]: int(counts[c]) for c in np.argsort(-counts, kind="stable")
                if c and counts[c]}

    def summary(self) -> dict:
        return {"pattern_time_us": self.pattern_time_us, "plane_time_us": self.plane_time_us,
                "frame_rate_hz": self.frame_rate_hz,
                "centroids": int(len(self.valid)), "valid_centroids": int(self.valid.sum()),
                "truth_outside_field": int(truth_outside_field(self.truth).sum()),
                "filter": self.filter, "gate_delay_us": self.gate_delay_us,
                **self.errors, "wall_s": self.wall_s,
                "run_file": str(self.path) if self.path else None}


def _result(sequence, out, timing: tuple, streams: dict, **extras) -> RunResult:
    """The RunResult of a run: its ``streams`` (schedule, intensities, centroid,
    centroid_filtered, valid, truth; saturated, reason, centroid_time_ns when known), the
    error figures against the sequence's truth and the wall time; ``timing`` is (the plane
    time and the pattern time in ns, the centroid period in ns, the perf_counter the run
    started at)."""
    plane_ns, pattern_ns, centroid_period_ns, t0 = timing
    core = [streams[k] for k in ("schedule", "intensities", "centroid", "centroid_filtered",
                                 "valid", "truth")]
    errors = run_errors(sequence, core[0], *core[2:], extras.get("second_order"))
    return RunResult(Path(out) if out else None, pattern_ns / 1000,
                     1e9 / centroid_period_ns, *core, errors, time.perf_counter() - t0,
                     saturated=streams.get("saturated"), reason=streams.get("reason"),
                     centroid_time_ns=streams.get("centroid_time_ns"),
                     plane_time_us=plane_ns / 1000, **extras)


def pattern_units(encoding) -> int:
    """U, the plane times of one pattern as DMD 2 shows it: its encoding's (1 for dithered and
    grey, 2^k − 1 for bitplanes:k, k for bitplanes-equal:k). ``encoding``: a PlaneEncoding or
    an encoding name; a strategy's own patterns (complementary's complements, fourier's
    phases) are patterns of their own, so ``moments2+grey`` is 1 too."""
    from dmdbench.contracts.patterns.strategies import plan_for, split_encoding_name

    name = encoding if isinstance(encoding, str) else encoding.name
    return plan_for(split_encoding_name(name)[1]).pattern_units


def plane_time_of(pattern_time_us: float, settings: RunSettings | None = None,
                  what: str = "pattern_time_us") -> float:
    """The plane time (µs) of a pattern time: a pattern of the settings' encoding is U plane
    times long (``pattern_units``), so its plane time is pattern time / U, which must be a
    whole number of ns (ValueError naming ``what``)."""
    settings = RunSettings() if settings is None else settings
    plan = strategy_encoding(settings.strategy, settings.encoding)
    units = pattern_units(plan)
    pattern_ns = us_to_ns(pattern_time_us, what)
    if pattern_ns % units:
        raise ValueError(f"{what} = {pattern_time_us:g} µs: a {plan.name} pattern is {units} "
                         f"plane times, and {pattern_time_us:g} µs / {units} is not a whole "
                         f"number of ns; give a multiple of {units} ns (e.g. "
                         f"{units * 44:g} µs: {units} × 44 µs)")
    return pattern_ns // units / 1000


def _sequence_table(sequence) -> dict:
    """/config's [sequence]: where the sequence came from and its frames."""
    return {"source": str(getattr(sequence, "source", "")), "frames": len(sequence),
            "frame_period_ns": int(sequence.frame_period_ns),
            "packing": getattr(sequence, "packing", "")}


def _bench_tables(cfg) -> dict:
    """``[bench.*]`` tables of a bench config (cfg.to_dict(), which ``bench_config_of`` reads
    back); nothing for None (real instruments)."""
    return {} if cfg is None else {f"bench.{k}": v for k, v in cfg.to_dict().items()}


def _version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("dmdbench")
    except PackageNotFoundError:
        return "unknown"


@dataclass(frozen=True)
class RunOptions:
    """What a run does beside measuring, none of it physics or the controller's settings.

    ``patterns``: a PatternSet (shown by the settings' encoding) or a PlaneEncoding (with its
    own) instead of the settings' strategy's; ``force``: replace an existing run file;
    ``extra_config``: more tables for the run file's /config; ``controller_options``: the
    Controller's keywords (block size, rings, clocks); ``progress``: called with the slot count
    of every block the controller hands on (a bar's update, dmdbench.progress);
    ``on_block``: called with a dmdbench.results.Block of every block's centroids as the
    controller makes them (the front door's live hook)."""

    patterns: object = None
    force: bool = False
    extra_config: dict | None = None
    controller_options: dict | None = None
    progress: Callable[[int], None] | None = None
    on_block: Callable | None = None


def run_with_controller(sequence, plane_time_us: float, out: str | Path | None = None, *,
                        settings: RunSettings | None = None, hardware="emulated://",
                        config=None, seed: int | None = None,
                        options: RunOptions | None = None) -> RunResult:
    """Acquire the sequence through the firmware controller on ``hardware`` (a spec for
    ``dmdbench.hardware.open_hardware``, or an object with projector, pattern_dmd, detector)
    and write the run file as it goes (``out``; None: nothing written).

    ``plane_time_us`` is the plane time, the tick of DMD 2's clock (a pattern of U planes'
    times takes U of them: ``pattern_units``; the front door and the command line take the
    pattern time and divide it, ``plane_time_of``). ``settings`` (a
    RunSettings; None: its defaults, the same as the command line's and ``dmdbench.run``'s)
    holds the strategy (moments1, moments2, complementary, fourier, dual, fourier2:
    contracts.patterns.strategies) and its encoding (dithered, grey — emulated instruments
    only, a real DMD shows binary planes —, bitplanes:k, bitplanes-equal:k), the median
    filter, the gate, the sampling and the corrections (dmdbench.corrections): a background
    (``"measure"``: a dark run first) and a deconvolution (``"auto"``: from the emulated bench
    config's detector bandwidth). /config records the bench config and the corrections.

    ``config`` (a BenchConfig, bench.config.load_config) and ``seed`` are the
    emulated bench's physics: ``emulated://`` instruments are built with them, so with the same
    seed a run equals the bench's direct acquisition bit for bit (tests/oracle.py); real
    instruments are their own physics and refuse a config other than ``ideal``. A hardware
    object must already hold that config (its ``world``). ``options``: RunOptions (a pattern
    set of one's own, the run file's force and extra tables, the Controller's keywords, a
    progress bar and the live hook)."""
    t0 = time.perf_counter()
    settings = RunSettings() if settings is None else settings
    options = RunOptions() if options is None else options
    period_ns = us_to_ns(plane_time_us, "plane_time_us")
    patterns = patterns_for(settings, options.patterns)
    cfg = given_config(config)
    asked_tau = settings.deconvolve_tau_ns()
    if asked_tau == "auto" and _real_spec(hardware):
        resolve_tau_ns(asked_tau, None)  # refused before any port is opened
    hw, owned = _open_hardware(hardware, cfg, seed)
    try:
        if _world_config(hw) is not None:  # a config that cannot run: before any output
            check_run_timing(_world_config(hw), period_ns, patterns.program)
        tau = resolve_tau_ns(asked_tau, _world_config(hw))
        controller = Controller(hw, **(options.controller_options or {}))
        run_config = controller.configure(
            sequence, patterns, period_ns, settings, detector_tau_ns=tau,
            dark_level=dark_level_of_config(
                _world_config(hw), patterns, sequence, period_ns, detector_tau_ns=tau,
                gate_delay_ns=us_to_ns(settings.gate_delay_us, "gate_delay_us", zero=True)))
        extra = {**_bench_tables(_world_config(hw)),
                 "corrections": corrections_table(run_config, asked_tau),
                 **(options.extra_config or {})}
        collected = _acquire(controller, out, (sequence, patterns, run_config, hw),
                             options.force, extra, _hooks(options.progress, options.on_block))
        attrs = _result_attrs(run_config, hw)
    finally:
        if owned and hasattr(hw, "close"):  # optional: a caller's own instruments may not close
            hw.close()
    streams = {k: np.concatenate(v) for k, v in collected.items()}
    second = ({k: streams[k] for k in SECOND_ORDER_STREAMS}
              if run_config.strategy in ORIENTATION_STRATEGIES else None)
    return _result(sequence, out, (period_ns, pattern_units(patterns) * period_ns,
                                   period_ns * run_config.pass_units, t0),
                   streams, strategy=run_config.strategy, second_order=second,
                   controller=_report_dict(controller.report),
                   corrections=corrections_table(run_config, asked_tau),
                   filter=filter_of(run_config.median, period_ns * run_config.pass_units,
                                    run_config.median_span_ns),
                   gate_delay_us=run_config.gate_delay_ns / 1000,
                   attrs_extra=attrs, settings=settings)


def _result_attrs(config, hw) -> dict:
    """What a RunResult's ``to_xarray()`` records beside the streams: the encoding, the plane
    time, the bench config and seed (emulated bench), the version."""
    keys = _bench_run_keys(hw)
    return {"encoding": config.encoding, "plane_time_us": config.pattern_period_ns / 1000,
            "gate_delay_us": config.gate_delay_ns / 1000,
            **{k: keys[k] for k in ("bench_config", "seed") if k in keys},
            "dmdbench_version": _version()}


def _real_spec(hardware) -> bool:
    """True for a hardware spec without any emulated instrument."""
    if not isinstance(hardware, str):
        return False
    from dmdbench.hardware import parse_hardware_spec

    return not any(u.startswith("emulated://") for u in parse_hardware_spec(hardware).values())


def _world_config(hw):
    """The BenchConfig behind emulated instruments (None for real ones)."""
    # optional: only a Hardware has a world (None for real instruments); a caller's has none
    return getattr(getattr(hw, "world", None), "config", None)


def bench_config_of(config_toml: str):
    """The BenchConfig a run file's /config recorded (None when it records none)."""
    import tomllib

    from dmdbench.bench.config import parse_config

    recorded = tomllib.loads(config_toml).get("bench")
    if not recorded:
        return None
    return parse_config(to_toml(recorded), "run file /config")


_COLLECTED = {"schedule": ((3,), np.int64), "intensities": ((), np.float64),
              "saturated": ((), bool), "centroid": ((2,), np.float64),
              "centroid_filtered": ((2,), np.float64), "valid": ((), bool),
              "truth": ((2,), np.float64), "orientation_deg": ((), np.float64),
              "axes_px": ((2,), np.float64), "orientation_valid": ((), bool),
              "truth_orientation_deg": ((), np.float64), "reason": ((), np.uint8),
              "centroid_time_ns": ((), np.int64)}
"""Every stream a controller run collects: (shape of one row, dtype), for an empty run too
(the second-order ones only from a moments2 run's blocks)."""


def _hooks(progress, on_block) -> Callable | None:
    """One per-block callback: a progress bar's update (slots) and the user's live hook
    (a dmdbench.results.Block), each when given."""
    if progress is None and on_block is None:
        return None

    def each(block) -> None:
        if progress is not None:
            progress(len(block.intensities))
        if on_block is not None and (len(block.valid) or len(block.centroid_filtered)):
            times = block.centroid_time_ns
            on_block(Block(np.zeros(0) if times is None else times * 1e-9, block.centroid,
                           block.valid, block.reason if block.reason is not None
                           else np.zeros(0, np.uint8), block.centroid_filtered))

    return each


def _acquire(controller, out, run: tuple, force: bool, extra_config: dict,
             each_block=None) -> dict:
    """Arm and run, collecting every block (and writing it when ``out``); ``run`` is
    (sequence, patterns, run config, hardware); ``each_block`` is called with every block
    after it is kept."""
    sequence, patterns, config, hw = run
    collected = {k: [np.zeros((0,) + shape, dtype)] for k, (shape, dtype) in _COLLECTED.items()}

    def keep(block):
        for key in _COLLECTED:
            if getattr(block, key) is not None:
                collected[key].append(getattr(block, key))
        if each_block is not None:
            each_block(block)

    controller.arm()
    if out is None:
        controller.run(on_block=keep)
        return collected
    tables = _config_tables(sequence, (patterns, config), hw, extra_config)
    with RunWriter(out, config_toml=to_toml(tables),
                   patterns_binary=_shown_planes(patterns), patterns_scale=patterns.scale,
                   attrs=_run_attrs(config, hw), force=force) as writer:
        controller.run(writer, on_block=keep)
    return collected


def _shown_planes(encoding) -> np.ndarray:
    """/patterns/binary: the binary planes DMD 2 shows; for the emulator's grey weights (no
    binary plane), the dithered moment patterns they stand in for."""
    planes = encoding.planes
    return planes if planes.max() <= 1 else moment_patterns().binary


def _config_tables(sequence, run: tuple, hw, extra_config) -> dict:
    """/config's tables: [run] (the plane and pattern times, the strategy, the encoding, the
    filter, the display program, ...), [hardware], [sequence], and the caller's; ``run`` is
    (the shown PlaneEncoding, the controller's RunConfig)."""
    patterns, config = run
    tables = {"run": {"plane_time_ns": config.pattern_period_ns,
                      "pattern_time_ns": pattern_units(patterns) * config.pattern_period_ns,
                      "pattern_phase_ns": config.phase_ns, "encoding": config.encoding,
                      "strategy": config.strategy,
                      "median_filter": config.median,
                      **({} if config.median_span_ns is None
                         else {"median_span_ns": config.median_span_ns}),
                      "gate_delay_ns": config.gate_delay_ns,
                      "gate_delay_us": config.gate_delay_ns / 1000,
                      "detector_sample_period_ns": config.detector_sample_period_ns,
                      "display_program": [list(step) for step in config.program],
                      "min_m00": config.min_m00, "min_m00_source": config.min_m00_source,
                      "path": "controller",
                      **_bench_run_keys(hw)},
              "hardware": _urls(hw),
              "sequence": _sequence_table(sequence)}
    tables.update(extra_config or {})
    return tables


def _bench_run_keys(hw) -> dict:
    """``bench_config`` and ``seed`` of the emulated bench (nothing for real instruments)."""
    cfg = _world_config(hw)
    if cfg is None:
        return {}
    return {"bench_config": cfg.name, "bench_config_source": cfg.source,
            "seed": int(getattr(hw.world, "seed", 0))}


def _run_attrs(config, hw) -> dict:
    urls = _urls(hw)
    attrs = {"pattern_encoding": config.encoding, "compute_device": _compute_device(hw),
             "dmdbench_version": _version(), "pattern_crc": f"{config.patterns_crc:08x}",
             "gate_delay_us": config.gate_delay_ns / 1000}
    for kind in ("projector", "pattern_dmd", "detector"):
        attrs[f"{kind}_url"] = urls.get(kind, "")
        try:
            attrs[f"{kind}_idn"] = str(getattr(hw, kind).identify())
        except Exception as exc:  # an attribute is never a reason to stop a run
            attrs[f"{kind}_idn"] = f"unknown ({type(exc).__name__})"
    return attrs


def _urls(hw) -> dict:
    urls = getattr(hw, "urls", None) or {}  # optional: a caller's instruments may name none
    if isinstance(urls, dict):
        return {k: str(v) for k, v in urls.items()}
    return dict(zip(("projector", "pattern_dmd", "detector"), map(str, urls), strict=False))


def _compute_device(hw) -> str:
    """The compute device behind an emulated bench, as the direct path records it ("numpy", or
    "<platform> / <device>" for OpenCL); "n/a" for instruments on serial links."""
    # optional, all three: only a Hardware has a world (None for real instruments), only an
    # EmulatedWorld names its compute device, and only an emulated detector its backend
    world = getattr(hw, "world", None)
    runs = getattr(world, "compute_device", None)
    if callable(runs) and runs():
        return runs()
    backend = getattr(world, "backend", None) or getattr(hw.detector, "backend", None)
    if backend is None:
        return "n/a"
    if backend != "opencl":
        return str(backend)
    from dmdbench.bench.compute import opencl_device_info

    info = opencl_device_info()
    return f"{info['platform']} / {info['device']}"


def patterns_for(settings: RunSettings, patterns=None):
    """The patterns a run of ``settings`` shows: ``patterns`` (a PatternSet or PlaneEncoding
    of one's own) or the strategy's (the moment patterns for moments1), in its encoding;
    made once a process (and kept in dmdbench's cache, "Files it keeps"), so a command may
    make them before it reads its sequence (dmdbench run: while a prefetched worker reads
    the file)."""
    if settings.strategy != "moments1" and not isinstance(patterns, PlaneEncoding):
        patterns = strategy_encoding(settings.strategy, settings.encoding)
    return as_encoding(patterns or moment_patterns(), settings.encoding)


def _open_hardware(hardware, config=None, seed: int | None = None):
    """(hardware, owned): open a spec string with the drivers (with the emulated bench's
    ``config`` and ``seed``), or use the object given, which must hold ``config`` already."""
    from dmdbench.hardware import open_hardware, refuse_config_for_real_instruments

    if isinstance(hardware, str):
        return open_hardware(hardware, config=config, seed=seed), True
    held = _world_config(hardware)
    if held is None:
        refuse_config_for_real_instruments(config, type(hardware).__name__)
    elif config is not None and config != held:
        raise ValueError(f"the hardware given emulates the bench config {held.name!r}, not "
                         f"{config.name!r}: open it with open_hardware(spec, config=...)")
    return hardware, False


def _report_dict(report) -> dict | None:
    if report is None:
        return None
    return {"status": report.status, "reason": report.reason, "blocks": report.blocks,
            "min_m00": report.min_m00, "min_m00_source": report.min_m00_source,
            "samples": report.samples, "centroids": report.centroids, **report.stats,
            "stage_ns": dict(report.stage_ns)}


def emulated_spec(hardware: str, backend: str = "opencl") -> str:
    """The hardware spec with the emulated bench's compute backend (the default one, opencl,
    needs no mention); real-instrument specs are returned as they are."""
    if backend == "opencl" or not hardware.startswith("emulated://") or "backend=" in hardware:
        return hardware
    return hardware + ("&" if "?" in hardware else "?") + f"backend={backend}"
