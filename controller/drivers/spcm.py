"""``spcm://...`` driver: the detector port over a Spectrum M4i digitizer (behind the PMM02),
through Spectrum's ``spcm`` package (which loads their spcm_win64.dll / libspcm_linux.so).

    spcm:///dev/spcm0[?range_mv=500&rate_hz=250000000]
    spcm:///dev/spcm0?markers=ch1[&marker_step_mv=300&marker_range_mv=2500]  (8-bit cards)
    spcm://TCPIP::192.168.1.10::inst0::INSTR          (a card in a digitizerNETBOX)

The card samples; it does not integrate. So:

- Acquisition is FIFO (SPC_REC_FIFO_SINGLE), channel 0 (the PMT), input range ``range_mv``
  (±mV, one of the card's ranges), started by the trigger on EXT0: DMD 1's SYNCH OUT, whose
  first edge is the start of frame 0, so sample i is at t = i / rate on the projector's axis.
- Three synch lines make the markers: X0 = DMD 1's SYNCH OUT (every frame; the run ends one
  frame period after its last edge), X1 = DMD 2's SYNCH OUT 1 (every picture: MARK_SLOT on its
  rising edge), X2 = DMD 2's SYNCH OUT 2 (the first step: MARK_FIRST). They reach the card one
  of two ways, chosen by ``?markers=``:

  - ``markers=x`` (the default, 16-bit cards such as the M4i.44xx): on the multi-purpose lines
    X0..X2, set to SPCM_XMODE_DIGIN and recorded with every sample in the top bits of channel
    0's 16-bit word (SPC_DIGMODE0). The bit layout of a sample word is in ``decode``.
  - ``markers=ch1`` (any card with two channels, the 8-bit M4i.22xx of the paper included: its
    samples have no spare bits): the three lines summed onto channel 1 by a binary-weighted
    resistor ladder, so channel 1 reads X0 + 2 X1 + 4 X2 steps of ``marker_step_mv`` (the
    voltage X0 alone gives, measured at bring-up) in the range ``marker_range_mv``.
    ``LadderMarkers`` decodes it: a level counts once it has held for ``MARKER_SETTLE_NS``
    (at least two samples), so the samples an edge passes through on its way between levels
    are never taken for lines of their own; the edge is then timed to its first settled
    sample.
- ``off=ch1`` (with ``markers=x``: a 16-bit card of two channels or more): a second PMT, on
  DMD 2's off-state path, on channel 1 at ±``off_range_mv`` (default ``range_mv``); the
  detector then has two channels (``channels()`` 2, ``SampleBlock.values_off``, the ``dual``
  strategy), summed per slot like channel 0, a sample saturated when either channel clips.
  With ``markers=ch1`` the ladder holds channel 1, so a second PMT is refused.
- ``configure(sample_period_ns=P > 0)`` samples at 10^9/P Hz and hands out every sample;
  ``sample_period_ns=0`` (per-slot) samples at ``rate_hz`` and sums each slot's samples on the
  host (a slot runs from one X1 edge to the next); samples before the first slot are dropped.
- Data streams through ``DataTransfer`` (a ring buffer, ``notify_samples`` per block).
- The card has no per-slot gain: ``configure(gain != 1)`` is refused (the PMT's gain is its
  PMM02 control voltage; the card's range is ``range_mv``), never faked.
"""

from __future__ import annotations

from collections import deque
from urllib.parse import parse_qsl

import numpy as np
from dmdbench.contracts.ports import (
    MARK_FIRST,
    MARK_SLOT,
    Detector,
    HardwareError,
    Identity,
    SampleBlock,
)
from dmdbench.contracts.protocol.client import DeviceTimeout
from dmdbench.controller.drivers.vendor import MissingDriverLibrary, vendor_module

