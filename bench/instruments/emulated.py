"""In-process emulated instruments: ordinary devices holding one shared ``EmulatedWorld``.

    world = EmulatedWorld(backend="numpy")
    projector = EmulatedProjector(world)
    pattern_dmd = EmulatedPatternDMD(world)
    detector = EmulatedDetector(world)

They implement the ports exactly as the serial drivers do (the same validation, in the port
classes of contracts/ports.py); bench/serve wraps these same classes in the protocol server,
so the bytes a host reads over a pty are computed by this code. A refused request raises
HardwareError(kind, method, why), e.g. changing the timing of a playing DMD.
"""

from __future__ import annotations

import zlib

import numpy as np
from dmdbench.bench.instruments.world import EmulatedWorld
from dmdbench.bench.scene_projector import FrameStore
from dmdbench.contracts.ports import (
    DMD_COLS,
    DMD_ROWS,
    Detector,
    Identity,
    PatternDMD,
    Projector,
    SampleBlock,
    is_binary,
    pattern_bytes,
    pattern_crc,
)
from dmdbench.contracts.protocol.client import identity_line, parse_identity

EMULATOR_FIRMWARE_VERSION = "0.1.0"


class _Emulated:
    """identify / status / reset over the world, whose attribute ``_slot`` holds this device's
    state; ``url`` is "emulated://"."""

    _slot = ""
    _label = ""  # how a refusal names the device

    def __init__(self, world: EmulatedWorld, url: str = "emulated://"):
        self.world, self.url = world, url

    @property
    def _state(self):
        return getattr(self.world, self._slot)

    def _status_hw(self) -> str:
        return self._state.state

    def _reset_hw(self) -> None:
        setattr(self.world, self._slot, type(self._state)())
        self.world.cancel_run()

    def _check_stopped(self, command: str) -> None:
        self._refuse(command, self._state.state != "running", f"{self._label} is playing: "
                                                              "stop it first")

    def _start_in_world(self) -> None:
        """Play; a run the world refuses to start leaves this device as it was."""
        before = self._state.state
        self._state.state = "running"
        try:
            self.world.maybe_start()
        except BaseException:
            self._state.state = before
            raise

    def _identify_hw(self) -> Identity:
        return parse_identity(identity_line(self.kind, self.world.serial,
                                            EMULATOR_FIRMWARE_VERSION))

    def _refuse(self, command: str, ok: bool, why: str) -> None:
        self.world.require(self.kind, command, ok, why)


class EmulatedProjector(_Emulated, Projector):
    """DMD 1 of the world. Beyond the hal port, the box-wise upload the protocol server uses:
    ``clear_frames``, ``put_frame``, ``frame_count``, ``frames_crc``."""

    _slot, _label = "projector", "projector"

    def _load_sequence_hw(self, sequence) -> None:
        self._check_stopped("load_sequence")
        self._state.source, self._state.state = sequence, "loaded"

    def clear_frames(self) -> None:
        self._check_stopped("clear_frames")
        self._state.source, self._state.state = None, "idle"

    def put_frame(self, k: int, r0: int, c0: int, rows: int, cols: int, packing: str,
                  data: bytes) -> None:
        """Frame k is dark but for the box [r0, r0+rows) × [c0, c0+cols) of stored bytes."""
        self._check_stopped("put_frame")
        if not isinstance(self._state.source, FrameStore):
            self._state.source = FrameStore()
        self._state.source.put(k, r0, c0, rows, cols, packing, data)
        self._state.state = "loaded"

    def frame_count(self) -> int:
        return self.world.frame_count()

    def frames_crc(self) -> int:
        return self.world.frames_crc()

    def _set_timing_hw(self, period_ns: int, phase_ns: int, loop: bool) -> None:
        self._check_stopped("set_timing")
        s = self._state
        s.frame_period_ns, s.phase_ns, s.loop = period_ns, phase_ns, loop

    def _timing_hw(self) -> tuple[int, int, bool]:
        s = self._state
        return s.frame_period_ns, s.phase_ns, s.loop

    def _start_hw(self) -> None:
        self._refuse("start", self.frame_count() > 0, "no sequence loaded")
        self._start_in_world()

    def _stop_hw(self) -> None:
        self._state.state = "loaded" if self._state.source is not None else "idle"


