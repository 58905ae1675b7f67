"""``dmdbench tradeoff``: sweep pattern time, encoding and photon budget (workflows.tradeoff)."""

from __future__ import annotations

import argparse
import math
from pathlib import Path

from dmdbench.cli import arguments
from dmdbench.contracts.limits import DEFAULT_MEDIAN
from dmdbench.workflows.tradeoff import (
    DEFAULT_ENCODINGS,
    DEFAULT_OUTPUT,
    DEFAULT_PHOTONS,
    DEFAULT_PLANE_TIMES_US,
    MIN_PASSES,
)

DEFAULT_FIDELITY_CONFIG = "paper"
CONFIG_ENCODINGS = ("dithered",)
"""The default encodings under a bench config: its clock effects act on one uniform pattern
clock, so bit-plane programs are refused (tradeoff.check_config_encodings)."""


def add_parser(sub) -> None:
    p = sub.add_parser("tradeoff", help="sweep plane time, encoding and photon budget: "
                                        "tracking RMSE against centroid rate")
    arguments.add_sequence(p)
    p.add_argument("--plane-times-us", type=arguments.time_us, nargs="+", default=None,
                   help="plane times t in µs (>= 44, the DLP7000 binary minimum); a dithered "
                        "pattern takes t, a bitplanes:k one (2^k − 1)·t (default "
                        f"{' '.join(f'{t:g}' for t in DEFAULT_PLANE_TIMES_US)}, each encoding "
                        f"keeping those at which {MIN_PASSES} passes fit in the sequence)")
    p.add_argument("--encodings", type=encodings, default=None,
                   help="comma-separated: dithered, grey, bitplanes:k, bitplanes-equal:k "
                        f"(default {','.join(DEFAULT_ENCODINGS)}; with a --config other than "
                        f"ideal, {','.join(CONFIG_ENCODINGS)}: the ones a config's clock runs)")
    p.add_argument("--photons", type=photons, nargs="+", default=DEFAULT_PHOTONS,
                   metavar="PE",
                   help="photon budgets: mean photoelectrons from the object in one 45-µs S1 "
                        "slot (shot noise); 'ideal' for a noiseless detector "
                        "(default ideal 1e4 1e3)")
    arguments.add_strategy(p, several=True)
    arguments.add_config(p)
    arguments.add_median(p)
    arguments.add_gate_delay(p, several=True)
    arguments.add_corrections(p)
    p.add_argument("--seeds", type=int, nargs="+", default=None, metavar="S",
                   help="repeat every point with each seed (the crossover shows their "
                        "spread; default: --seed alone)")
    arguments.add_backend(p)
    p.add_argument("--fidelity", action="store_true",
                   help="also measure what each emulator fidelity option changes and costs "
                        "(at 45 and 166 µs; adds a 'fidelity' key to the JSON)")
    p.add_argument("--fidelity-config", default=DEFAULT_FIDELITY_CONFIG, metavar="NAME_OR_FILE",
                   help="bench config whose effects --fidelity turns off one at a time "
                        f"(default {DEFAULT_FIDELITY_CONFIG}; 'none': skip the effects)")
    arguments.add_output(p, "folder for tradeoff.json and tradeoff.png", DEFAULT_OUTPUT)
    arguments.add_json(p, "print only the report JSON on stdout")
    arguments.add_force(p)
    p.set_defaults(func=main)


def main(args) -> int:
    """Run the sweep, write tradeoff.json and tradeoff.png, print the best points."""
    from dmdbench.contracts.files import claim_folder, claim_outputs
    from dmdbench.workflows.tradeoff import OUTPUT_NAMES, preflight

    out = Path(args.output)
    preflight(out, args.plane_times_us, args.force)  # before the sweep, not after it
    with claim_folder(out), claim_outputs([out / name for name in OUTPUT_NAMES], args.force):
        return _sweep_and_write(args, out)


def _sweep_and_write(args, out) -> int:
    from dmdbench import progress
    from dmdbench.bench.config import load_config
    from dmdbench.contracts.patterns.strategies import DEFAULT_STRATEGY
    from dmdbench.output_files import to_json
    from dmdbench.sequences.sequence_file import load_sequence
    from dmdbench.workflows.tradeoff import Grid, format_report, sweep, write_outputs

    config = arguments.bench_config(args)
    fidelity_config = (None if not args.fidelity or args.fidelity_config.lower() == "none"
                       else load_config(args.fidelity_config))
    seq = load_sequence(args.sequence)
    chosen = args.encodings or (DEFAULT_ENCODINGS if config.is_ideal else CONFIG_ENCODINGS)
    grid = Grid(None if args.plane_times_us is None else tuple(args.plane_times_us),
                tuple(chosen), tuple(args.photons), tuple(args.gate_delays_us),
                tuple(args.strategy),
                (arguments.seed(args),) if args.seeds is None else tuple(args.seeds))
    # the strategies are an axis of the grid; the filter and the corrections are settings
    settings = arguments.run_settings(args, strategy=DEFAULT_STRATEGY)
    with progress.bar(grid.size(seq), "tradeoff", "point") as bar:
        report = sweep(seq, grid, settings, config=config, backend=args.backend,
                       progress=progress.say, advance=bar.update)
    if args.fidelity:
        from dmdbench.workflows.fidelity import fidelity_report

        report["fidelity"] = fidelity_report(seq, median=args.median or DEFAULT_MEDIAN,
                                             backend=args.backend,
                                             config=fidelity_config, seed=arguments.seed(args),
                                             progress=progress.say)
    write_outputs(report, out)
    print(to_json(report) if args.json else format_report(report, out))
    return 0


def encodings(text: str) -> tuple[str, ...]:
    """``--encodings``: comma-separated encoding names, each checked."""
    from dmdbench.contracts.patterns.bitplanes import parse_encoding

    names = tuple(s.strip() for s in text.split(",") if s.strip())
    try:
        for name in names:
            parse_encoding(name)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    return names


def photons(text: str) -> float | None:
    """``--photons``: a budget > 0 (pe per 45-µs S1 slot), or ``ideal`` (None)."""
    if text.lower() in ("ideal", "none", "inf"):
        return None
    try:
        value = float(text)
    except ValueError:
        value = float("nan")
    if not value > 0 or not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"{text!r}: a photon budget must be a number > 0 "
                                         "(pe per 45-µs S1 slot) or 'ideal'")
    return value
