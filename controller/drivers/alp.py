"""``alp://N`` drivers: the projector and pattern-DMD ports over ViALUX's ALP-4.x API, through
alp4lib (PyPI ``alp4lib``, module ``ALP4``, which loads ViALUX's alpV42 / libalp42 library).

    alp://N[?version=4.2&lib=DIR&trigger=internal|in]

``N`` is the DeviceNum given to AlpDevAlloc: the board's serial number, or 0 (ALP_DEFAULT) for
the next free board (the projector is opened first, so ``alp://0`` twice gives DMD 1 the first
board found and DMD 2 the second);
``version`` and ``lib`` go to ``ALP4(version, libDir)``; ``trigger`` (pattern DMD only):
``internal`` (default, ALP_MASTER: DMD 2 runs on its own clock) or ``in`` (ALP_SLAVE: every
picture waits for a rising edge on TRIGGER IN, e.g. DMD 1's SYNCH OUT; the phase becomes the
trigger-in delay). docs/hardware.md has the wiring.

What the ALP gives, and so what these drivers do:

- Sequences are allocated at bit depth 1 and uploaded as ALP_DATA_BINARY_TOPDOWN, the layout
  the project exports (contracts.geometry.pack_binary), in ALP_BIN_UNINTERRUPTED mode (no dark
  phase: picture time = illuminate time). Grey (uint8) sequences are refused.
- Times are whole microseconds (AlpSeqTiming); a period that is not is refused, not rounded.
  Limits are inquired from the board (ALP_MIN_PICTURE_TIME, ALP_MAX_PICTURE_TIME,
  ALP_AVAIL_MEMORY in binary frames) and checked against what is asked; DMD 2 also keeps the
  DLP7000's 44 µs minimum (contracts.limits.DLP7000_MIN_PLANE_NS).
- DMD 2's display program is uploaded as one picture per step (plane shown ``units`` ticks:
  picture time = units × the pattern period); SYNCH OUT 1 pulses on every picture (MARK_SLOT)
  and SYNCH OUT 2 on the first step only (MARK_FIRST, ALP_DEV_DYN_SYNCH_OUT2_GATE, so at most
  16 steps). Programs whose steps differ in length need one sequence per step in queue mode
  and are refused.
- There is no read-back of the board's memory: ``patterns_crc`` is the CRC of what was
  uploaded (AlpSeqPut returned ALP_OK).
- Every ALPError becomes a HardwareError naming the device and the call; a failed upload
  frees its sequence; ``close`` halts and frees the sequences and the device, after a fault too.
"""

from __future__ import annotations

import zlib
from urllib.parse import parse_qsl, urlsplit

import numpy as np
from dmdbench.contracts.limits import DLP7000_MIN_PLANE_NS, DMD_COLS, DMD_ROWS
from dmdbench.contracts.ports import HardwareError, Identity, PatternDMD, Projector, pattern_bytes
from dmdbench.controller.drivers.vendor import MissingDriverLibrary, missing_native, vendor_module

# AlpProjInquire(ALP_PROJ_STATE) answers (ALP-4.x API description; alp4lib does not name them)
ALP_PROJ_ACTIVE = 1200
ALP_PROJ_IDLE = 1201
MAX_SYNCH_GATE = 16  # tAlpDynSynchOutGate.Period: 1..16
NS_PER_US = 1000

__all__ = ["AlpPatternDMD", "AlpProjector", "MissingDriverLibrary", "open_alp", "parse_alp_url"]


def parse_alp_url(url: str) -> dict:
    """{"device": N, "version": str, "lib": str | None, "trigger": "internal" | "in"} of an
    ``alp://N[?...]`` URL; ValueError naming the bad part."""
    split = urlsplit(url)
    if split.scheme != "alp" or not split.netloc.isdigit() or split.path not in ("", "/"):
        raise ValueError(f"{url!r}: an ALP URL is alp://N (N the board's serial number, 0 = "
                         "the next free board)[?version=4.2&lib=DIR&trigger=internal|in]")
    options = {"device": int(split.netloc), "version": "4.2", "lib": None,
               "trigger": "internal"}
    for key, value in parse_qsl(split.query, keep_blank_values=True):
        if key == "version" and value.replace(".", "").isdigit():
            options["version"] = value
        elif key == "lib" and value:
            options["lib"] = value
        elif key == "trigger" and value in ("internal", "in"):
            options["trigger"] = value
        else:
            raise ValueError(f"{url!r}: bad option {key}={value!r} (version=4.2, lib=DIR, "
                             "trigger=internal|in)")
    return options


