"""The physics behind the emulated instruments: one object the three devices share.

``EmulatedWorld`` holds what each instrument was told (the projector's frames and clock, the
pattern DMD's patterns and clock, the detector's configuration) and, once the detector is armed
and both DMDs play, computes the run with ``bench.emulator.EmulatedBench``:

    I[n] = gain · Σ_k W[n, k] · G[k, p(n)]      (per-slot mode, then any detector stages)

on the pattern clock Clock(pattern_period_ns, pattern_phase_ns − projector_phase_ns) — the
projector's time axis has t = 0 at the start of frame 0, so only the difference of the two
phases matters. The run covers every whole pass over the patterns inside one play of the
sequence (``loop`` is held and read back, but a run never wraps). G is cached per sequence
object, so runs of one sequence at several pattern periods compute it once.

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
``stages`` are for the ideal config only, and the detector refuses them otherwise.

Random effects draw from the world's seeded ``numpy.random.Generator`` (``seed``), which
advances run after run: the first run of a world with seed s equals the direct
``EmulatedBench(config=...).acquire(clock, numpy.random.default_rng(s))`` bit for bit; build a
new world with the same seed to repeat a run.

Custom detector stages (``bench.pmt.ideal.DetectorStage``: noise, bandwidth, ADC; ideal config
only) run in order on the values with that Generator; a stage may also define
``saturated(values) -> bool array`` to flag clipped samples. None by default (ideal detector).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from bench.config import BenchConfig, ideal_config, load_config
from bench.emulator import EmulatedBench
from bench.pmt.ideal import IdealPMT
from bench.pmt.sampling import sampled_light, samples_of_slots
from contracts.limits import (
    DEFAULT_FRAME_PERIOD_NS,
    DEFAULT_PATTERN_PERIOD_NS,
    DMD_ROWS,
    MAX_SEQUENCE_BYTES,
    PACKINGS,
)
from contracts.ports import MARK_FIRST, MARK_SLOT, HardwareError, SampleBlock, frames_crc32
from contracts.protocol.client import DeviceTimeout
from contracts.timeline import Clock, overlap_weights


@dataclass
class Faults:
    """Faults the emulated detector injects (see the module docstring)."""

    drop_marker_at: int | tuple[int, ...] | None = None
    skip_slots: int = 0
    stall_after_samples: int | None = None

    def dropped_slots(self) -> np.ndarray:
        d = self.drop_marker_at
        return np.atleast_1d(np.asarray([] if d is None else d, dtype=np.int64))


@dataclass(eq=False)
class SequenceView:
    """A sequences.Sequence-like with the attributes EmulatedBench reads."""

    frames: np.ndarray
    packing: str
    frame_period_ns: int
    truth_centroid_grid: np.ndarray
    bbox: np.ndarray | None = None
    scene: str | None = None
    source: str = ""

    def __len__(self) -> int:
        return int(self.frames.shape[0])

    @property
    def duration_ns(self) -> int:
        return len(self) * int(self.frame_period_ns)


class FrameStore:
    """Frames uploaded box by box (``SEQ:FRAME``): frame k is dark outside its box."""

    def __init__(self):
        self.packing: str | None = None
        self.count = 0
        self._boxes: dict[int, tuple[int, int, np.ndarray]] = {}
        self._frames: np.ndarray | None = None
        self._views: dict[int, SequenceView] = {}

    def put(self, k: int, r0: int, c0: int, rows: int, cols: int, packing: str,
            data: bytes) -> None:
        """Frame k := dark, with stored bytes ``data`` in [r0, r0+rows) × [c0, c0+cols)."""
        width = _check_box(k, r0, c0, rows, cols, packing, len(data))
        if self.packing not in (None, packing):
            raise ValueError(f"packing {packing} differs from the sequence's {self.packing}; "
                             "SEQ:CLEAR first")
        if (max(self.count, k + 1)) * DMD_ROWS * PACKINGS[packing] > MAX_SEQUENCE_BYTES:
            raise ValueError(f"frame {k}: sequence would exceed {MAX_SEQUENCE_BYTES} bytes")
        box = np.frombuffer(data, np.uint8).reshape(rows, width)
        self.packing = packing
        self._boxes[k] = (r0, c0 // 8 if packing == "alp_binary_topdown" else c0, box)
        self.count = max(self.count, k + 1)
        self._frames, self._views = None, {}

    def frames(self) -> np.ndarray:
        """(F, 768, W) uint8, built once per change."""
        if self._frames is None:
            out = np.zeros((self.count, DMD_ROWS, PACKINGS[self.packing or "uint8"]), np.uint8)
            for k, (r0, b0, box) in self._boxes.items():
                out[k, r0 : r0 + box.shape[0], b0 : b0 + box.shape[1]] = box
            out.flags.writeable = False
            self._frames = out
        return self._frames

    def bbox(self) -> np.ndarray:
        """(F, 4) int32 ``[row0, row1, col0, col1)`` of each frame's uploaded box (frames are
        dark outside it; zeros for a frame never sent), so a bench config's planner can sum
        G over the lit rows only, as it does for the host's own sequence."""
        out = np.zeros((self.count, 4), dtype=np.int32)
        per_byte = 8 if self.packing == "alp_binary_topdown" else 1
        for k, (r0, b0, box) in self._boxes.items():
            if box.size:
                out[k] = (r0, r0 + box.shape[0], b0 * per_byte,
                          (b0 + box.shape[1]) * per_byte)
        return out

    def sequence(self, frame_period_ns: int) -> SequenceView:
        """The uploaded frames as a sequence (one object per period, so G stays cached)."""
        if frame_period_ns not in self._views:
            frames = self.frames()
            self._views[frame_period_ns] = SequenceView(
                frames, self.packing, frame_period_ns, np.full((len(frames), 2), np.nan),
                self.bbox(), source="uploaded")
        return self._views[frame_period_ns]


