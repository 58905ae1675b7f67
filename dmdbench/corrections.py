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
(controller.firmware.Controller.configure: its RunSettings and detector_tau_ns): what it corrects is
its configuration, never knowledge of the emulator.

Whatever the corrections, the controller also learns what the emulated bench reads with DMD 1
dark, as a real bench's configured dark level: ``dark_level_of_config`` derives it from the
bench config (each slot's mean reading, its noise, the reading of one count, the rounding) and
hands it on as plain numbers (Controller.configure(dark_level=), a
controller.plausibility.DarkLevel), so a pass whose light is the background's alone is
invalid ("no light") even with ``--background none``.
"""

from __future__ import annotations

import math

import numpy as np

NONE = "none"
AUTO = "auto"
MEASURE = "measure"


def tau_ns_of_config(config) -> float | None:
    """τ = 1e9 / (2π·f_c) ns of the config's detector (None without a bandwidth limit): the
    same number bench.pmt.stages.FirstOrderLowPass uses."""
    from dmdbench.bench.pmt.stages import FirstOrderLowPass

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


DARK_PASSES = 64
"""Passes of the noise-free dark run the dark level is the mean of (after two to settle the
detector's memory): their spread covers the slots' jitter and drift."""
FLOAT_SLACK = 1e-9
"""Relative slack on the dark level for the float sums that reach it by another order."""


def dark_level_of_config(config, encoding, sequence, pattern_period_ns: int, *,
                         gate_delay_ns: int = 0, detector_tau_ns: float | None = None):
    """The controller.plausibility.DarkLevel of the emulated bench ``config`` (None: real
    instruments or the ideal bench, whose dark reading is exactly 0) for a run of
    ``encoding`` (a PlaneEncoding) at ``pattern_period_ns`` on ``sequence``'s frame period.

    The mean μ_s of each slot s is the bench's own detector chain run without its random
    stages over a dark DMD 1 (stray light, dark counts, both DMDs' leakage, the optics, the
    transition, the bandwidth, the digitizer's level before rounding, the controller's
    deconvolution with ``detector_tau_ns``), its spread over the slots added to the rounding.
    The noise is the chain's: Poisson counts λ multiplied with excess noise factor F, so
    σ_s = c_s·sqrt(F·λ) (c_s: codes per photoelectron; the largest λ of the pass when the
    detector's memory mixes the slots), a count c_s·``count_scale(F)``, the rounding half a
    code through the deconvolution's gain."""
    if config is None or config.is_ideal:
        return None
    from dmdbench.bench.effects import plan as plan_effects
    from dmdbench.bench.effects.pipeline import EffectPipeline
    from dmdbench.contracts.timeline import Clock
    from dmdbench.controller.firmware.background import dark_sequence
    from dmdbench.controller.plausibility import DarkLevel

    slots = len(encoding.program)
    span_ns = (DARK_PASSES + 3) * slots * int(pattern_period_ns)
    dark = dark_sequence(sequence, math.ceil(span_ns / int(sequence.frame_period_ns)) + 1)
    pipe = EffectPipeline(dark, encoding.planes, "numpy", plan_effects(dark, config))
    schedule = pipe.schedule(Clock(int(pattern_period_ns), 0), np.random.default_rng(0))
    dark_light = _dark_light(pipe, config, dark.packing)
    lam, level, per_pe = _noise_free_chain(pipe, schedule, int(gate_delay_ns), dark_light)
    gain = 1.0
    if detector_tau_ns is not None:
        level, gain = _deconvolved(level, int(pattern_period_ns), float(detector_tau_ns))
    whole = (len(level) // slots) * slots
    level, lam, per_pe = (a[2 * slots:whole].reshape(-1, slots) for a in (level, lam, per_pe))
    mean = level.mean(axis=0)
    spread = np.abs(level - mean).max(axis=0)
    stages = pipe.stages
    excess = config.pmt.excess_noise_factor if "gain_noise" in stages else 1.0
    counted = "shot_noise" in stages
    mixed = "detector_bandwidth" in stages and detector_tau_ns is None
    lam_s = lam.max() if mixed else lam.max(axis=0)
    c = per_pe.max(axis=0)
    std = c * np.sqrt(excess * lam_s) if counted else np.zeros(slots)
    count = c * count_scale(excess) if counted else np.zeros(slots)
    rounding = (0.5 * gain if "digitizer" in stages else 0.0) + spread \
        + FLOAT_SLACK * np.abs(mean)
    return DarkLevel(tuple(mean), tuple(std * np.ones(slots)), tuple(count),
                     tuple(rounding * np.ones(slots)))


def count_scale(excess_noise_factor: float) -> float:
    """Bernstein's scale b of one photoelectron multiplied by a gamma gain of mean 1 and
    variance θ = F − 1 (bench.pmt.stages.GainNoise): its moments E g^m = Π_{j<m} (1 + jθ) are
    at most m!/2 · F · b^(m−2) for every m >= 2 with b = max((1 + 2θ)/3, θ) (each factor
    1 + jθ, j >= 2, is at most (j + 1)·b; m = 3 and m → ∞ set it); 1/3 for plain Poisson."""
    theta = float(excess_noise_factor) - 1.0
    return max((1.0 + 2.0 * theta) / 3.0, theta)


_DARK_LIGHT: dict = {}


def _dark_light(pipe, config, packing: str) -> np.ndarray:
    """(P,) lit-mirror-ns per ns of light time each plane sends the detector from a dark
    DMD 1: its off mirrors' leakage through DMD 2 (bench.effects.contrast.ContrastLeakage of
    a frame with no light), through the optics' blur and mapping; cached by the planes and
    the config (a run at each rate shares it, as it shares G)."""
    from dmdbench.bench.compute.inputs import weights_digest
    from dmdbench.bench.effects.contrast import ContrastLeakage
    from dmdbench.bench.effects.pipeline import frame_full_level

    weights = np.asarray(pipe.weights)
    if not pipe.plan.runs("contrast_leakage"):
        return np.zeros(len(weights))
    key = (weights_digest(weights), config, packing)
    if key not in _DARK_LIGHT:
        effective = pipe.effective_patterns()  # the planes and the all-on DMD 2, as DMD 1 sees
        sums = effective.reshape(len(effective), -1).sum(axis=1, dtype=np.float64)
        full_on = weights.reshape(len(weights), -1).max(axis=1).astype(np.float64)
        leakage = ContrastLeakage(_leak(config.projector.contrast_ratio),
                                  _leak(config.pattern_dmd.contrast_ratio),
                                  frame_full_level(packing), full_on, sums[:-1],
                                  float(sums[-1]))
        if len(_DARK_LIGHT) >= 16:  # a few encodings and configs a process; never grows
            _DARK_LIGHT.clear()
        _DARK_LIGHT[key] = leakage.apply(np.zeros((1, len(weights) + 1)))[0]
    return _DARK_LIGHT[key]


def _leak(contrast_ratio: float) -> float:
    """The light an off mirror sends, 1/contrast (0 for a perfect one, contrast inf)."""
    return 0.0 if math.isinf(contrast_ratio) else 1.0 / contrast_ratio


def _window_light(pipe, start, end, plane, dark_light) -> np.ndarray:
    """Σ over [start, end) of the dark DMD 1's light (the bench's window_sums of dark frames:
    the window's ns inside the sequence × that plane's leakage)."""
    span = pipe.sequence.duration_ns
    ns = np.clip(np.minimum(end, span) - np.maximum(start, 0), 0, None).astype(np.float64)
    return ns * dark_light[np.asarray(plane, dtype=np.int64)]


def _noise_free_chain(pipe, schedule, gate_delay_ns: int, dark_light):
    """(λ, level, codes per pe) per slot: the mean photoelectrons before the detector's
    memory, the reading without the random stages (the digitizer's level before rounding),
    and the reading of one photoelectron; a gated integrator as the bench's ``gated_detect``
    (its settling part leaks into the gate through the bandwidth, only the gate is read)."""
    stages = pipe.stages
    windows, plane = schedule, schedule[:, 2]
    if gate_delay_ns:
        from dmdbench.bench.effects.pipeline import gate_windows  # the bench's own gates

        gate = gate_windows(schedule, gate_delay_ns)
        lit = schedule[:, 0]
        if "transition_dark_time" in stages:
            lit, _ = stages["transition_dark_time"].apply(schedule)
        parts = np.empty((2 * len(schedule), 3), dtype=np.int64)
        parts[0::2] = np.stack([schedule[:, 0], gate[:, 0], plane], axis=1)
        parts[1::2] = gate
        values = np.empty(2 * len(schedule))
        values[0::2] = _window_light(pipe, np.minimum(lit, gate[:, 0]), gate[:, 0], plane,
                                     dark_light)
        values[1::2] = _window_light(pipe, np.maximum(gate[:, 0], lit), gate[:, 1], plane,
                                     dark_light)
        windows = gate
    else:
        start, end = schedule[:, 0], schedule[:, 1]
        if "transition_dark_time" in stages:
            start, end = stages["transition_dark_time"].apply(schedule)
        parts, values = schedule, _window_light(pipe, start, end, plane, dark_light)
    for name in ("photon_scaling", "background"):
        if name in stages:
            values = stages[name].apply(values, parts)
    lam = values.copy()
    if "detector_bandwidth" in stages:
        values = stages["detector_bandwidth"].apply(values, parts)
    if gate_delay_ns:
        values, lam = values[1::2], np.maximum(lam[0::2], lam[1::2])
    if "digitizer" in stages:
        per_pe = stages["digitizer"].mean_codes(np.ones(len(values)), windows)
        return lam, stages["digitizer"].mean_codes(values, windows), per_pe
    return lam, values, np.ones(len(values))


def _deconvolved(level, period_ns: int, tau_ns: float):
    """(the level as the controller's deconvolution gives it, that inverse's gain on a
    reading's rounding: the sum of its impulse response's magnitudes)."""
    from dmdbench.controller.dsp import first_order_inverse

    lengths = np.full(len(level), period_ns, dtype=np.int64)
    out, _ = first_order_inverse(level, lengths, tau_ns)
    impulse = np.zeros(256)
    impulse[1] = 1.0
    response, _ = first_order_inverse(impulse, lengths[:256] if len(lengths) >= 256
                                      else np.full(256, period_ns, np.int64), tau_ns, 0.0)
    return out, float(np.abs(response).sum())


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
    dark = run_config.dark_level
    if dark is not None:  # the bench config's dark level, what min_m00 "dark level" bounds
        table.update({f"dark_level_{k}": list(getattr(dark, k))
                      for k in ("mean", "std", "count", "rounding")})
    if run_config.dual_calibration is not None:  # dual: the off detector's gain, measured
        table.update({f"dual_{k}": v for k, v in run_config.dual_calibration.as_dict().items()})
    if run_config.detector_tau_ns is None:
        table["deconvolution"] = NONE if requested_tau != AUTO else "auto: no bandwidth limit"
    else:
        table["deconvolution"] = AUTO if requested_tau == AUTO else "given"
        table["detector_tau_ns"] = float(run_config.detector_tau_ns)
    return table
