"""Emulator fidelity against cost: what each modelling option changes in the result and in time.

Every run here goes through the one chain (workflows.run.run_with_controller: the controller on
emulated instruments built with the option under test), so a figure is what the controller
reports on that bench.

The reference is the highest-fidelity emulation available: the dithered binary patterns DMD 2
really shows, inner products exact in integers (popcount). Each variant changes one option:

- ``float32 compute``: the same patterns through the compensated float32 path of
  bench.compute (what a device without fp64 would do); on 0/1 data every partial sum is an
  integer below 2^24, so the change must be exactly zero;
- ``grey patterns``: the ideal undithered S2, S3 (exact integer weights 3·x, 3·y): removes the
  dithering error, which no real DMD can;
- ``grey patterns, float32``: the grey S = x/N as float32 through the compensated float path;
- effects (``effects_report``): the bench config's full physics (default ``paper``, every
  effect bench.effects plans for it) is the reference there, and each variant turns one effect
  off (the config field set to its neutral value, checked with the planner). Every run is
  background-corrected as a bench would be calibrated: the per-pattern mean reading of a dark
  run (DMD 1 all off, same config, clock and seed) is subtracted before the centroid. Random
  effects share the seed, so a Δ there includes a new noise realisation.

For each variant and pattern time: Δ RMSE = RMSE_r(variant) − RMSE_r(reference) of the tracking
error (a), the RMS distance between the variant's raw centroids and the reference's
(``centroid_change_px``; ``centroid_change_vs_twin_px`` against the same patterns computed
exactly, for the float32 variants), and the wall time of its inner products (computed fresh,
uncached, over the rows the sequence lights, after a one-frame warm-up so that kernel builds are
not counted) and of the acquisition.
"""

from __future__ import annotations

import time

import numpy as np

from dmdbench import DEFAULT_MEDIAN
from dmdbench.bench.compute import InnerProducts
from dmdbench.bench.instruments.world import EmulatedWorld
from dmdbench.contracts.patterns.bitplanes import (
    PlaneEncoding,
    encoding_for,
    plane_time_ns,
    single_plane_encoding,
)
from dmdbench.controller.settings import RunSettings
from dmdbench.hardware import open_hardware
from dmdbench.metrics import figure_text
from dmdbench.workflows.points import point_rng
from dmdbench.workflows.run import RunOptions, run_with_controller

DEFAULT_TIMES_US = (45.0, 166.0)
_CHUNK_FRAMES = 128


def lit_rows(sequence) -> tuple[int, int]:
    """[r0, r1) covering every frame's lit mirrors (frames are dark outside, so sums over
    this band equal the full sums)."""
    bbox = sequence.bbox
    if bbox is None or len(bbox) == 0:
        return 0, int(sequence.frames.shape[1])
    bbox = np.asarray(bbox)
    return int(bbox[:, 0].min()), int(bbox[:, 1].max())


def timed_inner(sequence, patterns, backend: str, rows, **options) -> tuple[np.ndarray, float]:
    """G (F, P) computed now (no cache) and the seconds of the full pass (the engine is built
    and warmed up on one frame first: program builds and pattern uploads are not counted)."""
    engine = InnerProducts(patterns, backend=backend, **options)
    frames = sequence.frames
    engine(frames[:1], sequence.packing, rows=rows)
    t0 = time.perf_counter()
    blocks = [engine(frames[i : i + _CHUNK_FRAMES], sequence.packing, rows=rows)
              for i in range(0, len(frames), _CHUNK_FRAMES)]
    return np.concatenate(blocks), time.perf_counter() - t0


def variants(backend: str) -> list[dict]:
    """The options compared: name, what it means, the encoding and how G is computed."""
    out = [
        {"name": "reference", "what": "dithered binary patterns, exact integer popcount",
         "encoding": encoding_for("dithered"), "method": "auto"},
        {"name": "grey patterns", "what": "ideal grey S2, S3 (exact integer weights)",
         "encoding": single_plane_encoding("grey"), "method": "auto"},
    ]
    if backend == "opencl":
        out += [
            {"name": "float32 compute", "what": "dithered patterns, compensated float32 sums",
             "encoding": encoding_for("dithered"), "method": "float32", "twin": "reference"},
            {"name": "grey patterns, float32", "what": "grey weights in float32, compensated",
             "encoding": single_plane_encoding("grey"), "method": "float32",
             "twin": "grey patterns"},
        ]
    return out


def fidelity_report(sequence, pattern_times_us=DEFAULT_TIMES_US, *, median: int = DEFAULT_MEDIAN,
                    backend: str = "opencl", config=None, seed: int = 0,
                    progress=None) -> dict:
    """``{"reference", "rows", "variants": [{name, what, inner_products_s, runs: [...]}],
    "effects": {...}}`` (effects: see ``effects_report``, with the BenchConfig ``config``; left
    out when it is None)."""
    rows = lit_rows(sequence)
    results: dict[str, dict] = {}
    for v in variants(backend):
        if progress:
            progress(f"fidelity: {v['name']} ...")
        row = _measure(sequence, v, pattern_times_us, rows, median, backend)
        reference = results.get("reference", row)
        _add_deltas(row, reference, results.get(v.get("twin", "reference"), reference))
        results[row["name"]] = row
    results = _without_centroids(list(results.values()))
    report = {"reference": results[0]["what"], "rows": list(rows),
              "delta": "rmse_r(variant) - rmse_r(reference), tracking error (a), px",
              "variants": results}
    if config is not None:
        report["effects"] = effects_report(sequence, config, pattern_times_us, median=median,
                                           seed=seed, backend=backend, progress=progress)
    return report


