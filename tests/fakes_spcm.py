"""A fake of Spectrum's ``spcm`` package: ``Card``, ``Channels``, ``Clock``, ``Trigger``,
``MultiPurposeIOs``, ``DataTransfer``, ``SpcmException``/``SpcmTimeout`` with spcm's names
and the constants' values from spcm_core, over fake M4i cards that enforce the manual's rules:

- the call order: ``open`` before anything (a closed or unopened card raises
  ERR_INVALIDHANDLE); the card mode, a channel, the sample rate and the DMA buffer
  (``allocate_buffer`` then ``start_buffer_transfer(M2CMD_DATA_STARTDMA)``) before
  ``start`` in FIFO mode (ERR_SEQUENCE); no setup while the card runs (ERR_RUNNING);
- FIFO acquisition with ``loops(0)``; ``pre_trigger`` samples recorded before the trigger (at
  least, and rounded down to, ``pre_step``): the card's first samples are before t = 0;
- the ranges: input ranges of an M4i.22xx (±200, 500, 1000, 2500 mV), sample rates in
  [min, max] (ERR_VALUE), multi-purpose line modes among ``avail_modes`` (ERR_VALUE),
  ``notify_samples`` a divisor of the buffer and a multiple of 4 kiB (ERR_VALUE);
- SPC_DIGMODE0 (which X line replaces bit 15, 14, 13, 12 of channel 0's 16-bit word, one 5-bit
  field each): the card composes its words so, and only 16-bit cards have it (ERR_FEATURE);
- two channels (CHANNEL0 | CHANNEL1), each with its own input range: the DMA buffer is then
  (2, samples), and channel 1 reads what is wired to it: with ``ladder_step_mv`` set, the
  synch lines summed by a 1:2:4 resistor ladder (X0 + 2 X1 + 4 X2 steps), each change of level
  passing through ``edge_samples`` samples at levels in between; 8-bit cards (M4i.22xx) store
  int8 codes (end of scale 127), 16-bit ones int16;
- a stalled card: ``DataTransfer`` iteration stops (StopIteration) after its timeouts, as
  spcm's does when the card produces no data.

What the card records is the test's: ``FakeCard.source(first, n, rate_hz)`` returns the ADC
codes of channel 0 and the X0..X2 bits of the n samples from sample ``first`` on
(tests/controller/test_vendor_drivers.py wires it to the fake ALP boards).
"""

from __future__ import annotations

import types
from dataclasses import dataclass, field

import numpy as np

CONSTANTS = {
    "M2CMD_CARD_START": 0x4, "M2CMD_CARD_ENABLETRIGGER": 0x8, "M2CMD_CARD_STOP": 0x40,
    "M2CMD_DATA_STARTDMA": 0x10000, "M2CMD_DATA_STOPDMA": 0x40000,
    "SPCM_TYPE_AI": 0x1, "SPCM_TYPE_AO": 0x2, "SPC_REC_STD_SINGLE": 0x1,
    "SPC_REC_FIFO_SINGLE": 0x10, "CHANNEL0": 0x1, "CHANNEL1": 0x2, "SPC_CM_INTPLL": 0x1,
    "SPC_TMASK_SOFTWARE": 0x1, "SPC_TMASK_EXT0": 0x2, "SPC_TM_POS": 0x1, "SPC_TM_NEG": 0x2,
    "SPCM_XMODE_DIGIN": 0x4, "SPCM_XMODE_TRIGOUT": 0x20, "SPC_DIGMODE0": 47250,
    "SPCM_DIGMODE_OFF": 0x0, "SPCM_DIGMODE_X0": 0x21084000, "SPCM_DIGMODE_X1": 0x294A5000,
    "SPCM_DIGMODE_X2": 0x318C6000,
}
DIGMODE_SOURCE_X0 = 4  # a 5-bit field's code for line X0 (X1: 5, X2: 6); 0: the analog bit
C = types.SimpleNamespace(**CONSTANTS)
ERR_INVALIDHANDLE, ERR_BOARDNOTFOUND, ERR_VALUE, ERR_FEATURE, ERR_SEQUENCE, ERR_RUNNING = (
    0x0009, 0x000A, 0x0101, 0x0102, 0x0103, 0x0120)


class SpcmException(Exception):
    def __init__(self, error=None, register=None, value=None, text=None):
        self.error, self.register, self.value = error, register, value
        super().__init__(text or f"Spectrum error 0x{error or 0:04X}")


class SpcmTimeout(Exception):  # as in spcm: not an SpcmException
    pass


class SpcmDeviceNotFound(SpcmException):
    pass


