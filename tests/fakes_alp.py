"""A fake of alp4lib's ``ALP4`` module: the ``ALP4`` class with alp4lib's method names and
signatures, over fake ViALUX boards that enforce what the ALP-4.x API description documents:

- the call order: AlpDevAlloc (``Initialize``) before anything; AlpSeqAlloc before a sequence is
  controlled, put, timed or started; AlpSeqPut before AlpProjStart; AlpDevFree last (after it,
  alp4lib has deleted its library handle, so every call fails as it does there);
- the states: AlpProjControl, AlpDevControl and AlpDevFree only while the projection is idle
  (ALP_NOT_IDLE); AlpSeqPut, AlpSeqTiming and AlpSeqFree not on the sequence being displayed
  (ALP_SEQ_IN_USE; alp4lib only prints a warning for AlpSeqFree, so does the fake);
- the ranges: bit depth 1..8; picture time within [ALP_MIN_PICTURE_TIME, ALP_MAX_PICTURE_TIME]
  and illuminate time <= picture time; on-board memory (ALP_AVAIL_MEMORY, binary frames);
  AlpSeqPut data of exactly the sequence's size for its ALP_DATA_FORMAT; synch-gate periods
  0..16 (ALP_PARM_INVALID, ALP_NOT_AVAILABLE otherwise).

Errors are raised as alp4lib does (``ALPError(code)``, the message from the code); the fake
keeps the code too (``.code``) for the tests. The constants carry the API's values.

    module = fake_alp4_module({0: FakeBoard(serial=7001), 1: FakeBoard(serial=7002)})
    monkeypatch.setitem(sys.modules, "ALP4", module)
"""

from __future__ import annotations

import ctypes as ct
import types
from dataclasses import dataclass, field

import numpy as np

CONSTANTS = {
    "ALP_DEFAULT": 0, "ALP_OK": 0,
    "ALP_DEVICE_NUMBER": 2000, "ALP_VERSION": 2001, "ALP_AVAIL_MEMORY": 2003,
    "ALP_SYNCH_POLARITY": 2004, "ALP_TRIGGER_EDGE": 2005, "ALP_LEVEL_HIGH": 2006,
    "ALP_LEVEL_LOW": 2007, "ALP_EDGE_FALLING": 2008, "ALP_EDGE_RISING": 2009,
    "ALP_DEV_DMDTYPE": 2021, "ALP_DEV_DISPLAY_HEIGHT": 2057, "ALP_DEV_DISPLAY_WIDTH": 2058,
    "ALP_DEV_DYN_SYNCH_OUT1_GATE": 2023, "ALP_DEV_DYN_SYNCH_OUT2_GATE": 2024,
    "ALP_DEV_DYN_SYNCH_OUT3_GATE": 2025,
    "ALP_SEQ_REPEAT": 2100, "ALP_BITNUM": 2103, "ALP_BIN_MODE": 2104, "ALP_BIN_NORMAL": 2105,
    "ALP_BIN_UNINTERRUPTED": 2106, "ALP_DATA_FORMAT": 2110, "ALP_DATA_MSB_ALIGN": 0,
    "ALP_DATA_LSB_ALIGN": 1, "ALP_DATA_BINARY_TOPDOWN": 2, "ALP_DATA_BINARY_BOTTOMUP": 3,
    "ALP_BITPLANES": 2200, "ALP_PICNUM": 2201, "ALP_PICTURE_TIME": 2203,
    "ALP_ILLUMINATE_TIME": 2204, "ALP_MIN_PICTURE_TIME": 2211, "ALP_MIN_ILLUMINATE_TIME": 2212,
    "ALP_MAX_PICTURE_TIME": 2213,
    "ALP_PROJ_MODE": 2300, "ALP_MASTER": 2301, "ALP_SLAVE": 2302, "ALP_PROJ_STATE": 2400,
}
C = types.SimpleNamespace(**CONSTANTS)
PROJ_ACTIVE, PROJ_IDLE = 1200, 1201

