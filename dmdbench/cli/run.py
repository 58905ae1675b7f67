"""``dmdbench run``: one run of a sequence on the bench, written to a run file."""

from __future__ import annotations

import sys
from pathlib import Path

from dmdbench.cli import arguments


def add_parser(sub) -> None:
    p = sub.add_parser("run", help="one run of a sequence on the bench, written to a run file")
    arguments.add_sequence(p)
    arguments.add_pattern_time(p, default=45.0,
                               help="how long DMD 2 shows each pattern, µs (45 → ~7400 Hz, "
                                    "166 → ~2000 Hz); a bitplanes:k pattern is 2^k − 1 plane "
                                    "times, each >= 44 µs")
    p.add_argument("--pattern-phase-ns", type=int, default=0,
                   help="start of the first pattern slot in ns on the projector's time axis "
                        "(default 0: with frame 0)")
    p.add_argument("--encoding", type=encoding_name, default="dithered",
                   help="dithered (binary, as on the DMD; default), grey (ideal, emulator "
                        "only), bitplanes:k or bitplanes-equal:k (k = 1..8)")
    arguments.add_strategy(p)
    arguments.add_backend(p)
    arguments.add_median(p)
    arguments.add_gate_delay(p)
    arguments.add_hardware(p)
    p.add_argument("--sample-period-ns", type=int, default=0,
                   help="detector sampling (0: one integrated sample per pattern slot)")
    arguments.add_config(p)
    arguments.add_corrections(p)
    arguments.add_output(p, "run file to write (HDF5)")
    arguments.add_force(p)
    p.set_defaults(func=main)


def main(args) -> int:
    """A run through the firmware controller on ``--hardware``; exit 1 on a FAULT (the run
    file keeps every block acquired before it, marked aborted with the cause).

    ``--config`` / ``--seed`` are the emulated bench's physics (refused on real instruments
    unless ``ideal``); ``--background`` and ``--deconvolve-tau-us`` the controller's
    corrections (dmdbench.corrections). ``--encoding grey`` (ideal undithered patterns, which
    no binary DMD can show) runs on the emulator's ideal DMD only; ``bitplanes:k`` shows S2
    and S3 as k binary planes held for binary-weighted times (a pattern of ``--pattern-time-us``
    is then 2^k − 1 plane times: each at least the DLP7000's 44 µs)."""
    from dmdbench.contracts.files import claim_outputs

    with claim_outputs([args.output], args.force):  # a second writer of it: refused now
        return _run(args)


