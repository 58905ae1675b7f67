"""Small in-memory instruments for firmware unit tests (contracts.ports ports), with faults.

``FakeDetector`` plays a given array of slot intensities as the detector would deliver them:
per-slot (one integrated sample per slot) or sampled (``samples_per_slot`` samples per slot),
with MARK_SLOT on each slot's first sample and MARK_FIRST on S1's. Faults: drop the marker of
given slots (``drop_markers``; in per-slot mode ``merge=True`` makes the integrator swallow the
next slot instead), start mid-triple (``first_slot``), stall (``stall_after`` samples, then
nothing), a CRC-style HardwareError (``error_after`` samples), ignore ``max_samples``, or any
edit of the sample arrays (``tamper``).

``FakeWorld`` builds the three devices around an ``EmulatedBench`` so a controller run on the
fakes can be compared with the direct emulated path without the real drivers.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from dmdbench.contracts.ports import (
    MARK_FIRST,
    MARK_SLOT,
    HardwareError,
    Identity,
    SampleBlock,
    pattern_crc,
)
from dmdbench.contracts.protocol.spec import PROTOCOL_VERSION


class FakeClock:
    """Integer-ns clock; ``sleep_ns`` advances it (no wall-clock time passes), and every read
    advances it by ``tick_ns``."""

    def __init__(self, start_ns: int = 0, tick_ns: int = 0):
        self.now_ns, self.tick_ns = int(start_ns), int(tick_ns)

    def __call__(self) -> int:
        self.now_ns += self.tick_ns
        return self.now_ns

    def sleep_ns(self, ns: int) -> None:
        self.now_ns += int(ns)


class _Device:
    kind = "device"

    def __init__(self):
        self.state = "idle"
        self.calls: list[str] = []

    def identify(self) -> Identity:
        return Identity("dmdbench", f"{self.kind}-fake", "0001", f"1.0 protocol={PROTOCOL_VERSION}")

    def reset(self) -> None:
        self.calls.append("reset")
        self.state = "idle"

    def start(self) -> None:
        self.calls.append("start")
        self.state = "running"

    def stop(self) -> None:
        self.calls.append("stop")
        self.state = "done" if self.state == "running" else self.state

    def status(self) -> str:
        return self.state


class FakeProjector(_Device):
    kind = "projector"

    def __init__(self, timing_error: int = 0):
        super().__init__()
        self.sequence, self.timing_error = None, timing_error
        self._timing = (0, 0, False)

    def load_sequence(self, sequence) -> None:
        self.sequence, self.state = sequence, "loaded"

    def set_timing(self, frame_period_ns: int, phase_ns: int = 0, loop: bool = False) -> None:
        self._timing = (int(frame_period_ns) + self.timing_error, int(phase_ns), bool(loop))

    def timing(self):
        return self._timing


class FakePatternDMD(_Device):
    kind = "pattern_dmd"

    def __init__(self, crc_error: bool = False, timing_error: int = 0):
        super().__init__()
        self.crc_error, self.timing_error = crc_error, timing_error
        self.patterns, self._crc, self._timing = None, 0, (0, 0)

    def load_patterns(self, binary: np.ndarray) -> int:
        self.patterns = np.asarray(binary)
        self._crc = pattern_crc(self.patterns) ^ (0x1 if self.crc_error else 0)
        self.state = "loaded"
        return self._crc

    def patterns_crc(self) -> int:
        return self._crc

    def set_timing(self, pattern_period_ns: int, phase_ns: int = 0) -> None:
        self._timing = (int(pattern_period_ns) + self.timing_error, int(phase_ns))

    def set_program(self, steps) -> None:
        self._program = tuple(tuple(step) for step in steps)

    def program(self):
        return getattr(self, "_program", ())

    def timing(self):
        return self._timing


@dataclass
class SlotStream:
    """Slot intensities (per slot n = first_slot, first_slot + 1, …) on a pattern clock."""

    values: np.ndarray
    period_ns: int
    phase_ns: int = 0
    first_slot: int = 0
    pattern_count: int = 3
    saturated: np.ndarray | None = None

    def samples(self, samples_per_slot: int, drop: set, merge: bool):
        """(values, markers, t_ns, saturated) of the whole stream, vectorised."""
        n_slots = len(self.values)
        n = self.first_slot + np.arange(n_slots)
        sat = (np.zeros(n_slots, bool) if self.saturated is None
               else np.asarray(self.saturated, bool))
        marks = np.full(n_slots, MARK_SLOT, np.uint8) | np.where(
            n % self.pattern_count == 0, MARK_FIRST, 0).astype(np.uint8)
        dropped = np.isin(n, list(drop))
        marks[dropped] = 0
        k = samples_per_slot
        if k == 0:
            t = self.phase_ns + n * self.period_ns
            values = np.asarray(self.values, np.float64)
            if merge:  # the integrator was not re-triggered: slot n−1 swallows slot n
                keep = ~dropped
                sums = np.add.reduceat(values, np.flatnonzero(keep)) if keep.any() else values
                return sums, marks[keep], t[keep], sat[keep]
            return values, marks, t, sat
        base = np.floor(np.asarray(self.values, np.float64) / k)
        per = np.repeat(base, k).reshape(n_slots, k)
        per[:, 0] += np.asarray(self.values, np.float64) - base * k  # exact integer split
        sample_ns = self.period_ns // k
        t = (self.phase_ns + n[:, None] * self.period_ns + np.arange(k) * sample_ns).ravel()
        m = np.zeros((n_slots, k), np.uint8)
        m[:, 0] = marks
        return per.ravel(), m.ravel(), t, np.repeat(sat, k)


class FakeDetector(_Device):
    """Delivers a SlotStream once armed and started (``start_playing`` by the world)."""

    kind = "detector"

    def __init__(self, stream: SlotStream | None = None, *, samples_per_slot: int | None = None,
                 drop_markers=(), merge: bool = False, stall_after: int | None = None,
                 error_after: int | None = None, ignore_max: bool = False,
                 config_error: int = 0, tamper=None):
        super().__init__()
        self.stream, self.samples_per_slot = stream, samples_per_slot
        self.drop, self.merge = set(drop_markers), merge
        self.stall_after, self.error_after = stall_after, error_after
        self.ignore_max, self.config_error = ignore_max, config_error
        self.tamper = tamper  # f(values, markers, t_ns, saturated) edits the stream in place
        self._config = {"gain": 1.0, "sample_period_ns": 0}
        self._data = None
        self._pos = 0
        self.fetches = 0

    def configure(self, *, gain: float = 1.0, sample_period_ns: int = 0) -> None:
        self._config = {"gain": float(gain),
                        "sample_period_ns": int(sample_period_ns) + self.config_error}

    def configuration(self) -> dict:
        return dict(self._config)

    def set_gate(self, delay_ns: int) -> None:
        self._config["gate_delay_ns"] = int(delay_ns)

    def gate_delay_ns(self) -> int:
        return self._config.get("gate_delay_ns", 0)

    def arm(self) -> None:
        self.state = "armed"

    def start_playing(self) -> None:
        """Both DMDs play: the samples of the stream become available."""
        k = self.samples_per_slot
        if k is None:
            sp = self._config["sample_period_ns"]
            k = 0 if sp == 0 else self.stream.period_ns // sp
        self._data = self.stream.samples(k, self.drop, self.merge)
        if self.tamper is not None:
            self.tamper(*self._data)
        self._pos = 0
        self.state = "running"

    def fetch(self, max_samples: int) -> SampleBlock:
        self.fetches += 1
        if self._data is None:
            return _block(np.zeros(0), np.zeros(0, np.uint8), np.zeros(0, np.int64),
                          np.zeros(0, bool), False)
        total = len(self._data[0])
        if self.error_after is not None and self._pos >= self.error_after:
            raise HardwareError("detector", "FETC?", "CRC mismatch in sample block")
        stop = total if self.ignore_max else min(total, self._pos + int(max_samples))
        for limit in (self.stall_after, self.error_after):
            if limit is not None:
                stop = min(stop, max(limit, self._pos))
        sl = slice(self._pos, stop)
        self._pos = stop
        last = stop == total and self.stall_after is None
        return _block(*(a[sl] for a in self._data), last)


def _block(values, markers, t_ns, saturated, last) -> SampleBlock:
    return SampleBlock(np.asarray(values, np.float64), np.asarray(markers, np.uint8),
                       np.asarray(t_ns, np.int64), np.asarray(saturated, bool), bool(last))


@dataclass
class FakeHardware:
    """The three fakes; starting both DMDs (pattern DMD, then projector) starts the stream."""

    projector: FakeProjector = field(default_factory=FakeProjector)
    pattern_dmd: FakePatternDMD = field(default_factory=FakePatternDMD)
    detector: FakeDetector = field(default_factory=FakeDetector)
    urls: dict = field(default_factory=lambda: dict.fromkeys(
        ("projector", "pattern_dmd", "detector"), "fake://"))

    def __post_init__(self):
        start = self.projector.start

        def start_and_play():
            start()
            if self.detector.state == "armed" and self.pattern_dmd.state == "running":
                self.detector.start_playing()

        self.projector.start = start_and_play


def stream_hardware(values, period_ns: int, *, phase_ns: int = 0, first_slot: int = 0,
                    saturated=None, **detector_options) -> FakeHardware:
    """FakeHardware whose detector plays ``values`` as slots first_slot, first_slot + 1, …"""
    stream = SlotStream(np.asarray(values, np.float64), period_ns, phase_ns, first_slot,
                        saturated=saturated)
    return FakeHardware(detector=FakeDetector(stream, **detector_options))


class FakeWorldDetector(FakeDetector):
    """A FakeDetector whose stream is the EmulatedBench acquisition of what the DMDs hold."""

    def __init__(self, world: FakeHardware, backend: str = "numpy", **options):
        super().__init__(None, **options)
        self.world, self.backend = world, backend

    def start_playing(self) -> None:
        from dmdbench.bench.emulator import EmulatedBench
        from dmdbench.contracts.timeline import Clock

        period, phase = self.world.pattern_dmd.timing()
        bench = EmulatedBench(self.world.projector.sequence, self.world.pattern_dmd.patterns,
                              backend=self.backend)
        acq = bench.acquire(Clock(period, phase))
        first = int(Clock(period, phase).tick_at(acq.schedule[0, 0])) if len(acq.schedule) else 0
        self.stream = SlotStream(acq.intensities, period, phase, first,
                                 pattern_count=bench.pattern_count)
        super().start_playing()


def world_hardware(backend: str = "numpy", **detector_options) -> FakeHardware:
    """Fake projector and pattern DMD with the emulated bench's physics behind the detector."""
    hw = FakeHardware()
    hw.detector = FakeWorldDetector(hw, backend, **detector_options)
    return hw


