"""The physics behind the emulated instruments: one object the three devices share.

``EmulatedWorld`` holds what each instrument was told (the projector's frames and clock, the
pattern DMD's patterns and clock, the detector's configuration) and, once the detector is armed
and both DMDs play, computes the run with ``bench.emulator.EmulatedBench``:

    I[n] = gain · Σ_k W[n, k] · G[k, p(n)]      (per-slot mode, then any detector stages)

on the pattern clock Clock(pattern_period_ns, pattern_phase_ns − projector_phase_ns) — the
projector's time axis has t = 0 at the start of frame 0, so only the difference of the two
phases matters. The run covers every whole pass over the patterns inside one play of the
sequence (``loop`` is held and read back, but a run never wraps). G is cached per sequence
object, so runs of one sequence at several pattern periods compute it once. A run beyond
contracts.limits.MAX_RUN_SAMPLES, or one the bench config cannot play at this timing, is
refused at the start (HardwareError) before anything is allocated. Served on links
(bench.serve, ``lock``), the run is computed with the instruments' shared lock released, so the
request that starts it never holds the other instruments.

A gate (``detector.gate_delay_ns`` D > 0, per-slot mode) makes each slot's value the detector's
output integrated over [start + D, end) of that slot (bench.emulator, ``gate_delay_ns``).

In sampled mode (``sample_period_ns`` > 0) sample j covers [t0 + jT, t0 + (j+1)T) from the
first slot's start t0 until the last slot's end is covered, and receives the exact light
integral (bench.pmt.sampling); markers sit on the sample containing each slot's start.

Fault injection (for tests of the firmware), set at any time before the run starts::

    world.faults = Faults(drop_marker_at=7,           # slot 7's marker is lost (int or ints)
                          skip_slots=1,               # the detector starts 1 slot late
                          stall_after_samples=100)    # then stops answering: DeviceTimeout

``skip_slots`` drops the samples before slot k (mid-triple when k is not a multiple of P);
``drop_marker_at`` counts slots of the full schedule, before skipping; ``stall_after_samples``
counts delivered samples: fetches past it raise DeviceTimeout (over a serial link the server
does not answer, so the host's own timeout fires).

The bench's physics is a ``bench.config.BenchConfig`` (``config``, default ``ideal``): the run is
then ``EmulatedBench(..., config=config).acquire(clock, rng)``, exactly the effect stages
bench.effects.plan lists (clock drift and jitter, leakage, optics, photons, background, noise,
detector bandwidth, ADC), with the digitizer's clipped slots flagged in SampleBlock.saturated.
The config models the detector per slot: sampled mode (``sample_period_ns`` > 0) and custom
``stages`` are for the ideal config only, and the detector refuses them otherwise — except that
sampled mode also runs under a config that is ideal but for its ``[clocks]`` (DMD 2's phase,
drift and trigger jitter: the schedule changes, the detector stays ideal), so the firmware's
clock tracking can be tested on the sample stream.

Random effects draw from the world's seeded ``numpy.random.Generator`` (``seed``), which
advances run after run: the first run of a world with seed s equals the direct
``EmulatedBench(config=...).acquire(clock, numpy.random.default_rng(s))`` bit for bit; build a
new world with the same seed to repeat a run.

Custom detector stages (``bench.pmt.ideal.DetectorStage``: noise, bandwidth, ADC; ideal config
only) run in order on the values with that Generator; a stage may also define
``saturated(values) -> bool array`` to flag clipped samples. None by default (ideal detector).
"""

from __future__ import annotations

import threading
from dataclasses import dataclass, field

import numpy as np
from dmdbench.bench.config import BenchConfig, check_run_timing, ideal_config, load_config
from dmdbench.bench.emulator import EmulatedBench, clocks_only
from dmdbench.bench.g_methods import row_runs_device
from dmdbench.bench.pattern_dmd import PatternDMDModel
from dmdbench.bench.pmt.device import PMTDevice
from dmdbench.bench.pmt.ideal import IdealPMT
from dmdbench.bench.pmt.sampling import samples_of_slots
from dmdbench.bench.scene_projector import SceneProjector
from dmdbench.contracts.limits import MAX_RUN_SAMPLES, check_size, run_samples
from dmdbench.contracts.ports import MARK_FIRST, MARK_SLOT, HardwareError, SampleBlock
from dmdbench.contracts.protocol.client import DeviceTimeout
from dmdbench.contracts.timeline import Clock


@dataclass
class Faults:
    """Faults the emulated detector injects (see the module docstring)."""

    drop_marker_at: int | tuple[int, ...] | None = None
    skip_slots: int = 0
    stall_after_samples: int | None = None

    def dropped_slots(self) -> np.ndarray:
        d = self.drop_marker_at
        return np.atleast_1d(np.asarray([] if d is None else d, dtype=np.int64))


