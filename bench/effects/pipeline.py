"""Runs an EffectPlan: builds one stage object per planned stage and calls exactly those.

Data flow (each step only when planned; see bench.effects.planner.STAGE_ORDER):

    patterns ─ optics_blur ─ optics_mapping ─┐            (once per sequence, cached)
    frames ── lit_rows ─ inner_products ─────┴─ contrast_leakage ─→ G
    pattern clock ─ clock_offset ─ trigger_jitter ─→ schedule ─ transition_dark_time ─→ W
    temporal_integration (or the static collapse) ─→ S = ΣW·G
    ─ photon_scaling ─ background ─ shot_noise ─ gain_noise ─ detector_bandwidth ─ digitizer
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from dmdbench.bench.compute import InnerProducts
from dmdbench.bench.compute.inputs import weights_digest
from dmdbench.bench.config import BenchConfig
from dmdbench.bench.effects.contrast import ContrastLeakage
from dmdbench.bench.effects.integration import (
    InnerProductStage,
    LitRows,
    TemporalIntegration,
    static_slot_sums,
)
from dmdbench.bench.effects.planner import RANDOM_STAGES, EffectPlan
from dmdbench.bench.effects.timing import ClockOffset, TransitionDarkTime, TriggerJitter
from dmdbench.bench.optics import AffineMapping, ProjectionBlur
from dmdbench.bench.pattern_dmd import pattern_schedule
from dmdbench.bench.pmt import stages as pmt
from dmdbench.contracts import geometry as geo
from dmdbench.contracts.patterns.moments import place_on_dmd
from dmdbench.contracts.timeline import Clock, overlap_weights

DETECTOR_CHAIN = ("photon_scaling", "background", "shot_noise", "gain_noise",
                  "detector_bandwidth", "digitizer")


def _inv(ratio: float) -> float:
    return 0.0 if math.isinf(ratio) else 1.0 / ratio


def frame_full_level(packing: str) -> float:
    """The level of a fully lit DMD 1 mirror: 1 for binary frames, 255 for uint8."""
    return 1.0 if packing == "alp_binary_topdown" else 255.0


def _detector_stages(c: BenchConfig, packing: str) -> dict:
    flux = c.light.flux_pe_per_mirror_us
    return {
        "photon_scaling": lambda: pmt.PhotonScaling(flux / 1000.0, c.light.collection_efficiency,
                                                    frame_full_level(packing)),
        "background": lambda: pmt.Background(c.light.ambient_background_pe_per_us / 1000.0,
                                             c.pmt.dark_count_rate_hz * 1e-9),
        "shot_noise": pmt.ShotNoise,
        "gain_noise": lambda: pmt.GainNoise(c.pmt.excess_noise_factor),
        "detector_bandwidth": lambda: pmt.FirstOrderLowPass(c.pmt.bandwidth_hz),
        "digitizer": lambda: pmt.Digitizer(c.digitizer.bits, c.digitizer.input_range_v,
                                           c.digitizer.samples_per_slot, c.pmt.gain_e_per_pe,
                                           c.pmt.transimpedance_v_per_a),
    }


def build_stages(plan: EffectPlan, packing: str) -> dict:
    """{name: stage object} for the planned stages that are objects of their own."""
    c = plan.config
    makers = {
        "optics_blur": lambda: ProjectionBlur(c.optics.blur_sigma_mirrors),
        "optics_mapping": lambda: AffineMapping(c.optics.scale, c.optics.rotation_deg,
                                                tuple(c.optics.offset_mirrors)),
        "lit_rows": lambda: LitRows(plan.facts.row_groups),
        "clock_offset": lambda: ClockOffset(c.clocks.phase_ns, c.clocks.drift_ppm),
        "trigger_jitter": lambda: TriggerJitter(c.clocks.trigger_jitter_ns_rms),
        "transition_dark_time": lambda: TransitionDarkTime(c.pattern_dmd.transition_ns),
        "temporal_integration": TemporalIntegration,
        **_detector_stages(c, packing),
    }
    return {name: makers[name]() for name in plan.names if name in makers}


@dataclass
class EffectPipeline:
    """The bench with effects: G once (cached per sequence), then per pattern clock the
    schedule, W, the light integral and the detector chain."""

    sequence: object
    weights: np.ndarray
    backend: str
    plan: EffectPlan
    cache: dict = field(default_factory=dict)
    device: str = ""

    def __post_init__(self):
        self.stages = build_stages(self.plan, self.sequence.packing)
        self._field: EffectPipeline | None = None  # the field plane's pipeline (off path)

    # -- patterns and G ------------------------------------------------------------------------

    def effective_patterns(self) -> np.ndarray:
        """The patterns as DMD 1 sees them (Oᵀ p), plus the all-on DMD 2 when leakage runs."""
        p = self.weights
        if self.plan.runs("contrast_leakage"):
            ones = np.ones((1,) + p.shape[1:], dtype=np.uint8)
            p = np.concatenate([np.asarray(p, dtype=np.result_type(p.dtype, np.uint8)), ones])
        for name in ("optics_blur", "optics_mapping"):
            if name in self.stages:
                p = self.stages[name].apply(p)
        return p

    def inner_products(self) -> np.ndarray:
        """G' (F, P), or (1, P) for a static scene; G cached by the patterns and the optics."""
        o = self.plan.config.optics
        key = ("effects", weights_digest(self.weights), self.backend, self.plan.facts.static,
               self.plan.runs("contrast_leakage"), self.plan.runs("optics_blur"),
               self.plan.runs("optics_mapping"), o.blur_sigma_mirrors, o.scale,
               o.rotation_deg, tuple(o.offset_mirrors))
        if key not in self.cache:
            self.cache[key] = self._compute_inner()
        inner, self.device, sums = self.cache[key]
        if not self.plan.runs("contrast_leakage"):
            return inner
        return self._leakage(sums).apply(inner)

    def _compute_inner(self) -> tuple[np.ndarray, str, np.ndarray]:
        """(G over the effective patterns, device, Σ of each effective pattern)."""
        patterns = self.effective_patterns()
        engine = InnerProducts(patterns, backend=self.backend)
        n = 1 if self.plan.facts.static else len(self.sequence)
        groups = self.stages["lit_rows"].apply(n) if "lit_rows" in self.stages else None
        frames = self.sequence.frames
        inner = InnerProductStage(engine).apply(frames[:n] if n < len(frames) else frames,
                                                self.sequence.packing, groups)
        sums = patterns.reshape(len(patterns), -1).sum(axis=1, dtype=np.float64)
        return inner, engine.device, sums

    def _leakage(self, sums: np.ndarray) -> ContrastLeakage:
        if "contrast_leakage" not in self.stages:
            c = self.plan.config
            w = np.asarray(self.weights)
            full_on = w.reshape(len(w), -1).max(axis=1).astype(np.float64)
            self.stages["contrast_leakage"] = ContrastLeakage(
                _inv(c.projector.contrast_ratio), _inv(c.pattern_dmd.contrast_ratio),
                frame_full_level(self.sequence.packing), full_on, sums[:-1], float(sums[-1]))
        return self.stages["contrast_leakage"]

    # -- one acquisition ----------------------------------------------------------------------

    def schedule(self, pattern_clock: Clock, rng) -> np.ndarray:
        """The slots as they happen on the projector's time axis."""
        p, duration = int(self.weights.shape[0]), self.sequence.duration_ns
        if "clock_offset" in self.stages:
            sched = self.stages["clock_offset"].apply(p, pattern_clock, 0, duration)
        else:
            sched = pattern_schedule(p, pattern_clock, 0, duration)
        if "trigger_jitter" in self.stages:
            sched = self.stages["trigger_jitter"].apply(sched, rng)
        return sched

    def light_sums(self, schedule: np.ndarray) -> np.ndarray:
        """S[n] = Σ_k W[n, k]·G'[k, p(n)] over each slot's light window."""
        start, end = schedule[:, 0], schedule[:, 1]
        if "transition_dark_time" in self.stages:
            start, end = self.stages["transition_dark_time"].apply(schedule)
        return self.window_sums(start, end, schedule[:, 2])

    def window_sums(self, start: np.ndarray, end: np.ndarray, plane: np.ndarray
                    ) -> np.ndarray:
        """Σ_k W[n, k]·G'[k, plane[n]] over the windows [start, end) (empty ones give 0: a
        gate that opens inside DMD 2's transition has no light before it)."""
        start, end = np.asarray(start, np.int64), np.asarray(end, np.int64)
        lit = end > start
        out = np.zeros(len(start))
        if not lit.any():
            return out
        frames = Clock(int(self.sequence.frame_period_ns), 0)
        w = overlap_weights(start[lit], end[lit], frames, len(self.sequence))
        inner = self.inner_products()
        if "temporal_integration" in self.stages:
            out[lit] = self.stages["temporal_integration"].apply(w, inner, plane[lit])
        else:
            out[lit] = static_slot_sums(w, inner, plane[lit])
        return out

    def detect(self, sums: np.ndarray, schedule: np.ndarray, rng):
        """(values, saturated) of the detector chain."""
        values = sums.astype(np.float64)
        saturated = np.zeros(len(values), dtype=bool)
        for name in DETECTOR_CHAIN:
            stage = self.stages.get(name)
            if stage is None:
                continue
            if name == "digitizer":
                saturated = stage.saturated(values, schedule)
            values = stage.apply(values, schedule, rng)
        return values, saturated

    def gated_detect(self, schedule: np.ndarray, gate_delay_ns: int, rng):
        """(values, saturated) of a gated integrator: slot n = [s, e) is split at s + D into
        its settling part [s, s + D) and its gate [s + D, e), each with its own light
        (after the transition dark time) and its own photon counts; the detector's response
        runs over both parts back to back, so the settling part's light reaches the gate
        through the bandwidth, and only the gate's output is kept and digitized:

            Y_n = ∫_{s+D}^{e} y dt,   y the detector's output (τ·y' = u − y)

        The noise of a part is that of its own photons (Poisson, then gain), so the gate's
        value is as noisy as the light it kept. (D = 0 is ``detect``, one draw per slot.)

        A gate inside DMD 2's transition (D <= t_tr) sees what the detector sees then: no
        light before the gate (the mirrors are dark), the slot's whole light [s + t_tr, e)
        in it. The controller refuses D >= the pattern period before any work; a slot that
        trigger jitter made shorter than D keeps its last ns as the gate (the gate opens at
        most 1 ns before the next trigger), so a gate up to the period less 1 ns runs."""
        gate = gate_windows(schedule, gate_delay_ns)
        lit = schedule[:, 0]
        if "transition_dark_time" in self.stages:
            lit, _ = self.stages["transition_dark_time"].apply(schedule)
        split = np.maximum(gate[:, 0], lit)
        pre = self.window_sums(np.minimum(lit, gate[:, 0]), gate[:, 0], schedule[:, 2])
        inside = self.window_sums(split, gate[:, 1], schedule[:, 2])
        parts = np.empty((2 * len(schedule), 3), dtype=np.int64)
        parts[0::2] = np.stack([schedule[:, 0], gate[:, 0], schedule[:, 2]], axis=1)
        parts[1::2] = gate
        values = np.empty(2 * len(schedule))
        values[0::2], values[1::2] = pre, inside
        for name in DETECTOR_CHAIN[:-1]:
            if name in self.stages:
                values = self.stages[name].apply(values, parts, rng)
        values = values[1::2]
        saturated = np.zeros(len(values), dtype=bool)
        if "digitizer" in self.stages:
            saturated = self.stages["digitizer"].saturated(values, gate)
            values = self.stages["digitizer"].apply(values, gate, rng)
        return values, saturated

    # -- the off-state path: a second detector ([pmt_off]) --------------------------------

    def off_state_sums(self, schedule: np.ndarray, on_sums: np.ndarray) -> np.ndarray:
        """The light DMD 2 sends to its off-state path in each slot, on the field: the
        frames' light times (top_p − pattern p), top_p the plane's largest weight (1 for a
        binary plane), so S_off[n] = top_p·S_field[n] − S[n]: linear in G, so exact in the
        same integers (G_off = top·G_field − G_p) and through every stage of G (optics,
        leakage) alike. S_field comes from one extra plane, the field's mirrors all on, with
        its own G cached beside the patterns'."""
        if self._field is None:
            field_plane = place_on_dmd(np.ones((geo.FIELD_ROWS, geo.FIELD_COLS), np.uint8),
                                       np.uint8)[None]
            self._field = EffectPipeline(self.sequence, field_plane, self.backend, self.plan,
                                         self.cache)
        start, end = schedule[:, 0], schedule[:, 1]
        if "transition_dark_time" in self.stages:
            start, end = self.stages["transition_dark_time"].apply(schedule)
        field_sums = self._field.window_sums(start, end, np.zeros(len(schedule), np.int64))
        w = np.asarray(self.weights)
        top = w.reshape(len(w), -1).max(axis=1)[schedule[:, 2]]
        off = top * field_sums - on_sums
        return np.clip(off, 0, None) if off.dtype.kind == "f" else off  # blur's rounding

    def detect_off(self, off_sums: np.ndarray, schedule: np.ndarray, rng):
        """(values, saturated) of the off-state detector ([pmt_off]): the chain of
        ``detect`` with the off path's collection efficiency, PMT and dark counts (the
        stray light and the digitizer shared), each stage where that detector has it."""
        c, off = self.plan.config, self.plan.config.pmt_off
        flux = c.light.flux_pe_per_mirror_us
        values = np.asarray(off_sums, dtype=np.float64)
        saturated = np.zeros(len(values), dtype=bool)
        stages = []
        if flux is not None:
            stages += [pmt.PhotonScaling(flux / 1000.0, off.collection_efficiency,
                                         frame_full_level(self.sequence.packing)),
                       pmt.Background(c.light.ambient_background_pe_per_us / 1000.0,
                                      off.dark_count_rate_hz * 1e-9),
                       pmt.ShotNoise(), pmt.GainNoise(off.excess_noise_factor)]
        if off.bandwidth_hz is not None:
            stages.append(pmt.FirstOrderLowPass(off.bandwidth_hz))
        for stage in stages:
            values = stage.apply(values, schedule, rng)
        if c.digitizer.bits is not None:
            adc = pmt.Digitizer(c.digitizer.bits, c.digitizer.input_range_v,
                                c.digitizer.samples_per_slot, off.gain_e_per_pe,
                                off.transimpedance_v_per_a)
            saturated = adc.saturated(values, schedule)
            values = adc.apply(values, schedule, rng)
        return values, saturated

    def acquire_channels(self, pattern_clock: Clock, rng):
        """(schedule, values (n, 2), saturated (n, 2)) of one run with the second detector:
        channel 0 exactly ``acquire``'s (drawn first, so the same seed gives it bit for bit),
        channel 1 the off-state path's (``off_state_sums``, ``detect_off``)."""
        if self.plan.random and not isinstance(rng, np.random.Generator):
            raise ValueError(f"the bench config {self.plan.config.name!r} plans random stages:"
                             " pass rng=numpy.random.default_rng(seed)")
        schedule = self.schedule(pattern_clock, rng)
        sums = self.light_sums(schedule)
        values, saturated = self.detect(sums, schedule, rng)
        off, off_saturated = self.detect_off(self.off_state_sums(schedule, sums), schedule, rng)
        return (schedule, np.stack([values, off], axis=1),
                np.stack([saturated, off_saturated], axis=1))

    def acquire(self, pattern_clock: Clock, rng, gate_delay_ns: int = 0):
        """(schedule, values, saturated) of one run on ``pattern_clock``; a gate delay > 0
        integrates each slot from that delay after its trigger (``gated_detect``)."""
        if self.plan.random and not isinstance(rng, np.random.Generator):
            random = [n for n in self.plan.names if n in RANDOM_STAGES]
            raise ValueError(f"the bench config {self.plan.config.name!r} plans random stages "
                             f"({', '.join(random)}): pass rng=numpy.random.default_rng(seed)")
        schedule = self.schedule(pattern_clock, rng)
        if gate_delay_ns:
            values, saturated = self.gated_detect(schedule, gate_delay_ns, rng)
        else:
            values, saturated = self.detect(self.light_sums(schedule), schedule, rng)
        return schedule, values, saturated


