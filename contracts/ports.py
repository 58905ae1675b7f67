"""The three ports the firmware talks to. Emulated and real drivers fill in the same methods.

Time is integer ns on the projector's axis (t = 0 at the start of projector frame 0). The
firmware never asks which implementation it has (DESIGN.md, "One code path").

Detector samples come in blocks (``SampleBlock``) with the DMD 2 trigger/marker channel:
``markers`` bit 0 (``MARK_SLOT``) is set on the first sample of every pattern slot (DMD 2's
trigger out), bit 1 (``MARK_FIRST``) on the first sample of the first pattern of the set (S1).
In per-slot integration mode (``sample_period_ns == 0``) every sample is one whole slot.

A detector may carry two channels (``Detector.channels()``): the PMT on DMD 2's on-state path
(channel 0, ``values``) and a second one on its off-state path (channel 1, ``values_off``),
sampled on the same clock and markers.
"""

from __future__ import annotations

import math
import zlib
from abc import ABC, abstractmethod
from dataclasses import dataclass

import numpy as np
from dmdbench.contracts.checks import check_bool, check_int
from dmdbench.contracts.limits import (
    DMD_COLS,
    DMD_ROWS,
    MAX_FETCH_SAMPLES,
    MAX_PERIOD_NS,
    MAX_PHASE_NS,
    MAX_PROGRAM_STEPS,
    MAX_PROGRAM_UNITS,
    PACKINGS,
)

MARK_SLOT = 1
MARK_FIRST = 2


@dataclass(frozen=True)
class Identity:
    """What ``*IDN?`` answers: manufacturer, model, serial, firmware (and protocol) version."""

    manufacturer: str
    model: str
    serial: str
    firmware: str

    def __str__(self) -> str:
        return f"{self.manufacturer},{self.model},{self.serial},{self.firmware}"


@dataclass(frozen=True)
class SampleBlock:
    """Consecutive detector samples. ``values`` float64 (photoelectrons, or ADC codes when the
    digitiser stage runs); ``markers`` uint8 bit flags; ``t_ns`` int64 start time of each sample;
    ``saturated`` bool (ADC clipped, on either channel); ``last`` is True on the final block
    of a run; ``values_off`` the second channel (the off-state detector) of a two-channel
    detector, None for one channel."""

    values: np.ndarray
    markers: np.ndarray
    t_ns: np.ndarray
    saturated: np.ndarray
    last: bool = False
    values_off: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self.values)


class HardwareError(RuntimeError):
    """A device answered with an error or not at all: names the device and the command."""

    def __init__(self, device: str, command: str, message: str):
        self.device, self.command = device, command
        super().__init__(f"{device}: {command}: {message}")





def check_timing(period_name: str, period_ns, phase_ns) -> tuple[int, int]:
    """(period_ns, phase_ns) as ints: period in [1, 10^12] ns, |phase| <= 10^15 ns."""
    return (check_int(period_name, period_ns, 1, MAX_PERIOD_NS),
            check_int("phase_ns", phase_ns, -MAX_PHASE_NS, MAX_PHASE_NS))


def check_sequence(sequence) -> None:
    """A sequences.Sequence-like: ``frames`` (F >= 1, 768, W) uint8 for its ``packing``.

    The probes here check a caller's object at the port, so a missing attribute is named in a
    ValueError, not met later as an AttributeError (contracts sits below sequences and cannot
    use sequences.protocol.SequenceLike)."""
    packing = getattr(sequence, "packing", None)  # optional: checked, named when missing
    if packing not in PACKINGS:
        raise ValueError(f"sequence.packing must be one of {', '.join(PACKINGS)}, got "
                         f"{packing!r}")
    frames = getattr(sequence, "frames", None)  # optional: checked, named when missing
    want = (DMD_ROWS, PACKINGS[packing])
    # an array or an array-like (h5py dataset, memmap, ChunkedFrames): checked here
    array_like = all(hasattr(frames, a) for a in ("shape", "dtype", "__getitem__"))
    if (not array_like or frames.dtype != np.uint8 or len(frames.shape) != 3
            or tuple(frames.shape[1:]) != want or frames.shape[0] < 1):
        got = getattr(frames, "shape", type(frames).__name__)
        raise ValueError(f"sequence.frames must be (F >= 1, {want[0]}, {want[1]}) uint8 for "
                         f"{packing}, got {got}")
    check_int("sequence.frame_period_ns", sequence.frame_period_ns, 1, MAX_PERIOD_NS)