@dataclass
class FakeCard:
    product: str = "M4i.4421-x8"
    serial: int = 12345
    function_type: int = C.SPCM_TYPE_AI
    ranges_mv: tuple = (200, 500, 1000, 2500)
    min_rate_hz: int = 1_000
    max_rate_hz: int = 1_250_000_000
    sample_bytes: int = 2
    ladder_step_mv: float | None = None  # the synch-line ladder on channel 1 (None: nothing)
    edge_samples: int = 0  # samples a ladder edge spends between its levels
    x_avail: tuple = (C.SPCM_XMODE_DIGIN | C.SPCM_XMODE_TRIGOUT,) * 3
    source: object = None  # (first, n, rate_hz) -> (ADC codes, X0..X2 bits)
    digmode: dict = field(default_factory=dict)  # word bit -> X line replacing it
    stall_after: int | None = None  # samples after which the card produces nothing
    opened: bool = False
    mode: int | None = None
    channels: int = 0
    amp_mv: int | None = None
    amp1_mv: int | None = None  # channel 1's range
    rate_hz: int | None = None
    trigger: dict = field(default_factory=dict)
    x_modes: dict = field(default_factory=dict)
    dma: dict | None = None  # buffer_samples, notify_samples, started
    running: bool = False
    loops: int | None = None
    pre_trigger: int = 16  # samples kept before the trigger (SPC_PRETRIGGER)
    pre_step: int = 16  # its granularity
    produced: int = 0
    ladder_prev: float = 0.0  # the ladder's level at the end of the last block
    calls: list = field(default_factory=list)