def _check_box(k, r0, c0, rows, cols, packing, size) -> int:
    """Stored bytes per row of an upload box; ValueError naming what does not fit."""
    if packing not in PACKINGS:
        raise ValueError(f"packing must be one of {', '.join(PACKINGS)}, got {packing!r}")
    if k < 0 or r0 < 0 or c0 < 0 or rows < 0 or cols < 0:
        raise ValueError("frame index and box must be >= 0")
    if r0 + rows > DMD_ROWS or c0 + cols > 1024:
        raise ValueError(f"box rows [{r0}, {r0 + rows}) cols [{c0}, {c0 + cols}) exceeds "
                         "768 x 1024")
    binary = packing == "alp_binary_topdown"
    if binary and (c0 % 8 or cols % 8):
        raise ValueError("alp_binary_topdown boxes start and end on whole bytes: c0 and cols "
                         "must be multiples of 8")
    width = cols // 8 if binary else cols
    if size != rows * width:
        raise ValueError(f"box of {rows} x {cols} needs {rows * width} bytes, got {size}")
    return width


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

    def __len__(self) -> int:
        return len(self.values)


@dataclass
class _Projector:
    source: object | None = None  # a Sequence-like, or a FrameStore
    frame_period_ns: int = DEFAULT_FRAME_PERIOD_NS
    phase_ns: int = 0
    loop: bool = False
    state: str = "idle"


@dataclass
class _PatternDMD:
    binary: np.ndarray | None = None
    crc: int = 0
    pattern_period_ns: int = DEFAULT_PATTERN_PERIOD_NS
    phase_ns: int = 0
    state: str = "idle"