def _run(args) -> int:
    from dmdbench import progress
    from dmdbench.contracts.patterns.bitplanes import check_plane_time
    from dmdbench.contracts.ports import HardwareError
    from dmdbench.contracts.units import us_to_ns
    from dmdbench.controller.firmware import ControllerFault
    from dmdbench.sequences.sequence_file import load_sequence
    from dmdbench.workflows.run import (
        RunOptions,
        emulated_spec,
        patterns_for,
        plane_time_of,
        run_with_controller,
    )

    if args.encoding == "grey":
        _check_grey(args)
    _check_strategy_encoding(args)
    settings = arguments.run_settings(args)  # what dmdbench.run(..., settings=) takes
    plane_us = plane_time_of(args.pattern_time_us, settings, "--pattern-time-us")
    check_plane_time(us_to_ns(plane_us, "--pattern-time-us"), args.pattern_time_us)
    config = arguments.bench_config(args)
    patterns = patterns_for(settings)  # made now (dithered on a first run: ~0.6 s), while
    # a file's prefetched worker reads it (sequences.scan_workers.prefetch)
    seq = load_sequence(args.sequence)
    try:
        with progress.bar(progress.run_slots(seq, plane_us), "run", "slot") as bar:
            result = run_with_controller(
                seq, plane_us, args.output, settings=settings,
                hardware=emulated_spec(args.hardware, args.backend), config=config,
                seed=args.seed, options=RunOptions(patterns=patterns, force=args.force,
                                                   progress=bar.update))
    except (ControllerFault, HardwareError) as exc:
        if args.debug:
            raise
        kept = (f"; {args.output} keeps every block before it, marked aborted"
                if Path(args.output).exists() else "")
        print(f"dmdbench run: {exc}{kept}", file=sys.stderr)
        return 1
    s = result.summary()
    f = s["filter"]
    what = f"median {f['centroids']} ({f['span_us']:g} µs)" if f["name"] == "median" else "none"
    outside = (f", {s['truth_outside_field']} with truth outside the field, left out of the "
               "errors" if s.get("truth_outside_field") else "")
    print(f"{args.output}: {s['centroids']} centroids ({s['valid_centroids']} valid{outside}) at "
          f"{s['frame_rate_hz']:.0f} Hz; tracking RMSE r = {_px(s['rmse_raw_px']['r'])} raw, "
          f"{_px(s['rmse_px']['r'])} filtered (filter {what}), window RMSE r = "
          f"{_px(s['rmse_window_px']['r'])}; gate {s['gate_delay_us']:g} µs; "
          f"{s['wall_s']:.2f} s")
    if "orientation_rmse_deg" in s:
        from dmdbench.workflows.compare import orientation_text

        print(f"{orientation_text(s)} (--strategy {args.strategy})")
    print(f"bench config {config.name}{_corrections_text(result.corrections)}")
    return _unusable(args.output, result)


def _px(value: float) -> str:
    from dmdbench.metrics import figure_text

    return figure_text(value, ".3f", " px")


def _unusable(output, result) -> int:
    """1, with one line on stderr, when the run gave no tracking error to report (no valid
    centroid, too few, or no truth where they are): never a silent RMSE of nan; else 0.
    The run file keeps every pass, with its /reason."""
    from dmdbench.metrics import is_figure, missing_reason

    s = result.summary()
    if all(is_figure(s[k]["r"]) for k in ("rmse_px", "rmse_window_px")):
        return 0
    what = missing_reason(s["valid_centroids"], result.invalid_reasons())
    if s["valid_centroids"] == 0:
        what = what.replace("no valid centroid", f"no valid centroid of {s['centroids']}", 1)
    print(f"dmdbench run: error: {output}: {what}; no tracking error to report (the run file "
          "keeps every pass, with its /reason)", file=sys.stderr)
    return 1


def _corrections_text(corrections: dict | None) -> str:
    """"; background measured (b = …), deconvolved (τ = … µs)" for the run's summary line."""
    if not corrections:
        return ""
    parts = []
    if corrections["background"] != "none":
        values = ", ".join(f"{b:.4g}" for b in corrections["background_values"])
        parts.append(f"background {corrections['background']} ({values})")
    if "detector_tau_ns" in corrections:
        parts.append(f"deconvolved (τ = {corrections['detector_tau_ns'] / 1000:.3f} µs, "
                     f"{corrections['deconvolution']})")
    return "; " + ", ".join(parts) if parts else "; no corrections"


def encoding_name(text: str) -> str:
    """``--encoding``: one encoding name, checked (contracts.patterns.bitplanes)."""
    import argparse

    from dmdbench.contracts.patterns.bitplanes import parse_encoding

    try:
        parse_encoding(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    return text.strip()


def _check_grey(args) -> None:
    """``--encoding grey`` needs the emulator's ideal DMD: a real one shows binary planes."""
    if not args.hardware.startswith("emulated://"):
        raise ValueError(f"--encoding grey needs --hardware emulated:// (a DMD shows binary "
                         f"patterns only), not {args.hardware!r}; use --encoding dithered")


def _check_strategy_encoding(args) -> None:
    """``--strategy moments2|complementary`` are shown dithered or grey (one plane each)."""
    from dmdbench.contracts.patterns.strategies import encoding_name

    encoding_name(args.strategy, args.encoding)
