"""The corrections a scientist applies at the bench, as options of a run: background, deconvolution.

    --background measure|none|B1,B2,B3     dark reference subtracted from every triple:
                                           measured by the controller in a dark run of the
                                           same timing first, none, or given (one value per
                                           pattern, in the detector's units)
    --background-passes N                  length of that dark run in passes over the patterns
                                           (default: as long as the sequence)
    --deconvolve-tau-us TAU|auto|none      undo the detector's first-order response, time
                                           constant TAU µs; ``auto``: τ = 1/(2π·f_c) from the
                                           emulated bench config's pmt.bandwidth_hz (no
                                           bandwidth limit: nothing to undo). On real
                                           instruments give TAU (a bench config is refused
                                           there, so ``auto`` has nothing to read).

The controller receives plain numbers (controller.firmware.Controller.configure(background=,
detector_tau_ns=)): what it corrects is its configuration, never knowledge of the emulator.
"""

from __future__ import annotations

import argparse
import math

NONE = "none"
AUTO = "auto"
MEASURE = "measure"


def parse_background(text: str):
    """``measure`` → "measure", ``none`` → None, ``B1,B2,B3`` → a tuple of floats."""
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


def parse_tau_us(text: str):
    """``auto`` → "auto", ``none`` → None, a number of µs > 0 → float ns."""
    value = str(text).strip().lower()
    if value in (AUTO, NONE):
        return None if value == NONE else AUTO
    try:
        tau_us = float(value)
    except ValueError:
        tau_us = float("nan")
    if not math.isfinite(tau_us) or tau_us <= 0:
        raise argparse.ArgumentTypeError(f"--deconvolve-tau-us {text!r}: give a time constant "
                                         "in µs > 0, auto or none")
    return tau_us * 1000.0


def add_correction_arguments(parser) -> None:
    """``--background``, ``--background-passes`` and ``--deconvolve-tau-us`` (see above)."""
    parser.add_argument("--background", type=parse_background, default=None,
                        metavar="measure|none|B1,B2,B3",
                        help="background subtracted before the centroid: measure (a dark run "
                             "of the same timing first), none (default), or one value per "
                             "pattern")
    parser.add_argument("--background-passes", type=_positive_int, default=None, metavar="N",
                        help="passes over the patterns of the dark run (default: as long as "
                             "the sequence)")
    parser.add_argument("--deconvolve-tau-us", type=parse_tau_us, default=None,
                        dest="detector_tau_ns", metavar="TAU|auto|none",
                        help="undo the detector's first-order response of time constant TAU "
                             "µs; auto: from the bench config's pmt.bandwidth_hz (emulated "
                             "hardware only); none (default)")


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        value = 0
    if value < 1:
        raise argparse.ArgumentTypeError(f"{text!r}: give an integer >= 1")
    return value


def tau_ns_of_config(config) -> float | None:
    """τ = 1e9 / (2π·f_c) ns of the config's detector (None without a bandwidth limit): the
    same number bench.pmt.stages.FirstOrderLowPass uses."""
    from bench.pmt.stages import FirstOrderLowPass

    bandwidth = config.pmt.bandwidth_hz
    return None if bandwidth is None else FirstOrderLowPass(bandwidth).tau_ns


def resolve_tau_ns(detector_tau_ns, config) -> float | None:
    """The time constant the controller gets: a number as it is, ``"auto"`` from ``config``
    (the emulated bench's BenchConfig; None: real instruments, refused)."""
    if detector_tau_ns != AUTO:
        return None if detector_tau_ns is None else float(detector_tau_ns)
    if config is None:
        raise ValueError("--deconvolve-tau-us auto reads the detector bandwidth of the emulated "
                         "bench's config; these instruments are real: give the time constant "
                         "in µs (e.g. --deconvolve-tau-us 7.96 for a 20 kHz detector)")
    return tau_ns_of_config(config)


def corrections_table(run_config, requested_tau) -> dict:
    """The ``[corrections]`` table of a run file's /config: what the controller applied."""
    table = {"background": run_config.background_source}
    if run_config.background is not None:
        table["background_values"] = list(run_config.background)
    if run_config.background_source == "measured":
        passes = run_config.background_passes
        table["background_passes"] = "sequence" if passes is None else int(passes)
        if run_config.background_std is not None:  # σ_dark: sets the default min_m00
            table["background_std"] = list(run_config.background_std)
    if run_config.detector_tau_ns is None:
        table["deconvolution"] = NONE if requested_tau != AUTO else "auto: no bandwidth limit"
    else:
        table["deconvolution"] = AUTO if requested_tau == AUTO else "given"
        table["detector_tau_ns"] = float(run_config.detector_tau_ns)
    return table
