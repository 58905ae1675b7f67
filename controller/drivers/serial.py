"""Serial drivers: the hal ports over a pyserial-like port, speaking the dmdbench protocol.

Each driver RECEIVES its port (``serial.serial_for_url(...)``, built by
``controller.drivers.open_hardware``; a test may hand it a pty or a fake) and composes a
``ProtocolClient`` over it. Commands that start a run (INIT, ARM) may make the emulated
instruments compute the whole run before answering, so they wait ``slow_timeout_s``.

Frames travel box by box (``SEQ:FRAME``): only each frame's lit bounding box, rounded out to
whole bytes, so a sequence of mostly dark frames uploads quickly; the upload is verified with
``SEQ:COUNT?`` and ``SEQ:CRC?``.

Every command is synchronised with ``*OPC?`` and checked with ``SYST:ERR?`` in the same
message (contracts.protocol.client); a fetch asks ``FETC:CRC?`` beside its ``FETC?``. On
connect (``take_over``) the driver takes the instrument as it finds it: ends any partial line,
drops stale input, ``*CLS``, then (once ``*IDN?`` says it is the right instrument) ``ABOR``
and ``*RST`` and checks that it is idle with an empty error queue.
"""

from __future__ import annotations

import zlib

import numpy as np
from dmdbench.contracts.ports import (
    Detector,
    HardwareError,
    Identity,
    PatternDMD,
    Projector,
    SampleBlock,
    frames_crc32,
    pattern_bytes,
)
from dmdbench.contracts.protocol.client import ProtocolClient, parse_identity
from dmdbench.contracts.protocol.samples import unpack_samples

DEFAULT_SLOW_TIMEOUT_S = 120.0
_BBOX_CHUNK_FRAMES = 256


class _SerialLink:
    """The client, identify/reset/status, and checked parsing of replies."""

    def __init__(self, port, *, url: str = "", retries: int = 2,
                 slow_timeout_s: float = DEFAULT_SLOW_TIMEOUT_S):
        self.port, self.url, self.slow_timeout_s = port, url, slow_timeout_s
        self.client = ProtocolClient(port, self.kind, url=url, retries=retries)

    def close(self) -> None:
        self.port.close()

    def synchronise(self) -> None:
        """End what the last host left half-sent, drop stale input, ``*CLS;*OPC?``."""
        self.client.synchronise()

    def take_over(self) -> None:
        """Stop whatever the instrument was doing and bring it to its power-on state."""
        self.client.command("ABOR")
        self.client.command("*RST", timeout_s=self.slow_timeout_s)
        error = self.client.error_queue()
        if error.code != 0:  # pragma: no cover - command() already raised
            raise HardwareError(self.kind, "SYST:ERR?", f"{error} [{self.url}]")

    def _parsed(self, name: str, parse, *args, block: bool = False, crc: bool = False):
        """``parse(reply)`` of a query; an unparsable reply of an idempotent query is asked
        again (it was garbled on the way), up to the client's retries."""
        for attempt in range(self.client.retries + 1):
            reply = (self.client.query_block(name, *args, crc=crc) if block
                     else self.client.query(name, *args))
            try:
                return parse(reply)
            except ValueError as exc:
                if attempt == self.client.retries:
                    label = f"{name} {','.join(map(str, args))}".strip()
                    raise HardwareError(self.kind, label, f"unexpected reply {reply!r:.60}: "
                                                          f"{exc} [{self.url}]") from exc
                self.client.retried += 1
        raise AssertionError("unreachable")

    def _ints(self, name: str, count: int) -> tuple[int, ...]:
        return self._parsed(name, lambda text: _int_fields(text, count))

    def _identify_hw(self) -> Identity:
        return self._parsed("*IDN?", parse_identity)

    def _reset_hw(self) -> None:
        self.client.command("*RST")

    def _status_hw(self) -> str:
        return self.client.query("STAT?")


def _int_fields(text: str, count: int) -> tuple[int, ...]:
    fields = text.split(",")
    if len(fields) != count or not all(f.strip().lstrip("-").isdigit() for f in fields):
        raise ValueError(f"expected {count} integers")
    return tuple(int(f) for f in fields)


def _parse_program(text: str) -> tuple[tuple[int, int], ...]:
    values = _int_fields(text, text.count(",") + 1)
    if len(values) % 2:
        raise ValueError(f"a program is pairs plane,units, got {text!r}")
    return tuple(zip(values[::2], values[1::2], strict=True))