def check_patterns(patterns, *, grey: bool = False) -> np.ndarray:
    """(P >= 1, 768, 1024) patterns: binary 0/1 as uint8, or (``grey``: a device that can show
    them, the emulator's ideal DMD) non-negative integer weights as they are."""
    patterns = np.asarray(patterns)
    if patterns.ndim != 3 or patterns.shape[1:] != (DMD_ROWS, DMD_COLS) or patterns.shape[0] < 1:
        raise ValueError(f"patterns must be (P >= 1, {DMD_ROWS}, {DMD_COLS}) 0/1, got "
                         f"{patterns.shape}")
    if patterns.dtype != bool and not np.issubdtype(patterns.dtype, np.integer):
        raise ValueError(f"patterns must be binary 0/1 (bool or integer), got {patterns.dtype}")
    if patterns.dtype == bool or (patterns.min() >= 0 and patterns.max() <= 1):
        return patterns.astype(np.uint8, copy=False)
    if not grey:
        raise ValueError("patterns must be binary 0/1: a DMD shows binary planes only; dither "
                         "grey patterns first, or show them as bit-planes")
    if patterns.min() < 0:
        raise ValueError("grey pattern weights must be >= 0")
    return patterns


def is_binary(patterns: np.ndarray) -> bool:
    p = np.asarray(patterns)
    return p.dtype == np.bool_ or (np.issubdtype(p.dtype, np.integer) and p.min() >= 0
                                    and p.max() <= 1)


def pattern_bytes(patterns: np.ndarray) -> bytes:
    """The bytes a pattern upload carries: 0/1 patterns packed ALP_DATA_BINARY_TOPDOWN
    (``np.packbits(axis=-1)``, (P, 768, 128)); grey integer weights as their C-order bytes."""
    p = np.ascontiguousarray(patterns)
    if is_binary(p):
        return np.packbits(p.astype(bool), axis=-1).tobytes()
    return p.tobytes()


def pattern_crc(patterns: np.ndarray) -> int:
    """CRC-32 of ``pattern_bytes``: what ``PatternDMD.load_patterns`` answers."""
    return zlib.crc32(pattern_bytes(patterns)) & 0xFFFFFFFF


def check_program(program) -> tuple[tuple[int, int], ...]:
    """1..MAX_PROGRAM_STEPS steps (plane >= 0, 1 <= units <= MAX_PROGRAM_UNITS) as int pairs."""
    try:
        pairs = [tuple(step) for step in program]
    except TypeError:
        raise TypeError(f"a display program is a sequence of (plane, units), got {program!r}"
                        ) from None
    if not 1 <= len(pairs) <= MAX_PROGRAM_STEPS or any(len(p) != 2 for p in pairs):
        raise ValueError(f"a display program is 1..{MAX_PROGRAM_STEPS} (plane, units) pairs, "
                         f"got {program!r}")
    return tuple((check_int("program plane", q, 0),
                  check_int("program units", u, 1, MAX_PROGRAM_UNITS)) for q, u in pairs)


def frames_crc32(frames: np.ndarray) -> int:
    """CRC-32 of the (F, 768, W) stored frame bytes, C order, as ``SEQ:CRC?`` answers (frames
    made chunk by chunk give their own, ``frames.crc32()``, without being built whole)."""
    if hasattr(frames, "crc32"):  # optional: a ChunkedFrames' own, without building them whole
        return int(frames.crc32())
    return zlib.crc32(np.ascontiguousarray(frames, dtype=np.uint8))