DEFAULT_RANGE_MV = 500  # the bench config's default digitizer input range (±0.5 V)
DEFAULT_RATE_HZ = 250_000_000
NOTIFY_SAMPLES = 64 * 1024  # a multiple of 4 kiB of 8- or 16-bit samples, as the card needs
BUFFER_SAMPLES = 16 * NOTIFY_SAMPLES
PRE_TRIGGER_SAMPLES = 32  # asked for; the card's own granularity may change it (read back)
X_FRAME, X_SLOT, X_FIRST = 0, 1, 2  # multi-purpose line of each signal
ANALOG_BITS = 13  # the low bits of a sample word; X0..X2 ride in bits 13..15
# SPC_DIGMODE0: one 5-bit field per replaced bit of channel 0's word, bit 15 in the top field;
# spcm's SPCM_DIGMODE_Xn hold line n's code in every field, so a mask picks the bit it goes to
DIGMODE_FIELD = {15: 0xF8000000, 14: 0x07C00000, 13: 0x003E0000}
MARKERS = ("x", "ch1")  # where the synch lines reach the card (module docstring)
DEFAULT_MARKER_RANGE_MV = 2500  # channel 1's input range in markers=ch1
DEFAULT_MARKER_STEP_MV = 300  # X0 alone on the ladder; all three lines: 7 steps, 2.1 V
MARKER_SETTLE_NS = 20  # a ladder level counts once it has held this long (>= 2 samples)

__all__ = ["LadderMarkers", "MissingDriverLibrary", "SpcmDetector", "decode", "open_spcm",
           "parse_spcm_url"]
_NUMERIC_OPTIONS = ("range_mv", "rate_hz", "marker_range_mv", "marker_step_mv", "off_range_mv")
OFF = ("none", "ch1")  # where a second detector (the off-state path's PMT) is wired


def parse_spcm_url(url: str) -> dict:
    """{"identifier", "range_mv", "rate_hz", "markers", "marker_range_mv", "marker_step_mv",
    "off", "off_range_mv"} of a ``spcm://ID[?...]`` URL (off_range_mv None: range_mv)."""
    if not url.startswith("spcm://"):
        raise ValueError(f"{url!r}: not a spcm:// URL")
    ident, _, query = url[len("spcm://"):].partition("?")
    if not ident:
        raise ValueError(f"{url!r}: spcm:// needs the card, e.g. spcm:///dev/spcm0 or "
                         "spcm://TCPIP::HOST::inst0::INSTR")
    options = {"identifier": ident, "range_mv": DEFAULT_RANGE_MV, "rate_hz": DEFAULT_RATE_HZ,
               "markers": "x", "marker_range_mv": DEFAULT_MARKER_RANGE_MV,
               "marker_step_mv": DEFAULT_MARKER_STEP_MV, "off": "none", "off_range_mv": None}
    for key, value in parse_qsl(query, keep_blank_values=True):
        if key in _NUMERIC_OPTIONS and value.isdigit() and int(value) > 0:
            options[key] = int(value)
        elif (key == "markers" and value in MARKERS) or (key == "off" and value in OFF):
            options[key] = value
        else:
            raise ValueError(f"{url!r}: bad option {key}={value!r} (range_mv=N, rate_hz=N, "
                             "markers=x|ch1, marker_range_mv=N, marker_step_mv=N, "
                             "off=none|ch1, off_range_mv=N)")
    if options["off"] == "ch1" and options["markers"] == "ch1":
        raise ValueError(f"{url!r}: off=ch1 and markers=ch1 both want channel 1: a second "
                         "detector needs the markers on X0..X2 (markers=x, a 16-bit card; "
                         "docs/hardware.md)")
    if options["markers"] == "ch1" and 7 * options["marker_step_mv"] > options["marker_range_mv"]:
        raise ValueError(f"{url!r}: all three lines make 7 x marker_step_mv = "
                         f"{7 * options['marker_step_mv']} mV, beyond marker_range_mv = "
                         f"{options['marker_range_mv']}: take a larger range or a smaller step")
    return options


