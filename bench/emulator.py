"""The emulated two-DMD bench: one pass over the sequence (G), any number of timing scenarios.

Everything before the detector's noise is linear, so the bench computes G[k, p] = <frame k,
pattern p> once per (sequence, patterns) and reuses it for every pattern clock:

    I[n] = flux · Σ_k W[n, k] · G[k, p(n)]            (bench.pmt.ideal)

with W the exact ns overlaps of pattern slot n with projector frame k (contracts.timeline).
How G is computed is a named method (bench.g_methods; ``method="auto"``: the fastest exact one
that can), and G is kept on the sequence object.

With a ``config`` (bench.config.BenchConfig), the bench runs exactly the effect stages that
bench.effects.plan(sequence, config) lists (optics, contrast leakage, clock drift and jitter,
transition dark time, photons, background, noise, bandwidth, digitizer) and nothing else; a
static scene collapses the sum over frames, and a known bbox restricts G to the lit rows.
With config None or ``ideal`` the results are bit for bit those of the plain bench.

DMD 2 shows its planes by a display program (bench.pattern_dmd: steps of (plane, units of the
pattern clock's tick)); the default shows each plane once for one tick. Every step is one slot
of the schedule, ``[start_ns, end_ns, plane_index]``. ``acquire`` gives one value per slot (the
detector's gated integrator); ``acquire_sampled`` the detector's samples of a fixed period,
each the exact light integral over its interval (bench.pmt.sampling).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from dmdbench.bench.compute.inputs import weights_digest
from dmdbench.bench.config import BenchConfig, ideal_config, load_config
from dmdbench.bench.effects import EffectPlan
from dmdbench.bench.effects import plan as plan_effects
from dmdbench.bench.effects.pipeline import EffectPipeline, gate_windows
from dmdbench.bench.g_methods import (
    METHODS,
    check_method_name,
    g_cache,
    validate_method,
)
from dmdbench.bench.pattern_dmd.dmd import program_schedule
from dmdbench.bench.pmt import IdealPMT
from dmdbench.bench.pmt.sampling import sampled_light
from dmdbench.contracts.timeline import Clock, overlap_weights, time_average
from dmdbench.sequences.protocol import SequenceLike

__all__ = ["Acquisition", "EmulatedBench", "clocks_only"]


@dataclass
class Acquisition:
    """What the bench produced for one pattern clock (before any controller processing)."""

    schedule: np.ndarray  # (n, 3) int64 [start_ns, end_ns, pattern_index]
    intensities: np.ndarray  # (n,) float64
    truth: np.ndarray | None  # (n // S, 2) true centroid over each pass's window, when asked
    # for (``acquire(..., truth=True)``): the instruments never compute it, the controller does,
    # once, from the slot times it observes
    saturated: np.ndarray | None = None  # (n,) bool, slots the digitizer clipped; all False
    t_ns: np.ndarray | None = None  # sampled mode: (m,) start of each detector sample
    intensities_off: np.ndarray | None = None  # (n,) the off-state detector's reading of each
    # slot (a bench config with [pmt_off]); None: no second detector
    saturated_off: np.ndarray | None = None  # (n,) bool, its digitizer clipped the slot

    def __post_init__(self):
        if self.saturated is None:
            self.saturated = np.zeros(len(self.intensities), dtype=bool)


@dataclass
class EmulatedBench:
    """Scene projector (DMD 1) → pattern DMD (DMD 2) → ideal PMT, in-process.

    ``weights`` are the patterns DMD 2 shows: (P, 768, 1024) 0/1 binary (as on the real DMD),
    or integer grey weights (the ideal, undithered patterns of a PatternSet). ``config`` adds
    the bench physics (then ``pmt`` must stay the default: the config describes the detector).
    """

    sequence: SequenceLike
    weights: np.ndarray
    backend: str = "opencl"
    pmt: IdealPMT = field(default_factory=IdealPMT)
    config: BenchConfig | None = None
    program: tuple | None = None  # DMD 2's display program ((plane, units), ...); None: each
    # plane once for one tick
    method: str = "auto"  # how G is computed: "auto" or a name of bench.g_methods.METHODS
    # ("float32": the compensated float32 path of a device without fp64, the emulator-fidelity
    # option dmdbench tradeoff --fidelity weighs)
    _device: str = field(default="", repr=False)
    _method_used: str = field(default="", repr=False)
    _pipeline: EffectPipeline | None = field(default=None, repr=False)

    def __post_init__(self):
        check_method_name(self.method)
        if self.config is not None and self.method == "float32":
            raise ValueError("EmulatedBench: method='float32' is an option of the ideal bench")
        if self.config is not None:
            self.config = load_config(self.config)
            if self.pmt != IdealPMT():
                raise ValueError("EmulatedBench: give either config (the bench physics, detector "
                                 "included) or a custom pmt, not both")

    @property
    def plan(self) -> EffectPlan:
        """The effect stages this bench runs and why (``ideal`` when there is no config)."""
        return self._effects().plan

    def _effects(self) -> EffectPipeline:
        if self._pipeline is None:
            p = plan_effects(self.sequence, self.config or ideal_config())
            order = self._plane_order()
            weights = self.weights if order is None else np.asarray(self.weights)[order]
            self._pipeline = EffectPipeline(self.sequence, weights, self.backend, p,
                                            cache=g_cache(self.sequence))
        return self._pipeline

    def _plane_order(self) -> np.ndarray | None:
        """The planes in the order the program shows them, when it shows each plane once for
        one tick in another order than theirs (moments2's symmetric pass); None otherwise. The
        effect pipeline, which shows plane s in slot s, is given the planes in that order."""
        planes = [q for q, _units in self.shown_program]
        if (all(units == 1 for _q, units in self.shown_program)
                and sorted(planes) == list(range(int(self.weights.shape[0])))
                and planes != sorted(planes)):
            return np.asarray(planes, dtype=np.int64)
        return None

    def _effects_schedule(self, schedule: np.ndarray) -> np.ndarray:
        """The effect pipeline's schedule with each slot's plane as the program names it."""
        order = self._plane_order()
        if order is None:
            return schedule
        out = np.array(schedule, copy=True)
        out[:, 2] = order[out[:, 2]]
        return out

    @property
    def projector_clock(self) -> Clock:
        return Clock(int(self.sequence.frame_period_ns), 0)

    @property
    def duration_ns(self) -> int:
        return len(self.sequence) * int(self.sequence.frame_period_ns)

    @property
    def pattern_count(self) -> int:
        """Steps of one pass of the display program (slots per pass)."""
        return len(self.shown_program)

    @property
    def shown_program(self) -> tuple:
        if self.program is not None:
            return tuple(self.program)
        return tuple((q, 1) for q in range(int(self.weights.shape[0])))

    def inner_products(self) -> np.ndarray:
        """G (F, P), computed once per sequence and patterns (exact int64 for binary/uint8
        frames with integer patterns) by ``method`` (bench.g_methods: ``auto`` takes the
        fastest exact one), shared by every bench built on the same pair and kept on the
        sequence. This is the ideal G whatever the config (the effects' G' lives in the plan's
        pipeline: static collapse, optics, leakage); the engine reads the frames chunk by
        chunk over their lit rows, so a streamed sequence's frames never exist whole."""
        method = self.g_method
        per_seq = g_cache(self.sequence)
        key = (weights_digest(self.weights), self.backend, method)
        if key not in per_seq:
            per_seq[key] = METHODS[method].compute(self.sequence, self.weights, self.backend)
        inner, self._device = per_seq[key]
        return inner

    @property
    def g_method(self) -> str:
        """The name of the method that computes G (``method``, with ``auto`` resolved)."""
        if not self._method_used:
            self._method_used = validate_method(self.method, self.sequence, self.weights,
                                                self.backend)
        return self._method_used

    @property
    def device(self) -> str:
        if self.config is not None:
            effects = self._effects()
            effects.inner_products()
            return effects.device
        self.inner_products()
        return self._device

    def schedule(self, pattern_clock: Clock) -> np.ndarray:
        """Every whole pass of the display program inside the sequence, on ``pattern_clock``."""
        return program_schedule(self.shown_program, pattern_clock, 0, self.duration_ns)

    def acquire(self, pattern_clock: Clock, rng: np.random.Generator | None = None, *,
                truth: bool = True, gate_delay_ns: int = 0) -> Acquisition:
        """Slot intensities of every whole pass of the patterns inside the sequence.

        With a config, the schedule is the slots as they happened on the projector's time axis
        (clock offset and jitter included) and ``rng`` must be a seeded Generator when the plan
        has random stages. ``gate_delay_ns`` D: each slot's value is the detector's output
        integrated over [start + D, end) only (gated integration; D shorter than every slot);
        the schedule stays the slots as triggered."""
        frames, n_frames = self.projector_clock, len(self.sequence)
        if self.config is None:
            schedule = self.schedule(pattern_clock)
            gated = gate_windows(schedule, gate_delay_ns, refuse_short=True)
            w = overlap_weights(gated[:, 0], gated[:, 1], frames, n_frames)
            intensities = self.pmt.intensities(w, self.inner_products(), schedule[:, 2],
                                               gated, rng)
            saturated = self.pmt.saturated(intensities)
        elif self.config.pmt_off is not None:  # a second detector: two channels
            self._refuse_program_with_config()
            if gate_delay_ns:
                raise ValueError("EmulatedBench: the off-state detector ([pmt_off]) integrates "
                                 "whole slots; use gate_delay_ns=0 or a config without it")
            schedule, values, clipped = self._effects().acquire_channels(pattern_clock, rng)
            schedule = self._effects_schedule(schedule)
            return Acquisition(schedule, values[:, 0].copy(),
                               self.pass_truth(schedule) if truth else None,
                               clipped[:, 0].copy(), intensities_off=values[:, 1].copy(),
                               saturated_off=clipped[:, 1].copy())
        else:
            self._refuse_program_with_config()
            schedule, intensities, saturated = self._effects().acquire(pattern_clock, rng,
                                                                       gate_delay_ns)
            schedule = self._effects_schedule(schedule)
        return Acquisition(schedule, intensities, self.pass_truth(schedule) if truth else None,
                           saturated)

    def acquire_sampled(self, pattern_clock: Clock, sample_period_ns: int,
                        rng: np.random.Generator | None = None) -> Acquisition:
        """The detector sampled every ``sample_period_ns`` from the first slot's start until
        the last slot's end is covered: ``intensities`` and ``t_ns`` per sample, ``schedule``
        per slot (ideal bench only: a bench config models its detector per slot)."""
        if self.config is not None and not clocks_only(self.config):
            raise ValueError("EmulatedBench: a bench config models the detector per slot; "
                             "sampled acquisition is for the ideal bench (or one whose only "
                             "effects are DMD 2's clock)")
        if self.config is None:
            schedule = self.schedule(pattern_clock)
        else:  # the config's clock stages, with the same draws as its per-slot path
            self._refuse_program_with_config()
            schedule = self._effects_schedule(self._effects().schedule(pattern_clock, rng))
        frames = self.projector_clock
        w = overlap_weights(schedule[:, 0], schedule[:, 1], frames, len(self.sequence))
        t_ns, light = sampled_light(schedule, w, self.inner_products(), frames,
                                    sample_period_ns)
        values = self.pmt.sample_values(light, schedule, t_ns, sample_period_ns, rng)
        return Acquisition(schedule, values, None, self.pmt.saturated(values), t_ns)

    def pass_truth(self, schedule: np.ndarray) -> np.ndarray:
        """The true centroid averaged over each pass's window [start of step 0, end of the
        last step), exact ns overlaps with the projector's frames."""
        windows = schedule.reshape(-1, self.pattern_count, 3)
        w_pass = overlap_weights(windows[:, 0, 0], windows[:, -1, 1], self.projector_clock,
                                 len(self.sequence))
        return time_average(self.sequence.truth_centroid_grid, w_pass)

    def _refuse_program_with_config(self) -> None:
        default = tuple((q, 1) for q in range(int(self.weights.shape[0])))
        if self.shown_program != default and self._plane_order() is None:
            raise ValueError(f"the bench config {self.config.name!r} acts on one uniform "
                             "pattern clock showing each plane once: display programs that "
                             "hold a plane for several ticks (bit-planes) run on the ideal "
                             "bench only")


def clocks_only(config: BenchConfig) -> bool:
    """True when the config is ideal but for its [clocks] (DMD 2's phase, drift and trigger
    jitter): the schedule changes, the detector stays ideal."""
    from dataclasses import replace

    ideal = load_config("ideal")
    return replace(config, name=ideal.name, description=ideal.description,
                   clocks=ideal.clocks) == ideal