def _hex32(text: str) -> int:
    if len(text) != 8:
        raise ValueError("expected 8 hex digits")
    return int(text, 16)


class SerialProjector(_SerialLink, Projector):
    """DMD 1 over the protocol (``SEQ:...``, ``CONF:TIM``, ``INIT``/``ABOR``)."""

    def _load_sequence_hw(self, sequence) -> None:
        frames, packing = sequence.frames, sequence.packing
        self.client.command("SEQ:CLEAR")
        for k, r0, c0, rows, cols, data in upload_boxes(frames, packing):
            self.client.command("SEQ:FRAME", k, r0, c0, rows, cols, packing, block=data)
        (count,) = self._ints("SEQ:COUNT?", 1)
        crc = self._parsed("SEQ:CRC?", _hex32)
        want = frames_crc32(frames)
        if count != len(frames) or crc != want:
            raise HardwareError(self.kind, "SEQ:CRC?", f"upload check failed: device holds "
                                f"{count} frames, CRC {crc:08X}; sent {len(frames)}, CRC "
                                f"{want:08X} [{self.url}]")

    def _set_timing_hw(self, period_ns: int, phase_ns: int, loop: bool) -> None:
        self.client.command("CONF:TIM", period_ns, phase_ns, int(loop))

    def _timing_hw(self) -> tuple[int, int, bool]:
        period, phase, loop = self._parsed("CONF:TIM?", _projector_timing)
        return period, phase, loop

    def _start_hw(self) -> None:
        self.client.command("INIT", timeout_s=self.slow_timeout_s)

    def _stop_hw(self) -> None:
        self.client.command("ABOR")


def _projector_timing(text: str) -> tuple[int, int, bool]:
    period, phase, loop = _int_fields(text, 3)
    if loop not in (0, 1):
        raise ValueError("loop must be 0 or 1")
    return period, phase, bool(loop)


def upload_boxes(frames: np.ndarray, packing: str):
    """(k, r0, c0, rows, cols, bytes) of each frame's lit box, rounded out to whole stored
    bytes (c0, cols in mirrors); dark frames are skipped but the last, so the device learns
    the frame count."""
    per_byte = 8 if packing == "alp_binary_topdown" else 1
    n = len(frames)
    for k0 in range(0, n, _BBOX_CHUNK_FRAMES):
        chunk = np.asarray(frames[k0 : k0 + _BBOX_CHUNK_FRAMES])
        rows_lit, cols_lit = chunk.any(axis=2), chunk.any(axis=1)
        for i, (rl, cl) in enumerate(zip(rows_lit, cols_lit, strict=True)):
            k = k0 + i
            if not rl.any():
                if k == n - 1:
                    yield k, 0, 0, 0, 0, b""
                continue
            r0, r1 = int(np.argmax(rl)), len(rl) - int(np.argmax(rl[::-1]))
            b0, b1 = int(np.argmax(cl)), len(cl) - int(np.argmax(cl[::-1]))
            data = np.ascontiguousarray(chunk[i, r0:r1, b0:b1]).tobytes()
            yield k, r0, b0 * per_byte, r1 - r0, (b1 - b0) * per_byte, data


class SerialPatternDMD(_SerialLink, PatternDMD):
    """DMD 2 over the protocol (``PAT:LOAD``, ``PAT:CRC?``, ``CONF:TIM``, ``INIT``/``ABOR``)."""

    def _load_patterns_hw(self, binary: np.ndarray) -> int:
        data = pattern_bytes(binary)
        self.client.command("PAT:LOAD", block=data)
        crc, want = self._patterns_crc_hw(), zlib.crc32(data)
        if crc != want:  # integrity comes from the query, not from bytes after the block
            raise HardwareError(self.kind, f"PAT:LOAD #<{len(data)} bytes>",
                                f'-161,"Invalid block data; CRC mismatch: the device holds '
                                f'{crc:08X}, {want:08X} was sent" [{self.url}]')
        return crc

    def _patterns_crc_hw(self) -> int:
        return self._parsed("PAT:CRC?", _hex32)

    def _set_timing_hw(self, period_ns: int, phase_ns: int) -> None:
        self.client.command("CONF:TIM", period_ns, phase_ns)

    def _timing_hw(self) -> tuple[int, int]:
        period, phase = self._ints("CONF:TIM?", 2)
        return period, phase

    def _set_program_hw(self, program: tuple[tuple[int, int], ...]) -> None:
        self.client.command("PAT:PROG", *(v for step in program for v in step))

    def _program_hw(self) -> tuple[tuple[int, int], ...]:
        return self._parsed("PAT:PROG?", _parse_program)

    def _start_hw(self) -> None:
        self.client.command("INIT", timeout_s=self.slow_timeout_s)

    def _stop_hw(self) -> None:
        self.client.command("ABOR")