class Device(ABC):
    """Common to the three ports: identify, reset, status, stop; ``close`` releases the
    link.

    A driver fills in the ``_..._hw`` hooks, each an ``abstractmethod``: a driver missing one
    cannot be made (python-microscope's habit). The public methods validate, the hooks do the
    I/O; ``docs/hardware.md`` has a template."""

    kind = ""

    def __init__(self, url: str = ""):
        self.url = url

    def identify(self) -> Identity:
        return self._identify_hw()

    def reset(self) -> None:
        self._reset_hw()

    def status(self) -> str:
        return self._status_hw()

    def stop(self) -> None:
        """Stop playing (a DMD) or acquiring (the detector)."""
        self._stop_hw()

    def close(self) -> None:  # noqa: B027 - a link to release is optional: in-process has none
        """Release the link (nothing to do for in-process devices)."""

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.url!r})"

    @abstractmethod
    def _identify_hw(self) -> Identity:
        """The instrument's identity (``*IDN?``)."""

    @abstractmethod
    def _reset_hw(self) -> None:
        """Back to the power-on state (``*RST``)."""

    @abstractmethod
    def _status_hw(self) -> str:
        """idle | playing | armed | ... as the instrument reports it."""

    @abstractmethod
    def _stop_hw(self) -> None:
        """Stop playing or acquiring."""


class Player(Device):
    """A DMD: plays on its own clock from ``start`` until ``stop``; ``timing`` reads the clock
    back as it was set."""

    def timing(self) -> tuple:
        return self._timing_hw()

    def start(self) -> None:
        self._start_hw()

    @abstractmethod
    def _timing_hw(self) -> tuple:
        """The clock as the device holds it."""

    @abstractmethod
    def _start_hw(self) -> None:
        """Start playing on the device's clock."""

    @abstractmethod
    def _set_timing_hw(self, period_ns: int, phase_ns: int, *args) -> None:
        """Set the clock: period and phase (ns, checked); the projector also ``loop``."""


class Projector(Player):
    """DMD 1, the scene projector: plays a sequence of frames on its clock.

    ``load_sequence`` uploads the frames and then sets the frame period to the sequence's own
    ``frame_period_ns`` (phase and loop kept): call ``set_timing`` after it to play at another
    rate."""

    kind = "projector"

    def load_sequence(self, sequence) -> None:
        check_sequence(sequence)
        self._load_sequence_hw(sequence)
        _, phase_ns, loop = self.timing()
        self.set_timing(int(sequence.frame_period_ns), phase_ns, loop)

    def set_timing(self, frame_period_ns: int, phase_ns: int = 0, loop: bool = False) -> None:
        period, phase = check_timing("frame_period_ns", frame_period_ns, phase_ns)
        self._set_timing_hw(period, phase, check_bool("loop", loop))

    def timing(self) -> tuple[int, int, bool]:
        """(frame_period_ns, phase_ns, loop)."""
        return self._timing_hw()

    @abstractmethod
    def _load_sequence_hw(self, sequence) -> None:
        """Upload the frames (checked by ``check_sequence``)."""