def gate_windows(schedule: np.ndarray, gate_delay_ns: int, *,
                 refuse_short: bool = False) -> np.ndarray:
    """The windows a gated integrator sums: each slot [s, e) as [s + D, e).

    Parameters
    ----------
    schedule : (n, 3) int array
        The slots ``[start_ns, end_ns, plane]``.
    gate_delay_ns : int
        D, the gate's delay after each trigger; >= 0.
    refuse_short : bool
        What to do with a slot no longer than D. False (the effect pipeline's, where trigger
        jitter can shorten a slot): keep its last ns as the gate, [e - 1, e). True (the ideal
        bench's, whose slots are as programmed): refuse it.

    Returns
    -------
    (n, 3) int64 array
        The gates, plane column unchanged; for D > 0 never an empty or reversed window.

    Raises
    ------
    ValueError
        D < 0, or with ``refuse_short`` a slot no longer than D (naming the first one).
    """
    s = np.asarray(schedule, dtype=np.int64)
    d = int(gate_delay_ns)
    if d < 0:
        raise ValueError(f"gate_delay_ns must be >= 0, got {d}")
    if d == 0:  # no gate: the slots themselves, even an empty one
        return s.copy()
    short = (s[:, 1] - s[:, 0]) <= d
    if refuse_short and np.any(short):
        n = int(np.argmax(short))
        raise ValueError(f"gate delay {d} ns is not shorter than slot {n} "
                         f"({s[n, 1] - s[n, 0]} ns): the gate would never open")
    out = s.copy()
    out[:, 0] = np.minimum(s[:, 0] + d, s[:, 1] - 1)
    return out