def open_alp(kind: str, url: str, module=None):
    """The ``kind`` driver on the ALP board of ``url``: imports alp4lib (or uses ``module``, a
    fake in tests), loads the ViALUX library and allocates the device."""
    options = parse_alp_url(url)
    if kind not in ("projector", "pattern_dmd"):
        raise ValueError(f"{url!r}: an ALP board is a DMD: use it as projector or pattern_dmd, "
                         f"not {kind}")
    if kind == "projector" and options["trigger"] != "internal":
        raise ValueError(f"{url!r}: trigger=in is for the pattern DMD; DMD 1 runs on its own "
                         "clock and defines t = 0")
    alp4 = module if module is not None else import_alp4(url)
    try:
        board = alp4.ALP4(version=options["version"], libDir=options["lib"])
    except (OSError, ValueError) as exc:
        raise missing_native(url, f"ViALUX's ALP-{options['version']} library", exc) from exc
    cls = AlpProjector if kind == "projector" else AlpPatternDMD
    return cls(alp4, board, url=url, device=options["device"], trigger=options["trigger"])


def import_alp4(url: str):
    """alp4lib's ``ALP4`` module, or MissingDriverLibrary saying how to install it."""
    return vendor_module("ALP4", url=url, package="alp4lib", extra="alp",
                         native="ViALUX's ALP-4.2 library (alpV42.dll / libalp42.so, from "
                                "the ALP-4.2 installer)")


class _AlpBoard:
    """One allocated ALP device: the calls, their errors, its limits, the sequence it holds."""

    speaks_protocol = False  # a vendor API, not the dmdbench wire protocol (no protocol=N)

    def __init__(self, alp4, board, *, url: str, device: int, trigger: str = "internal"):
        self.url, self.api, self.board, self.trigger = url, alp4, board, trigger
        self.sequence = None  # the ALP sequence id this driver allocated, or None
        self.frames_held = 0
        self.allocated = False
        self._call("AlpDevAlloc", board.Initialize, device)
        self.allocated = True
        try:
            width = self._call("AlpDevInquire", board.DevInquire, alp4.ALP_DEV_DISPLAY_WIDTH)
            height = self._call("AlpDevInquire", board.DevInquire, alp4.ALP_DEV_DISPLAY_HEIGHT)
            if (height, width) != (DMD_ROWS, DMD_COLS):
                raise HardwareError(self.kind, "AlpDevInquire", f"{url} is a {width}x{height} "
                                    f"DMD; dmdbench drives {DMD_COLS}x{DMD_ROWS} (XGA) DMDs")
        except BaseException:
            self.close()
            raise

    def _call(self, name: str, fn, *args, **kwargs):
        try:
            return fn(*args, **kwargs)
        except self.api.ALPError as exc:
            raise HardwareError(self.kind, name, f"{exc} [{self.url}]") from exc

    def _refuse(self, command: str, why: str):
        raise HardwareError(self.kind, command, f"{why} [{self.url}]")

    def _identify_hw(self) -> Identity:
        serial = self._call("AlpDevInquire", self.board.DevInquire, self.api.ALP_DEVICE_NUMBER)
        version = self._call("AlpDevInquire", self.board.DevInquire, self.api.ALP_VERSION)
        return Identity("ViALUX", f"{self.kind}-ALP4", str(serial), f"ALP version {version}")

    def available_frames(self) -> int:
        """ALP_AVAIL_MEMORY: binary frames the board can still allocate (plus what we hold)."""
        free = self._call("AlpDevInquire", self.board.DevInquire, self.api.ALP_AVAIL_MEMORY)
        return int(free) + self.frames_held

    def _projecting(self) -> bool:
        if self.sequence is None:
            return False
        state = self._call("AlpProjInquire", self.board.ProjInquire, self.api.ALP_PROJ_STATE,
                           self.sequence)
        return state == ALP_PROJ_ACTIVE

    def _status_hw(self) -> str:
        if self._projecting():
            return "running"
        return "idle" if self.sequence is None else "loaded"

    def _check_stopped(self, command: str) -> None:
        if self._projecting():
            self._refuse(command, f"the {self.kind} is projecting: stop it first")

    def _upload(self, packed: np.ndarray) -> None:
        """(F, 768, 128) TOPDOWN bytes into a new bit-depth-1 sequence (the old one freed)."""
        n = len(packed)
        self._free_sequence()
        room = self.available_frames()
        if n > room:
            self._refuse("AlpSeqAlloc", f"{n} frames do not fit: the board has room for {room} "
                                        "binary frames")
        seq = self._call("AlpSeqAlloc", self.board.SeqAlloc, nbImg=n, bitDepth=1)
        self.sequence, self.frames_held = seq, n
        try:
            self._call("AlpSeqControl", self.board.SeqControl, self.api.ALP_DATA_FORMAT,
                       self.api.ALP_DATA_BINARY_TOPDOWN, seq)
            self._call("AlpSeqControl", self.board.SeqControl, self.api.ALP_BIN_MODE,
                       self.api.ALP_BIN_UNINTERRUPTED, seq)
            self._call("AlpSeqPut", self.board.SeqPut, np.ascontiguousarray(packed).ravel(),
                       SequenceId=seq)
        except BaseException:
            self._free_sequence()
            raise

    def _free_sequence(self) -> None:
        if self.sequence is not None:
            seq, self.sequence, self.frames_held = self.sequence, None, 0
            self._call("AlpSeqFree", self.board.FreeSeq, seq)

    def _picture_us(self, command: str, period_ns: int, units: int = 1) -> int:
        """``units × period_ns`` as whole µs within the board's limits for the sequence."""
        if period_ns % NS_PER_US:
            self._refuse(command, f"the ALP sets times in whole µs: {period_ns} ns is not")
        picture_us = units * period_ns // NS_PER_US
        if self.sequence is not None:
            lo = self._call("AlpSeqInquire", self.board.SeqInquire,
                            self.api.ALP_MIN_PICTURE_TIME, self.sequence)
            hi = self._call("AlpSeqInquire", self.board.SeqInquire,
                            self.api.ALP_MAX_PICTURE_TIME, self.sequence)
            if not lo <= picture_us <= hi:
                self._refuse(command, f"picture time {picture_us} µs is outside the board's "
                                      f"[{lo}, {hi}] µs for this sequence")
        return picture_us

    def _halt(self) -> None:
        self._call("AlpDevHalt", self.board.Halt)

    def _stop_hw(self) -> None:
        self._halt()

    def _reset_hw(self) -> None:
        self._halt()
        self._free_sequence()
        self._reset_state()

    def close(self) -> None:
        """Halt, free the sequence and the device; every step is tried even after a fault."""
        if not self.allocated:
            return
        self.allocated = False
        errors = []
        for step in (self._halt, self._free_sequence, lambda: self._call("AlpDevFree",
                                                                         self.board.Free)):
            try:
                step()
            except HardwareError as exc:
                errors.append(exc)
        self.sequence, self.frames_held = None, 0
        if errors:
            raise errors[0]