def _measure(sequence, v: dict, pattern_times_us, rows, median: int, backend: str) -> dict:
    enc: PlaneEncoding = v["encoding"]
    planes = enc.planes.astype(np.float32) if v["method"] == "float32" else enc.planes
    options = {"fp64": False} if v["method"] == "float32" else {}
    inner, inner_s = timed_inner(sequence, planes, backend, rows, **options)
    runs = []
    for t in pattern_times_us:
        t0 = time.perf_counter()
        world = EmulatedWorld(backend=backend, method=v["method"])
        with open_hardware("emulated://", world=world) as hw:
            res = run_with_controller(sequence, t, settings=RunSettings(median=median),
                                      hardware=hw, options=RunOptions(patterns=enc))
        runs.append({"pattern_time_us": float(t), "rmse_px": res.errors["rmse_px"],
                     "rmse_window_px": res.errors["rmse_window_px"], "acquire_s":
                     time.perf_counter() - t0, "_xy": res.centroid})
    return {"name": v["name"], "what": v["what"], "inner_products_s": inner_s,
            "inner_dtype": str(inner.dtype), "runs": runs}


def _add_deltas(row: dict, reference: dict, twin: dict) -> None:
    """Δ RMSE and wall-time ratio against the reference; centroid changes against the reference
    and against the variant's exact twin (float32 variants: the same patterns in integers)."""
    row["twin"] = twin["name"]
    for run, ref, exact in zip(row["runs"], reference["runs"], twin["runs"], strict=True):
        run["delta_rmse_px"] = run["rmse_px"]["r"] - ref["rmse_px"]["r"]
        run["centroid_change_px"] = _rms_distance(run["_xy"], ref["_xy"])
        run["centroid_change_vs_twin_px"] = _rms_distance(run["_xy"], exact["_xy"])
        run["wall_ratio"] = _wall(row, run) / _wall(reference, ref)


def _without_centroids(rows: list[dict]) -> list[dict]:
    """The rows with each run's raw centroids (``_xy``, kept for the deltas only) dropped."""
    for row in rows:
        for run in row["runs"]:
            del run["_xy"]
    return rows


def _wall(row: dict, run: dict) -> float:
    """Seconds a variant's run cost: the whole row's wall time when it is measured as one (the
    effects rows), else its inner products plus this run's acquisition."""
    if "wall_s" in row:
        return row["wall_s"]
    return row["inner_products_s"] + run["acquire_s"]


def _rms_distance(a, b) -> float:
    """RMS distance between centroids of the same index (clock drift can change the count:
    the common leading ones are compared)."""
    n = min(len(a), len(b))
    d = np.asarray(a)[:n] - np.asarray(b)[:n]
    return float(np.sqrt(np.mean(np.sum(d**2, axis=1)))) if len(d) else float("nan")


def format_fidelity(report: dict) -> str:
    """The fidelity table: one row per variant and pattern time."""
    lines = [f"fidelity against the reference ({report['reference']}), rows "
             f"{report['rows'][0]}..{report['rows'][1]}:",
             f"{'variant':<24}{'T µs':>6}{'RMSE r':>9}{'Δ RMSE':>9}{'Δ centroid':>12}"
             f"{'vs twin':>10}{'G s':>8}{'× time':>8}"]
    for v in report["variants"]:
        for run in v["runs"]:
            lines.append(f"{v['name']:<24}{run['pattern_time_us']:>6g}"
                         f"{figure_text(run['rmse_px']['r'], '.4f', width=9)}"
                         f"{figure_text(run['delta_rmse_px'], '+.4f', width=9)}"
                         f"{figure_text(run['centroid_change_px'], '.2e', width=12)}"
                         f"{figure_text(run['centroid_change_vs_twin_px'], '.1e', width=10)}"
                         f"{v['inner_products_s']:>8.2f}"
                         f"{figure_text(run['wall_ratio'], '.2f', width=8)}")
    if "effects" in report:
        lines += ["", format_effects(report["effects"])]
    return "\n".join(lines)


# -- effects of bench.effects -------------------------------------------------------------------

