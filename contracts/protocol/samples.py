"""The payload of a ``FETC?`` block: a run of detector samples, little-endian, columns packed.

    offset  size      field
    0       4         count      uint32, number of samples n
    4       8         start      uint64, index of the first sample in the run
    12      1         flags      uint8, bit 0: last (the run ends with this block)
    13      8n        values     float64 LE (photoelectrons, or ADC codes)
    13+8n   n         markers    uint8 (bit 0 MARK_SLOT, bit 1 MARK_FIRST)
    13+9n   8n        t_ns       int64 LE, start of each sample on the projector's time axis
    13+17n  n         saturated  uint8 0/1

Total 13 + 18 n bytes; anything else is a protocol error.
"""

from __future__ import annotations

import struct

import numpy as np

from contracts.ports import SampleBlock
from contracts.protocol.framing import ProtocolError

_HEAD = struct.Struct("<IQB")
BYTES_PER_SAMPLE = 18


def pack_samples(block: SampleBlock, start: int) -> bytes:
    """Bytes of ``block`` (samples ``start``.. of the run) in the layout above."""
    n = len(block)
    head = _HEAD.pack(n, start, 1 if block.last else 0)
    return b"".join([
        head,
        np.asarray(block.values, dtype="<f8").tobytes(),
        np.asarray(block.markers, dtype=np.uint8).tobytes(),
        np.asarray(block.t_ns, dtype="<i8").tobytes(),
        np.asarray(block.saturated, dtype=np.uint8).tobytes(),
    ])


def unpack_samples(payload: bytes) -> tuple[SampleBlock, int]:
    """(SampleBlock, start) from a payload; ProtocolError if its size or flags do not fit."""
    if len(payload) < _HEAD.size:
        raise ProtocolError(-161, f"sample block of {len(payload)} bytes has no header")
    n, start, flags = _HEAD.unpack_from(payload)
    if len(payload) != _HEAD.size + BYTES_PER_SAMPLE * n or flags & ~1:
        raise ProtocolError(-161, f"sample block of {len(payload)} bytes does not hold {n} "
                                  "samples")
    o = _HEAD.size
    values = np.frombuffer(payload, "<f8", n, o).astype(np.float64)
    markers = np.frombuffer(payload, np.uint8, n, o + 8 * n).copy()
    t_ns = np.frombuffer(payload, "<i8", n, o + 9 * n).astype(np.int64)
    saturated = np.frombuffer(payload, np.uint8, n, o + 17 * n).astype(bool)
    return SampleBlock(values, markers, t_ns, saturated, last=bool(flags & 1)), int(start)
