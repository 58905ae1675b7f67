"""``dmdbench compare``: one sequence at several DMD 2 pattern times against one truth (Fig. 5).

The paper's third experiment: 1609 object frames at 45 µs on DMD 1; DMD 2 repeats S1, S2, S3
with 45 µs patterns (7407 centroids/s, 536 over the sequence) or 166 µs (2008/s, 145). The runs
share the sequence object, so the inner products G (the one expensive pass over the frames) are
computed once and every rate only builds its overlaps W (bench/emulator.py caches G).

Errors against the truth, in moment-grid px, each as RMSE in x, y and radial
r = sqrt(dx² + dy²), of the median-filtered centroids (dmdbench/metrics.py):

(a) tracking error, the headline: the reconstructed trajectory, linearly interpolated between
    the centroids placed at their windows' mid times, against the true centroid of every
    projector frame whose mid time lies between the first and the last centroid. It counts
    everything: the estimator, motion blur within a window and what happens between centroids.
(b) mid-time error: each centroid against the truth at its window's mid time (interpolated
    between the frames' mid times): the error at the samples only, blur included.
(c) window error: each centroid against the true centroid averaged over its own window, the
    estimator's own error (dithering, noise, filtering), with motion blur forgiven.

Outputs in DIR: run_<T>us.h5 per pattern time, summary.json, fig5_trajectory.png ((b) of the
paper: truth and filtered reconstructions) and fig5_xy.png ((c)/(d): x and y against time, raw
and filtered, one row per rate).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from dmdbench.contracts.files import (
    claim_folder,
    claim_outputs,
    refuse_busy_folder,
    refuse_existing,
    refuse_non_folder,
)
from dmdbench.contracts.patterns.strategies import ORIENTATION_STRATEGIES
from dmdbench.metrics import figure_text, is_figure
from dmdbench.output_files import json_safe, write_json

DEFAULT_PATTERN_TIMES_US = (45.0, 166.0)
DEFAULT_OUTPUT = "compare-out"
FIGURES = ("fig5_trajectory.png", "fig5_xy.png")
ORIENTATION_FIGURE = "orientation.png"  # --strategy moments2: the angle against time
SUMMARY = "summary.json"


def run_file_name(pattern_time_us: float) -> str:
    """run_45us.h5, run_166us.h5, run_62.5us.h5."""
    return f"run_{float(pattern_time_us):g}us.h5"


def output_paths(out, pattern_times_us, strategy: str = "moments1") -> list[Path]:
    """Every file a comparison writes into ``out``."""
    out = Path(out)
    runs = [out / run_file_name(t) for t in pattern_times_us]
    figures = FIGURES + ((ORIENTATION_FIGURE,) if strategy in ORIENTATION_STRATEGIES else ())
    return runs + [out / SUMMARY] + [out / name for name in figures]


def run_rates(sequence, pattern_times_us, out=None, *, settings=None,
              hardware: str = "emulated://", config=None, seed: int = 0,
              options=None) -> list:
    """One RunResult per pattern time (a pattern's whole exposure: ``plane_time_of``), all on
    the same sequence object (G shared), through
    ``dmdbench.workflows.run.run_with_controller``; every rate gets the same ``seed`` (used by
    a bench config's random effects), the same ``settings`` (a RunSettings: strategy, filter,
    gate, corrections; None: the defaults) and the same ``options`` (RunOptions: force,
    progress)."""
    from dmdbench.workflows.run import (  # numpy, the bench: not for --help
        plane_time_of,
        run_with_controller,
    )

    _check_times(pattern_times_us)
    results = []
    for t in pattern_times_us:
        path = Path(out) / run_file_name(t) if out is not None else None
        results.append(run_with_controller(sequence, plane_time_of(t, settings), path,
                                           settings=settings, hardware=hardware,
                                           config=config, seed=int(seed), options=options))
    return results


def summary(sequence, results, config=None, seed: int = 0, setup: dict | None = None) -> dict:
    """``{"sequence": ..., "setup_s": {...}, "runs": [RunResult.summary() with the bench
    config, seed and corrections, ...]}``; ``setup_s`` are the one-time costs paid before the
    first rate (``prepare``), so that each run's ``wall_s`` is its own."""
    name = getattr(config, "name", config) or "ideal"
    runs = [{**r.summary(), "bench_config": name, "seed": int(seed),
             "corrections": r.corrections} for r in results]
    return {"sequence": str(getattr(sequence, "source", "")), "setup_s": setup or {},
            "rmse": "rmse_raw_px: tracking error (a) of /centroid; rmse_px: of "
                    "/centroid_filtered (the run's filter); {x, y, r} in moment-grid px",
            "runs": json_safe(runs)}


def prepare(sequence, hardware: str = "emulated://", config=None, settings=None) -> dict:
    """Pay the one-time costs before the first rate, timed apart: the pattern planes
    (dithering) of the settings' strategy and encoding (None: the defaults); on emulated
    instruments, the inner products G of the sequence with them (OpenCL program build
    included); and, where the centroid comes from dithered planes, each frame's resolution
    under them (``controller.firmware.controller.scene_light``). Every rate then shares them
    from the cache."""
    import time

    from dmdbench.contracts.patterns.strategies import strategy_encoding
    from dmdbench.controller.firmware.controller import scene_light
    from dmdbench.controller.settings import RunSettings

    settings = settings or RunSettings()
    t0 = time.perf_counter()
    enc = strategy_encoding(settings.strategy, settings.encoding)
    out = {"patterns_s": time.perf_counter() - t0}
    if isinstance(hardware, str) and hardware.startswith("emulated://"):
        from dmdbench.bench.emulator import EmulatedBench
        from dmdbench.hardware import parse_hardware_spec

        url = parse_hardware_spec(hardware)["detector"]
        backend = "numpy" if "backend=numpy" in url else "opencl"
        cfg = None if config is None or config.is_ideal else config
        t1 = time.perf_counter()
        _ = EmulatedBench(sequence, enc.planes, backend=backend, config=cfg).device
        out["inner_products_s"] = time.perf_counter() - t1
    t2 = time.perf_counter()
    light = scene_light(sequence, enc.name)
    if light is not None and light.resolution is not None:
        out["resolution_s"] = time.perf_counter() - t2
    return out


def tracks(results) -> list:
    """The figures' view of each run (dmdbench.figures.run_track): centroid times (ms), raw
    and filtered xy, valid, the filter and both errors for the legends."""
    from dmdbench.figures import run_track

    return [run_track(r) for r in results]


def draw(sequence, results, out) -> list[Path]:
    """fig5_trajectory.png, fig5_xy.png (the radial error against time, then x and y where
    it is largest) and, for moments2, orientation.png in ``out``: dmdbench.figures' Figures,
    one colour per rate in all of them (figures.rate_colors). The session's matplotlib
    backend is left alone."""
    from dmdbench.figures import rate_colors, save_png, trajectory_figure, xy_figure

    truth = np.asarray(sequence.truth_centroid_grid)
    t_ms = (np.arange(len(truth)) + 0.5) * sequence.frame_period_ns / 1e6
    name = str(getattr(sequence, "source", "")) or "sequence"
    ts = tracks(results)
    colors = rate_colors(r.pattern_time_us for r in results)
    paths = [save_png(trajectory_figure(truth, ts, colors=colors,
                                        title=f"{name}: true trajectory and reconstructions"),
                      Path(out) / FIGURES[0]),
             save_png(xy_figure(t_ms, truth, ts, colors=colors,
                                title=f"{name}: radial error against time; x and y over the "
                                      "6 ms where it is largest"),
                      Path(out) / FIGURES[1])]
    if any(r.second_order for r in results):
        paths.append(draw_orientation(sequence, results, Path(out) / ORIENTATION_FIGURE))
    return paths


def draw_orientation(sequence, results, path) -> Path:
    """orientation.png: each moments2 run's long-axis angle against time, next to the
    truth of every frame (sequence.truth_second_moments; none: the runs alone), each rate in
    its colour (figures.rate_colors of all the runs, as in the other pictures)."""
    import math

    from dmdbench.controller.dsp import orientation_of
    from dmdbench.figures import orientation_figure, rate_colors, save_png
    from dmdbench.sequences.protocol import SequenceTruth

    second = sequence.truth_second_moments if isinstance(sequence, SequenceTruth) else None
    truth = None if second is None else orientation_of(second)
    t_ms = (np.arange(len(sequence)) + 0.5) * sequence.frame_period_ns / 1e6
    runs = []
    for r, track in zip(results, tracks(results), strict=True):
        so = r.second_order or {}
        if so:
            err = r.errors.get("orientation_rmse_deg")
            note = (f"RMSE {err:.2f}°" if err is not None and math.isfinite(err) else
                    r.errors.get("orientation_reason") or "no orientation RMSE")
            runs.append((f"{track.label}, {note}", track.t_ms,
                         np.asarray(so["orientation_deg"]), r.pattern_time_us))
    name = str(getattr(sequence, "source", "")) or "sequence"
    colors = rate_colors(r.pattern_time_us for r in results)
    return save_png(orientation_figure(t_ms, truth, runs, colors=colors,
                                       title=f"{name}: orientation (long axis) against time"),
                    path)


def compare(sequence, pattern_times_us=DEFAULT_PATTERN_TIMES_US, out=DEFAULT_OUTPUT, *,
            settings=None, hardware: str = "emulated://", config=None, seed: int = 0,
            options=None) -> dict:
    """Run every rate with the same ``settings`` (a RunSettings; None: the defaults), write
    the run files, summary.json and the figures; return the summary. Strategy moments2 adds
    orientation.png (the angle against time, next to the truth). The one-time costs are paid
    first and reported apart (``prepare``, ``setup_s``). ``options``: RunOptions
    (``force``: replace existing outputs; ``progress``: called with the slots of every block
    of every rate)."""
    from dmdbench.controller.settings import RunSettings
    from dmdbench.workflows.run import RunOptions

    settings = settings or RunSettings()
    options = options or RunOptions()
    force = options.force
    strategy = settings.strategy
    out = Path(out)
    preflight(out, pattern_times_us, force, strategy)
    _check_config_times(config, pattern_times_us)
    with claim_folder(out), claim_outputs(output_paths(out, pattern_times_us, strategy), force):
        setup = prepare(sequence, hardware, config, settings)
        results = run_rates(sequence, pattern_times_us, out, settings=settings,
                            hardware=hardware, config=config, seed=seed, options=options)
        report = summary(sequence, results, config, seed, setup)
        write_json(out / SUMMARY, report, force)
        draw(sequence, results, out)
    return report


def preflight(out, pattern_times_us, force: bool = False, strategy: str = "moments1") -> None:
    """Refuse bad pattern times, an output folder that is a file or that another writer holds
    (``claim_folder``) and existing outputs (unless ``force``), before any work."""
    _check_times(pattern_times_us)
    refuse_non_folder(out)
    refuse_busy_folder(out)
    refuse_existing(output_paths(out, pattern_times_us, strategy), force)


def format_table(report: dict) -> str:
    """The comparison as a text table, one row per pattern time: the tracking error (a) of
    the raw centroids and of the filtered ones side by side, then the filter, (b), (c) of the
    filtered track, and the run's own wall time; the one-time costs on a line of their own."""
    head = (f"{'pattern':>8} {'rate':>7} {'centroids':>10}  {'(a) tracking, raw px':^22}  "
            f"{'(a) tracking, filtered':^22} {'filter':>9} {'(b) mid':>8} {'(c) win':>8} "
            f"{'wall':>6}\n"
            f"{'µs':>8} {'Hz':>7} {'valid/all':>10}  {'x':>6} {'y':>7} {'r':>7}  "
            f"{'x':>7} {'y':>7} {'r':>7} {'':>9} {'r px':>8} {'r px':>8} {'s':>6}")
    rows = [head]
    for r in report["runs"]:
        a, raw = r["rmse_px"], r["rmse_raw_px"]
        rows.append(f"{r['pattern_time_us']:>8g} {r['frame_rate_hz']:>7.0f} "
                    f"{r['valid_centroids']:>4}/{r['centroids']:<5}  {_cell(raw['x'], 6)} "
                    f"{_cell(raw['y'], 7)} {_cell(raw['r'], 7)}  {_cell(a['x'], 7)} "
                    f"{_cell(a['y'], 7)} {_cell(a['r'], 7)} {_filter_text(r.get('filter')):>9} "
                    f"{_cell(r['rmse_mid_px']['r'], 8)} {_cell(r['rmse_window_px']['r'], 8)} "
                    f"{r['wall_s']:>6.2f}")
    rows += _missing_lines(report)
    rows += [f"{r['pattern_time_us']:g} µs: {r['truth_outside_field']} of {r['centroids']} "
             "centroids have their truth outside the moment field, left out of the errors"
             for r in report["runs"] if r.get("truth_outside_field")]
    rows.append(filter_line(report))
    setup = report.get("setup_s") or {}
    if setup:
        rows.append("one-time costs before the first rate: " + ", ".join(
            f"{k[:-2].replace('_', ' ')} {v:.2f} s" for k, v in setup.items()))
    for r in report["runs"]:
        if "orientation_rmse_deg" in r:
            rows.append(f"{r['pattern_time_us']:>8g} µs: " + orientation_text(r))
    return "\n".join(rows)


def _cell(value, width: int) -> str:
    """A table cell of a figure that may be missing (``—``; the reason is on its own line)."""
    return figure_text(value, ".3f", width=width)


def _missing_lines(report: dict) -> list[str]:
    """One line per rate and figure that is missing, with its reason (``—`` in the table)."""
    lines = []
    for r in report["runs"]:
        for key, what in (("rmse_raw_px", "(a) raw"), ("rmse_px", "(a) filtered"),
                          ("rmse_mid_px", "(b)"), ("rmse_window_px", "(c)")):
            figure = r.get(key) or {}
            if not is_figure(figure.get("r")):
                lines.append(f"{r['pattern_time_us']:>8g} µs: {what} "
                             f"{figure_text(None, reason=figure.get('reason', 'no figure'))}")
    return lines


def orientation_text(summary: dict) -> str:
    """"orientation RMSE 1.103° over 130 passes with an orientation", or "orientation RMSE —
    (no orientation (round))" when no pass has one (moments2)."""
    value = summary.get("orientation_rmse_deg")
    if not is_figure(value):
        return "orientation RMSE " + figure_text(
            None, reason=summary.get("orientation_reason") or "no pass with an orientation")
    return (f"orientation RMSE {figure_text(value, '.3f', '°')} over "
            f"{summary['orientation_valid_frames']} passes with an orientation")


def _check_config_times(config, pattern_times_us) -> None:
    """A bench config that cannot play one of the rates is refused before the first run, not
    after the runs before it were written."""
    if config is None or isinstance(config, str):
        return
    from dmdbench.bench.config import check_run_timing
    from dmdbench.contracts.units import us_to_ns

    for t in pattern_times_us:
        check_run_timing(config, us_to_ns(t, "--pattern-time-us"))


def _filter_text(f: dict | None) -> str:
    """"median 3" or "none"."""
    if not f or f["name"] == "none":
        return "none"
    return f"median {f['centroids']}"


def filter_line(report: dict) -> str:
    """What the filter of each rate is and spans, and the gate delay when there is one."""
    parts = []
    for r in report["runs"]:
        f = r.get("filter") or {}
        asked = f.get("asked_span_us")
        what = (f"{f.get('centroids', 1)} centroid(s) = {f.get('span_us', 0):g} µs"
                if f.get("name") == "median" else "no filter")
        parts.append(f"{r['pattern_time_us']:g} µs: {what}")
        last = (asked, r.get("gate_delay_us", 0.0))
    asked, gate = last if report["runs"] else (None, 0.0)
    text = "filter: running median, " + "; ".join(parts)
    if asked is not None:
        text += f" (asked: a span of {asked:g} µs, the odd count of centroids nearest to it)"
    if gate:
        text += f"\ngate: the detector integrates each slot from {gate:g} µs after its trigger"
    return text


def _check_times(pattern_times_us) -> None:
    from dmdbench.contracts.patterns.bitplanes import check_plane_time
    from dmdbench.contracts.units import us_to_ns

    if not len(pattern_times_us):
        raise ValueError("--pattern-time-us: give at least one pattern time")
    for t in pattern_times_us:
        check_plane_time(us_to_ns(t, "--pattern-time-us"))
    if len(set(map(float, pattern_times_us))) != len(pattern_times_us):
        raise ValueError(f"--pattern-time-us: repeated times {list(pattern_times_us)}")


# --- several strategies: the methods on one bench (issue 27) -------------------------------

METHODS_FIGURE = "methods.png"  # error against centroid rate, one mark per method


def method_run_name(strategy: str, pattern_time_us: float) -> str:
    """run_fourier_45us.h5: a strategy's run file in a comparison of methods."""
    return f"run_{strategy}_{float(pattern_time_us):g}us.h5"


def methods_output_paths(out, strategies, pattern_times_us) -> list[Path]:
    """Every file a comparison of methods writes into ``out``."""
    out = Path(out)
    runs = [out / method_run_name(s, t) for s in strategies for t in pattern_times_us]
    return runs + [out / SUMMARY, out / METHODS_FIGURE]


def check_strategies(strategies) -> tuple[str, ...]:
    """The strategies of a comparison of methods, each checked, none repeated."""
    from dmdbench.contracts.patterns.strategies import check_strategy

    names = tuple(check_strategy(s) for s in strategies)
    if not names:
        raise ValueError("--strategy: give at least one pattern strategy")
    if len(set(names)) != len(names):
        raise ValueError(f"--strategy: repeated strategies {','.join(names)}; give each once")
    return names


def methods_preflight(out, strategies, pattern_times_us, force: bool = False) -> None:
    """``preflight`` for a comparison of methods: bad strategies or times, a busy or
    non-folder output, existing outputs (unless ``force``), refused before any work."""
    check_strategies(strategies)
    _check_times(pattern_times_us)
    refuse_non_folder(out)
    refuse_busy_folder(out)
    refuse_existing(methods_output_paths(out, strategies, pattern_times_us), force)


def background_bias_px(result) -> list:
    """[x, y]: the mean of centroid − truth over the valid passes whose truth is known and
    inside the field (the raw centroids: a bias the filter does not remove); [None, None]
    where no pass counts."""
    from dmdbench.metrics import truth_outside_field

    xy = np.asarray(result.centroid, dtype=np.float64).reshape(-1, 2)
    truth = np.asarray(result.truth, dtype=np.float64).reshape(-1, 2)
    keep = (np.asarray(result.valid, bool) & np.isfinite(truth).all(axis=1)
            & ~truth_outside_field(truth))
    if not keep.any():
        return [None, None]
    return [float(v) for v in (xy[keep] - truth[keep]).mean(axis=0)]


def method_row(strategy: str, result, slots_per_pass: int) -> dict:
    """One row of the comparison of methods, from the strategy's own RunResult."""
    summary_ = result.summary()
    orientation = (result.errors.get("orientation_rmse_deg")
                   if strategy in ORIENTATION_STRATEGIES else None)
    return {"strategy": strategy, "pattern_time_us": result.pattern_time_us,
            "patterns_per_position": int(slots_per_pass),
            "centroid_rate_hz": float(result.frame_rate_hz),
            "centroids": summary_["centroids"], "valid_centroids": summary_["valid_centroids"],
            "rmse_raw_px": summary_["rmse_raw_px"]["r"], "rmse_px": summary_["rmse_px"]["r"],
            "background_bias_px": background_bias_px(result),
            "orientation_rmse_deg": orientation if is_figure(orientation) else None,
            "wall_s": float(result.wall_s), "run_file": summary_["run_file"]}


def compare_methods(sequence, methods, pattern_times_us=DEFAULT_PATTERN_TIMES_US,
                    out=DEFAULT_OUTPUT, *, hardware: str = "emulated://", config=None,
                    seed: int = 0, options=None) -> dict:
    """Each method (a RunSettings, one per strategy: ``settings.replace(strategy=S)``) run at
    each pattern time with the same sequence, bench config and seed: one comparison per
    strategy, each exactly the run ``dmdbench run --strategy S`` makes. Writes
    run_<S>_<T>us.h5 per run, summary.json (``methods``: one row per run; ``runs``: each run's
    full summary) and methods.png (error against centroid rate, one mark per method); returns
    the summary. ``options``: RunOptions (force, progress), for every run."""
    from dmdbench.contracts.patterns.strategies import encoding_name, plan_for
    from dmdbench.workflows.run import RunOptions, plane_time_of, run_with_controller

    options = options or RunOptions()
    force = options.force
    strategies = check_strategies([m.strategy for m in methods])
    out = Path(out)
    methods_preflight(out, strategies, pattern_times_us, force)
    _check_config_times(config, pattern_times_us)
    with claim_folder(out), claim_outputs(
            methods_output_paths(out, strategies, pattern_times_us), force):
        rows, runs, setup = [], [], {}
        for strategy, own in zip(strategies, methods, strict=True):
            setup[strategy] = prepare(sequence, hardware, config, own)
            slots = len(plan_for(encoding_name(strategy, own.encoding)).program)
            for t in pattern_times_us:
                result = run_with_controller(sequence, plane_time_of(t, own),
                                             out / method_run_name(strategy, t), settings=own,
                                             hardware=hardware, config=config, seed=int(seed),
                                             options=options)
                rows.append(method_row(strategy, result, slots))
                runs.append(result)
        report = {**summary(sequence, runs, config, seed), "setup_s": setup,
                  "methods": json_safe(rows)}
        write_json(out / SUMMARY, report, force)
        draw_methods(sequence, report, out / METHODS_FIGURE)
    return report


def draw_methods(sequence, report: dict, path) -> Path:
    """methods.png: dmdbench.figures.methods_figure of the report's rows."""
    from dmdbench.figures import methods_figure, save_png

    name = str(getattr(sequence, "source", "")) or "sequence"
    cfg = (report["runs"][0].get("bench_config") if report["runs"] else None) or "ideal"
    return save_png(methods_figure(report["methods"], title=f"{name}, {cfg} bench: tracking "
                                   "RMSE r against centroid rate, one mark per method"), path)


def format_methods_table(report: dict) -> str:
    """The comparison of methods as a text table, one row per strategy and pattern time."""
    head = (f"{'strategy':>13} {'pattern':>8} {'slots':>6} {'rate':>7} {'centroids':>10} "
            f"{'RMSE r, px':^15} {'bias px':^15} {'orient.':>8} {'wall':>6}\n"
            f"{'':>13} {'µs':>8} {'a pass':>6} {'Hz':>7} {'valid/all':>10} "
            f"{'raw':>7} {'filt.':>7} {'x':>7} {'y':>7} {'° RMS':>8} {'s':>6}")
    lines = [head]
    for m in report["methods"]:
        bx, by = m["background_bias_px"]
        lines.append(f"{m['strategy']:>13} {m['pattern_time_us']:>8g} "
                     f"{m['patterns_per_position']:>6} {m['centroid_rate_hz']:>7.0f} "
                     f"{m['valid_centroids']:>4}/{m['centroids']:<5} {_cell(m['rmse_raw_px'], 7)} "
                     f"{_cell(m['rmse_px'], 7)} {_cell(bx, 7)} {_cell(by, 7)} "
                     f"{figure_text(m['orientation_rmse_deg'], '.2f', width=8)} "
                     f"{m['wall_s']:>6.2f}")
    lines.append("RMSE r: tracking error (a), raw centroids and filtered; bias: mean centroid − "
                 "truth over the valid passes; orient.: the orientation RMSE of moments2 and "
                 "fourier2 (— where "
                 "the strategy measures none)")
    lines.append(methods_filter_line(report))
    return "\n".join(lines)


def methods_filter_line(report: dict) -> str:
    """The filter of each strategy's run: "filter (running median): moments1 45 µs 3
    centroid(s) = 405 µs; fourier 45 µs none"."""
    parts = []
    for m, r in zip(report["methods"], report["runs"], strict=True):
        f = r.get("filter") or {}
        what = (f"{f.get('centroids', 1)} centroid(s) = {f.get('span_us', 0):g} µs"
                if f.get("name") == "median" else "none")
        parts.append(f"{m['strategy']} {m['pattern_time_us']:g} µs {what}")
    return "filter (running median): " + "; ".join(parts)