INF = float("inf")
EFFECT_OFF = {
    "optics_blur": {"optics": {"blur_sigma_mirrors": 0.0}},
    "optics_mapping": {"optics": {"scale": 1.0, "rotation_deg": 0.0,
                                  "offset_mirrors": (0.0, 0.0)}},
    "contrast_leakage": {"projector": {"contrast_ratio": INF},
                         "pattern_dmd": {"contrast_ratio": INF}},
    "clock_offset": {"clocks": {"phase_ns": 0, "drift_ppm": 0.0}},
    "trigger_jitter": {"clocks": {"trigger_jitter_ns_rms": 0.0}},
    "transition_dark_time": {"pattern_dmd": {"transition_ns": 0}},
    "background": {"light": {"ambient_background_pe_per_us": 0.0},
                   "pmt": {"dark_count_rate_hz": 0.0}},
    "gain_noise": {"pmt": {"excess_noise_factor": 1.0}},
    "detector_bandwidth": {"pmt": {"bandwidth_hz": None}},
    "digitizer": {"digitizer": {"bits": None}},
}
"""How each optional effect is turned off: the config fields and their neutral values. Shot
noise and photon scaling cannot be turned off alone (the planner ties them to the photon budget,
which the digitizer needs); the ``no effects`` row is the bench without any of them."""


def effects_report(sequence, config, pattern_times_us=DEFAULT_TIMES_US, *,
                   median: int = DEFAULT_MEDIAN, seed: int = 0, backend: str = "opencl",
                   progress=None) -> dict:
    """The BenchConfig's full physics against the same with one effect off, and against none
    (``dmdbench tradeoff --fidelity`` uses the ``paper`` preset).

    Returns ``{"config", "reference", "variants": [{name, what, wall_s, runs: [...]}],
    "not_planned": [...]}``; each run has rmse_px, delta_rmse_px, centroid_change_px."""
    from dmdbench.bench.config import given_config
    from dmdbench.bench.effects import plan

    cfg = given_config(config)
    planned = plan(sequence, cfg)
    cases = [("all effects", f"{cfg.name}: {', '.join(planned.names)}", cfg)]
    for stage, change in EFFECT_OFF.items():
        if not planned.runs(stage):
            continue
        variant = cfg.with_changes(**change)
        if not plan(sequence, variant).runs(stage):
            cases.append((f"no {stage}", f"{stage} off: {_describe(change)}", variant))
    cases.append(("no effects", "the plain bench (ideal detector)", None))
    _effect_row(sequence, *cases[0], pattern_times_us, median, seed, backend)  # warm-up builds
    rows = []
    for name, what, c in cases:
        if progress:
            progress(f"fidelity: effects, {name} ...")
        rows.append(_effect_row(sequence, name, what, c, pattern_times_us, median, seed,
                                backend))
    for row in rows:
        _add_deltas(row, rows[0], rows[0])
    return {"config": cfg.name, "reference": rows[0]["what"],
            "variants": _without_centroids(rows),
            "not_planned": [n for n in EFFECT_OFF if not planned.runs(n)]}


def _effect_row(sequence, name, what, cfg, pattern_times_us, median, seed, backend) -> dict:
    """One config on a fresh copy of the sequence (its own G, so the wall time includes it),
    through the controller with a measured background (a dark run of the same config, clock
    and seed first, as a bench is calibrated; none for the plain bench). Every variant of a
    plane time draws the same noise (``point_rng`` of the sequence, the plane time and the
    seed: dmdbench.workflows.points), so that the deltas are the effects' own."""
    from dataclasses import replace

    t0 = time.perf_counter()
    fresh = replace(sequence)
    runs = []
    for t in pattern_times_us:
        rng = point_rng({"sequence": str(getattr(sequence, "source", "")),
                         "plane_time_us": plane_time_ns(t) / 1000, "seed": int(seed)})
        world = EmulatedWorld(backend=backend, config=cfg, rng=rng)
        settings = RunSettings(median=median, background=None if cfg is None else "measure")
        with open_hardware("emulated://", world=world) as hw:
            res = run_with_controller(fresh, t, settings=settings, hardware=hw)
        runs.append({"pattern_time_us": float(t), "rmse_px": res.errors["rmse_px"],
                     "rmse_window_px": res.errors["rmse_window_px"],
                     "valid_centroids": int(res.valid.sum()), "_xy": res.centroid})
    return {"name": name, "what": what, "wall_s": time.perf_counter() - t0, "runs": runs}


def _describe(change: dict) -> str:
    return ", ".join(f"{section}.{key} = {'none' if v is None else v}"
                     for section, values in change.items() for key, v in values.items())


def format_effects(report: dict) -> str:
    """The effects table: one row per variant and pattern time."""
    lines = [f"effects of bench config {report['config']!r} (reference: all of them; "
             "background-corrected):",
             f"{'variant':<28}{'T µs':>6}{'RMSE r':>9}{'Δ RMSE':>9}{'Δ centroid':>12}"
             f"{'wall s':>8}"]
    for v in report["variants"]:
        for run in v["runs"]:
            lines.append(f"{v['name']:<28}{run['pattern_time_us']:>6g}"
                         f"{figure_text(run['rmse_px']['r'], '.3f', width=9)}"
                         f"{figure_text(run['delta_rmse_px'], '+.3f', width=9)}"
                         f"{figure_text(run['centroid_change_px'], '.3f', width=12)}"
                         f"{v['wall_s']:>8.2f}")
    if report["not_planned"]:
        lines.append(f"not planned for this config: {', '.join(report['not_planned'])}")
    return "\n".join(lines)
