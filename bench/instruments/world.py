"""The physics behind the emulated instruments: one object the three devices share.

``EmulatedWorld`` holds what each instrument was told (the projector's frames and clock, the
pattern DMD's patterns and program, the detector's setup) and, once the detector is armed and
both DMDs play, has the run computed (bench.instruments.acquisition, on
``bench.emulator.EmulatedBench``) and hands its samples out (``fetch_at``):

    I[n] = gain · Σ_k W[n, k] · G[k, p(n)]      (per-slot mode, then any detector stages)

on the pattern clock Clock(pattern_period_ns, pattern_phase_ns − projector_phase_ns): the
projector's time axis has t = 0 at the start of frame 0, so only the difference of the two
phases matters. The run covers every whole pass inside one play of the sequence (``loop`` is
held and read back, but a run never wraps).

Notes
-----
The bench's physics is a ``bench.config.BenchConfig`` (``config``, default ``ideal``): the run
is then ``EmulatedBench(..., config=config).acquire(clock, rng)``, the effect stages
bench.effects.plan lists. A config models the detector per slot: sampled mode and custom
``stages`` (``bench.pmt.ideal.DetectorStage``, run in order on the values) are for the ideal
config, or, for sampled mode, one that is ideal but for its ``[clocks]``. Random effects draw
from the world's seeded Generator (``seed``), which advances run after run: the first run of a
world with seed s equals ``EmulatedBench(config=...).acquire(clock, default_rng(s))`` bit for
bit. Served on links (bench.serve, ``lock``), the run is computed with the instruments' shared
lock released. Faults for tests of the firmware: ``world.faults`` (acquisition.Faults).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from dmdbench.bench.config import BenchConfig, check_run_timing, ideal_config, load_config
from dmdbench.bench.emulator import EmulatedBench, clocks_only
from dmdbench.bench.g_methods import row_runs_device
from dmdbench.bench.instruments.acquisition import (
    Faults,
    Run,
    check_run_size,
    computed_unlocked,
    empty_block,
    per_slot_run,
    sampled_run,
)
from dmdbench.bench.pattern_dmd import PatternDMDModel
from dmdbench.bench.pmt.device import PMTDevice
from dmdbench.bench.pmt.ideal import IdealPMT
from dmdbench.bench.scene_projector import SceneProjector
from dmdbench.contracts.ports import HardwareError, SampleBlock
from dmdbench.contracts.protocol.client import DeviceTimeout
from dmdbench.contracts.timeline import Clock

__all__ = ["EmulatedWorld", "Faults", "Run"]


@dataclass
class EmulatedWorld:
    """The shared model of the bench (see the module docstring). ``backend`` picks the G
    engine ("opencl" or "numpy": both exact); ``seed`` seeds ``rng`` unless one is given;
    ``config`` is the bench's physics (a BenchConfig, a preset name or a TOML path; None:
    ``ideal``)."""

    backend: str = "opencl"
    stages: list = field(default_factory=list)
    seed: int = 0
    rng: np.random.Generator | None = None
    faults: Faults = field(default_factory=Faults)
    serial: str = "000001"
    config: BenchConfig | str | None = None
    method: str = "auto"  # how G is computed (bench.g_methods): "auto", or "float32" (the
    # compensated float32 path of a device without fp64, ideal bench only)
    lock: object = field(default=None, repr=False, compare=False)  # the instruments' shared
    # lock when they serve links (bench.serve): released while a run is computed

    def __post_init__(self):
        self.config = ideal_config() if self.config is None else load_config(self.config)
        if self.stages and not self.ideal:
            raise ValueError(f"EmulatedWorld: custom detector stages and the bench config "
                             f"{self.config.name!r} both describe the detector: give one")
        if self.rng is None:
            self.rng = np.random.default_rng(self.seed)
        self.projector, self.pattern = SceneProjector(), PatternDMDModel()
        self.detector = PMTDevice()
        self.run: Run | None = None
        self._starts = 0  # counts the runs started, to drop one cancelled while computed
        self._computing = False

    # -- what the instruments were told ------------------------------------------------------

    def require(self, kind: str, command: str, ok: bool, why: str) -> None:
        """Refuse ``command`` on ``kind`` with HardwareError(why) unless ``ok``."""
        if not ok:
            raise HardwareError(kind, command, why)

    def sequence(self):
        """The loaded frames as a sequence whose frame_period_ns is the projector's."""
        return self.projector.sequence()

    def frame_count(self) -> int:
        return self.projector.frames_count

    def frames_crc(self) -> int:
        return self.projector.frames_crc()

    @property
    def ideal(self) -> bool:
        """True when the config turns every effect off (the plain, exact bench)."""
        return self.config.is_ideal

    def compute_device(self) -> str | None:
        """What will compute G for what is loaded: a rendered scene's row runs on the ideal
        bench (bench.g_methods.row_runs_device: on the device, or on the host), else None (the
        backend's engine)."""
        if (self.ideal and self.method == "auto" and self.projector.source is not None
                and self.pattern.binary is not None):
            return row_runs_device(self.sequence(), self.pattern.binary, self.backend)
        return None

    def pattern_clock(self) -> Clock:
        """DMD 2's clock on the projector's time axis."""
        return Clock(self.pattern.pattern_period_ns,
                     self.pattern.phase_ns - self.projector.phase_ns)

    # -- the run -----------------------------------------------------------------------------

    def maybe_start(self) -> None:
        """Acquire once the detector is armed and both DMDs play."""
        if (self.detector.state == "armed" and self.projector.state == "running"
                and self.pattern.state == "running"):
            self._check_run_size()
            try:
                check_run_timing(self.config, self.pattern.pattern_period_ns,
                                 self.pattern.shown_program())
            except ValueError as exc:
                raise HardwareError("pattern_dmd", "start", str(exc)) from None
            self.require("detector", "start", not self._computing,
                         "the previous start is still being computed: wait for it")
            self._starts += 1
            start = self._starts
            run = self._computed_unlocked()
            if start == self._starts and self._ready():  # not cancelled meanwhile
                self.run = run
                self.detector.state = "running"

    def _ready(self) -> bool:
        return (self.detector.state == "armed" and self.projector.state == "running"
                and self.pattern.state == "running")

    def _computed_unlocked(self) -> Run:
        """``_acquire()``, by a worker while a shared ``lock`` is released (acquisition)."""
        self._computing = True
        try:
            return computed_unlocked(self.lock, self._acquire)
        finally:
            self._computing = False

    def _check_run_size(self) -> None:
        """The run's samples within contracts.limits.MAX_RUN_SAMPLES, before anything is
        allocated (acquisition.check_run_size)."""
        check_run_size(self.frame_count(), int(self.projector.frame_period_ns),
                       self.pattern.pattern_period_ns, self.detector.sample_period_ns)

    def drop_run(self) -> None:
        """No run (the detector re-armed, stopped or reset): one being computed is dropped."""
        self._starts += 1
        self.run = None

    def cancel_run(self) -> None:
        """A DMD was reset mid-run: drop the run; an armed detector waits for the next start."""
        self.drop_run()
        if self.detector.state == "running":
            self.detector.state = "armed"

    def _acquire(self) -> Run:
        clock, period = self.pattern_clock(), self.detector.sample_period_ns
        if self.ideal:
            pmt = IdealPMT(flux_pe_per_mirror_ns=self.detector.gain, stages=list(self.stages))
            bench = EmulatedBench(self.sequence(), self.pattern.binary, backend=self.backend,
                                  pmt=pmt, program=self.pattern.program, method=self.method)
        else:
            bench = EmulatedBench(self.sequence(), self.pattern.binary, backend=self.backend,
                                  config=self.config, program=self.pattern.program)
        if period == 0:
            return per_slot_run(bench.acquire(clock, self.rng, truth=False,
                                              gate_delay_ns=self.detector.gate_delay_ns),
                                bench.pattern_count, self.faults)
        return sampled_run(bench.acquire_sampled(clock, period, self.rng), bench.pattern_count,
                           period, self.faults)

    def refuse_detector_setup(self, gain: float, sample_period_ns: int) -> str | None:
        """Why the bench config cannot model this detector setup (None: it can)."""
        if sample_period_ns and self.detector.gate_delay_ns:
            return "the gate belongs to the per-slot integrator: CONF:GATE 0 first"
        if self.ideal:
            return None
        if gain != 1.0:
            return (f"the bench config {self.config.name!r} sets the detector's gain "
                    f"(pmt.gain_e_per_pe): use gain=1")
        if sample_period_ns and not clocks_only(self.config):
            return (f"the bench config {self.config.name!r} models the detector per slot (its "
                    "digitizer sums each slot's samples): use sample_period_ns=0")
        return None

    def fetch_at(self, start: int, max_samples: int) -> SampleBlock:
        """Samples [start, start + n) of the run, n <= max_samples; acknowledges (frees) the
        samples before ``start``. Empty and not last while no run is under way."""
        d = self.detector
        self.require("detector", "fetch", d.state != "idle", "not armed: arm first")
        run = self.run
        if run is None:
            return empty_block(last=False)
        self.require("detector", "fetch", run.released <= start <= run.cursor,
                     f"start {start} outside [{run.released}, {run.cursor}] (samples before "
                     f"{run.released} were released)")
        stall = self.faults.stall_after_samples
        if stall is not None and start >= stall:
            raise DeviceTimeout("detector", "fetch", f"no answer: stalled after {stall} samples "
                                                     "(Faults.stall_after_samples)")
        stop = min(start + max_samples, len(run), stall if stall is not None else len(run))
        run.released, run.cursor = start, max(run.cursor, stop)
        last = stop == len(run)
        if last:
            self._finish()
        off = None if run.values_off is None else run.values_off[start:stop].copy()
        return SampleBlock(run.values[start:stop].copy(), run.markers[start:stop].copy(),
                           run.t_ns[start:stop].copy(), run.saturated[start:stop].copy(), last,
                           values_off=off)

    def channels(self) -> int:
        """2 when the bench config has a second detector ([pmt_off]), else 1."""
        return 1 if self.config.pmt_off is None else 2

    def _finish(self) -> None:
        self.detector.state = "done"
        if self.projector.state == "running" and not self.projector.loop:
            self.projector.state = "done"