# ALP-4.x return codes
NOT_ONLINE, NOT_IDLE, NOT_AVAILABLE, NOT_READY = 1001, 1002, 1003, 1004
PARM_INVALID, ADDR_INVALID, MEMORY_FULL, SEQ_IN_USE = 1005, 1006, 1007, 1008
MESSAGES = {
    NOT_ONLINE: "The specified ALP device has not been found or is not ready.",
    NOT_IDLE: "The ALP device is not in idle state.",
    NOT_AVAILABLE: "The specified ALP device identifier is not valid.",
    NOT_READY: "The ALP device is already allocated.",
    PARM_INVALID: "One of the parameters is invalid.",
    ADDR_INVALID: "Error accessing user data.",
    MEMORY_FULL: "The requested memory is not available (full?).",
    SEQ_IN_USE: "The sequence specified is currently in use.",
}
ROWS, COLS = 768, 1024


class ALPError(Exception):
    def __init__(self, error_code):
        self.code = error_code
        super().__init__(MESSAGES[error_code])


class tAlpDynSynchOutGate(ct.Structure):  # noqa: N801 (the API's name)
    _fields_ = [("Period", ct.c_ubyte), ("Polarity", ct.c_ubyte), ("Gate", ct.c_ubyte * 16)]


@dataclass
class FakeSequence:
    frames: int
    bit_depth: int
    data_format: int = 0
    bin_mode: int = C.ALP_BIN_NORMAL
    repeat: int = 1
    picture_us: int = 33_334
    illuminate_us: int = 0
    trigger_in_delay_us: int = 0
    data: np.ndarray | None = None  # (frames, 768, 128) TOPDOWN bytes once put


@dataclass
class FakeBoard:
    """One ViALUX board and its DMD: what the API can inquire and what was done to it."""

    serial: int = 7000
    version: int = 42
    memory_frames: int = 43_690  # ALP-4.2 high-speed, 2 GiB of binary XGA frames
    min_picture_us: int = 44
    max_picture_us: int = 10_000_000
    size: tuple[int, int] = (ROWS, COLS)
    allocated: bool = False
    sequences: dict = field(default_factory=dict)
    next_id: int = 1
    proj_mode: int = C.ALP_MASTER
    trigger_edge: int = C.ALP_EDGE_RISING
    gates: dict = field(default_factory=dict)  # control -> (period, polarity, gate tuple)
    running: int | None = None  # the sequence displayed
    loop: bool = False
    runs: list = field(default_factory=list)  # (sequence id, loop) of every start
    warnings: list = field(default_factory=list)  # what alp4lib would have printed
    calls: list = field(default_factory=list)

    def used_frames(self) -> int:
        return sum(s.frames * s.bit_depth for s in self.sequences.values())

    def finish(self) -> None:
        """A once-through projection (AlpProjStart) has shown its last frame."""
        if self.running is not None and not self.loop:
            self.running = None