@dataclass
class Run:
    """One acquisition: the samples of the whole run, handed out by ``fetch_at``."""

    schedule: np.ndarray
    values: np.ndarray
    markers: np.ndarray
    t_ns: np.ndarray
    saturated: np.ndarray
    cursor: int = 0
    released: int = 0
    values_off: np.ndarray | None = None  # the off-state detector's channel ([pmt_off])

    def __len__(self) -> int:
        return len(self.values)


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
                                 self.pattern.steps())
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
        """``_acquire()``; with a shared ``lock`` (held by this thread's request), computed
        by a worker while the lock is released, so the other instruments go on answering."""
        if self.lock is None:
            return self._acquire()
        done: dict = {}
        ready = threading.Condition(self.lock)

        def work():
            try:
                done["run"] = self._acquire()
            except BaseException as exc:  # handed to the request that started the run
                done["error"] = exc
            with ready:
                ready.notify_all()

        self._computing = True
        try:
            with ready:
                threading.Thread(target=work, daemon=True, name="world-acquire").start()
                ready.wait_for(lambda: done)  # releases the lock (every level) meanwhile
        finally:
            self._computing = False
        if "error" in done:
            raise done["error"]
        return done["run"]

    def _check_run_size(self) -> None:
        """HardwareError (the run not started) when the run would yield more samples than
        contracts.limits.MAX_RUN_SAMPLES: decided before anything is allocated, so no request
        can hold the instruments for long or exhaust memory."""
        sample_period = self.detector.sample_period_ns
        period = sample_period or self.pattern.pattern_period_ns
        duration = self.frame_count() * int(self.projector.frame_period_ns)
        try:
            check_size(f"{'sample_period_ns' if sample_period else 'pattern_period_ns'} = "
                       f"{period}", run_samples(duration, period), MAX_RUN_SAMPLES,
                       f"{'samples' if sample_period else 'slots'} in a run of "
                       f"{self.frame_count()} frames of {self.projector.frame_period_ns} ns",
                       "set a longer period (CONF:TIM) or load fewer frames")
        except ValueError as exc:
            raise HardwareError("detector" if sample_period else "pattern_dmd", "start",
                                str(exc)) from None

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
            return self._per_slot_run(bench.acquire(clock, self.rng, truth=False,
                                                    gate_delay_ns=self.detector.gate_delay_ns),
                                      bench.pattern_count)
        return self._sampled_run(bench.acquire_sampled(clock, period, self.rng),
                                 bench.pattern_count, period)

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

    def _per_slot_run(self, acq, steps_per_pass: int) -> Run:
        schedule = acq.schedule
        markers = slot_markers(len(schedule), steps_per_pass)
        markers[self._dropped(len(schedule))] = 0
        first = min(self.faults.skip_slots, len(schedule))
        saturated = np.asarray(acq.saturated, dtype=bool)
        off = acq.intensities_off
        if off is not None:  # a pass whose off channel clipped is as lost as its on one
            saturated = saturated | np.asarray(acq.saturated_off, dtype=bool)
            off = off[first:]
        return Run(schedule, acq.intensities[first:], markers[first:],
                   schedule[first:, 0].copy(), saturated[first:], values_off=off)

    def _sampled_run(self, acq, steps_per_pass: int, period: int) -> Run:
        schedule, t_ns = acq.schedule, acq.t_ns
        markers = np.zeros(len(t_ns), np.uint8)
        if len(schedule):
            where = samples_of_slots(schedule, int(t_ns[0]), period)
            keep = np.ones(len(schedule), bool)
            keep[self._dropped(len(schedule))] = False
            marks = slot_markers(len(schedule), steps_per_pass)
            np.bitwise_or.at(markers, where[keep], marks[keep])
            skip = self.faults.skip_slots
            first = int(where[skip]) if skip < len(schedule) else len(t_ns)
        else:
            first = 0
        saturated = np.asarray(acq.saturated, dtype=bool)
        return Run(schedule, acq.intensities[first:], markers[first:], t_ns[first:],
                   saturated[first:])

    def _dropped(self, n_slots: int) -> np.ndarray:
        d = self.faults.dropped_slots()
        return d[(d >= 0) & (d < n_slots)]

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


def slot_markers(slots: int, steps_per_pass: int) -> np.ndarray:
    """MARK_SLOT on every slot, | MARK_FIRST on the first step of each pass (S1), uint8: the
    schedule is whole passes from its first slot."""
    first = np.arange(slots) % steps_per_pass == 0
    return (MARK_SLOT | np.where(first, MARK_FIRST, 0)).astype(np.uint8)


def empty_block(last: bool) -> SampleBlock:
    return SampleBlock(np.zeros(0), np.zeros(0, np.uint8), np.zeros(0, np.int64),
                       np.zeros(0, bool), last)
