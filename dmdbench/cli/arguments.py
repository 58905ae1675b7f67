"""Every option that several sub-commands share, defined once, with its argparse type.

Each ``add_*`` function adds one option (or one group that always travels together) to a
sub-command's parser; where commands differ in what the option means for them (the default of
``-o``, what ``--json`` prints) that part is a parameter. The types turn text into values or
raise ``argparse.ArgumentTypeError`` (a usage error: exit status 2 with the usage line).

Nothing here imports numpy or the bench: ``dmdbench --help`` builds every parser.
"""

from __future__ import annotations

import argparse
import math

from dmdbench.contracts.limits import DEFAULT_MEDIAN_SPAN_US, MAX_PERIOD_NS, check_median

DEFAULT_SEQUENCE = "fig5"
DEFAULT_HARDWARE = "emulated://"
DEFAULT_CONFIG = "ideal"
BACKENDS = ("opencl", "numpy")
HARDWARE_HELP = ('instruments: "emulated://" (default), one serial URL, or '
                 '"projector=URL,pattern_dmd=URL,detector=URL"')

# -- types --------------------------------------------------------------------------------------


def median_length(text: str) -> int:
    """``--median``: a window length >= 1 (1 turns the filter off); contracts.limits'
    check_median, which the console's CONF:MED uses too."""
    try:
        return check_median(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


MAX_TIME_US = MAX_PERIOD_NS / 1000
"""Longest time an option takes in µs (1000 s)."""


def number(what: str, *, gt: float | None = None, le: float | None = None):
    """The argparse type of a numeric option: the text parsed as a finite float within
    (gt, le], checked before any conversion, so inf, nan or 1e300 give one usage line naming
    the option (argparse adds it), never an OverflowError further on."""
    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            value = float("nan")
        if (not math.isfinite(value) or (gt is not None and not value > gt)
                or (le is not None and not value <= le)):
            bounds = " and ".join(b for b in (f"> {gt:g}" if gt is not None else "",
                                              f"<= {le:g}" if le is not None else "") if b)
            raise argparse.ArgumentTypeError(f"{text!r}: give {what}, a finite number "
                                             f"{bounds}".rstrip())
        return value
    return parse


def time_us(text: str) -> float:
    """A time in µs > 0 and at most MAX_TIME_US (whole ns: checked by contracts.units)."""
    return number("a time in µs", gt=0, le=MAX_TIME_US)(text)


def seed_value(text: str) -> int:
    """``--seed``: an integer >= 0 (numpy's SeedSequence takes any such)."""
    try:
        value = int(text)
    except ValueError:
        value = -1
    if value < 0:
        raise argparse.ArgumentTypeError(f"{text!r}: give an integer >= 0")
    return value


def positive_int(text: str) -> int:
    """An integer >= 1."""
    try:
        value = int(text)
    except ValueError:
        value = 0
    if value < 1:
        raise argparse.ArgumentTypeError(f"{text!r}: give an integer >= 1")
    return value


def background(text: str):
    """``--background``: ``measure`` → "measure", ``none`` → None, ``B1,B2,B3`` → floats."""
    from dmdbench.corrections import MEASURE, NONE

    value = str(text).strip().lower()
    if value == MEASURE:
        return MEASURE
    if value == NONE:
        return None
    try:
        values = tuple(float(v) for v in value.split(","))
    except ValueError:
        values = ()
    if len(values) < 2 or not all(math.isfinite(v) for v in values):
        raise argparse.ArgumentTypeError(
            f"--background {text!r}: give measure, none or one finite number per pattern "
            "(B1,B2,B3)")
    return values


def tau_us(text: str):
    """``--deconvolve-tau-us``: ``auto`` → "auto", ``none`` → None, µs > 0 → float ns."""
    from dmdbench.corrections import AUTO, NONE

    value = str(text).strip().lower()
    if value in (AUTO, NONE):
        return None if value == NONE else AUTO
    return number("a time constant in µs (or auto, none)", gt=0, le=MAX_TIME_US)(value) * 1e3


# -- options ------------------------------------------------------------------------------------


def add_sequence(parser) -> None:
    parser.add_argument("--sequence", default=DEFAULT_SEQUENCE,
                        help=f"preset name, scene .toml or sequence .h5 (default "
                             f"{DEFAULT_SEQUENCE})")


def add_pattern_time(parser, *, default, several: bool = False, help: str) -> None:
    """``--pattern-time-us``: DMD 2's pattern period in µs (checked by the workflow: >= 44,
    a whole number of ns); ``several``: one or more of them."""
    parser.add_argument("--pattern-time-us", type=time_us, default=default,
                        nargs="+" if several else None, help=help)


def add_hardware(parser) -> None:
    parser.add_argument("--hardware", default=DEFAULT_HARDWARE, help=HARDWARE_HELP)


def add_backend(parser) -> None:
    parser.add_argument("--backend", choices=BACKENDS, default=BACKENDS[0],
                        help="compute backend of the emulated instruments (default opencl, "
                             "both exact)")


def add_median(parser) -> None:
    """``--median N`` (centroids) or ``--median-us SPAN`` (a time: both rates filter over
    about the same time); neither: ``--median-us`` DEFAULT_MEDIAN_SPAN_US."""
    group = parser.add_mutually_exclusive_group()
    group.add_argument("--median", type=median_length, default=None,
                       help="median filter length over centroids (1: off; default: the span "
                            "of --median-us)")
    group.add_argument("--median-us", type=span_us, default=None, metavar="SPAN",
                       help="median filter over a span of time: the odd number of centroids "
                            f"nearest to it (0: off; default {DEFAULT_MEDIAN_SPAN_US:g}: 3 "
                            "centroids at 45 µs, none at 166 µs)")


def span_us(text: str) -> float:
    """``--median-us``: a span >= 0 µs, a whole number of ns."""
    from dmdbench.contracts.units import us_to_ns

    try:
        return us_to_ns(float(text), "--median-us", zero=True) / 1000
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def add_gate_delay(parser, *, several: bool = False) -> None:
    """``--gate-delay-us D`` (``--gate-delays-us D ...`` with ``several``): the detector
    integrates each slot from D after its trigger (gated integration; 0: the whole slot)."""
    if several:
        parser.add_argument("--gate-delays-us", type=gate_us, nargs="+", default=(0.0,),
                            metavar="D", help="gate delays to sweep (µs; default 0)")
    else:
        parser.add_argument("--gate-delay-us", type=gate_us, default=0.0, metavar="D",
                            help="gated integration: the detector integrates each slot from D "
                                 "µs after its trigger (default 0: the whole slot)")


def gate_us(text: str) -> float:
    """A gate delay >= 0 µs, a whole number of ns."""
    from dmdbench.contracts.units import us_to_ns

    try:
        return us_to_ns(float(text), "--gate-delay-us", zero=True) / 1000
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def add_config(parser) -> None:
    """``--config NAME_OR_FILE`` (bench config preset or TOML; default ideal) and ``--seed N``:
    the emulated bench's physics. The sub-command loads it once with ``bench_config``."""
    from dmdbench.bench.config import list_configs

    parser.add_argument("--config", default=DEFAULT_CONFIG, metavar="NAME_OR_FILE",
                        help=f"bench config: a preset ({', '.join(list_configs())}) or a TOML "
                             f"file (default {DEFAULT_CONFIG}: geometry only, exact)")
    parser.add_argument("--seed", type=seed_value, default=None,
                        help="seed of the random stages (noise, jitter) of the bench "
                             "config (default 0)")


def add_corrections(parser) -> None:
    """``--background``, ``--background-passes`` and ``--deconvolve-tau-us``: the controller's
    corrections (dmdbench.corrections)."""
    parser.add_argument("--background", type=background, default=None,
                        metavar="measure|none|B1,B2,B3",
                        help="background subtracted before the centroid: measure (a dark run "
                             "of the same timing first), none (default), or one value per "
                             "pattern")
    parser.add_argument("--background-passes", type=positive_int, default=None, metavar="N",
                        help="passes over the patterns of the dark run (default: as long as "
                             "the sequence)")
    parser.add_argument("--deconvolve-tau-us", type=tau_us, default=None,
                        dest="detector_tau_ns", metavar="TAU|auto|none",
                        help="undo the detector's first-order response of time constant TAU "
                             "µs; auto: from the bench config's pmt.bandwidth_hz (emulated "
                             "hardware only); none (default)")


def add_output(parser, help: str, default: str | None = None) -> None:
    """``-o/--output``: required unless there is a ``default`` (named in the help)."""
    if default is None:
        parser.add_argument("-o", "--output", required=True, help=help)
    else:
        parser.add_argument("-o", "--output", default=default,
                            help=f"{help} (default {default})")


def add_force(parser) -> None:
    parser.add_argument("--force", action="store_true", help="overwrite existing outputs")


def add_json(parser, help: str) -> None:
    parser.add_argument("--json", action="store_true", help=help)


# -- values -------------------------------------------------------------------------------------


def bench_config(args):
    """The BenchConfig of ``--config``, loaded once here at the edge; the workflows get the
    object."""
    from dmdbench.bench.config import load_config

    return load_config(args.config)


def seed(args) -> int:
    """``--seed`` (0 when not given)."""
    return args.seed or 0


def run_settings(args, **fixed):
    """The controller's settings the options give, as one RunSettings (controller.settings):
    the same object ``dmdbench.run(..., settings=...)`` takes, so a command and a notebook with
    the same words give the same run. Options a command does not have take the defaults;
    ``fixed``: settings the command sets itself (tradeoff's strategies are an axis)."""
    from dmdbench.controller.settings import RunSettings

    given = {k: v for k, v in vars(args).items()
             if k in RunSettings.__dataclass_fields__ and v is not None}
    tau = vars(args).get("detector_tau_ns")  # --deconvolve-tau-us, parsed to ns
    given["deconvolve_tau_us"] = tau if tau in (None, "auto") else tau / 1000
    given.update(fixed)
    return RunSettings(**{k: v for k, v in given.items() if v is not None})


def add_strategy(parser, *, several: bool = False) -> None:
    """``--strategy``: the pattern strategy (contracts.patterns.strategies; RunSettings'
    ``strategy``), or with ``several`` a comma-separated list of them. ``--patterns`` is its
    earlier name, still taken."""
    parser.add_argument(
        "--strategy", "--patterns", dest="strategy", type=strategies if several else strategy,
        default=(("moments1",) if several else "moments1"),
        help=("comma-separated pattern strategies: " if several else "pattern strategy: ")
        + "moments1 (S1-S3, the centroid; default), moments2 (also the second-order moments: "
          "orientation and axes), complementary (each pattern with its complement: background "
          "cancels, half the rate), fourier (six phase-shifted Fourier patterns, Zhang et al. "
          "2019), dual (two patterns with a second detector on the off-state path, Zha et al. "
          "2022: a bench config with [pmt_off]), fourier2 (S1 and three Fourier fringes: the "
          "centroid from their phases, orientation and axes from their moduli, wherever the "
          "object is)")


def strategy(text: str) -> str:
    """One pattern strategy, checked."""
    from dmdbench.contracts.patterns.strategies import check_strategy

    try:
        return check_strategy(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def strategies(text: str) -> tuple[str, ...]:
    """Comma-separated pattern strategies, each checked."""
    names = tuple(n.strip() for n in str(text).split(",") if n.strip())
    if not names:
        raise argparse.ArgumentTypeError("--strategy: give at least one strategy")
    return tuple(strategy(n) for n in names)
