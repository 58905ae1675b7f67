"""``dmdbench compare``: one sequence at several pattern times against one truth (Fig. 5)."""

from __future__ import annotations

import argparse
import sys

from dmdbench.cli import arguments
from dmdbench.workflows.compare import DEFAULT_OUTPUT, DEFAULT_PATTERN_TIMES_US


def add_parser(sub) -> None:
    p = sub.add_parser("compare", help="one sequence at several pattern times against the "
                                       "same truth (the paper's Fig. 5)")
    arguments.add_sequence(p)
    arguments.add_pattern_time(p, default=DEFAULT_PATTERN_TIMES_US, several=True,
                               help="DMD 2 pattern times in µs (>= 44; default 45 166: ~7400 "
                                    "and ~2000 Hz)")
    arguments.add_strategy(p, several=True)  # several: a comparison of methods
    arguments.add_hardware(p)
    arguments.add_config(p)
    arguments.add_corrections(p)
    arguments.add_median(p)
    arguments.add_gate_delay(p)
    arguments.add_output(p, "folder to write into", DEFAULT_OUTPUT)
    arguments.add_json(p, "print only the summary JSON on stdout")
    arguments.add_force(p)
    p.set_defaults(func=main)


def main(args) -> int:
    """Load the sequence once, run every rate, write the outputs, print the table (or JSON).
    Several strategies (``--strategy a,b``): a comparison of methods (``main_methods``)."""
    strategies = tuple(args.strategy)
    args = argparse.Namespace(**{**vars(args), "strategy": strategies[0]})
    if len(strategies) > 1:
        return main_methods(args, strategies)
    from dmdbench import progress
    from dmdbench.output_files import to_json
    from dmdbench.sequences.sequence_file import load_sequence
    from dmdbench.workflows.compare import (
        compare,
        format_table,
        output_paths,
        preflight,
        run_file_name,
    )
    from dmdbench.workflows.run import RunOptions, plane_time_of

    preflight(args.output, args.pattern_time_us, args.force, args.strategy)
    config = arguments.bench_config(args)
    seq = load_sequence(args.sequence)
    settings = arguments.run_settings(args)
    slots = sum(progress.run_slots(seq, plane_time_of(t, settings, "--pattern-time-us"))
                for t in args.pattern_time_us)
    with progress.bar(slots, "compare", "slot") as bar:
        report = compare(seq, args.pattern_time_us, args.output,
                         settings=settings, hardware=args.hardware,
                         config=config, seed=arguments.seed(args),
                         options=RunOptions(force=args.force, progress=bar.update))
    if args.json:
        print(to_json(report))
        return _without_error(args.output, report)
    print(format_table(report))  # a missing figure shows as — with its reason
    print(_setup_line(report))
    names = ", ".join(p.name for p in output_paths(args.output, [], args.strategy))
    print(f"\n{args.output}: {names}, "
          f"{', '.join(run_file_name(t) for t in args.pattern_time_us)}")
    return _without_error(args.output, report)


def _without_error(output, report: dict) -> int:
    """1, with one line on stderr, when a rate gave no tracking error (no valid centroid, or
    too few): never a silent — in the table; else 0. The run files keep every pass."""
    from dmdbench.metrics import is_figure

    bad = [r for r in report["runs"] if not all(
        is_figure(r.get(k, {}).get("r")) for k in ("rmse_px", "rmse_window_px"))]
    if not bad:
        return 0
    rates = ", ".join(f"{r['pattern_time_us']:g} µs ({r['valid_centroids']} of {r['centroids']} "
                      "centroids valid)" for r in bad)
    print(f"dmdbench compare: error: {output}: no tracking error at {rates}; the run files "
          "keep every pass, with its /reason", file=sys.stderr)
    return 1


def _setup_line(report: dict) -> str:
    """"bench config paper, seed 0; background measured, deconvolution auto (τ 7.958 µs)"."""
    first = report["runs"][0] if report["runs"] else {}
    text = f"bench config {first.get('bench_config', 'ideal')}, seed {first.get('seed', 0)}"
    c = first.get("corrections") or {}
    if c:
        text += f"; background {c['background']}, deconvolution {c['deconvolution']}"
        if c.get("detector_tau_ns"):
            text += f" (τ {c['detector_tau_ns'] / 1000:.3f} µs)"
    return text


def main_methods(args, strategies) -> int:
    """Each strategy at each pattern time on the same sequence, bench config and seed
    (dmdbench.workflows.compare.compare_methods): the table of methods, the files."""
    from dmdbench import progress
    from dmdbench.output_files import to_json
    from dmdbench.sequences.sequence_file import load_sequence
    from dmdbench.workflows.compare import (
        compare_methods,
        format_methods_table,
        methods_output_paths,
        methods_preflight,
    )
    from dmdbench.workflows.run import RunOptions, plane_time_of

    methods_preflight(args.output, strategies, args.pattern_time_us, args.force)
    config = arguments.bench_config(args)
    seq = load_sequence(args.sequence)
    settings = arguments.run_settings(args)
    methods = [settings.replace(strategy=s) for s in strategies]
    slots = sum(progress.run_slots(seq, plane_time_of(t, m, "--pattern-time-us"))
                for m in methods for t in args.pattern_time_us)
    with progress.bar(slots, "compare", "slot") as bar:
        report = compare_methods(seq, methods, args.pattern_time_us, args.output,
                                 hardware=args.hardware, config=config,
                                 seed=arguments.seed(args),
                                 options=RunOptions(force=args.force, progress=bar.update))
    if args.json:
        print(to_json(report))
        return _without_error(args.output, report)
    print(format_methods_table(report))
    print(_setup_line(report))
    names = ", ".join(p.name for p in methods_output_paths(args.output, strategies,
                                                            args.pattern_time_us))
    print(f"\n{args.output}: {names}")
    return _without_error(args.output, report)