def open_spcm(kind: str, url: str, module=None) -> SpcmDetector:
    options = parse_spcm_url(url)
    if kind != "detector":
        raise ValueError(f"{url!r}: a Spectrum digitizer is the detector, not the {kind}")
    spcm = module if module is not None else import_spcm(url)
    off, off_range_mv = options.pop("off"), options.pop("off_range_mv")
    detector = SpcmDetector(spcm, url=url, **options)
    if off == "ch1":  # a second PMT on channel 1, at its own range (default channel 0's)
        detector.off_range_mv = options["range_mv"] if off_range_mv is None else off_range_mv
    return detector


def import_spcm(url: str):
    """Spectrum's ``spcm`` module, or MissingDriverLibrary saying how to install it."""
    return vendor_module("spcm", url=url, package="spcm", extra="spcm",
                         native="Spectrum's driver (spcm_win64.dll / libspcm_linux.so, from "
                                "the Spectrum driver installer)")


def digmode_word(spcm) -> int:
    """The SPC_DIGMODE0 value putting X0, X1, X2 into bits 13, 14, 15 of channel 0."""
    return ((spcm.SPCM_DIGMODE_X0 & DIGMODE_FIELD[13]) | (spcm.SPCM_DIGMODE_X1 & DIGMODE_FIELD[14])
            | (spcm.SPCM_DIGMODE_X2 & DIGMODE_FIELD[15]))


