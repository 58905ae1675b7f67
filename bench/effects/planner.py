"""The planner: which effect stages a scene and a bench config call for, and why the rest not.

    p = plan("fig5", load_config("harsh"))
    p.stages    # [(name, reason)] in execution order
    p.skipped   # [(name, why)]

The emulator (bench.emulator.EmulatedBench with a config) runs exactly ``p.stages``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from dmdbench.bench.config import BenchConfig, ideal_config, load_config
from dmdbench.bench.effects.facts import SceneFacts, scene_facts
from dmdbench.sequences.protocol import SequenceLike

STAGE_ORDER = (
    "optics_blur", "optics_mapping", "lit_rows", "inner_products", "contrast_leakage",
    "clock_offset", "trigger_jitter", "transition_dark_time", "temporal_integration",
    "photon_scaling", "background", "shot_noise", "gain_noise", "detector_bandwidth",
    "digitizer",
)
RANDOM_STAGES = ("trigger_jitter", "shot_noise", "gain_noise")


@dataclass(frozen=True)
class EffectPlan:
    """The stages that run, in order, with their reasons; the skipped ones with why."""

    stages: tuple[tuple[str, str], ...]
    skipped: tuple[tuple[str, str], ...]
    facts: SceneFacts
    config: BenchConfig

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(name for name, _ in self.stages)

    def runs(self, name: str) -> bool:
        if name not in STAGE_ORDER:
            raise KeyError(f"unknown stage {name!r}; stages: {', '.join(STAGE_ORDER)}")
        return name in self.names

    @property
    def random(self) -> bool:
        """True when a planned stage needs a seeded Generator."""
        return any(self.runs(name) for name in RANDOM_STAGES)

    def to_dict(self) -> dict:
        return {"stages": [{"name": n, "reason": r} for n, r in self.stages],
                "skipped": [{"name": n, "why": w} for n, w in self.skipped]}


def _inv(ratio: float) -> float:
    return 0.0 if math.isinf(ratio) else 1.0 / ratio


def _optics_blur(f: SceneFacts, c: BenchConfig):
    s = c.optics.blur_sigma_mirrors
    if s > 0:
        return True, (f"projection PSF σ = {s:g} mirrors: the patterns are blurred once "
                      "(adjoint, <B f, p> = <f, B p>) and become float weights")
    return False, "optics.blur_sigma_mirrors = 0: sharp projection"


def _optics_mapping(f: SceneFacts, c: BenchConfig):
    o = c.optics
    if not o.identity_mapping:
        return True, (f"DMD 1 → DMD 2 mapping scale {o.scale:g}, rotation {o.rotation_deg:g}°, "
                      f"offset {list(o.offset_mirrors)} mirrors: patterns resampled once into "
                      "DMD 1 coordinates (adjoint p∘A, float weights)")
    return False, "identity mapping: DMD 1 pixels fall on DMD 2 mirrors one to one"


def _lit_rows(f: SceneFacts, c: BenchConfig):
    return f.row_groups is not None, f.rows_reason


def _inner_products(f: SceneFacts, c: BenchConfig):
    what = "frame 0 only (static scene)" if f.static else f"all {f.frames} frames"
    return True, f"G[k, p] = <frame k, pattern p> of {what}, computed once per sequence"


def _contrast(f: SceneFacts, c: BenchConfig):
    c1, c2 = _inv(c.projector.contrast_ratio), _inv(c.pattern_dmd.contrast_ratio)
    if c1 or c2:
        return True, (f"off mirrors leak 1/{c.projector.contrast_ratio:g} (DMD 1) and "
                      f"1/{c.pattern_dmd.contrast_ratio:g} (DMD 2) of the light: "
                      "G' = G + leak terms, from G and one extra all-on pattern")
    return False, "contrast ratios are inf: off mirrors are dark"


def _clock_offset(f: SceneFacts, c: BenchConfig):
    k = c.clocks
    if k.phase_ns or k.drift_ppm:
        return True, (f"DMD 2's clock starts {k.phase_ns} ns late and runs {k.drift_ppm:+g} ppm "
                      "against DMD 1's: the schedule, and so W, changes")
    return False, "clocks locked: phase 0 ns, drift 0 ppm"


def _jitter(f: SceneFacts, c: BenchConfig):
    s = c.clocks.trigger_jitter_ns_rms
    if s > 0:
        return True, f"slot edges jitter by {s:g} ns rms (seeded): W changes, pixels do not"
    return False, "clocks.trigger_jitter_ns_rms = 0"


def _transition(f: SceneFacts, c: BenchConfig):
    t = c.pattern_dmd.transition_ns
    if t > 0:
        return True, f"{t} ns dark at each pattern switch: W over [start + {t} ns, end)"
    return False, "pattern_dmd.transition_ns = 0: mirrors switch instantly"


def _temporal(f: SceneFacts, c: BenchConfig):
    if f.static:
        return False, (f"{f.static_reason}: I[n] = (lit ns of slot n)·G[0, p(n)], "
                       "no sum over frames")
    return True, f"{f.static_reason}: I[n] = Σ_k W[n, k]·G[k, p(n)] over the frames"


def _photons(f: SceneFacts, c: BenchConfig):
    flux = c.light.flux_pe_per_mirror_us
    if flux is None:
        return False, ('no photon budget (light.flux_pe_per_mirror_us = "none"): intensities '
                       "stay in lit-mirror-ns")
    return True, (f"{flux:g} pe per lit mirror per µs × collection efficiency "
                  f"{c.light.collection_efficiency:g}")


def _background(f: SceneFacts, c: BenchConfig):
    amb, dark = c.light.ambient_background_pe_per_us, c.pmt.dark_count_rate_hz
    if amb > 0 or dark > 0:
        return True, (f"ambient {amb:g} pe/µs + dark counts {dark:g} Hz, × slot time, "
                      "before the shot noise")
    return False, "no ambient background and no dark counts"


def _shot(f: SceneFacts, c: BenchConfig):
    if c.light.flux_pe_per_mirror_us is None:
        return False, "no photon budget: nothing to count"
    return True, "Poisson photon counts of every slot (seeded)"


def _gain(f: SceneFacts, c: BenchConfig):
    e = c.pmt.excess_noise_factor
    if e > 1:
        return True, (f"PMT excess noise factor {e:g}: gamma multiplication noise, "
                      f"variance (F − 1)·N (seeded)")
    return False, "pmt.excess_noise_factor = 1: noiseless multiplication"


def _bandwidth(f: SceneFacts, c: BenchConfig):
    bw = c.pmt.bandwidth_hz
    if bw is None:
        return False, 'pmt.bandwidth_hz = "none": the detector is fast against every slot'
    tau_us = 1e6 / (2 * math.pi * bw)
    return True, (f"first-order low-pass {bw:g} Hz (τ = {tau_us:.2f} µs): each slot leaks "
                  "into the next")


def _digitizer(f: SceneFacts, c: BenchConfig):
    d = c.digitizer
    if d.bits is None:
        return False, 'digitizer.bits = "none": values stay photoelectrons (float)'
    return True, (f"{d.bits}-bit ADC over ±{d.input_range_v:g} V, {d.samples_per_slot} "
                  "sample(s) per slot, clipping flagged as saturated")


_RULES = {
    "optics_blur": _optics_blur, "optics_mapping": _optics_mapping, "lit_rows": _lit_rows,
    "inner_products": _inner_products, "contrast_leakage": _contrast,
    "clock_offset": _clock_offset, "trigger_jitter": _jitter,
    "transition_dark_time": _transition, "temporal_integration": _temporal,
    "photon_scaling": _photons, "background": _background, "shot_noise": _shot,
    "gain_noise": _gain, "detector_bandwidth": _bandwidth, "digitizer": _digitizer,
}


def _as_sequence(sequence_or_scene):
    """A Sequence from a Sequence, a Scene, a preset name or a path."""
    if isinstance(sequence_or_scene, SequenceLike):
        return sequence_or_scene
    from dmdbench.sequences import Scene, load_sequence, render

    if isinstance(sequence_or_scene, Scene):
        return render(sequence_or_scene)
    return load_sequence(sequence_or_scene)


def plan(sequence_or_scene, config: BenchConfig | str | None = None) -> EffectPlan:
    """The EffectPlan for a sequence (or a Scene, preset name or path) under a bench config (a
    BenchConfig, a preset name or a TOML path; None means ``ideal``)."""
    cfg = ideal_config() if config is None else load_config(config)
    facts = scene_facts(_as_sequence(sequence_or_scene))
    runs, skipped = [], []
    for name in STAGE_ORDER:
        active, text = _RULES[name](facts, cfg)
        (runs if active else skipped).append((name, text))
    return EffectPlan(tuple(runs), tuple(skipped), facts, cfg)
