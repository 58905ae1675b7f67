"""The firmware-style controller: configure the three devices, arm, run, drain.

One code path for emulated and real hardware: the controller holds a ``hardware`` object with
``projector``, ``pattern_dmd`` and ``detector`` (contracts.ports ports) and never asks which
implementation it has. Why it numbers slots by the observed clock, what is a FAULT, how the
corrections and the dual calibration enter and what the run file keeps: docs/DESIGN.md, "The
controller's run, and the clock it observes"; where ``min_m00`` comes from: docs/validity.md,
"The dark level".

Notes
-----
Data flow of a run:

    detector.fetch ─► sample ring ─► segmentation (markers) ─► slot clock (observed times)
                  ─► slot ring ─► triples (S1-aligned)
                  ─► DSP (centroids, streaming median, truth) ─► on_block / RunWriter.append

A triple is valid when m00 = a1·(I1 − b1) > ``min_m00``; with a measured background

    min_m00 = 5 · a1 · σ_dark(S1)        (σ_dark: standard deviation of S1 over the dark run)
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from dmdbench.contracts.checks import check_int
from dmdbench.contracts.limits import MAX_RUN_SAMPLES, check_median, check_size, run_samples
from dmdbench.contracts.patterns.strategies import (
    CENTRE,
    TWO_CHANNEL_STRATEGIES,
    as_encoding,
    centroid_dither_errors,
    centroid_resolution_model,
    dither_px2_of,
    readings_per_pass,
    strategy_of,
)
from dmdbench.contracts.ports import HardwareError, pattern_crc
from dmdbench.contracts.units import us_to_ns
from dmdbench.controller.dsp import StreamingDeconvolution
from dmdbench.controller.firmware.background import (
    dark_frames_needed,
    dark_sequence,
    dark_triples,
    mean_per_pattern,
    std_per_pattern,
)
from dmdbench.controller.firmware.calibration import (
    DualCalibration,
    calibration_planes,
    dual_calibration,
)
from dmdbench.controller.firmware.pipeline import (
    BlockDSP,
    BlockOutput,
    Reconstruction,
    TruthTable,
)
from dmdbench.controller.firmware.ring import RingBuffer, RingOverflow
from dmdbench.controller.firmware.schedule import ClockMismatch, SlotClock, SlotSchedule
from dmdbench.controller.firmware.segment import (
    SAMPLE_FIELDS,
    SLOT_FIELDS,
    segment_per_slot,
    segment_sampled,
)
from dmdbench.controller.firmware.states import (
    ControllerFault,
    Fault,
    FaultCause,
    State,
    StateMachine,
)
from dmdbench.controller.firmware.triples import TripleAssembler
from dmdbench.controller.plausibility import SceneLight, dither_resolution, fringe_resolution
from dmdbench.controller.settings import RunSettings
from dmdbench.sequences.measure import field_light, lit_bbox
from dmdbench.sequences.protocol import SequenceLike, SequenceTruth


@dataclass(frozen=True)
class RunConfig:
    """Everything ``configure`` set, as the devices confirmed it."""

    pattern_period_ns: int
    phase_ns: int
    encoding: str
    detector_sample_period_ns: int
    median: int
    min_m00: float
    background: tuple | None
    scale: tuple
    pattern_count: int
    frame_period_ns: int
    frames: int
    patterns_crc: int
    detector_tau_ns: float | None = None
    background_source: str = "none"  # none | given | measured
    background_passes: int | None = None  # passes of the dark run (measured)
    background_std: tuple | None = None  # σ_dark per pattern of the dark run (measured)
    min_m00_source: str = "given"  # given | default (0) | dark (DARK_SIGMAS·a1·σ_dark(S1))
    program: tuple = ()  # DMD 2's display program ((plane, units), ...): one slot per step
    combine: tuple | None = None  # (P, S) the moments' readings from a pass's S slots (the
    # encoding's digital gains); None: one slot per moment (S1, S2, S3)
    strategy: str = "moments1"  # the pattern strategy (contracts.patterns.strategies)
    gate_delay_ns: int = 0  # the detector integrates each slot from this after its trigger
    median_span_ns: int | None = None  # the median's span in time, when given so (median is
    # then the odd number of centroids nearest to it: median_for_span)
    dark_level: object = None  # controller.plausibility.DarkLevel the bench's configuration
    # gave (min_m00_source "dark level": its bound), None: not known
    dual_calibration: object = None  # dual: controller.firmware.calibration.DualCalibration
    # (the off detector's gain g from the runs with DMD 2 all on and all off), else None

    @property
    def pass_units(self) -> int:
        """Ticks of the pattern clock in one pass of the program."""
        return sum(units for _, units in self.program) or self.pattern_count

    @property
    def rate_hz(self) -> float:
        """Centroids per second: one per pass of the program."""
        return 1e9 / (self.pattern_period_ns * self.pass_units)


@dataclass
class RunReport:
    """What a run did: status, alignment counts, per-stage time and per-block latency.

    ``blocks``/``samples``: non-empty detector blocks and their samples; ``stats``: the
    AlignStats counts (slots, broken_slots, leading_slots, triples, resyncs,
    discarded_triples) and the tracked pattern clock (clock_period_ns, clock_ppm against the
    configured period, clock_jitter_ns_rms of the slot starts about it); ``stage_ns``:
    perf-counter ns spent in fetch, segment (segmentation, slot clock and triple assembly),
    dsp and write (on_block and the run file); ``block_latency_ns``: from
    the start of each block's fetch to the end of its write; ``min_m00``/``min_m00_source``:
    the validity threshold the DSP applied (see the module docstring)."""

    status: str = "running"  # complete | aborted | fault
    reason: str = ""
    min_m00: float = 0.0  # the validity threshold of the run, and where it came from
    min_m00_source: str = "given"
    blocks: int = 0
    samples: int = 0
    centroids: int = 0
    stats: dict = field(default_factory=dict)
    stage_ns: dict = field(default_factory=lambda: dict.fromkeys(
        ("fetch", "segment", "dsp", "write"), 0))
    block_latency_ns: list = field(default_factory=list)


class Controller:
    """``Controller(hardware, clock=...)``: configure → arm → run (→ IDLE), or FAULT."""

    def __init__(self, hardware, *, clock: Callable[[], int] = time.monotonic_ns,
                 sleep_ns: Callable[[int], None] | None = None, block_samples: int = 16384,
                 sample_ring: int = 1 << 17, slot_ring: int = 1 << 17,
                 timeout_ns: int = 2_000_000_000, poll_ns: int = 200_000):
        self.hw = hardware
        self.clock = clock
        self._sleep_ns = sleep_ns or (lambda ns: time.sleep(ns / 1e9))
        self._perf = time.perf_counter_ns  # the stages' timings (RunReport.stage_ns)
        self.block_samples, self.timeout_ns, self.poll_ns = block_samples, timeout_ns, poll_ns
        self._sm = StateMachine(clock)
        self._samples = RingBuffer("sample", sample_ring, **SAMPLE_FIELDS)
        self._slots = RingBuffer("slot", slot_ring, **SLOT_FIELDS, n=np.int64,
                                 corrected=np.float64)
        self.config: RunConfig | None = None
        self.report: RunReport | None = None
        self._sequence = None
        self._abort_requested = False
        self._deconvolution: StreamingDeconvolution | None = None
        self.background_report: RunReport | None = None
        self.background_std: tuple[float, ...] | None = None
        self._inner_run = False  # a dark or calibration run: no dual calibration of its own

    # -- state ---------------------------------------------------------------------------------

    @property
    def state(self) -> State:
        return self._sm.state

    @property
    def fault(self) -> Fault | None:
        return self._sm.fault

    @property
    def transitions(self) -> list:
        """The transition log: (t_ns, source, target, reason) per transition."""
        return list(self._sm.log)

    # -- commands ------------------------------------------------------------------------------

    def configure(self, sequence, patterns, pattern_period_ns: int,
                  settings: RunSettings | None = None, *, detector_tau_ns: float | None = None,
                  dark_level=None) -> RunConfig:
        """Upload the sequence and patterns, set and read back every timing; → CONFIGURED.

        ``patterns``: a PlaneEncoding (contracts.patterns.bitplanes: the planes, DMD 2's display
        program and the reconstruction), or a PatternSet shown by ``settings.encoding``
        (dithered, grey, bitplanes:k, bitplanes-equal:k). ``pattern_period_ns`` is the tick of
        DMD 2's clock (the plane time): a step of u units lasts u ticks.

        ``settings`` (controller.settings.RunSettings, None: its defaults, the same as the
        command line's and the front door's) holds the rest: the phase, the detector's sample
        period, the median filter (a count, or a span of time: ``median_for_span``, so both
        rates filter over about the same time), the validity threshold ``min_m00`` (None: 0,
        or 5·a1·σ_dark(S1) with a measured background: the module docstring says why), the
        background (None, (b1, …, bP) to subtract, or ``"measure"``: ``measure_background``
        first, ``background_passes`` passes, None: as long as the sequence), the gate delay
        (the detector integrates each slot from that delay after its trigger: ``_check_gate``)
        and the deconvolution's time constant.

        ``detector_tau_ns``: the deconvolution's time constant resolved to ns by the caller
        (``settings.deconvolve_tau_us = "auto"`` is the bench config's, which the controller
        does not know: dmdbench.corrections.resolve_tau_ns); None: the settings' own.
        ``dark_level``: what each slot reads with no light in the field (a
        controller.plausibility.DarkLevel, the bench's configured level); unless min_m00 is
        given or the background measured, min_m00 is its bound (source "dark level")."""
        self._sm.require(State.IDLE, State.CONFIGURED, command="configure")
        settings = RunSettings() if settings is None else settings
        timing = _timing_of(settings, pattern_period_ns, detector_tau_ns)
        tau = timing.tau_ns
        _check_run_size(sequence, pattern_period_ns, timing.sample_period_ns)
        plan = as_encoding(patterns, settings.encoding)
        weights, scale, program = plan.planes, plan.scale, plan.program
        background = settings.background
        if strategy_of(plan) in TWO_CHANNEL_STRATEGIES:  # dual calibrates its background
            background = _check_two_channels(self._guard(self.hw.detector.channels), tau,
                                             background)
        _check_program_mode(program, timing.sample_period_ns, tau)
        _check_yields_centroids(sequence, program, timing.period_ns, timing.sample_period_ns)
        _check_gate(timing.gate_delay_ns, timing.period_ns, timing.sample_period_ns, tau)
        pass_ns = timing.period_ns * sum(u for _, u in program)
        median = (settings.median if timing.median_span_ns is None
                  else median_for_span(timing.median_span_ns, pass_ns))
        median = _run_median(median, sequence, pass_ns,
                             from_span=timing.median_span_ns is not None)
        source, passes, dark_std = _background_source(background), None, None
        threshold = settings.min_m00  # checked by RunSettings: finite, >= 0, or None
        if source == "measured":
            passes = settings.background_passes
            background = self.measure_background(sequence, plan, pattern_period_ns, settings,
                                                 detector_tau_ns=tau)
            dark_std = self.background_std
        background = _check_background(background, readings_per_pass(plan))
        calibration = None
        if strategy_of(plan) in TWO_CHANNEL_STRATEGIES and not self._inner_run:
            calibration = self.calibrate_dual(sequence, plan, pattern_period_ns, settings,
                                              detector_tau_ns=tau)
        threshold, threshold_source = _default_min_m00(threshold, dark_std, float(scale[0]))
        if threshold_source == "default" and dark_level is not None:  # light, not dark level
            threshold = dark_level.min_m00(float(scale[0]), plan.combine[0], background)
            threshold_source = "dark level"
        frame_period_ns = int(sequence.frame_period_ns)
        crc = self._guard(lambda: self._upload(sequence, weights, program))
        self._guard(lambda: self._set_timings(frame_period_ns, timing.period_ns,
                                              timing.phase_ns, timing.sample_period_ns,
                                              timing.gate_delay_ns))
        self._sequence = sequence
        self.config = RunConfig(
            timing.period_ns, timing.phase_ns, plan.name, timing.sample_period_ns,
            int(median), threshold, background, tuple(float(a) for a in scale),
            len(program), frame_period_ns, len(sequence), crc, tau, source, passes,
            dark_std, threshold_source, program, _combine_of(plan), strategy_of(plan),
            timing.gate_delay_ns, timing.median_span_ns, dark_level, calibration)
        self._sm.go(State.CONFIGURED, f"pattern period {pattern_period_ns} ns")
        return self.config

    def measure_background(self, sequence, patterns, pattern_period_ns: int,
                           settings: RunSettings | None = None, *,
                           detector_tau_ns: float | None = None) -> tuple[float, ...]:
        """(b1, …, bP): the mean reading of each pattern with DMD 1 dark, on the timing of a run
        of ``sequence`` with ``settings`` (same frame period, pattern period and phase, same
        slot corrections; ``detector_tau_ns`` as ``configure`` takes it).

        A complete run of an all-dark sequence of ``settings.background_passes`` passes over
        the patterns (None: as long as ``sequence``); → IDLE afterwards (its report is
        ``background_report``, the readings' standard deviations σ_dark are
        ``background_std``)."""
        settings = RunSettings() if settings is None else settings
        plan = as_encoding(patterns, settings.encoding)
        p = readings_per_pass(plan)  # one per slot; on and off with two channels
        units = sum(u for _, u in plan.program)
        frames = dark_frames_needed(sequence, settings.background_passes, units,
                                    int(pattern_period_ns), int(settings.pattern_phase_ns))
        dark = settings.replace(  # the dark run itself measures nothing
            median=1, median_us=None, min_m00=None, background_passes=None,
            background=((0.0,) * p if strategy_of(plan) in TWO_CHANNEL_STRATEGIES else None))
        inner, self._inner_run = self._inner_run, True
        try:
            self.configure(dark_sequence(sequence, frames), plan, pattern_period_ns, dark,
                           detector_tau_ns=_timing_of(settings, pattern_period_ns,
                                                      detector_tau_ns).tau_ns)
        finally:
            self._inner_run = inner
        self.arm()
        blocks: list[BlockOutput] = []
        self.run(on_block=blocks.append)
        self.background_report = self.report
        try:
            self.background_std = std_per_pattern(blocks, p)
            return mean_per_pattern(blocks, p)
        except ValueError as exc:
            raise HardwareError("detector", "measure_background", str(exc)) from None

    def calibrate_dual(self, sequence, patterns, pattern_period_ns: int,
                       settings: RunSettings | None = None, *,
                       detector_tau_ns: float | None = None) -> DualCalibration:
        """``dual``'s gain calibration (controller.firmware.calibration): two complete runs of
        ``sequence`` on the timing of a run with ``settings``, DMD 2's field all on, then all
        off; g from their whole passes' mean readings. → IDLE afterwards.

        HardwareError (detector) when a run gives no whole pass or a detector saw no light."""
        settings = RunSettings() if settings is None else settings
        plan = as_encoding(patterns, settings.encoding)
        p = readings_per_pass(plan)
        quiet = settings.replace(median=1, median_us=None, min_m00=None,
                                 background_passes=None, background=(0.0,) * p)
        tau = _timing_of(settings, pattern_period_ns, detector_tau_ns).tau_ns
        readings = []
        self._inner_run = True
        try:
            for planes in calibration_planes(plan.planes):
                self.configure(sequence, dataclasses.replace(plan, planes=planes),
                               pattern_period_ns, quiet, detector_tau_ns=tau)
                self.arm()
                blocks: list[BlockOutput] = []
                self.run(on_block=blocks.append)
                readings.append(dark_triples(blocks, p))
            return dual_calibration(*readings)
        except ValueError as exc:
            raise HardwareError("detector", "calibrate_dual", str(exc)) from None
        finally:
            self._inner_run = False

    def arm(self) -> None:
        """Arm the detector (it waits for DMD 2's first trigger); → ARMED."""
        self._sm.require(State.CONFIGURED, command="arm")
        self._guard(self.hw.detector.arm)
        self._sm.go(State.ARMED, "detector armed")

    def run(self, writer=None, on_block: Callable[[BlockOutput], None] | None = None
            ) -> RunReport:
        """Start both DMDs, process every block until the detector's last; → DRAINING → IDLE.

        Each processed block goes to ``on_block`` and to ``writer.append`` (a RunWriter), which
        is closed at the end: complete, aborted (ABOR, after the blocks already acquired), or
        on a fault aborted with the cause, its blocks kept, and ControllerFault raised."""
        self._sm.require(State.ARMED, command="run")
        self._abort_requested = False
        self.report = RunReport(min_m00=self.config.min_m00,
                                min_m00_source=self.config.min_m00_source)
        self._start_pipeline()
        self._sm.go(State.RUNNING, "starting DMD 2, then the projector")
        try:
            self._guard(self._start_devices)
            complete = self._acquire(writer, on_block)
            if complete:
                self._sm.go(State.DRAINING, "last block received")
            self._emit(self._process(final=True), writer, on_block)
            self._emit(self._dsp.flush(), writer, on_block)
            if complete:
                self._guard(self._stop_devices)
        except ControllerFault as exc:
            self._drain_filter(writer, on_block)
            self._finish(writer, "fault", str(exc))
            raise
        except BaseException as exc:  # Ctrl-C, SIGTERM, a failing on_block: stop, keep the file
            self._drain_filter(writer, on_block)
            self._host_failure(writer, exc)
            raise
        if complete:
            self._finish(writer, "complete", "")
            self._sm.go(State.IDLE, "drained")
        else:
            self._finish(writer, "aborted", "aborted by the operator (ABOR)")
            self._sm.go(State.IDLE, "aborted")
        return self.report

    def _drain_filter(self, writer, on_block) -> None:
        """On a fault, the median filter's last outputs too (best effort), so the centroids of
        the blocks already acquired all reach the file filtered: its streams end together."""
        try:
            out = self._dsp.flush()
            if not len(out.centroid_filtered):
                return
            if on_block is not None:
                on_block(out)
            if writer is not None:
                writer.append(**out.streams())
        except BaseException:  # a failing writer (its fault is the one reported), a 2nd Ctrl-C
            pass

    def _host_failure(self, writer, exc: BaseException) -> None:
        """FAULT for an exception of the host side (not a device's): stop, close the file."""
        self._best_effort_stop()
        cause = FaultCause.HOST_ERROR if isinstance(exc, Exception) else FaultCause.INTERRUPTED
        self._sm.fail(cause, f"{type(exc).__name__}: {exc}")
        self._finish(writer, "fault", f"FAULT {self.fault}")

    def abort(self) -> None:
        """Stop a run (at the next block) or drop an armed/configured setup; → IDLE."""
        if self.state in (State.RUNNING, State.DRAINING):
            self._abort_requested = True
            return
        if self.state in (State.CONFIGURED, State.ARMED):
            self._best_effort_stop()
            self._sm.go(State.IDLE, "aborted")

    def reset(self) -> None:
        """Reset every device and clear a fault; → IDLE (not while a run is in progress)."""
        self._sm.require(State.IDLE, State.CONFIGURED, State.ARMED, State.FAULT,
                         command="reset")
        for device in (self.hw.detector, self.hw.pattern_dmd, self.hw.projector):
            try:
                device.reset()
            except (HardwareError, TimeoutError, OSError):
                pass  # a reset that fails leaves the fault to the next command
        self.config = None
        if self.state is not State.IDLE:
            self._sm.go(State.IDLE, "reset")

    # -- configuration steps -------------------------------------------------------------------

    def _upload(self, sequence, weights, program) -> int:
        self.hw.projector.load_sequence(sequence)
        host = pattern_crc(weights)
        device = int(self.hw.pattern_dmd.load_patterns(weights)) & 0xFFFFFFFF
        if device != host:
            self._raise(FaultCause.PATTERN_CRC,
                        f"pattern_dmd answered CRC-32 0x{device:08x} for the upload, host "
                        f"computed 0x{host:08x}: the patterns were damaged in transfer")
        self.hw.pattern_dmd.set_program(program)
        shown = tuple(tuple(step) for step in self.hw.pattern_dmd.program())
        if shown != tuple(program):
            self._raise(FaultCause.READBACK_MISMATCH,
                        f"pattern_dmd.program: set {list(program)}, read back {list(shown)}")
        return host

    def _set_timings(self, frame_period_ns, pattern_period_ns, phase_ns, sample_period_ns,
                     gate_delay_ns: int = 0):
        hw = self.hw
        hw.projector.set_timing(frame_period_ns, 0, False)
        self._compare("projector", ("frame_period_ns", "phase_ns", "loop"),
                      (frame_period_ns, 0, False), hw.projector.timing())
        hw.pattern_dmd.set_timing(pattern_period_ns, phase_ns)
        self._compare("pattern_dmd", ("pattern_period_ns", "phase_ns"),
                      (pattern_period_ns, phase_ns), hw.pattern_dmd.timing())
        hw.detector.configure(gain=1.0, sample_period_ns=sample_period_ns)
        conf = hw.detector.configuration()
        self._compare("detector", ("sample_period_ns",), (sample_period_ns,),
                      (conf.get("sample_period_ns", sample_period_ns),))
        hw.detector.set_gate(gate_delay_ns)
        self._compare("detector", ("gate_delay_ns",), (gate_delay_ns,),
                      (hw.detector.gate_delay_ns(),))

    def _compare(self, device, names, wanted, got) -> None:
        got = tuple(got)
        for name, want, value in zip(names, wanted, got, strict=False):
            if (bool(value) if isinstance(want, bool) else int(value)) != want:
                self._raise(FaultCause.READBACK_MISMATCH,
                            f"{device}.{name}: set {want}, read back {value}")

    # -- the run -------------------------------------------------------------------------------

    def _start_pipeline(self) -> None:
        c = self.config
        self._schedule = SlotSchedule(c.pattern_period_ns, c.phase_ns, c.pattern_count)
        self._slot_clock = SlotClock(c.pattern_period_ns)
        self._assembler = TripleAssembler(self._schedule, c.program)
        seq = self._sequence
        truth = TruthTable(seq.truth_centroid_grid, c.frame_period_ns,
                           seq.truth_second_moments if isinstance(seq, SequenceTruth) else None)
        how = Reconstruction(c.scale, c.median, c.min_m00, c.background, c.combine,
                             c.strategy, CENTRE if c.strategy == "moments2" else None,
                             dither_px2_of(c.encoding), c.dark_level,
                             None if c.dual_calibration is None else c.dual_calibration.gain)
        self._dsp = BlockDSP(self._schedule, truth, how,
                             scene_light(self._sequence, c.encoding))
        self._deconvolution = (None if c.detector_tau_ns is None
                               else StreamingDeconvolution(c.detector_tau_ns, c.pattern_period_ns))
        self._samples.clear()
        self._slots.clear()

    def _start_devices(self) -> None:
        self.hw.pattern_dmd.start()  # DMD 2 free-runs; t = 0 is the projector's first frame
        self.hw.projector.start()

    def _stop_devices(self) -> None:
        for device in (self.hw.projector, self.hw.pattern_dmd, self.hw.detector):
            device.stop()

    def _best_effort_stop(self) -> None:
        try:
            self._stop_devices()
        except (HardwareError, TimeoutError, OSError):
            pass

    def _acquire(self, writer, on_block) -> bool:
        """Fetch and process until the last block (True) or an operator abort (False)."""
        last_data = self.clock()
        while not self._abort_requested:
            t0 = self._perf()
            block = self._guard(self._fetch)
            self.report.stage_ns["fetch"] += self._perf() - t0
            if len(block):
                last_data = self.clock()
            elif not block.last:
                self._check_stall(last_data)
                continue
            if block.last:
                return True
            self._emit(self._process(final=False), writer, on_block, fetched_at_ns=t0)
        self._best_effort_stop()
        return False

    def _fetch(self):
        free = self._samples.free
        if free == 0:
            raise RingOverflow("sample", self._samples.capacity, len(self._samples), 0)
        block = self.hw.detector.fetch(min(self.block_samples, free))
        off = block.values_off  # a two-channel detector's off-state path; NaN: one channel
        self._samples.push(values=block.values, markers=block.markers, t_ns=block.t_ns,
                           saturated=block.saturated,
                           values_off=np.full(len(block), np.nan) if off is None else off)
        if len(block):
            self.report.blocks += 1
            self.report.samples += len(block)
        return block

    def _check_stall(self, last_data_ns: int) -> None:
        silent = self.clock() - last_data_ns
        if silent > self.timeout_ns:
            self._raise(FaultCause.DEVICE_TIMEOUT,
                        f"detector stopped answering: no samples for {silent / 1e6:.1f} ms "
                        f"(limit {self.timeout_ns / 1e6:.1f} ms)")
        self._sleep_ns(self.poll_ns)

    def _process(self, *, final: bool) -> BlockOutput:
        """Segment what the sample ring holds, assemble triples, run the DSP on them."""
        t0 = self._perf()
        c = self.config
        samples = self._samples.peek()
        if c.detector_sample_period_ns == 0:
            slots, used = segment_per_slot(samples)
        else:
            slots, used = segment_sampled(samples, c.detector_sample_period_ns, final=final)
        self._samples.consume(used)
        try:
            slots = self._slot_clock.index(slots, final=final)
        except ClockMismatch as exc:
            self._raise(FaultCause.CLOCK_MISMATCH, str(exc))
        slots["corrected"] = self._corrected(slots)
        self._guard(lambda: self._slots.push(**slots))
        triples, used = self._assembler.assemble(self._slots.peek(), final=final,
                                                 period_ns=self._slot_clock.period_ns)
        self._slots.consume(used)
        t1 = self._perf()
        out = self._dsp.process(triples)
        self.report.stage_ns["segment"] += t1 - t0
        self.report.stage_ns["dsp"] += self._perf() - t1
        return out

    def _corrected(self, slots: dict) -> np.ndarray:
        """The slot values after the configured slot corrections (the deconvolution)."""
        if self._deconvolution is None:
            return slots["value"]
        return self._deconvolution.push(slots["value"], slots["n"])

    def _emit(self, out: BlockOutput, writer, on_block, fetched_at_ns: int | None = None
              ) -> None:
        """Hand a processed block to ``on_block`` and the writer; record its latency (from
        the start of its fetch to the end of its write) when ``fetched_at_ns`` is given."""
        t0 = self._perf()
        out.stats = {**self._assembler.stats.as_dict(), **self._slot_clock.stats()}
        self.report.stats = out.stats
        self.report.centroids += len(out)
        if len(out) or len(out.centroid_filtered):
            if on_block is not None:
                on_block(out)
            if writer is not None:
                self._guard(lambda: writer.append(**out.streams()), FaultCause.WRITER_ERROR)
        t1 = self._perf()
        self.report.stage_ns["write"] += t1 - t0
        if fetched_at_ns is not None:
            self.report.block_latency_ns.append(t1 - fetched_at_ns)

    def _finish(self, writer, status: str, reason: str) -> None:
        self.report.status, self.report.reason = status, reason
        if writer is None:
            return
        try:
            writer.close("complete" if status == "complete" else "aborted", reason)
        except OSError:  # the file's own failure is the fault being reported
            if status == "complete":
                raise

    # -- faults --------------------------------------------------------------------------------

    def _raise(self, cause: FaultCause, detail: str):
        """FAULT with its cause: stop the devices (best effort) and raise ControllerFault."""
        fault = self._sm.fail(cause, detail)
        self._best_effort_stop()
        raise ControllerFault(fault)

    def _guard(self, call: Callable, cause: FaultCause | None = None):
        """Run ``call``; a device error, timeout or overflow becomes FAULT with its cause."""
        try:
            return call()
        except ControllerFault:
            raise
        except RingOverflow as exc:
            self._raise(FaultCause.RING_OVERFLOW, str(exc))
        except (TimeoutError, HardwareError, OSError) as exc:
            self._raise(cause or _cause_of(exc), f"{type(exc).__name__}: {exc}")


def _cause_of(exc: BaseException) -> FaultCause:
    text = str(exc).lower()
    if isinstance(exc, TimeoutError) or "timeout" in text or "timed out" in text:
        return FaultCause.DEVICE_TIMEOUT
    return FaultCause.DEVICE_ERROR


def _background_source(background) -> str:
    """"none", "measured" (``"measure"``) or "given" (values)."""
    if background is None:
        return "none"
    if isinstance(background, str):
        if background != "measure":
            raise ValueError(f"background must be None, (b1, ..., bP) or 'measure', got "
                             f"{background!r}")
        return "measured"
    return "given"


def _combine_of(plan) -> tuple | None:
    """The encoding's (P, S) reconstruction as nested tuples; None when it is the identity."""
    combine = plan.combine
    if combine.shape[0] == combine.shape[1] and np.array_equal(combine, np.eye(len(combine))):
        return None
    return tuple(tuple(float(v) for v in row) for row in combine)


def _check_program_mode(program, sample_period_ns: int, tau_ns) -> None:
    """Steps longer than one tick (bit-planes) need the gated integrator and no deconvolution:
    both model slots of one tick."""
    if all(units == 1 for _, units in program):
        return
    if sample_period_ns:
        raise ValueError("a display program with steps of several ticks (bit-planes) needs "
                         "the detector's gated integrator: detector_sample_period_ns = 0")
    if tau_ns is not None:
        raise ValueError("detector deconvolution assumes slots of one tick: it cannot undo a "
                         "display program with steps of several ticks (bit-planes)")


def _check_gate(gate_ns: int, period_ns: int, sample_period_ns: int, tau_ns) -> None:
    """A gate delay must leave part of every slot (shorter than one tick of the pattern
    clock), belongs to the per-slot integrator, and the deconvolution, which inverts the
    response integrated over whole slots, cannot undo a gated one."""
    if not gate_ns:
        return
    if gate_ns >= period_ns:
        raise ValueError(f"gate delay {gate_ns / 1000:g} µs must be shorter than the pattern "
                         f"period ({period_ns / 1000:g} µs): the gate would never open")
    if sample_period_ns:
        raise ValueError("a gate delay needs the detector's per-slot integrator: "
                         "detector_sample_period_ns = 0")
    if tau_ns is not None:
        raise ValueError("detector deconvolution inverts whole-slot integration: it cannot "
                         "undo a gated detector; use one or the other")


def median_for_span(span_ns: int, centroid_period_ns: int) -> int:
    """The odd number of centroids whose span (count × centroid period) is nearest to
    ``span_ns`` (at least 1: no filter): 675 µs is 5 centroids at 135 µs each (45-µs
    patterns) and 1 at 498 µs (166 µs). Odd, so that the median is a sample's value and not
    biased to the upper of two middle ones."""
    check_int("median_span_ns", span_ns, 0, error=ValueError,
              message="median_span_ns must be a whole number of ns >= 0, got {value!r}")
    half = math.floor((span_ns / centroid_period_ns - 1) / 2 + 0.5)
    return 2 * max(half, 0) + 1


def _run_median(median, sequence, pass_ns: int, *, from_span: bool) -> int:
    """The median filter length within contracts.limits.check_median's bounds (MAX_MEDIAN,
    and the run's centroids: one a pass), checked before the run allocates anything; a
    length derived from a span of time is cut to the largest odd count the run holds."""
    passes = len(sequence) * int(sequence.frame_period_ns) // pass_ns
    if from_span:
        median = max(1, min(median, passes if passes % 2 else passes - 1))
    try:
        return check_median(median, centroids=passes)
    except ValueError as exc:
        raise type(exc)(f"median = {median!r}: {exc}") from None  # LimitError stays one


def _check_two_channels(channels: int, tau_ns, background):
    """A two-channel strategy (``dual``) needs a detector of two channels and calibrates its
    backgrounds (a dark run, unless given); it takes no deconvolution (the off detector has
    its own response). Returns the background to use."""
    if channels != 2:
        raise ValueError(f"pattern strategy dual reads two detectors (on- and off-state); "
                         f"this detector has {channels} channel(s): use a bench config with "
                         "a [pmt_off] table, or another strategy")
    if tau_ns is not None:
        raise ValueError("pattern strategy dual takes no deconvolution (its two detectors have "
                         "their own responses): use --deconvolve-tau-us none")
    return "measure" if background is None else background


def _check_background(background, pattern_count: int) -> tuple | None:
    """The background as a tuple of ``pattern_count`` finite floats (or None)."""
    if background is None:
        return None
    values = tuple(float(b) for b in background)
    if len(values) != pattern_count or not all(math.isfinite(v) for v in values):
        raise ValueError(f"background must be {pattern_count} finite numbers (one per "
                         f"pattern), got {list(background)}")
    return values


DARK_SIGMAS = 5.0
"""min_m00 = DARK_SIGMAS · a1 · σ_dark(S1) by default when the background is measured."""


def _default_min_m00(min_m00: float | None, dark_std, a1: float) -> tuple[float, str]:
    """(threshold, source): as given; else 5·|a1|·σ_dark(S1) from a dark run; else 0."""
    if min_m00 is not None:
        return min_m00, "given"
    if dark_std is None:
        return 0.0, "default"
    return DARK_SIGMAS * abs(a1) * float(dark_std[0]), "dark"


def _check_tau(tau_ns) -> float | None:
    if tau_ns is None:
        return None
    # a real number, not an integer: outside check_int
    if isinstance(tau_ns, bool) or not isinstance(tau_ns, int | float | np.number) \
            or not math.isfinite(tau_ns) or tau_ns <= 0:
        raise ValueError(f"detector_tau_ns must be a number of ns > 0, got {tau_ns!r}")
    return float(tau_ns)


def _check_yields_centroids(sequence, program, pattern_period_ns: int,
                            sample_period_ns: int) -> None:
    """Refuse, before anything is uploaded, a timing that can give no centroid: a pass of
    the patterns longer than the whole sequence, or detector samples further apart than the
    shortest slot (a slot the detector never samples has no reading)."""
    pass_ns = sum(units for _, units in program) * pattern_period_ns
    frames = len(sequence)
    duration_ns = frames * int(sequence.frame_period_ns)
    if pass_ns > duration_ns:
        raise ValueError(
            f"one pass of the {len(program)} patterns takes {pass_ns / 1000:g} µs, longer "
            f"than the sequence ({frames} frames × {int(sequence.frame_period_ns) / 1000:g} µs "
            f"= {duration_ns / 1000:g} µs): the run would give no centroid; shorten the "
            "pattern time or give a longer sequence")
    slot_ns = min(units for _, units in program) * pattern_period_ns
    if sample_period_ns > slot_ns:
        raise ValueError(
            f"detector_sample_period_ns = {sample_period_ns} is longer than a pattern slot "
            f"({slot_ns} ns): the detector would miss slots and the run give no centroid; "
            f"sample at most every {slot_ns} ns, or 0 (one integrated sample per slot)")


def scene_light(sequence, encoding: str | None = None) -> SceneLight | None:
    """What DMD 1 shows inside the moment field, frame by frame (None for a sequence without
    frames: the light-change check is then off): the sequence's own ``field_light`` where its
    renderer measured it, else measured here from the frames; for an encoding whose centroid
    comes from dithered planes (``centroid_dither_errors``; the phases of dithered fringes:
    ``centroid_resolution_model``), each frame's resolution too
    (controller.plausibility.dither_resolution, fringe_resolution), measured once per
    sequence object and encoding: every rate of a comparison and every point of a trade-off
    share it."""
    if not isinstance(sequence, SequenceLike):  # the clock and the truth only: no frames
        return None
    frames, bbox = sequence.frames, sequence.bbox
    light = sequence.field_light if isinstance(sequence, SequenceTruth) else None
    if light is None:  # not known from the sequence's making: measured from its frames
        light = field_light(frames, sequence.packing, bbox)
    resolution = None
    errors = None if encoding is None else centroid_dither_errors(encoding)
    model = None if encoding is None else centroid_resolution_model(encoding)
    if errors is not None or model is not None:
        # kept with the sequence object, as its G is (a sequence without a __dict__: not kept)
        kept = getattr(sequence, "__dict__", {}).setdefault("_dither_resolution", {})
        if encoding not in kept:
            bbox = lit_bbox(frames, sequence.packing) if bbox is None else bbox
            kept[encoding] = (dither_resolution(frames, sequence.packing, bbox, errors)
                              if errors is not None
                              else fringe_resolution(frames, sequence.packing, bbox, model))
        resolution = kept[encoding]
    return SceneLight.of(light, int(sequence.frame_period_ns), resolution)


def _check_run_size(sequence, pattern_period_ns: int, sample_period_ns: int) -> None:
    """A run's samples (one per slot, each slot at least one tick; or one per sample period)
    within contracts.limits.MAX_RUN_SAMPLES, before anything is uploaded."""
    name, period = (("detector_sample_period_ns", sample_period_ns) if sample_period_ns
                    else ("pattern_period_ns", pattern_period_ns))
    duration = len(sequence) * int(sequence.frame_period_ns)
    what = "samples" if sample_period_ns else "slots"
    check_size(f"{name} = {period}", run_samples(duration, period), MAX_RUN_SAMPLES,
               f"{what} in a run of {len(sequence)} frames of {sequence.frame_period_ns} ns",
               f"use a longer {name.removesuffix('_ns').replace('_', ' ')} or a shorter "
               "sequence")


def _check_ns(**values) -> None:
    """Integer ns; periods within their floor (pattern period > 0, sampling >= 0)."""
    floors = {"pattern_period_ns": 1, "detector_sample_period_ns": 0, "gate_delay_ns": 0}
    for name, value in values.items():
        check_int(f"{name} (ns)", value)
        if name in floors and value < floors[name]:
            raise ValueError(f"{name} = {value}: must be >= {floors[name]} ns")


@dataclass(frozen=True)
class _Timing:
    """A run's times in integer ns, from its RunSettings and its plane time."""

    period_ns: int
    phase_ns: int
    sample_period_ns: int
    gate_delay_ns: int
    median_span_ns: int | None
    tau_ns: float | None


def _timing_of(settings: RunSettings, pattern_period_ns: int, tau_ns) -> _Timing:
    """The settings' times as the devices take them (integer ns, checked) and the
    deconvolution's time constant: ``tau_ns`` when the caller resolved it, else the settings'
    (``"auto"`` needs the bench config: refused here)."""
    gate_ns = us_to_ns(settings.gate_delay_us, "gate_delay_us", zero=True)
    _check_ns(pattern_period_ns=pattern_period_ns, phase_ns=settings.pattern_phase_ns,
              detector_sample_period_ns=settings.sample_period_ns, gate_delay_ns=gate_ns)
    if tau_ns is None:
        tau_ns = settings.deconvolve_tau_ns()
        if tau_ns == "auto":
            raise ValueError("deconvolve_tau_us = 'auto' is the emulated bench config's time "
                             "constant, which the controller does not know: resolve it first "
                             "(dmdbench.corrections.resolve_tau_ns) and pass detector_tau_ns")
    span = settings.median_filter().get("median_us")
    return _Timing(int(pattern_period_ns), int(settings.pattern_phase_ns),
                   int(settings.sample_period_ns), gate_ns,
                   None if span is None else us_to_ns(span, "median_us", zero=True),
                   _check_tau(tau_ns))