def decode(words: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(analog codes int64, X-line bits uint8) of channel-0 sample words: the low
    ``ANALOG_BITS`` bits are the signed ADC code, bits 13, 14, 15 the lines X0, X1, X2 (the
    layout the bring-up checks, docs/hardware.md)."""
    w = np.asarray(words).astype(np.int64) & 0xFFFF
    analog = w & ((1 << ANALOG_BITS) - 1)
    analog = np.where(analog >= 1 << (ANALOG_BITS - 1), analog - (1 << ANALOG_BITS), analog)
    return analog, ((w >> ANALOG_BITS) & 0b111).astype(np.uint8)


class LadderMarkers:
    """X0..X2 from channel 1 of a card in ``markers=ch1``: the lines summed by a binary-weighted
    ladder, X0 + 2 X1 + 4 X2 steps of ``step_codes`` ADC codes.

    A level counts from the first of ``hold`` samples that all read it; samples that read
    otherwise (an edge on its way between levels, a glitch shorter than ``hold``) keep the last
    settled level. Deciding a sample needs the ``hold - 1`` after it, so the decoder holds back
    that many samples of both channels until the next block: it hands out every sample in
    order, each exactly once, ``hold - 1`` samples late.
    """

    def __init__(self, step_codes: float, hold: int):
        if step_codes <= 0 or hold < 2:
            raise ValueError(f"step_codes {step_codes} > 0 and hold {hold} >= 2 needed")
        self.step, self.hold, self.settled = float(step_codes), int(hold), 0
        self._analog = np.zeros(0, np.int64)
        self._level = np.zeros(0, np.int64)

    def __call__(self, analog: np.ndarray, ladder: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(channel-0 codes, X bits uint8) of the next samples that can be decided."""
        a = np.concatenate([self._analog, np.asarray(analog, np.int64)])
        level = np.concatenate([self._level, np.rint(np.asarray(ladder) / self.step)
                                .astype(np.int64)])
        m = len(level) - (self.hold - 1)
        if m <= 0:
            self._analog, self._level = a, level
            return np.zeros(0, np.int64), np.zeros(0, np.uint8)
        same = np.concatenate([[0], np.cumsum(level[1:] == level[:-1])])
        held = same[self.hold - 1:self.hold - 1 + m] - same[:m] == self.hold - 1
        bad = held & ((level[:m] < 0) | (level[:m] > 7))
        if bad.any():
            raise ValueError(f"channel 1 holds {level[:m][bad][0]} steps of the ladder, not "
                             "0..7 (X0 + 2 X1 + 4 X2): check the ladder's wiring and "
                             "marker_step_mv / marker_range_mv in the URL (docs/hardware.md)")
        last = np.maximum.accumulate(np.where(held, np.arange(m), -1))
        x = np.where(last >= 0, level[np.maximum(last, 0)], self.settled)
        self.settled = int(x[-1])
        self._analog, self._level = a[m:], level[m:]
        return a[:m], x.astype(np.uint8)


class SpcmDetector(Detector):
    """The PMT's voltage on an M4i, with DMD 1 and DMD 2's synch outputs on X0..X2."""

    speaks_protocol = False  # a vendor API, not the dmdbench wire protocol (no protocol=N)

    def __init__(self, spcm, *, url: str, identifier: str, range_mv: int, rate_hz: int,
                 markers: str = "x", marker_range_mv: int = DEFAULT_MARKER_RANGE_MV,
                 marker_step_mv: int = DEFAULT_MARKER_STEP_MV):
        self.url, self.api, self.range_mv, self.rate_hz = url, spcm, range_mv, rate_hz
        self.markers, self.marker_range_mv = markers, marker_range_mv
        self.marker_step_mv = marker_step_mv
        self.off_range_mv: int | None = None  # ?off=ch1: a second PMT on channel 1 at this
        # range (open_spcm sets it; with markers=x only); None: one channel
        self._off_full = 0  # channel 1's end of scale with off=ch1 (read at arm)
        self._full = (1 << (ANALOG_BITS - 1)) - 1  # channel 0's end of scale (read at arm)
        self._ladder = None
        self.card = None
        try:
            self.card = spcm.Card(identifier)
            self.card.open()
        except spcm.SpcmException as exc:
            raise HardwareError(self.kind, "open", f"cannot open {identifier}: {exc} "
                                               f"[{url}]") from exc
        try:
            if self.card.function_type() != spcm.SPCM_TYPE_AI:
                raise HardwareError(self.kind, "open", f"{identifier} is not a digitizer "
                                    f"({self.card.product_name()}) [{url}]")
        except BaseException:
            self.close()
            raise
        self._period_ns = 0
        self._clear()

    def _clear(self) -> None:
        self.state = "idle"
        self.transfer = None
        self._blocks = None
        self._seen = 0  # samples read from the card, counted from the trigger (t = 0)
        self._prev_x = 0  # X bits of the last sample read
        self._frame_edges: list[int] = []
        self._slot = None  # per-slot mode: [start, marker, sum, saturated, off sum] of the
        # open slot
        self._out: deque = deque()  # (values, markers, t_ns, saturated, off) ready to hand out
        self._end = None  # sample index where the run ends, once known
        self._ladder = None  # markers=ch1: the channel-1 decoder of this acquisition

    def _card_call(self, command: str, fn, *args):
        try:
            return fn(*args)
        except self.api.SpcmTimeout as exc:
            raise DeviceTimeout(self.kind, command, f"{exc} [{self.url}]") from exc
        except self.api.SpcmException as exc:
            raise HardwareError(self.kind, command, f"{exc} [{self.url}]") from exc

    def _refuse(self, command: str, why: str):
        raise HardwareError(self.kind, command, f"{why} [{self.url}]")

    def _identify_hw(self) -> Identity:
        name = self._card_call("identify", self.card.product_name)
        sn = self._card_call("identify", self.card.sn)
        return Identity("Spectrum", f"{self.kind}-{name}", str(sn), "spcm")

    def _status_hw(self) -> str:
        return self.state

    @property
    def off(self) -> bool:
        """A second PMT (DMD 2's off-state path) on channel 1."""
        return self.off_range_mv is not None

    def _channels_hw(self) -> int:
        return 2 if self.off else 1

    def _configure_hw(self, gain: float, sample_period_ns: int) -> None:
        if self.state in ("armed", "running"):
            self._refuse("configure", f"detector is {self.state}: stop it first")
        if gain != 1.0:
            self._refuse("configure", f"gain {gain}: the M4i has no gain of its own; set the "
                                      "PMT's gain on the PMM02 and the card's input range with "
                                      "?range_mv= in the URL, and configure gain=1")
        if sample_period_ns and 10**9 % sample_period_ns:
            self._refuse("configure", f"sample_period_ns {sample_period_ns}: the card samples "
                                      "at whole Hz; use a period that divides 10^9 ns")
        self._period_ns = sample_period_ns

    def _configuration_hw(self) -> dict:
        return {"gain": 1.0, "sample_period_ns": self._period_ns}

    def _rate(self) -> int:
        return 10**9 // self._period_ns if self._period_ns else self.rate_hz

    def _arm_hw(self) -> None:
        if self.state in ("armed", "running"):
            self._stop_hw()
        self._clear()
        spcm, card, call = self.api, self.card, self._card_call
        ladder = self.markers == "ch1"
        call("card_mode", card.card_mode, spcm.SPC_REC_FIFO_SINGLE)
        two = ladder or self.off
        channels = call("channels", spcm.Channels, card,
                        spcm.CHANNEL0 | spcm.CHANNEL1 if two else spcm.CHANNEL0)
        call("amp", channels[0].amp, self.range_mv)
        if two:
            call("amp", channels[1].amp, self.marker_range_mv if ladder else self.off_range_mv)
        clock = call("clock", spcm.Clock, card)
        call("clock mode", clock.mode, spcm.SPC_CM_INTPLL)
        got = call("sample_rate", clock.sample_rate, self._rate())
        if got != self._rate():
            self._refuse("arm", f"the card samples at {got} Hz, not the {self._rate()} Hz "
                                "asked: choose a rate it has")
        trigger = call("trigger", spcm.Trigger, card)
        call("trigger", trigger.or_mask, spcm.SPC_TMASK_EXT0)
        call("trigger", trigger.ext0_mode, spcm.SPC_TM_POS)
        size = call("bytes_per_sample", card.bytes_per_sample)
        if ladder:
            self._full = int(call("max_sample_value", card.max_sample_value))
            settle = -(-MARKER_SETTLE_NS * self._rate() // 10**9)
            self._ladder = LadderMarkers(self.marker_step_mv / self.marker_range_mv * self._full,
                                         max(2, settle))
        else:
            if size != 2:
                self._refuse("arm", f"the card stores {size}-byte samples, with no spare bits "
                                    "for the marker lines: sum DMD 1 and 2's synch outputs onto "
                                    "channel 1 through the 1:2:4 ladder and add ?markers=ch1 "
                                    "to the URL (docs/hardware.md, 'Wiring')")
            lines = call("multi-purpose I/O", spcm.MultiPurposeIOs, card)
            for x in (X_FRAME, X_SLOT, X_FIRST):
                if not call("x_mode", lines[x].avail_modes) & spcm.SPCM_XMODE_DIGIN:
                    self._refuse("arm", f"line X{x} cannot be a digital input on this card: "
                                        "the markers need X0..X2 as DIGIN, or the ladder on "
                                        "channel 1 with ?markers=ch1 (docs/hardware.md)")
                call("x_mode", lines[x].x_mode, spcm.SPCM_XMODE_DIGIN)
            call("digital mode", card.set_i, spcm.SPC_DIGMODE0, digmode_word(spcm))
            self._full = (1 << (ANALOG_BITS - 1)) - 1
            if self.off:  # channel 1's words are all analog (the lines ride in channel 0's)
                self._off_full = int(call("max_sample_value", card.max_sample_value))
        self.transfer = call("DataTransfer", spcm.DataTransfer, card)
        call("allocate_buffer", self.transfer.allocate_buffer, BUFFER_SAMPLES)
        call("loops", card.loops, 0)  # FIFO until stopped
        # the card keeps a few samples before the trigger: read back how many, and count
        # samples from the trigger, so sample 0 is t = 0
        self._seen = -int(call("pre_trigger", self.transfer.pre_trigger, PRE_TRIGGER_SAMPLES))
        call("start_buffer_transfer", lambda: self.transfer.start_buffer_transfer(
            spcm.M2CMD_DATA_STARTDMA, notify_samples=NOTIFY_SAMPLES))
        call("start", card.start, spcm.M2CMD_CARD_ENABLETRIGGER)
        self._blocks = iter(self.transfer)
        self.state = "armed"

    def _fetch_hw(self, max_samples: int) -> SampleBlock:
        if self.state not in ("armed", "running", "done"):
            self._refuse("fetch", "the detector is not armed: arm it first")
        while self._pending() < max_samples and self._end_not_handed_out():
            self._read_block()
            if self._pending():
                break  # hand out what is ready: a stream, not a wait for a full block
        return self._hand_out(max_samples)

    def _end_not_handed_out(self) -> bool:
        return self.state != "done"

    def _pending(self) -> int:
        return sum(len(v) for v, *_ in self._out)

    def _read_block(self) -> None:
        try:
            data = next(self._blocks)
        except StopIteration:
            raise DeviceTimeout(self.kind, "fetch", f"no data from the card after "
                                f"{self._seen} samples: is DMD 1's SYNCH OUT on EXT0? "
                                f"[{self.url}]") from None
        except self.api.SpcmException as exc:
            raise HardwareError(self.kind, "fetch", f"{exc} [{self.url}]") from exc
        self.state = "running"
        data = np.asarray(data)
        if self._ladder is None:
            self._take(*decode(data[0]), off=data[1].astype(np.int64) if self.off else None)
            return
        try:
            self._take(*self._ladder(data[0], data[1]))
        except ValueError as exc:
            self._refuse("fetch", str(exc))

    def _take(self, analog: np.ndarray, x: np.ndarray, off: np.ndarray | None = None) -> None:
        """Turn the next samples (channel-0 codes, X bits; channel 1's codes with off=ch1)
        into samples or slots, and notice the run's end."""
        n0, n = self._seen, len(analog)
        if not n:
            return
        prev = np.concatenate([[self._prev_x], x[:-1]]).astype(np.uint8)
        rising = x & ~prev
        self._seen, self._prev_x = n0 + n, int(x[-1])
        index = n0 + np.arange(n)
        self._frame_edges.extend(index[(rising >> X_FRAME) & 1 == 1].tolist())
        if not self._frame_edges and self._seen > 0:
            self._refuse("fetch", f"no DMD 1 SYNCH OUT edge on X0 in the first {self._seen} "
                                  "samples, though it triggered the card: check the wiring and "
                                  "the card's digital-input layout (docs/hardware.md)")
        end = self._run_end()
        lo = max(0, min(n, -n0))  # the pre-trigger samples are before t = 0: dropped
        hi = n if end is None else max(lo, min(n, end - n0))
        keep = slice(lo, hi)
        analog, x, rising, index = analog[keep], x[keep], rising[keep], index[keep]
        off = None if off is None else off[keep]
        slot_edge = (rising >> X_SLOT) & 1 == 1
        markers = np.where(slot_edge, MARK_SLOT, 0) | np.where(
            slot_edge & ((x >> X_FIRST) & 1 == 1), MARK_FIRST, 0)
        full = int(self._max_code())
        clipped = (analog >= full) | (analog <= -full - 1)
        if off is not None:  # a sample is saturated when either channel clips
            clipped |= (off >= self._off_full) | (off <= -self._off_full - 1)
        if self._period_ns:
            self._emit(analog.astype(np.float64), markers.astype(np.uint8),
                       index * self._period_ns, clipped,
                       None if off is None else off.astype(np.float64))
        else:
            self._integrate(analog, markers, index, clipped, off)
        if end is not None:
            if not self._period_ns:
                self._close_slot()
            self._end = end
            self._finish()

    def _run_end(self) -> int | None:
        """One frame period after DMD 1's last SYNCH OUT edge, once it has been silent for
        two periods (needs two frames to know the period)."""
        edges = self._frame_edges
        if len(edges) < 2:
            return None
        period = edges[-1] - edges[-2]
        if self._seen <= edges[-1] + 2 * period:
            return None
        return edges[-1] + period

    def _max_code(self) -> int:
        return self._full

    def _t_ns(self, index: np.ndarray) -> np.ndarray:
        return np.asarray(index, np.int64) * 10**9 // self._rate()

    def _integrate(self, analog, markers, index, clipped, off=None) -> None:
        """Per-slot sums on the host: each slot from its X1 edge to the next one (channel 1's
        too with off=ch1)."""
        starts = np.flatnonzero(markers & MARK_SLOT)
        # a block that opens on a slot's edge (sample 0 of a run whose first slot starts with
        # frame 0) cuts there once: [0, 0) would close that slot empty and open it again
        cuts = sorted({0, *starts.tolist(), len(analog)})
        for a, b in zip(cuts[:-1], cuts[1:], strict=True):
            if a in starts:
                self._close_slot()
                self._slot = [int(index[a]), int(markers[a]), 0, False, 0]
            if self._slot is not None and b > a:
                self._slot[2] += int(analog[a:b].sum())
                self._slot[3] |= bool(clipped[a:b].any())
                if off is not None:
                    self._slot[4] += int(off[a:b].sum())

    def _close_slot(self) -> None:
        if self._slot is not None:
            start, marker, total, sat, off_total = self._slot
            self._emit(np.array([float(total)]), np.array([marker], np.uint8),
                       self._t_ns(np.array([start])), np.array([sat]),
                       np.array([float(off_total)]) if self.off else None)
            self._slot = None

    def _emit(self, values, markers, t_ns, saturated, off=None) -> None:
        if len(values):
            self._out.append((values, markers, np.asarray(t_ns, np.int64), saturated, off))

    def _finish(self) -> None:
        self._card_call("stop", self.card.stop, self.api.M2CMD_DATA_STOPDMA)
        self.state = "done"

    def _hand_out(self, max_samples: int) -> SampleBlock:
        parts, count = [], 0
        while self._out and count < max_samples:
            v, m, t, s, o = self._out.popleft()
            take = max_samples - count
            if len(v) > take:
                self._out.appendleft((v[take:], m[take:], t[take:], s[take:],
                                      None if o is None else o[take:]))
                v, m, t, s = v[:take], m[:take], t[:take], s[:take]
                o = None if o is None else o[:take]
            parts.append((v, m, t, s, o))
            count += len(v)
        last = self.state == "done" and not self._out

        def cat(i, dtype):
            return (np.concatenate([p[i] for p in parts]).astype(dtype) if parts
                    else np.zeros(0, dtype))

        return SampleBlock(cat(0, np.float64), cat(1, np.uint8), cat(2, np.int64),
                           cat(3, bool), last=last,
                           values_off=cat(4, np.float64) if self.off else None)

    def _stop_hw(self) -> None:
        if self.state in ("armed", "running"):
            self._card_call("stop", self.card.stop, self.api.M2CMD_DATA_STOPDMA)
        self._clear()

    def _reset_hw(self) -> None:
        self._stop_hw()
        self._card_call("reset", self.card.reset)
        self._period_ns = 0

    def close(self) -> None:
        """Stop the card and release it (after a fault too)."""
        if self.card is None:
            return
        card, self.card = self.card, None
        try:
            if self.state in ("armed", "running"):
                card.stop(self.api.M2CMD_DATA_STOPDMA)
        except self.api.SpcmException:
            pass
        finally:
            self.state = "idle"
            card.close()