class EmulatedPatternDMD(_Emulated, PatternDMD):
    """DMD 2 of the world; ``load_packed`` takes the ALP bytes the protocol carries."""

    _slot, _label = "pattern", "pattern DMD"

    shows_grey = True  # the emulator's ideal DMD also shows integer grey weights

    def _load_patterns_hw(self, patterns: np.ndarray) -> int:
        if is_binary(patterns):
            return self.load_packed(pattern_bytes(patterns))
        self._check_stopped("load_patterns")
        weights = np.array(patterns, copy=True)
        weights.flags.writeable = False
        self._state.load(weights, pattern_crc(weights))
        return self._state.crc

    def load_packed(self, data: bytes) -> int:
        """Patterns from (P, 768, 128) ALP_DATA_BINARY_TOPDOWN bytes; returns their CRC-32."""
        self._check_stopped("load_patterns")
        row_bytes = DMD_COLS // 8
        if not data or len(data) % (DMD_ROWS * row_bytes):
            raise ValueError(f"pattern data of {len(data)} bytes is not a whole number of "
                             f"768 x 128-byte patterns")
        packed = np.frombuffer(data, np.uint8).reshape(-1, DMD_ROWS, row_bytes)
        binary = np.unpackbits(packed, axis=-1)
        binary.flags.writeable = False
        self._state.load(binary, zlib.crc32(data))
        return self._state.crc

    def pattern_count(self) -> int:
        return 0 if self._state.binary is None else int(self._state.binary.shape[0])

    def _patterns_crc_hw(self) -> int:
        return self._state.crc

    def _set_timing_hw(self, period_ns: int, phase_ns: int) -> None:
        self._check_stopped("set_timing")
        self._state.pattern_period_ns, self._state.phase_ns = period_ns, phase_ns

    def _timing_hw(self) -> tuple[int, int]:
        return self._state.pattern_period_ns, self._state.phase_ns

    def _set_program_hw(self, program: tuple[tuple[int, int], ...]) -> None:
        self._check_stopped("set_program")
        count = self.pattern_count()
        self._refuse("set_program", count > 0, "no patterns loaded")
        bad = [q for q, _ in program if q >= count]
        self._refuse("set_program", not bad, f"plane {bad[0] if bad else 0} does not exist: "
                                             f"{count} planes are loaded")
        self._state.program = program

    def _program_hw(self) -> tuple[tuple[int, int], ...]:
        return self._state.shown_program()

    def _start_hw(self) -> None:
        self._refuse("start", self._state.binary is not None, "no patterns loaded")
        self._start_in_world()

    def _stop_hw(self) -> None:
        self._state.state = "loaded" if self._state.binary is not None else "idle"


class EmulatedDetector(_Emulated, Detector):
    """The world's PMT. ``fetch`` continues from its own cursor; ``fetch_at(start, n)`` is the
    idempotent form the protocol server uses (``FETC? n,start``)."""

    _slot, _label = "detector", "detector"

    def _reset_hw(self) -> None:
        setattr(self.world, self._slot, type(self._state)())
        self.world.drop_run()

    def _configure_hw(self, gain: float, sample_period_ns: int) -> None:
        self._refuse("configure", self._state.state in ("idle", "done"),
                     f"detector is {self._state.state}: stop it first")
        why = self.world.refuse_detector_setup(gain, sample_period_ns)
        self._refuse("configure", why is None, why or "")
        self._state.gain, self._state.sample_period_ns = gain, sample_period_ns

    def _configuration_hw(self) -> dict:
        return {"gain": self._state.gain, "sample_period_ns": self._state.sample_period_ns}

    def _set_gate_hw(self, delay_ns: int) -> None:
        self._refuse("set_gate", self._state.state in ("idle", "done"),
                     f"detector is {self._state.state}: stop it first")
        self._refuse("set_gate", not (delay_ns and self._state.sample_period_ns),
                     "the gate belongs to the per-slot integrator: CONF:SAMP 0 first")
        self._state.gate_delay_ns = delay_ns

    def _gate_hw(self) -> int:
        return self._state.gate_delay_ns

    def _channels_hw(self) -> int:
        return self.world.channels()

    def _arm_hw(self) -> None:
        self.world.drop_run()
        self._state.state = "armed"
        self.world.maybe_start()

    def _fetch_hw(self, max_samples: int) -> SampleBlock:
        run = self.world.run
        return self.fetch_at(run.cursor if run is not None else 0, max_samples)

    def fetch_at(self, start: int, max_samples: int) -> SampleBlock:
        return self.world.fetch_at(start, max_samples)

    def _stop_hw(self) -> None:
        self.world.drop_run()
        self._state.state = "idle"


def emulated_devices(world: EmulatedWorld | None = None, url: str = "emulated://"):
    """(projector, pattern_dmd, detector) sharing ``world`` (a new one when None)."""
    world = world if world is not None else EmulatedWorld()
    return (EmulatedProjector(world, url), EmulatedPatternDMD(world, url),
            EmulatedDetector(world, url))
