"""The emulated two-DMD bench: one pass over the sequence (G), any number of timing scenarios.

Everything before the detector's noise is linear, so the bench computes G[k, p] = <frame k,
pattern p> once per (sequence, patterns) and reuses it for every pattern clock:

    I[n] = flux · Σ_k W[n, k] · G[k, p(n)]            (bench.pmt.ideal)

with W the exact ns overlaps of pattern slot n with projector frame k (contracts.timeline).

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

import weakref
from dataclasses import dataclass, field

import numpy as np
from dmdbench.bench.compute import InnerProducts
from dmdbench.bench.compute.inputs import prepare_patterns, weights_digest
from dmdbench.bench.compute.runs import RunInnerProducts
from dmdbench.bench.config import BenchConfig, ideal_config, load_config
from dmdbench.bench.effects import EffectPlan
from dmdbench.bench.effects import plan as plan_effects
from dmdbench.bench.effects.facts import row_facts
from dmdbench.bench.effects.integration import InnerProductStage
from dmdbench.bench.effects.pipeline import EffectPipeline
from dmdbench.bench.pattern_dmd.dmd import program_schedule
from dmdbench.bench.pmt import IdealPMT
from dmdbench.bench.pmt.sampling import sampled_light
from dmdbench.contracts.limits import STREAM_CHUNK_FRAMES
from dmdbench.contracts.timeline import Clock, overlap_weights, time_average
from dmdbench.sequences.measure import zero_one_planes

# G per (sequence object, patterns digest, backend); dropped with the sequence.
_INNER_CACHE: dict[int, dict] = {}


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

    sequence: object  # sequences.Sequence
    weights: np.ndarray
    backend: str = "opencl"
    pmt: IdealPMT = field(default_factory=IdealPMT)
    config: BenchConfig | None = None
    program: tuple | None = None  # DMD 2's display program ((plane, units), ...); None: each
    # plane once for one tick
    compute: str = "exact"  # "float32": G by the compensated float32 path (a device without
    # fp64), the emulator-fidelity option dmdbench tradeoff --fidelity weighs
    _device: str = field(default="", repr=False)
    _pipeline: EffectPipeline | None = field(default=None, repr=False)

    def __post_init__(self):
        if self.compute not in ("exact", "float32"):
            raise ValueError(f"EmulatedBench: compute must be 'exact' or 'float32', got "
                             f"{self.compute!r}")
        if self.config is not None and self.compute != "exact":
            raise ValueError("EmulatedBench: compute='float32' is an option of the ideal bench")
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
            self._pipeline = EffectPipeline(self.sequence, self.weights, self.backend, p,
                                            cache=_cached_inner(self.sequence))
        return self._pipeline

    @property
    def projector_clock(self) -> Clock:
        return Clock(int(self.sequence.frame_period_ns), 0)

    @property
    def duration_ns(self) -> int:
        return len(self.sequence) * int(self.sequence.frame_period_ns)

    @property
    def pattern_count(self) -> int:
        """Steps of one pass of the display program (slots per pass)."""
        return len(self.steps)

    @property
    def steps(self) -> tuple:
        if self.program is not None:
            return tuple(self.program)
        return tuple((q, 1) for q in range(int(self.weights.shape[0])))

    def inner_products(self) -> np.ndarray:
        """G (F, P), computed once per sequence and patterns (exact int64 for binary/uint8
        frames with integer patterns), shared by every bench built on the same pair. This is
        the ideal G whatever the config (the effects' G' lives in the plan's pipeline: static
        collapse, optics, leakage), over each frame's lit rows when the sequence has a bbox
        (bench.effects.facts.row_facts: exact, the other rows are dark), read chunk by chunk
        so a streamed sequence's frames never exist whole."""
        per_seq = _cached_inner(self.sequence)
        key = (weights_digest(self.weights), self.backend, self.compute)
        if key not in per_seq:
            if self.compute == "float32":
                engine = InnerProducts(self.weights.astype(np.float32), backend=self.backend,
                                       **({"fp64": False} if self.backend == "opencl" else {}))
                inner = InnerProductStage(engine).apply(self.sequence.frames,
                                                        self.sequence.packing)
                per_seq[key] = (inner, engine.device)
            else:
                per_seq[key] = self._exact_inner_products()
        inner, self._device = per_seq[key]
        return inner

    def _exact_inner_products(self) -> tuple[np.ndarray, str]:
        """(G, device): from the frames' row runs when the renderer gives them (exact
        integers, the cost of the rows: summed on the device from the object's pose,
        sequences.raster, or from the runs on the host, bench.compute.runs), else with the
        engine over each chunk's lit rows (bench.effects.facts.row_facts, from the bbox)."""
        frames = self.sequence.frames
        device = row_runs_device(self.sequence, self.weights, self.backend)
        if device == RASTER_DEVICE:
            return frames.lit_sums(np.asarray(self.weights, dtype=np.int64)), device
        if device == WORDS_DEVICE:  # a file decoded once, kept as lit words
            return frames.word_sums(self.weights), WORDS_DEVICE
        if device is not None:
            row_runs, runs = frames.row_runs, RunInnerProducts(prepare_patterns(self.weights))
            n = len(frames)
            parts = [runs(row_runs(k0, min(k0 + STREAM_CHUNK_FRAMES, n)))
                     for k0 in range(0, n, STREAM_CHUNK_FRAMES)]
            return np.concatenate(parts), runs.device
        engine = InnerProducts(self.weights, backend=self.backend)
        groups, _ = row_facts(self.sequence, len(self.sequence))
        return (InnerProductStage(engine).apply(frames, self.sequence.packing, groups),
                engine.device)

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
        return program_schedule(self.steps, pattern_clock, 0, self.duration_ns)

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
            gated = gate_windows(schedule, gate_delay_ns)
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
            return Acquisition(schedule, values[:, 0].copy(),
                               self.pass_truth(schedule) if truth else None,
                               clipped[:, 0].copy(), intensities_off=values[:, 1].copy(),
                               saturated_off=clipped[:, 1].copy())
        else:
            self._refuse_program_with_config()
            schedule, intensities, saturated = self._effects().acquire(pattern_clock, rng,
                                                                       gate_delay_ns)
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
            schedule = self._effects().schedule(pattern_clock, rng)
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
        if self.steps != default:
            raise ValueError(f"the bench config {self.config.name!r} acts on one uniform "
                             "pattern clock showing each plane once: display programs that "
                             "hold a plane for several ticks (bit-planes) run on the ideal "
                             "bench only")