class AlpProjector(_AlpBoard, Projector):
    """DMD 1 (ViALUX STAR-07) over ALP-4: a bit-depth-1 sequence of the frames, ALP_MASTER,
    picture time = the frame period, played once (AlpProjStart) or looped (AlpProjStartCont).
    Its SYNCH OUT marks every frame: t = 0 is the first pulse."""

    def __init__(self, alp4, board, **options):
        self._reset_state()
        super().__init__(alp4, board, **options)

    def _reset_state(self) -> None:
        self._timing = (NS_PER_US * 1000, 0, False)
        self._frames_crc = None

    def _load_sequence_hw(self, sequence) -> None:
        self._check_stopped("load_sequence")
        if sequence.packing != "alp_binary_topdown":
            self._refuse("load_sequence", f"the ALP driver uploads bit-depth-1 sequences; this "
                                          f"one is {sequence.packing}: export it binary "
                                          "(packing alp_binary_topdown)")
        frames = np.asarray(sequence.frames)
        self._picture_us("load_sequence", int(sequence.frame_period_ns))
        self._upload(frames)
        self._frames_crc = zlib.crc32(np.ascontiguousarray(frames))

    def frames_crc(self) -> int | None:
        """CRC-32 of the frames uploaded (the ALP cannot read them back)."""
        return self._frames_crc

    def _set_timing_hw(self, period_ns: int, phase_ns: int, loop: bool) -> None:
        self._check_stopped("set_timing")
        if phase_ns:
            self._refuse("set_timing", f"DMD 1 defines t = 0: its phase is 0, not {phase_ns} ns")
        self._picture_us("set_timing", period_ns)
        self._timing = (period_ns, phase_ns, loop)

    def _timing_hw(self) -> tuple[int, int, bool]:
        return self._timing

    def _start_hw(self) -> None:
        if self.sequence is None:
            self._refuse("start", "no sequence loaded")
        period_ns, _, loop = self._timing
        us = self._picture_us("start", period_ns)
        b, api = self.board, self.api
        self._call("AlpProjControl", b.ProjControl, api.ALP_PROJ_MODE, api.ALP_MASTER)
        self._call("AlpSeqControl", b.SeqControl, api.ALP_SEQ_REPEAT, 1, self.sequence)
        self._call("AlpSeqTiming", b.SetTiming, SequenceId=self.sequence, illuminationTime=us,
                   pictureTime=us)
        self._call("AlpProjStartCont" if loop else "AlpProjStart", b.Run,
                   SequenceId=self.sequence, loop=loop)