class SerialDetector(_SerialLink, Detector):
    """The PMT over the protocol. ``fetch`` always sends its cursor (``FETC? max,start``), so a
    fetch whose reply was lost or corrupted is asked again without losing samples.

    A detector of two channels (``CONF:CHAN?`` 2: a second PMT on DMD 2's off-state path) is
    fetched twice a block, ``FETC? max,start,0`` then ``FETC? n,start,1`` for the n samples the
    first gave (both with their CRC); the second's markers, times and flags must be the
    first's, and its values are the block's ``values_off``. An instrument that does not know
    ``CONF:CHAN?`` (-113) has one channel."""

    def __init__(self, port, **options):
        super().__init__(port, **options)
        self._cursor = 0
        self._two = False  # the last channels() said 2: fetch channel 1 as well

    def _channels_hw(self) -> int:
        try:
            (channels,) = self._ints("CONF:CHAN?", 1)
        except HardwareError as exc:
            if "-113" not in str(exc):  # undefined header: an instrument of one channel
                raise
            channels = 1
        if channels not in (1, 2):
            raise HardwareError(self.kind, "CONF:CHAN?", f"unexpected reply {channels}: a "
                                f"detector has 1 or 2 channels [{self.url}]")
        self._two = channels == 2
        return channels

    def _configure_hw(self, gain: float, sample_period_ns: int) -> None:
        self.client.command("CONF:GAIN", repr(gain))
        self.client.command("CONF:SAMP", sample_period_ns)

    def _configuration_hw(self) -> dict:
        gain = self._parsed("CONF:GAIN?", float)
        (period,) = self._ints("CONF:SAMP?", 1)
        return {"gain": gain, "sample_period_ns": period}

    def _set_gate_hw(self, delay_ns: int) -> None:
        self.client.command("CONF:GATE", delay_ns)

    def _gate_hw(self) -> int:
        (delay,) = self._ints("CONF:GATE?", 1)
        return delay

    def _arm_hw(self) -> None:
        self.client.command("ARM", timeout_s=self.slow_timeout_s)
        self._cursor = 0

    def _fetch_hw(self, max_samples: int) -> SampleBlock:
        start = self._cursor

        def parse(payload: bytes) -> SampleBlock:
            block, got = unpack_samples(payload)
            if got != start or len(block) > max_samples:
                raise ValueError(f"asked for <= {max_samples} samples from {start}, got "
                                 f"{len(block)} from {got}")
            return block

        block = self._parsed("FETC?", parse, max_samples, start, block=True, crc=True)
        if self._two and len(block):
            block = self._with_channel_1(block, start)
        self._cursor = start + len(block)
        return block

    def _with_channel_1(self, block: SampleBlock, start: int) -> SampleBlock:
        """``block`` (channel 0, samples from ``start``) with channel 1's values of the same
        samples as its ``values_off``."""
        n = len(block)

        def parse(payload: bytes) -> SampleBlock:
            off, got = unpack_samples(payload)
            if got != start or len(off) != n or off.last != block.last:
                raise ValueError(f"channel 1: asked for the {n} samples from {start}, got "
                                 f"{len(off)} from {got}")
            for name in ("markers", "t_ns", "saturated"):
                if not np.array_equal(getattr(off, name), getattr(block, name)):
                    raise ValueError(f"channel 1's {name} differ from channel 0's")
            return off

        off = self._parsed("FETC?", parse, n, start, 1, block=True, crc=True)
        return SampleBlock(block.values, block.markers, block.t_ns, block.saturated,
                           block.last, values_off=off.values)

    def _stop_hw(self) -> None:
        self.client.command("ABOR")
        self._cursor = 0

    def _reset_hw(self) -> None:
        super()._reset_hw()
        self._cursor = 0

    def take_over(self) -> None:
        super().take_over()
        self._cursor = 0