@dataclass
class _Detector:
    gain: float = 1.0
    sample_period_ns: int = 0
    state: str = "idle"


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

    def __post_init__(self):
        self.config = ideal_config() if self.config is None else load_config(self.config)
        if self.stages and not self.ideal:
            raise ValueError(f"EmulatedWorld: custom detector stages and the bench config "
                             f"{self.config.name!r} both describe the detector: give one")
        if self.rng is None:
            self.rng = np.random.default_rng(self.seed)
        self.projector, self.pattern, self.detector = _Projector(), _PatternDMD(), _Detector()
        self.run: Run | None = None
        self._retimed: tuple | None = None

    # -- what the instruments were told ------------------------------------------------------

    def require(self, kind: str, command: str, ok: bool, why: str) -> None:
        """Refuse ``command`` on ``kind`` with HardwareError(why) unless ``ok``."""
        if not ok:
            raise HardwareError(kind, command, why)

    def sequence(self):
        """The loaded frames as a sequence whose frame_period_ns is the projector's."""
        src, period = self.projector.source, self.projector.frame_period_ns
        if isinstance(src, FrameStore):
            return src.sequence(period)
        if int(src.frame_period_ns) == period:
            return src
        if self._retimed is None or self._retimed[0] is not src or self._retimed[1] != period:
            view = SequenceView(src.frames, src.packing, period, src.truth_centroid_grid,
                                getattr(src, "bbox", None), source=getattr(src, "source", ""))
            self._retimed = (src, period, view)
        return self._retimed[2]

    def frame_count(self) -> int:
        src = self.projector.source
        return 0 if src is None else (src.count if isinstance(src, FrameStore) else len(src))

    def frames_crc(self) -> int:
        src = self.projector.source
        if src is None or self.frame_count() == 0:
            return 0
        return frames_crc32(src.frames() if isinstance(src, FrameStore) else src.frames)

    @property
    def ideal(self) -> bool:
        """True when the config turns every effect off (the plain, exact bench)."""
        return self.config.is_ideal

    def pattern_clock(self) -> Clock:
        """DMD 2's clock on the projector's time axis."""
        return Clock(self.pattern.pattern_period_ns,
                     self.pattern.phase_ns - self.projector.phase_ns)

    # -- the run -----------------------------------------------------------------------------

    def maybe_start(self) -> None:
        """Acquire once the detector is armed and both DMDs play."""
        if (self.detector.state == "armed" and self.projector.state == "running"
                and self.pattern.state == "running"):
            self.run = self._acquire()
            self.detector.state = "running"

    def cancel_run(self) -> None:
        """A DMD was reset mid-run: drop the run; an armed detector waits for the next start."""
        self.run = None
        if self.detector.state == "running":
            self.detector.state = "armed"

    def _acquire(self) -> Run:
        clock = self.pattern_clock()
        if not self.ideal:
            bench = EmulatedBench(self.sequence(), self.pattern.binary, backend=self.backend,
                                  config=self.config)
            acq = bench.acquire(clock, self.rng)
            return self._per_slot_run(acq.schedule, acq.intensities, acq.saturated)
        pmt = IdealPMT(flux_pe_per_mirror_ns=self.detector.gain, stages=list(self.stages))
        bench = EmulatedBench(self.sequence(), self.pattern.binary, backend=self.backend,
                              pmt=pmt)
        if self.detector.sample_period_ns == 0:
            acq = bench.acquire(clock, self.rng)
            return self._per_slot_run(acq.schedule, acq.intensities,
                                      self._saturated(acq.intensities))
        return self._sampled_run(bench, clock)

    def refuse_detector_setup(self, gain: float, sample_period_ns: int) -> str | None:
        """Why the bench config cannot model this detector setup (None: it can)."""
        if self.ideal:
            return None
        if sample_period_ns:
            return (f"the bench config {self.config.name!r} models the detector per slot (its "
                    "digitizer sums each slot's samples): use sample_period_ns=0")
        if gain != 1.0:
            return (f"the bench config {self.config.name!r} sets the detector's gain "
                    f"(pmt.gain_e_per_pe): use gain=1")
        return None

    def _per_slot_run(self, schedule: np.ndarray, values: np.ndarray,
                      saturated: np.ndarray) -> Run:
        markers = slot_markers(schedule)
        markers[self._dropped(len(schedule))] = 0
        first = min(self.faults.skip_slots, len(schedule))
        saturated = np.asarray(saturated, dtype=bool)
        return Run(schedule, values[first:], markers[first:], schedule[first:, 0].copy(),
                   saturated[first:])

    def _sampled_run(self, bench: EmulatedBench, clock: Clock) -> Run:
        schedule = bench.schedule(clock)
        period = self.detector.sample_period_ns
        frames = bench.projector_clock
        w = overlap_weights(schedule[:, 0], schedule[:, 1], frames, len(bench.sequence))
        t_ns, light = sampled_light(schedule, w, bench.inner_products(), frames, period)
        values = light.astype(np.float64)
        if self.detector.gain != 1.0:
            values = values * self.detector.gain
        if self.stages:
            slots = sample_slots(schedule, t_ns, period)
            for stage in self.stages:
                values = stage.apply(values, slots, self.rng)
        markers = np.zeros(len(t_ns), np.uint8)
        if len(schedule):
            where = samples_of_slots(schedule, int(t_ns[0]), period)
            keep = np.ones(len(schedule), bool)
            keep[self._dropped(len(schedule))] = False
            np.bitwise_or.at(markers, where[keep], slot_markers(schedule)[keep])
            skip = self.faults.skip_slots
            first = int(where[skip]) if skip < len(schedule) else len(t_ns)
        else:
            first = 0
        saturated = self._saturated(values)
        return Run(schedule, values[first:], markers[first:], t_ns[first:], saturated[first:])

    def _dropped(self, n_slots: int) -> np.ndarray:
        d = self.faults.dropped_slots()
        return d[(d >= 0) & (d < n_slots)]

    def _saturated(self, values: np.ndarray) -> np.ndarray:
        mask = np.zeros(len(values), bool)
        for stage in self.stages:
            flag = getattr(stage, "saturated", None)
            if callable(flag):
                mask |= np.asarray(flag(values), bool)
        return mask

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
        return SampleBlock(run.values[start:stop].copy(), run.markers[start:stop].copy(),
                           run.t_ns[start:stop].copy(), run.saturated[start:stop].copy(), last)

    def _finish(self) -> None:
        self.detector.state = "done"
        if self.projector.state == "running" and not self.projector.loop:
            self.projector.state = "done"


def slot_markers(schedule: np.ndarray) -> np.ndarray:
    """MARK_SLOT on every slot, | MARK_FIRST on pattern 0, uint8."""
    first = np.asarray(schedule)[:, 2] == 0
    return (MARK_SLOT | np.where(first, MARK_FIRST, 0)).astype(np.uint8)


def sample_slots(schedule: np.ndarray, t_ns: np.ndarray, period_ns: int) -> np.ndarray:
    """(m, 3) [start_ns, end_ns, pattern index of the slot holding the start, or -1] of each
    sample: the ``slot_ns`` a DetectorStage receives in sampled mode."""
    slot = np.searchsorted(schedule[:, 0], t_ns, side="right") - 1
    inside = (slot >= 0) & (t_ns < schedule[np.maximum(slot, 0), 1])
    pattern = np.where(inside, schedule[np.maximum(slot, 0), 2], -1)
    return np.stack([t_ns, t_ns + period_ns, pattern], axis=1).astype(np.int64)


def empty_block(last: bool) -> SampleBlock:
    return SampleBlock(np.zeros(0), np.zeros(0, np.uint8), np.zeros(0, np.int64),
                       np.zeros(0, bool), last)
