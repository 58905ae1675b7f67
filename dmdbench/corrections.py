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

The options are parsed in dmdbench/cli/arguments.py. The controller receives plain numbers
(controller.firmware.Controller.configure(background=, detector_tau_ns=)): what it corrects is
its configuration, never knowledge of the emulator.
"""

from __future__ import annotations

NONE = "none"
AUTO = "auto"
MEASURE = "measure"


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
