"""``dmdbench tradeoff``: what tracking accuracy costs in time.

Sweeps the DMD 2 plane time t (>= 44 µs, the DLP7000 binary minimum), the pattern encoding
(contracts.patterns.bitplanes: ``dithered`` binary as in the paper, or k bit-planes of
binary-weighted time, one pattern taking (2^k − 1)·t) and the photon budget, and reports for
each point the tracking RMSE (a) against the truth, the centroid rate and the emulator's wall
time. G (inner products with every plane) is computed once per encoding and sequence; each point
only builds W (overlaps), the detector's noise and the centroids.

Photon budget: ``photons`` = mean photoelectrons the object sends to the PMT during one S1 slot
of 45 µs (the paper's pattern time), averaged over the sequence's frames. The source's flux is
fixed, so an S1 shown for T collects photons · T / 45 µs and shorter patterns are noisier:

    flux = photons / (<frame, S1>_mean · 45 000 ns)   [pe per lit mirror per ns]
    I_plane ~ Poisson(flux · Σ_k W[plane, k] · G[k, plane])          (bench.pmt.stages.ShotNoise)

``photons = None`` is the ideal detector (no noise, intensities in lit-mirror-ns). The centroid
shot noise is about σ_x ≈ sqrt(N·x / n1) px for n1 photoelectrons in S1 (≈ 180/sqrt(n1) px in
the middle of the field), so a 45-µs budget of 10^3 pe gives ~6 px per raw centroid.

With few photons short patterns are noisy; with fast motion long ones blur and undersample: on
fig5 with 1000 pe per 45 µs the dithered curve's best plane time lies strictly inside the sweep.

With a bench config (``--config``, other than ``ideal``) every point runs that config's physics
instead (``EmulatedBench(config=...)``: drift, jitter, leakage, optics, background, noise,
detector, ADC) with the Generator ``point_rng(seed, point)``, and a budget rescales the config's
flux to ``photons`` per 45-µs S1 slot, dividing the PMT gain by the same factor so that the
digitizer sees the same volts (budget ``ideal``: the config's own flux). The config's clock
acts on one uniform pattern clock, so only single-plane encodings (dithered, grey) take one.
The controller's corrections (``--background``, ``--deconvolve-tau-us``, as in ``compare``)
apply to every point when given; none by default.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from dmdbench.contracts.files import refuse_busy_folder, refuse_existing, refuse_non_folder
from dmdbench.contracts.patterns.bitplanes import plane_time_ns
from dmdbench.metrics import MISSING as MISSING_MARK
from dmdbench.metrics import figure_text, is_figure, missing_reason
from dmdbench.output_files import to_json, write_json

if TYPE_CHECKING:
    from dmdbench.contracts.patterns.bitplanes import PlaneEncoding

# The bench (bench.emulator, .pattern_dmd, .pmt, .timeline) and controller.dsp bring scipy and
# pyopencl: imported where a sweep needs them, so that ``dmdbench --help`` stays quick.

PHOTON_REFERENCE_NS = 45_000
"""The photon budget is stated per S1 slot of this length (the paper's 45 µs)."""
DEFAULT_PLANE_TIMES_US = (44.0, 60.0, 90.0, 135.0, 166.0, 250.0, 400.0, 650.0, 1000.0)
"""The default plane times; each encoding keeps those at which MIN_PASSES passes fit in the
sequence (``grid_times``)."""
MIN_PASSES = 2
"""A tracking error interpolates between centroids: a point needs two whole passes."""
DEFAULT_ENCODINGS = ("dithered", "bitplanes:2", "bitplanes:4", "bitplanes:8")
DEFAULT_PHOTONS = (None, 1e4, 1e3)
DEFAULT_OUTPUT = "tradeoff-out"
OUTPUT_NAMES = ("tradeoff.json", "tradeoff.png", "crossover.png")


@dataclass(frozen=True)
class Point:
    """One sweep point: an encoding shown with plane time ``plane_time_us``, a photon budget
    (None: the bench config's own flux), a gate delay and the seed it is repeated with."""

    encoding: str
    plane_time_us: float
    photons: float | None
    gate_delay_us: float = 0.0
    seed: int = 0

    def params(self, sequence, config=None) -> dict:
        """What names the point (dmdbench.workflows.points: its seed is ``point_seed`` of
        these): the sequence and the bench config by the last part of their name (a preset's
        name, a file's name: the same whatever the working folder; a Sequence or a
        BenchConfig by its source; None: ideal), the encoding, the plane time, the budget,
        the gate delay and the seed. ``tradeoff`` and ``sweep`` name a point alike, so the
        same point draws the same noise in both."""
        def name(thing) -> str:
            return Path(str(thing if isinstance(thing, str)
                            else getattr(thing, "source", ""))).name

        return {"sequence": name(sequence),
                "config": "ideal" if config is None else name(config),
                "encoding": self.encoding, "plane_time_us": float(self.plane_time_us),
                "photons": self.photons, "gate_delay_us": float(self.gate_delay_us),
                "seed": int(self.seed)}


@dataclass(frozen=True)
class Grid:
    """The axes of a trade-off: plane times (None: the default grid, adapted to the sequence:
    ``grid_times``), encodings, photon budgets (None: the bench config's own flux), gate
    delays, strategies (those other than moments1 take the single-plane encodings only) and
    the seeds every point is repeated with."""

    plane_times_us: tuple | None = None
    encodings: tuple = DEFAULT_ENCODINGS
    photons: tuple = DEFAULT_PHOTONS
    gate_delays_us: tuple = (0.0,)
    strategies: tuple = ("moments1",)
    seeds: tuple = (0,)

    def size(self, sequence=None) -> int:
        """How many points ``sweep`` runs over this grid (the default plane times adapted to
        ``sequence``)."""
        names = sweep_encodings(self.encodings, self.strategies)
        if self.plane_times_us is None:
            times = sum(len(g["plane_times_us"])
                        for g in sweep_grid(sequence, None, names).values())
        else:
            times = len(names) * len(self.plane_times_us)
        return times * len(self.photons) * len(self.gate_delays_us) * len(self.seeds)


def inner_for(sequence, encoding: PlaneEncoding, backend: str = "opencl") -> np.ndarray:
    """G (F, Q) of the sequence with every plane of ``encoding``, cached per sequence object
    (the dithered planes are the PatternSet's binary patterns, shared with every run of them)."""
    from dmdbench.bench.emulator import EmulatedBench

    return EmulatedBench(sequence, encoding.planes, backend=backend).inner_products()


def flux_for(photons: float | None, inner: np.ndarray) -> float:
    """pe per lit mirror per ns such that one 45-µs S1 slot collects ``photons`` on average.

    S1 is plane 0 of every encoding (all ones in the field), so <frame, S1> = G[:, 0].
    """
    if photons is None:
        return 1.0
    lit = float(np.mean(inner[:, 0]))
    if not photons > 0 or lit <= 0:
        raise ValueError(f"photons must be > 0 and the sequence must be lit, got {photons}")
    from dmdbench.bench.config import MAX_FLUX_PE_PER_MIRROR_US

    flux = float(photons) / (lit * PHOTON_REFERENCE_NS)
    if flux * 1000 > MAX_FLUX_PE_PER_MIRROR_US:  # checked before any Poisson draw
        raise ValueError(f"photons = {photons:g} per 45-µs S1 slot needs {flux * 1000:.3g} pe "
                         f"per mirror per µs, more than a bench allows "
                         f"({MAX_FLUX_PE_PER_MIRROR_US:g}): give fewer photons")
    return flux





def check_budgets(photons, inner: np.ndarray, config, packing: str) -> None:
    """Refuse, before any point runs, a photon budget that no point could run: one beyond any
    bench's flux, or one the bench config cannot be scaled to. The budget depends on S1 alone
    (plane 0 of every encoding), so the first encoding's G decides for all (ValueError, the
    command's one line and exit 2; a point that fails for its own reasons is a row)."""
    for budget in photons:
        if config is None:
            flux_for(budget, inner)
        else:
            config_for(config, budget, inner, packing)


def config_for(config, photons: float | None, inner: np.ndarray, packing: str):
    """The bench config with its flux rescaled so that one 45-µs S1 slot collects ``photons``
    pe from the object on average, and its PMT gain divided by the same factor (the same volts
    at the digitizer); ``photons`` None: the config as it is."""
    flux_us = config.light.flux_pe_per_mirror_us
    if photons is None or flux_us is None:
        return config
    from dmdbench.bench.effects.pipeline import frame_full_level

    lit = float(np.mean(inner[:, 0])) / frame_full_level(packing)
    if not photons > 0 or lit <= 0:
        raise ValueError(f"photons must be > 0 and the sequence must be lit, got {photons}")
    eta = config.light.collection_efficiency
    new_flux_us = float(photons) / (eta * lit * PHOTON_REFERENCE_NS / 1000)
    factor = new_flux_us / flux_us
    try:
        return config.with_changes(light={"flux_pe_per_mirror_us": new_flux_us}, pmt={
            "gain_e_per_pe": max(1.0, config.pmt.gain_e_per_pe / factor)})
    except ValueError as exc:  # a derived field out of its bound: the budget is the fix
        own = config_photons(config, inner, packing)
        raise ValueError(f"photon budget {float(photons):g} (--photons, pe per 45-µs S1 "
                         f"slot): bench config "
                         f"{config.name} scaled to it (flux × {factor:.3g}, PMT gain ÷ "
                         f"{factor:.3g}, the same volts at the digitizer) is out of bounds "
                         f"({exc}); give a photon budget nearer the config's own "
                         f"({own:.3g})") from None



def config_photons(config, inner: np.ndarray, packing: str) -> float | None:
    """The photon budget of the bench config's own flux: mean pe from the object in one
    45-µs S1 slot (the inverse of ``config_for``); None without a photon budget."""
    flux_us = config.light.flux_pe_per_mirror_us
    if flux_us is None:
        return None
    from dmdbench.bench.effects.pipeline import frame_full_level

    lit = float(np.mean(inner[:, 0])) / frame_full_level(packing)
    return flux_us * config.light.collection_efficiency * lit * PHOTON_REFERENCE_NS / 1000


def check_config_encodings(config, encodings) -> None:
    """A bench config (not ideal) runs encodings that show each plane once for one tick (its
    clock effects act on one uniform pattern clock): not bit-planes."""
    from dmdbench.contracts.patterns.strategies import pattern_name, plan_for

    if config is None:
        return
    for name in encodings:
        enc = plan_for(pattern_name(name))
        if enc.program != tuple((q, 1) for q in range(enc.planes.shape[0])):
            raise ValueError(f"--encodings {name} with --config {config.name}: the config's "
                             "clock effects act on one uniform pattern clock; use single-plane "
                             "encodings (dithered, grey) or --config ideal")


def point_hardware(point: Point, inner: np.ndarray, packing: str, *, noise_seed: int,
                   config=None, backend: str = "opencl"):
    """The emulated instruments of one point: the bench config's physics with its flux set to
    the point's budget (``config_for``), or the ideal bench with the photon-budget detector
    (photon scaling and shot noise). Noise: ``numpy.random.default_rng(noise_seed)``, the
    point's ``point_seed`` (dmdbench.workflows.points: the one rule of every grid), so that
    ``dmdbench run --config C --seed <point_seed>`` repeats a point at the config's flux."""
    from dmdbench.bench.instruments.world import EmulatedWorld
    from dmdbench.bench.pmt.stages import PhotonScaling, ShotNoise
    from dmdbench.hardware import open_hardware

    rng = np.random.default_rng(int(noise_seed))
    if config is not None:
        world = EmulatedWorld(backend=backend, rng=rng,
                              config=config_for(config, point.photons, inner, packing))
    else:
        stages = ([] if point.photons is None
                  else [PhotonScaling(flux_for(point.photons, inner)), ShotNoise()])
        world = EmulatedWorld(backend=backend, rng=rng, stages=stages)
    return open_hardware("emulated://", world=world)


def run_point(sequence, encoding: PlaneEncoding, point: Point, inner: np.ndarray, *,
              settings=None, config=None, backend: str = "opencl",
              noise_seed: int | None = None) -> dict:
    """One point through the one chain, the engine of ``tradeoff`` and of every ``sweep``
    point: the controller on the point's emulated instruments (``point_hardware``), its
    centroids and errors (raw and filtered), and its wall time (G, shared by every point of
    the encoding, excluded). ``config``: a BenchConfig other than ideal, or None.
    ``settings``: the RunSettings of every point (the filter and the corrections; the point
    gives the gate delay, the encoding its strategy). ``noise_seed``: the point's seed (None:
    ``point_seed`` of ``point.params``)."""
    from dmdbench.controller.settings import RunSettings
    from dmdbench.workflows.points import point_seed
    from dmdbench.workflows.run import RunOptions, pattern_units, run_with_controller

    t0 = time.perf_counter()
    t_ns = plane_time_ns(point.plane_time_us)
    noise_seed = (point_seed(point.params(sequence, config)) if noise_seed is None
                  else int(noise_seed))
    own = (settings or RunSettings()).replace(gate_delay_us=point.gate_delay_us)
    with point_hardware(point, inner, sequence.packing, noise_seed=noise_seed, config=config,
                        backend=backend) as hw:
        result = run_with_controller(sequence, t_ns / 1000, settings=own, hardware=hw,
                                     options=RunOptions(patterns=encoding))
        flux = _flux_of(hw)
    pattern_ns = pattern_units(encoding) * t_ns
    return {"pattern_time_us": pattern_ns / 1000, "plane_time_us": t_ns / 1000,
            "encoding": encoding.name, "strategy": result.strategy, "photons": point.photons,
            "seed": int(point.seed), "point_seed": noise_seed,
            "gate_delay_us": point.gate_delay_us,
            "gate": gate_budget(t_ns, round(point.gate_delay_us * 1000), config),
            "flux_pe_per_mirror_us": flux, "filter": result.filter,
            "frame_rate_hz": 1e9 / (t_ns * sum(u for _, u in encoding.program)),
            "centroids": int(len(result.valid)), "valid_centroids": int(result.valid.sum()),
            **_with_reasons(result), "wall_s": time.perf_counter() - t0}


def _with_reasons(result) -> dict:
    """The run's error figures; where the tracking error is missing, its reason (the
    controller's reasons for the invalid centroids included) beside each missing figure and
    as the row's ``reason``."""
    errors = dict(result.errors)
    if is_figure(errors["rmse_px"]["r"]):
        return errors
    why = missing_reason(int(result.valid.sum()), result.invalid_reasons(),
                         total=len(result.valid))
    for key, value in errors.items():
        if isinstance(value, dict) and not is_figure(value.get("r")):
            errors[key] = {**value, "reason": why}
    return {**errors, "reason": why}


def unrun_point(encoding: PlaneEncoding, point: Point, reason: str, config=None) -> dict:
    """The row of a point that could not run (``reason``: the refusal, e.g. a pass longer
    than the sequence or a gate as long as the slot): its coordinates, no centroid, every
    error figure missing with the reason beside it. Fits, best points, the crossover and the
    pictures leave it out; the table shows it as — and the reason."""
    from dmdbench.contracts.patterns.strategies import strategy_of
    from dmdbench.workflows.run import pattern_units

    t_ns = plane_time_ns(point.plane_time_us)
    gate_ns = round(point.gate_delay_us * 1000)
    pattern_ns = pattern_units(encoding) * t_ns
    missing = {"x": float("nan"), "y": float("nan"), "r": float("nan"), "reason": reason}
    return {"pattern_time_us": pattern_ns / 1000, "plane_time_us": t_ns / 1000,
            "encoding": encoding.name, "strategy": strategy_of(encoding),
            "photons": point.photons, "seed": int(point.seed),
            "gate_delay_us": point.gate_delay_us,
            "gate": gate_budget(t_ns, gate_ns, config) if gate_ns < t_ns else None,
            "frame_rate_hz": 1e9 / (t_ns * sum(u for _, u in encoding.program)),
            "centroids": 0, "valid_centroids": 0,
            **{k: dict(missing) for k in ("rmse_px", "rmse_mid_px", "rmse_window_px",
                                          "rmse_raw_px", "rmse_mid_raw_px",
                                          "rmse_window_raw_px")},
            "max_error_px": float("nan"), "max_error_raw_px": float("nan"), "wall_s": 0.0,
            "reason": reason}


def safe_point(sequence, encoding: PlaneEncoding, point: Point, inner: np.ndarray, *,
               settings=None, config=None, backend: str = "opencl") -> dict:
    """``run_point``, or the point's row with its reason (``unrun_point``) when the point is
    refused (a ValueError: a pass longer than the sequence, a gate as long as the slot, a
    budget the bench cannot take) or the controller faults: one point never ends a sweep."""
    from dmdbench.contracts.ports import HardwareError
    from dmdbench.controller.firmware import ControllerFault

    try:
        return run_point(sequence, encoding, point, inner, settings=settings, config=config,
                         backend=backend)
    except (ValueError, ControllerFault, HardwareError) as exc:
        return unrun_point(encoding, point, str(exc), config)


def _flux_of(hw) -> float | None:
    """The photon flux (pe per lit mirror per µs) of the point's bench config, if any."""
    # optional: only a Hardware has a world (None for real instruments); a caller's has none
    cfg = getattr(getattr(hw, "world", None), "config", None)
    return None if cfg is None or cfg.is_ideal else cfg.light.flux_pe_per_mirror_us


def gate_budget(slot_ns: int, gate_ns: int, config=None) -> dict:
    """What a gate delay D costs and buys in a slot of T (the bench config's first-order
    detector, τ = 1/(2π·bandwidth), and DMD 2's transition dark time t_tr):

        light_kept = (T − max(D, t_tr)) / (T − t_tr)        the slot's own light integrated
        leakage    = τ·(e^(−D/τ) − e^(−T/τ)) / (T − D)       the reading a lit slot leaves in
                                                              the next (dark) one, per unit of
                                                              its steady reading over the gate

    (the step response of τ·y' = u − y integrated over [D, T) of the next slot). No
    bandwidth (ideal or ``none``): leakage 0."""
    tr = 0 if config is None else int(config.pattern_dmd.transition_ns)
    kept = (slot_ns - max(gate_ns, tr)) / (slot_ns - tr) if slot_ns > tr else 0.0
    bw = None if config is None else config.pmt.bandwidth_hz
    if bw is None:
        return {"light_kept": kept, "leakage": 0.0}
    tau = 1e9 / (2 * math.pi * bw)
    leak = tau * (math.exp(-gate_ns / tau) - math.exp(-slot_ns / tau)) / (slot_ns - gate_ns)
    return {"light_kept": kept, "leakage": leak}


def sweep(sequence, grid: Grid | None = None, settings=None, *, config=None,
          backend: str = "opencl", progress=None, advance=None) -> dict:
    """Every (strategy × encoding, budget, gate delay, plane time, seed) point of ``grid``
    (a Grid; None: the default one), each ``run_point``; G once per encoding. The strategies
    other than moments1 take the single-plane encodings only (dithered, grey: the others are
    skipped for them); their points carry ``strategy`` and, for moments2,
    ``orientation_rmse_deg``. Several seeds repeat every point, so that ``crossover`` can
    show their spread. A point that cannot give an error figure (refused, one centroid, none
    valid) is a row with its ``reason`` (``safe_point``), left out of ``best`` and
    ``crossover``; the sweep goes on. Returns the report ``{"sequence", "bench_config",
    "photon_reference_us", "grid", "encodings", "points", "best", "crossover"}``.
    ``settings``: the RunSettings of every point (the filter and the corrections; None: the
    defaults). ``config``: a BenchConfig (bench.config.load_config; None or ideal: the
    photon-budget detector above). ``progress`` gets a line per point, ``advance`` 1 per
    point (a bar's update, dmdbench.progress; ``Grid.size`` says how many)."""
    from dmdbench.contracts.patterns.strategies import plan_for
    from dmdbench.controller.settings import RunSettings

    axes = grid or Grid()
    settings = settings or RunSettings()
    for t in axes.plane_times_us or ():
        plane_time_ns(t)  # refuse bad times before any work
    config = _non_ideal(config)
    check_config_encodings(config, axes.encodings)
    names = sweep_encodings(axes.encodings, axes.strategies)
    if not names:
        raise ValueError(f"--strategy {','.join(axes.strategies)} are shown dithered or grey: "
                         "add one of those to --encodings")
    photons = axes.photons
    grid = sweep_grid(sequence, axes.plane_times_us, names)
    seeds = [int(s) for s in axes.seeds]
    gates = [float(g) for g in axes.gate_delays_us]
    points, info, own = [], {}, None
    total = sum(len(g["plane_times_us"]) for g in grid.values()) * len(photons) * len(gates) \
        * len(seeds)
    label = "ideal" if config is None else config.name
    for enc in (plan_for(name) for name in names):
        t0 = time.perf_counter()
        inner = inner_for(sequence, enc, backend)
        info[enc.name] = {"planes": int(enc.planes.shape[0]), "pattern_units": enc.pattern_units,
                          "inner_products_s": time.perf_counter() - t0}
        if own is None and config is not None:
            own = config_photons(config, inner, sequence.packing)
        if enc.name == names[0]:
            check_budgets(photons, inner, config, sequence.packing)
        for budget in photons:
            for gate in gates:
                for t in grid[enc.name]["plane_times_us"]:
                    for s in seeds:
                        row = safe_point(sequence, enc,
                                         Point(enc.name, float(t), budget, gate, s), inner,
                                         settings=settings, config=config, backend=backend)
                        points.append(row)
                        if progress:
                            progress(_progress_line(len(points), total, row, label))
                        if advance:
                            advance(1)
    figured = [p for p in points if "reason" not in p]
    return {"sequence": str(getattr(sequence, "source", "")), "seed": seeds[0],
            "seeds": seeds, "gate_delays_us": gates,
            "bench_config": label, "config_photons": own,
            "filter": figured[0]["filter"] if figured else None,
            "corrections": _corrections_of(settings),
            "photon_reference_us": PHOTON_REFERENCE_NS / 1000,
            "rmse": "rmse_px: tracking error (a) {x, y, r} in moment-grid px of the filtered "
                    "centroids (the point's filter); rmse_raw_px: of the raw ones; a point "
                    "without a figure has null and its reason",
            "grid": grid, "encodings": info, "points": points, "best": best_points(points),
            "crossover": crossover(points)}


def passes_in(sequence, encoding: PlaneEncoding, plane_time_us: float) -> int:
    """Whole passes of the encoding's display program at this plane time that fit in the
    sequence (the controller refuses a pass longer than the sequence)."""
    pass_ns = sum(units for _, units in encoding.program) * plane_time_ns(plane_time_us)
    return int(len(sequence) * int(sequence.frame_period_ns) // pass_ns)


def grid_times(sequence, encoding: PlaneEncoding, plane_times_us=None) -> dict:
    """``{"plane_times_us": [...], "left_out_us": [...], "why": ...}``: the plane times the
    sweep runs for ``encoding``. Given times are all run (a point that cannot run is a row
    with its reason); None: the default ones at which MIN_PASSES passes fit in the sequence
    (a tracking error needs two centroids), the others left out and named."""
    if plane_times_us is not None:
        return {"plane_times_us": sorted(float(t) for t in plane_times_us), "left_out_us": []}
    fits = [t for t in DEFAULT_PLANE_TIMES_US
            if passes_in(sequence, encoding, t) >= MIN_PASSES]
    out = {"plane_times_us": fits,
           "left_out_us": [t for t in DEFAULT_PLANE_TIMES_US if t not in fits]}
    if out["left_out_us"]:
        out["why"] = (f"fewer than {MIN_PASSES} passes of its {len(encoding.program)} patterns "
                      f"fit in the sequence ({len(sequence)} frames × "
                      f"{int(sequence.frame_period_ns) / 1000:g} µs)")
    return out


def sweep_grid(sequence, plane_times_us, encoding_names) -> dict:
    """{encoding name: grid_times} for every encoding a sweep runs."""
    from dmdbench.contracts.patterns.strategies import plan_for

    return {name: grid_times(sequence, plan_for(name), plane_times_us)
            for name in encoding_names}


def sweep_encodings(encodings, strategies=("moments1",)) -> list[str]:
    """The encoding names a sweep runs: every encoding for moments1, the single-plane ones
    (contracts.patterns.strategies.STRATEGY_ENCODINGS) for the other strategies."""
    from dmdbench.contracts.patterns.strategies import STRATEGY_ENCODINGS, encoding_name

    return [encoding_name(s, e) for s in strategies for e in encodings
            if s == "moments1" or e in STRATEGY_ENCODINGS]


def _corrections_of(settings) -> dict:
    """The report's ``corrections``: the controller's corrections the settings ask for
    (background, background_passes, detector_tau_ns; the ones not asked left out)."""
    asked = {"background": settings.background, "background_passes": settings.background_passes,
             "detector_tau_ns": settings.deconvolve_tau_ns()}
    return {k: v for k, v in asked.items() if v is not None}


def _non_ideal(config):
    """The BenchConfig, or None for None and ``ideal`` (the plain photon-budget path)."""
    from dmdbench.bench.config import given_config

    cfg = given_config(config)
    return None if cfg is None or cfg.is_ideal else cfg


def curve_key(point: dict) -> tuple:
    return point["encoding"], point["photons"], point.get("gate_delay_us", 0.0)


def seed_means(points: list[dict]) -> dict:
    """{curve_key: [one row per plane time: the first seed's point with ``rmse_px`` and
    ``rmse_raw_px`` replaced by their means over the seeds, and ``rmse_r_std``,
    ``rmse_raw_r_std`` (sample std; 0 for one seed), ``seeds``]} sorted by plane time; rows
    without a figure (their ``reason``) are left out of the means (NaN when every seed's
    is)."""
    groups: dict[tuple, dict[float, list[dict]]] = {}
    for p in points:
        groups.setdefault(curve_key(p), {}).setdefault(p["plane_time_us"], []).append(p)
    out = {}
    for key, by_time in groups.items():
        rows = []
        for t in sorted(by_time):
            same = by_time[t]
            # the first seed with a figure speaks for the plane time; a reason only when none
            row = dict(next((q for q in same if "reason" not in q), same[0]))
            for name in ("rmse_px", "rmse_raw_px"):
                r = np.array([q[name]["r"] for q in same if name in q and _finite(q[name]["r"])])
                mean = float(r.mean()) if r.size else float("nan")
                std = float(r.std(ddof=1)) if r.size > 1 else 0.0
                row[name] = {**same[0].get(name, {}), "r": mean}
                row["rmse_r_std" if name == "rmse_px" else "rmse_raw_r_std"] = std
            row["seeds"] = len(same)
            rows.append(row)
        out[key] = rows
    return out


def best_points(points: list[dict]) -> dict:
    """The lowest radial tracking RMSE (mean over seeds) overall and per curve (encoding,
    budget, gate delay), with whether the curve's best plane time is interior (neither its
    shortest nor its longest among those with a figure); ``without_figure``: the curves where
    no point gave one, with the reasons."""
    per_curve, without = [], []
    for (enc, budget, gate), rows in seed_means(points).items():
        finite = [r for r in rows if _finite(r["rmse_px"]["r"])]
        if not finite:
            without.append({"encoding": enc, "photons": budget, "gate_delay_us": gate,
                            "reason": _common_reason(rows)})
            continue
        best = min(finite, key=lambda r: r["rmse_px"]["r"])
        times = [r["plane_time_us"] for r in finite]
        interior = min(times) < best["plane_time_us"] < max(times)
        per_curve.append({"encoding": enc, "photons": budget, "gate_delay_us": gate,
                          **_brief(best), "interior": bool(interior), "points": len(finite)})
    overall = min(per_curve, key=lambda r: r["rmse_px"]["r"]) if per_curve else None
    return {"overall": overall, "curves": per_curve, "without_figure": without}


def _common_reason(rows: list[dict]) -> str:
    """The reasons of a curve's rows without a figure, each once, in plane-time order."""
    reasons = dict.fromkeys(r.get("reason") or r["rmse_px"].get("reason") or "no figure"
                            for r in rows)
    return "; ".join(reasons)


def crossover(points: list[dict]) -> list[dict]:
    """Which pattern time wins, by how much, and where the fastest stops paying: per
    (encoding, gate delay), for each photon budget, the mean ± std over seeds of the radial
    tracking RMSE of every plane time (filtered and raw), the winner, and the fastest plane
    time against the slowest:

        ratio = mean_fast / mean_slow,   z = (mean_fast − mean_slow) / sqrt(s_f²/n_f + s_s²/n_s)

    (ratio < 1: the fastest tracks better; |z| > 2: beyond the seeds' spread), the fastest
    and slowest among the plane times with a figure (``fast_plane_time_us``,
    ``slow_plane_time_us``; ``reasons`` says why the others have none). ``crossings``
    are the budgets where ratio crosses 1 between two neighbouring budgets, interpolated in
    log(photons) against log(ratio): the fastest tracker stops paying below (or above) them."""
    curves: dict[tuple, dict] = {}
    for (enc, budget, gate), rows in seed_means(points).items():
        curves.setdefault((enc, gate), {})[budget] = rows
    out = []
    for (enc, gate), budgets in curves.items():
        per_budget = [_budget_verdict(budget, rows) for budget, rows in budgets.items()]
        out.append({"encoding": enc, "gate_delay_us": gate, "budgets": per_budget,
                    "crossings": {kind: _crossings(per_budget, kind)
                                  for kind in ("filtered", "raw")}})
    return out


def _budget_verdict(budget, rows: list[dict]) -> dict:
    times = {"filtered": ("rmse_px", "rmse_r_std"), "raw": ("rmse_raw_px", "rmse_raw_r_std")}
    entry = {"photons": budget, "plane_times_us": [r["plane_time_us"] for r in rows],
             "seeds": min(r["seeds"] for r in rows),
             "reasons": [None if _finite(r["rmse_px"]["r"]) else
                         (r.get("reason") or r["rmse_px"].get("reason")) for r in rows]}
    for kind, (name, std) in times.items():
        mean = [r[name]["r"] for r in rows]
        spread = [r[std] for r in rows]
        entry[kind] = {"rmse_r_mean": mean, "rmse_r_std": spread}
        finite = [i for i, m in enumerate(mean) if _finite(m)]
        if not finite:
            continue
        ranked = sorted(finite, key=lambda i: mean[i])
        win = ranked[0]
        entry[kind]["winner_plane_time_us"] = rows[win]["plane_time_us"]
        entry[kind]["runner_up_over_winner"] = (mean[ranked[1]] / mean[win]
                                                if len(ranked) > 1 else None)
        f, s = finite[0], finite[-1]  # the fastest and slowest plane times with a figure
        if s > f:
            n = entry["seeds"]
            entry[kind]["fast_plane_time_us"] = rows[f]["plane_time_us"]
            entry[kind]["slow_plane_time_us"] = rows[s]["plane_time_us"]
            sigma = math.sqrt((spread[f] ** 2 + spread[s] ** 2) / n)
            diff = mean[f] - mean[s]
            entry[kind]["fast_over_slow"] = mean[f] / mean[s]
            entry[kind]["fast_minus_slow_px"] = diff
            entry[kind]["z"] = diff / sigma if sigma > 0 else None
    return entry


def _crossings(per_budget: list[dict], kind: str) -> list[float]:
    """Budgets (pe per 45-µs S1 slot) where fast_over_slow crosses 1 (log-log interpolation
    between neighbouring budgets; the config's own flux, budget None, is left out)."""
    pts = sorted((b["photons"], b[kind].get("fast_over_slow")) for b in per_budget
                 if b["photons"] is not None and b[kind].get("fast_over_slow"))
    out = []
    for (p0, r0), (p1, r1) in zip(pts, pts[1:], strict=False):
        l0, l1 = math.log(r0), math.log(r1)
        if l0 == 0:
            out.append(float(p0))
        elif l0 * l1 < 0:
            frac = l0 / (l0 - l1)
            out.append(float(math.exp(math.log(p0) + frac * (math.log(p1) - math.log(p0)))))
    return out


def _brief(p: dict) -> dict:
    keys = ("pattern_time_us", "plane_time_us", "frame_rate_hz", "rmse_px", "rmse_raw_px",
            "rmse_r_std", "seeds", "wall_s", "orientation_rmse_deg")
    return {k: p[k] for k in keys if k in p}


def _finite(value) -> bool:
    return value is not None and math.isfinite(value)


def _progress_line(done: int, total: int, row: dict, bench_config: str = "ideal") -> str:
    own = "ideal" if bench_config == "ideal" else f"{bench_config}'s flux"
    budget = own if row["photons"] is None else f"{row['photons']:.0e} pe"
    gate = f", gate {row['gate_delay_us']:g} µs" if row.get("gate_delay_us") else ""
    head = f"[{done}/{total}] {row['plane_time_us']:g} µs {row['encoding']} {budget}{gate}, " \
           f"seed {row.get('seed', 0)}: "
    if "reason" in row and not row["centroids"]:
        return head + figure_text(None, reason=row["reason"])
    text = (f"{row['frame_rate_hz']:.0f} Hz, {row['centroids']} centroids, RMSE r "
            f"{figure_text(row['rmse_raw_px']['r'], '.3f', ' px')} raw, "
            f"{figure_text(row['rmse_px']['r'], '.3f')} filtered, {row['wall_s']:.2f} s")
    return head + text + (f" ({row['reason']})" if "reason" in row else "")


def preflight(out, plane_times_us, force: bool = False) -> None:
    """Refuse bad plane times, an output folder that is a file and existing outputs (unless
    ``force``), before the sweep."""
    for t in plane_times_us or ():
        plane_time_ns(t)
    refuse_non_folder(out)
    refuse_busy_folder(out)  # another writer of the folder (claim_folder): refused now
    refuse_existing([Path(out) / name for name in OUTPUT_NAMES], force)


def write_outputs(report: dict, out: Path) -> None:
    """tradeoff.json (every point, those without a figure with their reason) and the
    pictures, which draw only the points with a figure (``drawable``)."""
    from dmdbench.figures import crossover_figure, save_png, tradeoff_figure

    out.mkdir(parents=True, exist_ok=True)
    write_json(out / "tradeoff.json", report, force=True)
    shown = drawable(report)
    save_png(tradeoff_figure(shown), out / "tradeoff.png")
    save_png(crossover_figure(shown), out / "crossover.png")


def drawable(report: dict) -> dict:
    """The report as the pictures see it: only the points with a figure (best and crossover
    already leave the others out)."""
    return {**report, "points": [p for p in report["points"] if _finite(p["rmse_px"]["r"])]}


def format_report(report: dict, out: Path | None) -> str:
    """The best point per curve as a table (a curve without a figure: — and its reasons),
    the points without a figure with their reasons, then where the files are."""
    lines = [f"{'encoding':<18}{'photons':>9}{'gate µs':>8}{'plane µs':>10}{'pattern µs':>12}"
             f"{'rate Hz':>10}{'RMSE r px':>11}{'raw r px':>10}{'interior':>10}"]
    default = "ideal" if report.get("bench_config", "ideal") == "ideal" else "config"

    def budget_of(b):
        return default if b["photons"] is None else f"{b['photons']:.0e}"

    for b in report["best"]["curves"]:
        lines.append(f"{b['encoding']:<18}{budget_of(b):>9}{b.get('gate_delay_us', 0.0):>8g}"
                     f"{b['plane_time_us']:>10g}"
                     f"{b['pattern_time_us']:>12g}{b['frame_rate_hz']:>10.0f}"
                     f"{figure_text(b['rmse_px']['r'], '.3f', width=11)}"
                     f"{figure_text(b['rmse_raw_px']['r'], '.3f', width=10)}"
                     f"{'yes' if b['interior'] else 'no':>10}"
                     + (f"  {_orientation(b)}" if "orientation_rmse_deg" in b else ""))
    for b in report["best"].get("without_figure", []):
        lines.append(f"{b['encoding']:<18}{budget_of(b):>9}{b.get('gate_delay_us', 0.0):>8g}"
                     f"{figure_text(None, width=10)}  no point with a figure (below)")
    lines += unfigured_lines(report)
    if "fidelity" in report:
        from dmdbench.workflows.fidelity import format_fidelity

        lines += ["", format_fidelity(report["fidelity"])]
    lines += crossover_lines(report)
    if out is not None:  # None: a report held in memory (dmdbench.tradeoff), no files
        lines.append(f"\n{out / 'tradeoff.json'}, {out / 'tradeoff.png'}, "
                     f"{out / 'crossover.png'}")
    return "\n".join(lines)


def _orientation(b: dict) -> str:
    value = b.get("orientation_rmse_deg")
    return f"orientation RMSE {figure_text(value, '.2f', '°', b.get('orientation_reason'))}"


def unfigured_lines(report: dict) -> list[str]:
    """The points without a figure, one line per curve and reason: which plane times, and
    why (— in the table); the default plane times the grid left out, and why."""
    groups: dict[tuple, list[float]] = {}
    for p in report["points"]:
        if not _finite(p["rmse_px"]["r"]):
            why = p.get("reason") or p["rmse_px"].get("reason") or "no figure"
            key = (p["encoding"], p["photons"], p.get("gate_delay_us", 0.0), why)
            groups.setdefault(key, []).append(p["plane_time_us"])
    lines = []
    own = "ideal" if report.get("bench_config", "ideal") == "ideal" else "the config's flux"
    for (enc, photons, gate, why), times in groups.items():
        budget = own if photons is None else f"{photons:.0e} pe"
        at = ", ".join(f"{t:g}" for t in dict.fromkeys(times))
        lines.append(f"  {MISSING_MARK} {enc} {budget}, gate {gate:g} µs, at {at} µs: {why}")
    out = (["", "points without a figure (left out of the best points, the crossover and the "
            "pictures):"] + lines) if lines else []
    grid = [f"  {name} leaves out {', '.join(f'{t:g}' for t in g['left_out_us'])} µs: "
            f"{g['why']}" for name, g in (report.get("grid") or {}).items()
            if g.get("left_out_us")]
    return out + (["", "the default grid, adapted to the sequence:"] + grid if grid else [])


def crossover_lines(report: dict) -> list[str]:
    """The fastest against the slowest plane time per budget and gate, mean ± std over
    seeds (filtered), with the gate's light kept and leakage."""
    lines = []
    gates = {(p["plane_time_us"], p.get("gate_delay_us", 0.0)): p.get("gate")
             for p in report["points"]}
    deconvolved = "detector_tau_ns" in (report.get("corrections") or {})
    for c in report.get("crossover", []):
        for b in c["budgets"]:
            f = b["filtered"]
            if "fast_over_slow" not in f:
                continue
            t = b["plane_times_us"]
            i, j = t.index(f["fast_plane_time_us"]), t.index(f["slow_plane_time_us"])
            m, sd = f["rmse_r_mean"], f["rmse_r_std"]
            g = gates.get((t[i], c["gate_delay_us"])) or {}
            if not (c["gate_delay_us"] or g.get("leakage")):
                g = {}  # no gate and no bandwidth: nothing to say
            own = report.get("bench_config", "ideal")
            budget = (("ideal" if own == "ideal" else f"{own}'s flux") if b["photons"] is None
                      else f"{b['photons']:.0e} pe")
            lines.append(
                f"{c['encoding']} {budget}, gate {c['gate_delay_us']:g} µs: {t[i]:g} µs "
                f"{m[i]:.2f} ± {sd[i]:.2f} px vs {t[j]:g} µs {m[j]:.2f} ± {sd[j]:.2f} px "
                f"(× {f['fast_over_slow']:.2f}, {b['seeds']} seed{'s' if b['seeds'] > 1 else ''})"
                "; best "
                f"{f['winner_plane_time_us']:g} µs"
                + (f"; gate keeps {g['light_kept']:.0%} of the light, leakage "
                   f"{g['leakage']:.1%}" if g else "")
                + (", undone by the deconvolution" if g and deconvolved else ""))
        for kind, where in c["crossings"].items():
            if where:
                lines.append(f"  {c['encoding']}, gate {c['gate_delay_us']:g} µs, {kind}: the "
                             f"fastest stops paying at ~{', '.join(f'{w:.3g}' for w in where)} "
                             "pe per 45-µs S1 slot")
    return ([""] + lines) if lines else []


__all__ = ["DEFAULT_ENCODINGS", "DEFAULT_PHOTONS", "DEFAULT_PLANE_TIMES_US", "PHOTON_REFERENCE_NS",
           "Point", "best_points", "flux_for", "inner_for", "point_hardware", "run_point",
           "sweep", "to_json"]