class PatternDMD(Player):
    """DMD 2: binary patterns shown in order on the pattern clock."""

    kind = "pattern_dmd"

    shows_grey = False
    """True for a device that can show integer grey weights in one plane (the emulator's ideal
    DMD only: a real DMD's mirrors are on or off)."""

    def load_patterns(self, binary) -> int:
        return self._load_patterns_hw(check_patterns(binary, grey=self.shows_grey))

    def patterns_crc(self) -> int:
        return self._patterns_crc_hw()

    def set_timing(self, pattern_period_ns: int, phase_ns: int = 0) -> None:
        self._set_timing_hw(*check_timing("pattern_period_ns", pattern_period_ns, phase_ns))

    def set_program(self, program) -> None:
        """The display program: step j shows plane ``program[j][0]`` for ``program[j][1]`` ticks
        of the pattern clock, repeating, one trigger out per step. ``load_patterns`` resets it
        to each plane once for one tick."""
        self._set_program_hw(check_program(program))

    def program(self) -> tuple[tuple[int, int], ...]:
        """Read back the display program as the device holds it."""
        return tuple((int(q), int(u)) for q, u in self._program_hw())

    @abstractmethod
    def _load_patterns_hw(self, binary) -> int:
        """Upload the (P, 768, 1024) planes (checked); returns their CRC-32."""

    @abstractmethod
    def _patterns_crc_hw(self) -> int:
        """CRC-32 of the planes the device holds."""

    @abstractmethod
    def _set_program_hw(self, program) -> None:
        """Hold the display program ((plane, units), ...; checked)."""

    @abstractmethod
    def _program_hw(self):
        """The display program as the device holds it."""


class Detector(Device):
    """The PMT behind its amplifier and digitiser, with DMD 2's trigger on a marker channel.

    ``fetch`` hands out at most ``MAX_FETCH_SAMPLES`` per call on every implementation, so
    block boundaries agree."""

    kind = "detector"

    def configure(self, *, gain: float = 1.0, sample_period_ns: int = 0) -> None:
        # a real number, not an integer: outside check_int
        if isinstance(gain, bool) or not isinstance(gain, int | float | np.number):
            raise TypeError(f"gain must be a number, got {gain!r}")
        if not math.isfinite(gain) or gain <= 0:
            raise ValueError(f"gain must be finite and > 0, got {gain}")
        period = check_int("sample_period_ns", sample_period_ns, 0, MAX_PERIOD_NS)
        self._configure_hw(float(gain), period)

    def configuration(self) -> dict:
        """{"gain": float, "sample_period_ns": int}."""
        return self._configuration_hw()

    def set_gate(self, delay_ns: int) -> None:
        """Gated integration: each slot's value integrates the detector's output only from
        ``delay_ns`` after the slot's trigger to the slot's end (0: the whole slot), so the
        settling of a slow detector is left out at the cost of the light before the gate
        opens. Per-slot mode only (sample_period_ns = 0)."""
        self._set_gate_hw(check_int("gate_delay_ns", delay_ns, 0, MAX_PERIOD_NS))

    def gate_delay_ns(self) -> int:
        """The gate delay as the detector holds it (ns)."""
        return int(self._gate_hw())

    def _set_gate_hw(self, delay_ns: int) -> None:
        """A detector without a gate integrates whole slots: only 0 is accepted."""
        if delay_ns:
            raise HardwareError(self.kind, "set_gate", f"gate delay {delay_ns} ns: this "
                                "detector integrates whole slots (no gate); use 0")

    def _gate_hw(self) -> int:
        return 0

    def channels(self) -> int:
        """1, or 2 for a detector that also reads DMD 2's off-state path (``values_off``)."""
        return int(self._channels_hw())

    def _channels_hw(self) -> int:
        """One channel unless the driver says otherwise."""
        return 1

    def arm(self) -> None:
        self._arm_hw()

    def fetch(self, max_samples: int) -> SampleBlock:
        n = check_int("max_samples", max_samples, 1)
        return self._fetch_hw(min(n, MAX_FETCH_SAMPLES))

    @abstractmethod
    def _configure_hw(self, gain: float, sample_period_ns: int) -> None:
        """Set the gain and the sampling (checked)."""

    @abstractmethod
    def _configuration_hw(self) -> dict:
        """{"gain", "sample_period_ns"} as the detector holds them."""

    @abstractmethod
    def _arm_hw(self) -> None:
        """Wait for the first trigger."""

    @abstractmethod
    def _fetch_hw(self, max_samples: int) -> SampleBlock:
        """At most ``max_samples`` samples acquired since the last fetch."""