class AlpPatternDMD(_AlpBoard, PatternDMD):
    """DMD 2 (DLP Discovery V7000 on a ViALUX board) over ALP-4: the display program as one
    bit-depth-1 picture per step, looped (AlpProjStartCont) on its own clock (ALP_MASTER) or
    one picture per TRIGGER IN edge (``trigger=in``, ALP_SLAVE)."""

    def __init__(self, alp4, board, **options):
        self._reset_state()
        super().__init__(alp4, board, **options)

    def _reset_state(self) -> None:
        self._packed = None  # (Q, 768, 128) planes as uploaded
        self._crc = 0
        self._program: tuple[tuple[int, int], ...] = ()
        self._timing = (DLP7000_MIN_PLANE_NS + 1000, 0)

    def _load_patterns_hw(self, binary: np.ndarray) -> int:
        self._check_stopped("load_patterns")
        data = pattern_bytes(binary)
        packed = np.frombuffer(data, np.uint8).reshape(-1, DMD_ROWS, DMD_COLS // 8)
        program = tuple((q, 1) for q in range(len(packed)))
        self._check_program("load_patterns", program, len(packed))
        self._upload(packed[[q for q, _ in program]])
        self._packed, self._crc, self._program = packed, zlib.crc32(data) & 0xFFFFFFFF, program
        return self._crc

    def _patterns_crc_hw(self) -> int:
        return self._crc

    def _check_program(self, command: str, program, planes: int) -> None:
        if len(program) > MAX_SYNCH_GATE:
            self._refuse(command, f"{len(program)} steps: the ALP marks the first of at most "
                                  f"{MAX_SYNCH_GATE} (its synch-out gate period)")
        if len({u for _, u in program}) > 1:
            self._refuse(command, "steps of different lengths (a bitplanes encoding) need one "
                                  "ALP sequence per step in queue mode, which this driver does "
                                  "not do: use steps of equal units (the dithered encoding)")
        bad = [q for q, _ in program if q >= planes]
        if bad:
            self._refuse(command, f"plane {bad[0]} does not exist: {planes} planes are loaded")

    def _set_program_hw(self, program: tuple[tuple[int, int], ...]) -> None:
        self._check_stopped("set_program")
        if self._packed is None:
            self._refuse("set_program", "no patterns loaded")
        self._check_program("set_program", program, len(self._packed))
        self._upload(self._packed[[q for q, _ in program]])
        self._program = program

    def _program_hw(self) -> tuple[tuple[int, int], ...]:
        return self._program

    def _set_timing_hw(self, period_ns: int, phase_ns: int) -> None:
        self._check_stopped("set_timing")
        if period_ns < DLP7000_MIN_PLANE_NS:
            self._refuse("set_timing", f"{period_ns} ns is below the DLP7000's "
                                       f"{DLP7000_MIN_PLANE_NS} ns binary-pattern minimum")
        units = self._program[0][1] if self._program else 1
        self._picture_us("set_timing", period_ns, units)
        if self.trigger == "in" and (phase_ns < 0 or phase_ns % NS_PER_US):
            self._refuse("set_timing", f"with trigger=in the phase is the trigger-in delay: "
                                       f"whole µs >= 0, not {phase_ns} ns")
        self._timing = (period_ns, phase_ns)

    def _timing_hw(self) -> tuple[int, int]:
        return self._timing

    def _synch_gates(self) -> None:
        """SYNCH OUT 1 on every picture, SYNCH OUT 2 on the first step of the program."""
        n = len(self._program)
        for control, period, gate in ((self.api.ALP_DEV_DYN_SYNCH_OUT1_GATE, 1, [1]),
                                      (self.api.ALP_DEV_DYN_SYNCH_OUT2_GATE, n,
                                       [1] + [0] * (n - 1))):
            g = self.api.tAlpDynSynchOutGate()
            g.Period, g.Polarity = period, 1
            for i, v in enumerate(gate):
                g.Gate[i] = v
            self._call("AlpDevControlEx", self.board.DevControlEx, control, g)

    def _start_hw(self) -> None:
        if self.sequence is None:
            self._refuse("start", "no patterns loaded")
        period_ns, phase_ns = self._timing
        us = self._picture_us("start", period_ns, self._program[0][1])
        b, api = self.board, self.api
        slave = self.trigger == "in"
        self._call("AlpProjControl", b.ProjControl, api.ALP_PROJ_MODE,
                   api.ALP_SLAVE if slave else api.ALP_MASTER)
        if slave:
            self._call("AlpDevControl", b.DevControl, api.ALP_TRIGGER_EDGE, api.ALP_EDGE_RISING)
        self._synch_gates()
        self._call("AlpSeqTiming", b.SetTiming, SequenceId=self.sequence, illuminationTime=us,
                   pictureTime=us, triggerInDelay=phase_ns // NS_PER_US if slave else 0)
        self._call("AlpProjStartCont", b.Run, SequenceId=self.sequence, loop=True)