def fake_spcm_module(cards: dict[str, FakeCard]) -> types.ModuleType:
    """A module standing for ``spcm`` over ``cards`` (device identifier -> FakeCard)."""
    module = types.ModuleType("spcm")
    module.__dict__.update(CONSTANTS)
    module.SpcmException, module.SpcmTimeout = SpcmException, SpcmTimeout
    module.SpcmDeviceNotFound, module.cards = SpcmDeviceNotFound, cards

    class Card:
        def __init__(self, device_identifier="", **kwargs):
            self.device_identifier, self._state = device_identifier, None

        def _card(self, name, *, setup=False) -> FakeCard:
            s = self._state
            if s is None or not s.opened:
                raise SpcmException(ERR_INVALIDHANDLE, text="no open card handle")
            if setup and s.running:
                raise SpcmException(ERR_RUNNING, text=f"{name}: the card is running")
            s.calls.append(name)
            return s

        def open(self, device_identifier=None):
            ident = device_identifier or self.device_identifier
            if ident not in cards:
                raise SpcmDeviceNotFound(ERR_BOARDNOTFOUND, text=f"card {ident} not found")
            if cards[ident].opened:
                raise SpcmException(0x000B, text=f"card {ident} in use")
            self._state = cards[ident]
            self._state.opened = True
            return self

        def close(self):
            if self._state is not None:
                self._state.opened = self._state.running = False
                self._state.dma = None
                self._state = None

        def function_type(self):
            return self._card("function_type").function_type

        def product_name(self):
            return self._card("product_name").product

        def sn(self):
            return self._card("sn").serial

        def loops(self, loops=None):
            s = self._card("loops", setup=loops is not None)
            if loops is not None:
                if loops < 0:
                    raise SpcmException(ERR_VALUE, text=f"loops {loops}")
                s.loops = int(loops)
            return s.loops

        def bytes_per_sample(self):
            return self._card("bytes_per_sample").sample_bytes

        def max_sample_value(self):
            return 127 if self._card("max_sample_value").sample_bytes == 1 else 8191

        def set_i(self, register, value):
            s = self._card("set_i", setup=True)
            if register != C.SPC_DIGMODE0:
                raise SpcmException(0x0100, text=f"register {register} (the fake knows only "
                                                 "SPC_DIGMODE0)")
            if s.sample_bytes != 2:
                raise SpcmException(ERR_FEATURE, text="no digital inputs in 8-bit samples")
            mapping = {}
            for bit, shift in ((15, 27), (14, 22), (13, 17), (12, 12)):
                code = (value >> shift) & 0x1F
                if code and not DIGMODE_SOURCE_X0 <= code < DIGMODE_SOURCE_X0 + 3:
                    raise SpcmException(ERR_VALUE, text=f"SPC_DIGMODE0 field of bit {bit}")
                if code:
                    mapping[bit] = code - DIGMODE_SOURCE_X0
            if value & 0xFFF:
                raise SpcmException(ERR_VALUE, text="SPC_DIGMODE0 low bits must be 0")
            s.digmode = mapping

        def _compose(self, codes, xbits) -> np.ndarray:
            """The card's words: the ADC code, with bits replaced by X lines in DIGIN mode."""
            s = self._state
            word = np.asarray(codes, np.int64) & 0xFFFF
            for bit, x in s.digmode.items():
                digin = s.x_modes.get(x) == C.SPCM_XMODE_DIGIN
                line = (np.asarray(xbits, np.int64) >> x) & 1 if digin else 0
                word = (word & ~(1 << bit)) | (line << bit)
            if s.sample_bytes == 1:
                return np.clip(codes, -128, 127).astype(np.int8)
            return word.astype(np.uint16).view(np.int16)

        def _ladder(self, xbits) -> np.ndarray:
            """Channel 1's codes: the ladder's level in its range, edges drawn out."""
            s = self._state
            xbits = np.asarray(xbits, np.int64)
            level = ((xbits & 1) + 2 * (xbits >> 1 & 1) + 4 * (xbits >> 2 & 1)).astype(float)
            if s.ladder_step_mv is None:
                level[:] = 0
            if s.edge_samples:
                prev = np.concatenate([[s.ladder_prev], level[:-1]])
                s.ladder_prev = level[-1]
                change = np.flatnonzero(level != prev)
                for k in range(s.edge_samples):  # the samples an edge takes, in between
                    at = change[change + k < len(level)] + k
                    level[at] = prev[at - k] + (level[at] - prev[at - k]) * (k + 1) / (
                        s.edge_samples + 1)
            full = self.max_sample_value()
            codes = np.rint(level * (s.ladder_step_mv or 0) / s.amp1_mv * full)
            return np.clip(codes, -full - 1, full).astype(np.int8 if s.sample_bytes == 1
                                                           else np.int16)

        def card_mode(self, card_mode=None):
            s = self._card("card_mode", setup=card_mode is not None)
            if card_mode is not None:
                if card_mode not in (C.SPC_REC_STD_SINGLE, C.SPC_REC_FIFO_SINGLE):
                    raise SpcmException(ERR_VALUE, text=f"card mode {card_mode}")
                s.mode = card_mode
            return s.mode

        def start(self, *args):
            s = self._card("start", setup=True)
            if s.mode is None or not s.channels or s.rate_hz is None or s.amp_mv is None:
                raise SpcmException(ERR_SEQUENCE, text="start before mode, channels, rate, "
                                                       "range were set")
            if s.mode == C.SPC_REC_FIFO_SINGLE and not (s.dma and s.dma["started"]):
                raise SpcmException(ERR_SEQUENCE, text="FIFO start before the DMA transfer")
            if s.mode == C.SPC_REC_FIFO_SINGLE and s.loops != 0:
                raise SpcmException(ERR_SEQUENCE, text="FIFO start with loops != 0 (a fixed "
                                                       "number of segments)")
            s.running, s.produced, s.ladder_prev = True, 0, 0.0

        def stop(self, *args):
            s = self._card("stop")
            s.running = False
            if C.M2CMD_DATA_STOPDMA in args and s.dma:
                s.dma["started"] = False

        def reset(self):
            s = self._card("reset")
            s.amp1_mv = None
            s.mode, s.channels, s.amp_mv, s.rate_hz, s.dma, s.running = (None, 0, None, None,
                                                                         None, False)
            s.trigger.clear()
            s.x_modes.clear()

    class _Channel:
        def __init__(self, card, index):
            self.card, self.index = card, index

        def amp(self, value=None, return_unit=None):
            s = self.card._card("amp", setup=value is not None)
            name = "amp_mv" if self.index == 0 else "amp1_mv"
            if value is not None:
                if int(value) not in s.ranges_mv:
                    raise SpcmException(ERR_VALUE, text=f"input range ±{value} mV")
                if self.index and not s.channels & C.CHANNEL1:
                    raise SpcmException(ERR_VALUE, text="channel 1 is not enabled")
                setattr(s, name, int(value))
            return getattr(s, name)

    class Channels:
        def __init__(self, card=None, card_enable=None, stack=None, stack_enable=None):
            s = card._card("channels_enable", setup=True)
            if card_enable not in (C.CHANNEL0, C.CHANNEL0 | C.CHANNEL1):
                raise SpcmException(ERR_VALUE, text=f"channel mask {card_enable}")
            s.channels, self.card = card_enable, card

        def __getitem__(self, index):
            return _Channel(self.card, index)

    class Clock:
        def __init__(self, card, *args, **kwargs):
            self.card = card
            card._card("clock")

        def mode(self, mode=None):
            self.card._card("clock mode", setup=mode is not None)
            if mode is not None and mode != C.SPC_CM_INTPLL:
                raise SpcmException(ERR_VALUE, text=f"clock mode {mode}")
            return C.SPC_CM_INTPLL

        def sample_rate(self, sample_rate=0, max=False, special_clock=False,  # noqa: A002
                        auto_adjust=False, return_unit=None):
            s = self.card._card("sample_rate", setup=bool(sample_rate))
            if sample_rate:
                if not s.min_rate_hz <= sample_rate <= s.max_rate_hz:
                    raise SpcmException(ERR_VALUE, text=f"sample rate {sample_rate} Hz")
                s.rate_hz = int(sample_rate)
            return s.rate_hz

    class Trigger:
        def __init__(self, card, **kwargs):
            self.card = card
            card._card("trigger")

        def or_mask(self, mask=None):
            s = self.card._card("or_mask", setup=mask is not None)
            if mask is not None:
                s.trigger["or_mask"] = mask
            return s.trigger.get("or_mask", C.SPC_TMASK_SOFTWARE)

        def ext0_mode(self, mode=None):
            s = self.card._card("ext0_mode", setup=mode is not None)
            if mode is not None:
                if mode not in (C.SPC_TM_POS, C.SPC_TM_NEG):
                    raise SpcmException(ERR_VALUE, text=f"ext0 mode {mode}")
                s.trigger["ext0_mode"] = mode
            return s.trigger.get("ext0_mode")

    class _XLine:
        def __init__(self, card, x):
            self.card, self.x_index = card, x

        def avail_modes(self):
            return self.card._card("avail_modes").x_avail[self.x_index]

        def x_mode(self, mode=None):
            s = self.card._card("x_mode", setup=mode is not None)
            if mode is not None:
                if not mode & s.x_avail[self.x_index]:
                    raise SpcmException(ERR_VALUE, text=f"X{self.x_index} mode {mode}")
                s.x_modes[self.x_index] = mode
            return s.x_modes.get(self.x_index, 0)

    class MultiPurposeIOs:
        def __init__(self, card, *args, **kwargs):
            self.card = card
            self.num_xio_lines = len(card._card("mpio").x_avail)

        def __getitem__(self, x):
            if not 0 <= x < self.num_xio_lines:
                raise IndexError(x)
            return _XLine(self.card, x)

    class DataTransfer:
        def __init__(self, card, *args, **kwargs):
            self.card = card
            card._card("data transfer")
            self.buffer = None
            self._max_timeout = 3

        def allocate_buffer(self, num_samples, no_reshape=False):
            s = self.card._card("allocate_buffer", setup=True)
            count = bin(s.channels).count("1")
            if count == 2 and s.amp1_mv is None:
                raise SpcmException(ERR_SEQUENCE, text="channel 1 enabled without a range")
            self.buffer = np.zeros((count, int(num_samples)),
                                   np.int8 if s.sample_bytes == 1 else np.int16)
            s.dma = {"buffer_samples": int(num_samples), "notify_samples": None,
                     "started": False}

        def pre_trigger(self, num_samples=None):
            s = self.card._card("pre_trigger", setup=num_samples is not None)
            if num_samples is not None:
                if num_samples < s.pre_step:
                    raise SpcmException(ERR_VALUE, text=f"pre-trigger {num_samples} samples")
                s.pre_trigger = int(num_samples) // s.pre_step * s.pre_step
            return s.pre_trigger

        def start_buffer_transfer(self, *args, notify_samples=None, **kwargs):
            s = self.card._card("start_buffer_transfer")
            if s.dma is None or self.buffer is None:
                raise SpcmException(ERR_SEQUENCE, text="no buffer allocated")
            n = int(notify_samples or s.dma["buffer_samples"])
            if s.dma["buffer_samples"] % n or (2 * n) % 4096:
                raise SpcmException(ERR_VALUE, text=f"notify size {n} samples")
            if C.M2CMD_DATA_STARTDMA not in args:
                raise SpcmException(ERR_SEQUENCE, text="no M2CMD_DATA_STARTDMA")
            s.dma.update(notify_samples=n, started=True)
            self._pos = 0

        def __iter__(self):
            return self

        def __next__(self):
            s = self.card._card("wait_dma")
            if not s.running or not (s.dma and s.dma["started"]):
                raise SpcmException(ERR_SEQUENCE, text="no acquisition running")
            n = s.dma["notify_samples"]
            if s.stall_after is not None and s.produced + n > s.stall_after:
                raise StopIteration  # spcm: SpcmTimeout max_timeout times, then stops
            # the first pre_trigger samples precede the trigger: t < 0
            codes, xbits = s.source(s.produced - s.pre_trigger, n, s.rate_hz)
            pos = self._pos
            self.buffer[0, pos:pos + n] = self.card._compose(codes, xbits)
            if len(self.buffer) == 2:
                self.buffer[1, pos:pos + n] = self.card._ladder(xbits)
            self._pos = (pos + n) % s.dma["buffer_samples"]
            s.produced += n
            return self.buffer[:, pos:pos + n]

    module.Card, module.Channels, module.Clock, module.Trigger = Card, Channels, Clock, Trigger
    module.MultiPurposeIOs, module.DataTransfer = MultiPurposeIOs, DataTransfer
    return module