def fake_alp4_module(boards: dict[int, FakeBoard]) -> types.ModuleType:
    """A module standing for alp4lib's ``ALP4``, over ``boards`` (DeviceNum -> FakeBoard;
    DeviceNum 0, ALP_DEFAULT, takes the first free one)."""
    module = types.ModuleType("ALP4")
    module.__dict__.update(CONSTANTS)
    module.ALPError, module.tAlpDynSynchOutGate = ALPError, tAlpDynSynchOutGate
    module.boards = boards

    class ALP4:
        def __init__(self, version="4.3", libDir=None):  # noqa: N803 (alp4lib's names)
            if version not in ("4.1", "4.2", "4.3", "4.4", "5.0", "5.1"):
                raise ValueError("Version not supported.")
            self.version, self.lib_dir = version, libDir
            self.board: FakeBoard | None = None
            self._freed = False
            self._lastDDRseq = None

        # -- plumbing ---------------------------------------------------------------------
        def _dev(self, name) -> FakeBoard:
            if self._freed:  # alp4lib deletes its library handle in Free()
                raise AttributeError("'ALP4' object has no attribute '_ALPLib'")
            if self.board is None or not self.board.allocated:
                raise ALPError(NOT_AVAILABLE)
            self.board.calls.append(name)
            return self.board

        def _seq(self, board, seq_id) -> FakeSequence:
            seq_id = self._lastDDRseq if seq_id is None else seq_id
            if seq_id not in board.sequences:
                raise ALPError(NOT_AVAILABLE)
            return board.sequences[seq_id]

        def _idle(self, board) -> None:
            if board.running is not None:
                raise ALPError(NOT_IDLE)

        # -- AlpDev... --------------------------------------------------------------------
        def Initialize(self, DeviceNum=None):  # noqa: N802, N803
            num = 0 if DeviceNum is None else int(DeviceNum)
            if num == 0:
                free = [b for _, b in sorted(boards.items()) if not b.allocated]
                board = free[0] if free else None
            else:
                board = boards.get(num)
            if board is None:
                raise ALPError(NOT_ONLINE)
            if board.allocated:
                raise ALPError(NOT_READY)
            board.allocated, self.board = True, board
            board.calls.append("AlpDevAlloc")

        def DevInquire(self, inquireType):  # noqa: N802, N803
            b = self._dev("AlpDevInquire")
            values = {C.ALP_DEVICE_NUMBER: b.serial, C.ALP_VERSION: b.version,
                      C.ALP_AVAIL_MEMORY: b.memory_frames - b.used_frames(),
                      C.ALP_DEV_DISPLAY_HEIGHT: b.size[0], C.ALP_DEV_DISPLAY_WIDTH: b.size[1],
                      C.ALP_DEV_DMDTYPE: 4, C.ALP_TRIGGER_EDGE: b.trigger_edge}
            if inquireType not in values:
                raise ALPError(PARM_INVALID)
            return values[inquireType]

        def DevControl(self, controlType, value):  # noqa: N802, N803
            b = self._dev("AlpDevControl")
            self._idle(b)
            if controlType != C.ALP_TRIGGER_EDGE or value not in (C.ALP_EDGE_RISING,
                                                                  C.ALP_EDGE_FALLING):
                raise ALPError(PARM_INVALID)
            b.trigger_edge = value

        def DevControlEx(self, controlType, userStruct):  # noqa: N802, N803
            b = self._dev("AlpDevControlEx")
            if controlType not in (C.ALP_DEV_DYN_SYNCH_OUT1_GATE, C.ALP_DEV_DYN_SYNCH_OUT2_GATE,
                                   C.ALP_DEV_DYN_SYNCH_OUT3_GATE):
                raise ALPError(PARM_INVALID)
            if not isinstance(userStruct, tAlpDynSynchOutGate):
                raise ALPError(ADDR_INVALID)
            period, gate = userStruct.Period, tuple(userStruct.Gate)
            if period > 16 or userStruct.Polarity > 1 or any(g > 1 for g in gate):
                raise ALPError(PARM_INVALID)
            b.gates[controlType] = (period, userStruct.Polarity, gate[:period])

        def Halt(self):  # noqa: N802
            b = self._dev("AlpDevHalt")
            b.running = None

        def Free(self):  # noqa: N802
            b = self._dev("AlpDevFree")
            self._idle(b)
            b.sequences.clear()
            b.allocated, self._freed = False, True

        # -- AlpSeq... --------------------------------------------------------------------
        def SeqAlloc(self, nbImg=1, bitDepth=1):  # noqa: N802, N803
            b = self._dev("AlpSeqAlloc")
            if not 1 <= bitDepth <= 8 or nbImg < 1:
                raise ALPError(PARM_INVALID)
            if nbImg * bitDepth > b.memory_frames - b.used_frames():
                raise ALPError(MEMORY_FULL)
            seq_id, b.next_id = b.next_id, b.next_id + 1
            b.sequences[seq_id] = FakeSequence(nbImg, bitDepth)
            self._lastDDRseq = seq_id
            return seq_id

        def SeqControl(self, controlType, value, SequenceId=None):  # noqa: N802, N803
            b = self._dev("AlpSeqControl")
            s = self._seq(b, SequenceId)
            if controlType == C.ALP_DATA_FORMAT and value in (0, 1, 2, 3):
                s.data_format = value
            elif controlType == C.ALP_BIN_MODE and value in (C.ALP_BIN_NORMAL,
                                                             C.ALP_BIN_UNINTERRUPTED):
                s.bin_mode = value
            elif controlType == C.ALP_SEQ_REPEAT and value >= 1:
                s.repeat = value
            else:
                raise ALPError(PARM_INVALID)

        def SeqPut(self, imgData, SequenceId=None, PicOffset=0, PicLoad=0,  # noqa: N802, N803
                   dataFormat="Python"):  # noqa: N803
            b = self._dev("AlpSeqPut")
            seq_id = self._lastDDRseq if SequenceId is None else SequenceId
            s = self._seq(b, seq_id)
            if b.running == seq_id:
                raise ALPError(SEQ_IN_USE)
            data = np.asarray(imgData).astype(np.uint8)
            binary = s.data_format in (2, 3)
            per_frame = ROWS * COLS // 8 if binary else ROWS * COLS
            if PicOffset or PicLoad or s.bit_depth != 1 or data.size != s.frames * per_frame:
                raise ALPError(PARM_INVALID)
            if not binary:  # MSB-aligned bytes, one per pixel: keep the top bit
                data = np.packbits(data.reshape(-1, COLS) >> 7, axis=-1)
            frames = data.reshape(s.frames, ROWS, COLS // 8)
            s.data = frames[:, ::-1] if s.data_format == 3 else frames.copy()

        def SetTiming(self, SequenceId=None, illuminationTime=None, pictureTime=None,  # noqa: N802, N803
                      synchDelay=None, synchPulseWidth=None, triggerInDelay=None):  # noqa: N803
            b = self._dev("AlpSeqTiming")
            seq_id = self._lastDDRseq if SequenceId is None else SequenceId
            s = self._seq(b, seq_id)
            if b.running == seq_id:
                raise ALPError(SEQ_IN_USE)
            picture = pictureTime or illuminationTime or 33_334
            illuminate = illuminationTime or picture
            if not b.min_picture_us <= picture <= b.max_picture_us or illuminate > picture:
                raise ALPError(PARM_INVALID)
            if (triggerInDelay or 0) < 0:
                raise ALPError(PARM_INVALID)
            s.picture_us, s.illuminate_us = picture, illuminate
            s.trigger_in_delay_us = triggerInDelay or 0

        def SeqInquire(self, inquireType, SequenceId=None):  # noqa: N802, N803
            b = self._dev("AlpSeqInquire")
            s = self._seq(b, SequenceId)
            values = {C.ALP_MIN_PICTURE_TIME: b.min_picture_us,
                      C.ALP_MAX_PICTURE_TIME: b.max_picture_us, C.ALP_PICNUM: s.frames,
                      C.ALP_BITPLANES: s.bit_depth, C.ALP_PICTURE_TIME: s.picture_us,
                      C.ALP_ILLUMINATE_TIME: s.illuminate_us}
            if inquireType not in values:
                raise ALPError(PARM_INVALID)
            return values[inquireType]

        def FreeSeq(self, SequenceId=None):  # noqa: N802, N803
            b = self._dev("AlpSeqFree")
            seq_id = self._lastDDRseq if SequenceId is None else SequenceId
            if b.running == seq_id:  # alp4lib: _checkError(..., warning=True) only prints
                b.warnings.append(f"AlpSeqFree({seq_id}): {MESSAGES[SEQ_IN_USE]}")
                return
            self._seq(b, seq_id)
            del b.sequences[seq_id]

        # -- AlpProj... -------------------------------------------------------------------
        def ProjControl(self, controlType, value):  # noqa: N802, N803
            b = self._dev("AlpProjControl")
            self._idle(b)
            if controlType != C.ALP_PROJ_MODE or value not in (C.ALP_MASTER, C.ALP_SLAVE):
                raise ALPError(PARM_INVALID)
            b.proj_mode = value

        def ProjInquire(self, inquireType, SequenceId=None):  # noqa: N802, N803
            b = self._dev("AlpProjInquire")
            if inquireType == C.ALP_PROJ_STATE:
                return PROJ_ACTIVE if b.running is not None else PROJ_IDLE
            if inquireType == C.ALP_PROJ_MODE:
                return b.proj_mode
            raise ALPError(PARM_INVALID)

        def Run(self, SequenceId=None, loop=True):  # noqa: N802, N803
            b = self._dev("AlpProjStartCont" if loop else "AlpProjStart")
            seq_id = self._lastDDRseq if SequenceId is None else SequenceId
            s = self._seq(b, seq_id)
            if s.data is None:  # nothing was put: the API has no picture to show
                raise ALPError(PARM_INVALID)
            self._idle(b)
            b.running, b.loop = seq_id, bool(loop)
            b.runs.append((seq_id, bool(loop)))

    module.ALP4 = ALP4
    return module
