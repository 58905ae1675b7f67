"""The payload of a ``FETC?`` block: one plain array of float64, little-endian, that
``inst.query_binary_values("FETC? 100,0", datatype="d", is_big_endian=False,
container=numpy.array)`` decodes as it is:

    index        field
    0            count      n, the number of samples
    1            start      index of the first sample in the run
    2            last       1.0 when the run ends with this block, else 0.0
    3 .. 3+n     values     photoelectrons (lit-mirror-ns for the ideal bench), or ADC codes
    3+n ..       markers    bit 0 MARK_SLOT, bit 1 MARK_FIRST (0..3)
    3+2n ..      t_ns       start of each sample on the projector's time axis (integer ns)
    3+3n ..      saturated  0.0 / 1.0

so ``a[3:].reshape(4, n)`` gives the four columns. Total 8 (3 + 4n) bytes. Integers are exact
in float64 up to 2**53 (t_ns: 104 days); anything else is a protocol error.
"""

from __future__ import annotations

import numpy as np
from dmdbench.contracts.ports import SampleBlock
from dmdbench.contracts.protocol.framing import ProtocolError

HEADER_VALUES = 3
VALUES_PER_SAMPLE = 4
BYTES_PER_SAMPLE = 8 * VALUES_PER_SAMPLE
DTYPE = "<f8"
"""What pyvisa's ``query_binary_values(datatype="d", is_big_endian=False)`` reads."""
_EXACT = 2**53


def pack_samples(block: SampleBlock, start: int) -> bytes:
    """Bytes of ``block`` (samples ``start``.. of the run) in the layout above."""
    n = len(block)
    t_ns = np.asarray(block.t_ns, dtype=np.int64)
    if n and int(np.abs(t_ns).max()) >= _EXACT or start >= _EXACT:
        raise ValueError("sample times beyond 2**53 ns do not fit the FETC? block")
    out = np.empty(HEADER_VALUES + VALUES_PER_SAMPLE * n, dtype=DTYPE)
    out[:HEADER_VALUES] = (n, start, 1.0 if block.last else 0.0)
    columns = out[HEADER_VALUES:].reshape(VALUES_PER_SAMPLE, n)
    columns[0] = np.asarray(block.values, dtype=np.float64)
    columns[1] = np.asarray(block.markers, dtype=np.uint8)
    columns[2] = t_ns
    columns[3] = np.asarray(block.saturated, dtype=bool)
    return out.tobytes()


def unpack_samples(payload: bytes) -> tuple[SampleBlock, int]:
    """(SampleBlock, start) from a payload; ProtocolError if its size or fields do not fit."""
    if len(payload) % 8 or len(payload) < 8 * HEADER_VALUES:
        raise ProtocolError(-161, f"sample block of {len(payload)} bytes has no header")
    a = np.frombuffer(payload, DTYPE)
    n_f, start_f, last_f = (float(v) for v in a[:HEADER_VALUES])
    n = int(n_f) if n_f.is_integer() and 0 <= n_f < _EXACT else -1
    if n < 0 or a.size != HEADER_VALUES + VALUES_PER_SAMPLE * n or last_f not in (0.0, 1.0) \
            or not (start_f.is_integer() and 0 <= start_f < _EXACT):
        raise ProtocolError(-161, f"sample block of {len(payload)} bytes does not hold "
                                  f"{n_f!r} samples")
    values, markers, t_ns, saturated = a[HEADER_VALUES:].reshape(VALUES_PER_SAMPLE, n)
    ints = np.concatenate([markers, t_ns])
    if not (np.all(np.isfinite(ints)) and np.all(ints == np.round(ints))
            and np.all((markers >= 0) & (markers <= 255))
            and np.all(np.abs(t_ns) < _EXACT) and np.all((saturated == 0) | (saturated == 1))):
        raise ProtocolError(-161, "sample block holds non-integer markers, times or flags")
    block = SampleBlock(values.astype(np.float64), markers.astype(np.uint8),
                        t_ns.astype(np.int64), saturated.astype(bool), last=last_f == 1.0)
    return block, int(start_f)