@dataclass
class TinyPatterns:
    """A PatternSet stand-in: P small 0/1 patterns and their scale (S1 all ones)."""

    scale: tuple = (1.0, 256.0, 256.0)

    def weights(self, encoding: str = "dithered"):
        binary = np.zeros((len(self.scale), 4, 16), np.uint8)
        binary[0] = 1
        binary[1, :, 8:] = 1
        binary[2, 2:] = 1
        return binary, np.asarray(self.scale, np.float64)

    @property
    def count(self) -> int:
        return len(self.scale)


@dataclass(eq=False)
class FakeSequence:
    """What the controller needs of a Sequence: its clock and its per-frame truth."""

    frame_period_ns: int = 45_000
    truth_centroid_grid: np.ndarray = field(
        default_factory=lambda: np.tile([[128.5, 100.0]], (100, 1)))

    def __len__(self) -> int:
        return len(self.truth_centroid_grid)


def triple_values(n_triples: int, xy=(128.0, 64.0), m00: float = 1000.0,
                  scale=(1.0, 256.0, 256.0)) -> np.ndarray:
    """Slot intensities of ``n_triples`` passes whose centroid is ``xy`` (exact in binary)."""
    one = [m00, xy[0] * m00 / scale[1], xy[1] * m00 / scale[2]]
    return np.tile(one, n_triples)


def small_run_writer(path, **kw):
    """A RunWriter of a one-line config and one 8-mirror pattern."""
    from dmdbench.controller.run_file import RunWriter

    return RunWriter(path, config_toml="[run]\nx = 1\n", patterns_binary=np.eye(8)[None],
                     patterns_scale=np.array([1.0]), **kw)


def left_running(path, **attrs):
    """A closed run file at ``path`` whose status says "running", with ``attrs`` set."""
    import h5py

    small_run_writer(path).close()
    with h5py.File(path, "r+") as f:
        f.attrs["status"] = "running"
        for key, value in attrs.items():
            f.attrs[key] = value