RASTER_DEVICE = "OpenCL (row spans from the pose)"
WORDS_DEVICE = "numpy (a file's lit words, popcount)"


def row_runs_device(sequence, weights, backend: str) -> str | None:
    """What computes the exact G of ``sequence`` against ``weights`` without an engine over
    the frames: from its row runs, RASTER_DEVICE (the renderer's sums on the OpenCL device,
    sequences.raster) on the opencl backend, "numpy (row runs)" (bench.compute.runs)
    otherwise; from a file's kept lit words against 0/1 planes, WORDS_DEVICE (popcount on
    the host, sequences.measure.word_sums); None otherwise (an engine over the frames, the
    backend's device). The run file's compute_device is this (bench.instruments.world)."""
    if not uses_row_runs(sequence, weights):
        words = getattr(getattr(sequence, "frames", None), "word_sums", None)
        return WORDS_DEVICE if words is not None and zero_one_planes(weights) else None
    if backend == "opencl" and getattr(sequence.frames, "lit_sums", None) is not None:
        return RASTER_DEVICE
    return RunInnerProducts.device


def uses_row_runs(sequence, weights) -> bool:
    """True when the exact G of ``sequence`` against ``weights`` comes from its frames' row
    runs (a renderer that knows them, binary or integer patterns: bench.compute.runs), not
    from an engine over the frames."""
    if getattr(getattr(sequence, "frames", None), "row_runs", None) is None:
        return False
    w = np.asarray(weights)
    return w.dtype == bool or np.issubdtype(w.dtype, np.integer)


def gate_windows(schedule: np.ndarray, gate_delay_ns: int) -> np.ndarray:
    """The schedule with each slot's start moved ``gate_delay_ns`` later: the windows a gated
    integrator sums. The delay must be shorter than every slot (ValueError names the first
    slot it is not)."""
    s = np.asarray(schedule, dtype=np.int64)
    d = int(gate_delay_ns)
    if d == 0:
        return s
    if d < 0:
        raise ValueError(f"gate_delay_ns must be >= 0, got {d}")
    short = (s[:, 1] - s[:, 0]) <= d
    if np.any(short):
        n = int(np.argmax(short))
        raise ValueError(f"gate delay {d} ns is not shorter than slot {n} "
                         f"({s[n, 1] - s[n, 0]} ns): the gate would never open")
    out = s.copy()
    out[:, 0] += d
    return out


def clocks_only(config: BenchConfig) -> bool:
    """True when the config is ideal but for its [clocks] (DMD 2's phase, drift and trigger
    jitter): the schedule changes, the detector stays ideal."""
    from dataclasses import replace

    ideal = load_config("ideal")
    return replace(config, name=ideal.name, description=ideal.description,
                   clocks=ideal.clocks) == ideal


def _cached_inner(sequence) -> dict:
    """The G cache of one sequence object, dropped when the sequence is garbage-collected."""
    key = id(sequence)
    if key not in _INNER_CACHE:
        _INNER_CACHE[key] = {}
        weakref.finalize(sequence, _INNER_CACHE.pop, key, None)
    return _INNER_CACHE[key]
