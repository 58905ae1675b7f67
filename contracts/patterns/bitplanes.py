"""Pattern encodings for DMD 2: how each moment pattern S1–S3 becomes binary planes in time.

A DMD mirror is on or off; grey is made in time. An encoding shows each pattern p as a list of
binary planes b_{p,j}, plane j held for u_{p,j} plane times t (t >= the DLP7000's 44 µs binary
minimum) and its reading multiplied by a digital gain d_{p,j}. The detector integrates the light
of each plane; the controller adds the readings:

    M_p = Σ_j d_{p,j} · I_{p,j},    I_{p,j} = ∫_{plane j} <frame(τ), b_{p,j}> dτ

so for a static frame M_p = t · <frame, Σ_j d_{p,j} u_{p,j} b_{p,j}> (its grey equivalent) and
moment_p = scale_p · M_p / t. Every pattern of an encoding takes the same time U·t.

Encodings (``encoding_for(name)``):

- ``dithered``: the paper's binary patterns (Floyd–Steinberg), one plane each, U = 1.
- ``bitplanes:k`` (k = 1..8), binary-weighted time: S2 and S3 quantised to k bits,
  q = round(S·L) with L = 2^k − 1, shown as their bit-planes LSB first, plane j held for 2^j·t,
  gain 1 (the PWM grey of a DMD controller). S1 (all ones) is one plane held for the whole
  pattern time. U = L: one pattern takes (2^k − 1) × t. scale = (1/L, N/L, N/L).
- ``bitplanes-equal:k``: the same planes, each held for t, the readings weighted 2^j digitally
  (the detector reads every plane); S1 held for k·t. U = k. scale = (1/k, N/L, N/L).
- ``grey``: the ideal grey weights of the PatternSet (not binary: no DMD can show them in one
  plane), U = 1; the emulator's reference for what dithering costs.

Either way x_c = m10/m00 = N·<f, q2>/(L·<f, 1>), the centroid of the quantised pattern.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from dmdbench.contracts import geometry as geo
from dmdbench.contracts.checks import check_int
from dmdbench.contracts.limits import DLP7000_MIN_PLANE_NS, MAX_BITS
from dmdbench.contracts.patterns.moments import PatternSet, moment_patterns
from dmdbench.contracts.units import us_to_ns

ENCODING_NAMES = ("dithered", "grey", "bitplanes:k", "bitplanes-equal:k")


@dataclass(frozen=True)
class PlaneEncoding:
    """The planes DMD 2 shows for S1, S2, S3 and how their readings add up to moments.

    planes:  (Q, 768, 1024) the binary planes (uint8 0/1; int32 weights for ``grey``).
    layout:  per pattern, a tuple of (plane index, time units u, gain d) in display order.
    scale:   (P,) moment_p = scale_p · M_p / t (m00, m10, m01).
    """

    name: str
    planes: np.ndarray
    layout: tuple[tuple[tuple[int, int, int], ...], ...]
    scale: np.ndarray
    bits: int = 1
    combine_matrix: np.ndarray | None = None  # (P, S), when not the layout's digital gains

    @property
    def pattern_count(self) -> int:
        return len(self.layout)

    @property
    def pattern_units(self) -> int:
        """U: the time of one pattern in plane times t (the same for every pattern)."""
        units = {sum(u for _, u, _ in planes) for planes in self.layout}
        if len(units) != 1:
            raise ValueError(f"encoding {self.name}: patterns of unequal length {sorted(units)}")
        return units.pop()

    @property
    def program(self) -> tuple[tuple[int, int], ...]:
        """DMD 2's display program: (plane index, units of the plane time) in display order,
        one detector slot each (the pattern DMD port's ``set_program``)."""
        return tuple((index, units) for planes in self.layout for index, units, _ in planes)

    @property
    def combine(self) -> np.ndarray:
        """(P, S) float64, the controller's reconstruction: M_p = Σ_j combine[p, j]·I_j over
        the S steps of one pass (the digital gains d on the steps of pattern p, 0 elsewhere,
        unless the encoding gives its own: contracts.patterns.strategies)."""
        if self.combine_matrix is not None:
            return np.array(self.combine_matrix, dtype=np.float64)
        out = np.zeros((self.pattern_count, len(self.program)))
        j = 0
        for p, planes in enumerate(self.layout):
            for _, _, gain in planes:
                out[p, j] = gain
                j += 1
        return out

    def pattern_time_ns(self, plane_time_ns: int) -> int:
        """Time of one pattern, U · t."""
        return self.pattern_units * int(plane_time_ns)


def quantise(pattern_set: PatternSet, bits: int) -> np.ndarray:
    """(P, 768, 1024) int64 q = round(S · (2^bits − 1)), half up, exact in integers.

    The grey weights are g = 3N·S (S1: 1 in the field), so q = floor((2·g·L + 3N) / (6N)).
    """
    levels = _levels(bits)
    g = pattern_set.grey_weights.astype(np.int64)
    q = (2 * g * levels + geo.SUPER * pattern_set.n) // (2 * geo.SUPER * pattern_set.n)
    q[0] = pattern_set.grey_weights[0].astype(np.int64) * levels
    return q


def bit_planes(q: np.ndarray, bits: int) -> np.ndarray:
    """(bits, ...) uint8 0/1 planes of non-negative integers q, LSB first: q = Σ_j 2^j plane_j."""
    q = np.asarray(q)
    if q.min() < 0 or q.max() > _levels(bits):
        raise ValueError(f"bit_planes: values must lie in 0..{_levels(bits)} for {bits} bits")
    return np.stack([((q >> j) & 1).astype(np.uint8) for j in range(bits)])


def bitplane_encoding(bits: int, equal_time: bool = False,
                      pattern_set: PatternSet | None = None) -> PlaneEncoding:
    """S1 as one held plane, S2 and S3 as ``bits`` planes each (see the module docstring)."""
    ps = pattern_set or moment_patterns()
    levels = _levels(bits)
    q = quantise(ps, bits)
    planes = [ps.grey_weights[0].astype(np.uint8)]
    layout: list[tuple] = []
    s1_units = bits if equal_time else levels
    layout.append(((0, s1_units, 1),))
    for p in (1, 2):
        first = len(planes)
        planes.extend(bit_planes(q[p], bits))
        layout.append(tuple((first + j, 1, 2**j) if equal_time else (first + j, 2**j, 1)
                            for j in range(bits)))
    scale = np.array([1.0 / s1_units, ps.n / levels, ps.n / levels])
    name = f"bitplanes{'-equal' if equal_time else ''}:{bits}"
    return PlaneEncoding(name, _frozen(np.stack(planes)), tuple(layout), scale, bits)


def single_plane_encoding(name: str, pattern_set: PatternSet | None = None) -> PlaneEncoding:
    """``dithered`` (binary) or ``grey`` (ideal weights): one plane per pattern, U = 1."""
    ps = pattern_set or moment_patterns()
    weights, scale = ps.weights(name)
    layout = tuple(((p, 1, 1),) for p in range(weights.shape[0]))
    return PlaneEncoding(name, weights, layout, np.asarray(scale, dtype=np.float64))


def parse_encoding(name: str) -> tuple[str, int]:
    """(kind, bits) of an encoding name, without building anything; raises naming the choices."""
    text = str(name).strip()
    if text in ("dithered", "grey"):
        return text, 1
    kind, _, bits = text.partition(":")
    if kind in ("bitplanes", "bitplanes-equal") and bits.isdigit() and 1 <= int(bits) <= MAX_BITS:
        return kind, int(bits)
    raise ValueError(f"encoding {text!r} unknown; use one of {', '.join(ENCODING_NAMES)} "
                     f"(k = 1..{MAX_BITS}), e.g. bitplanes:4")


def encoding_for(name: str, pattern_set: PatternSet | None = None) -> PlaneEncoding:
    """The encoding called ``name``: dithered, grey, bitplanes:k or bitplanes-equal:k."""
    kind, bits = parse_encoding(name)
    if kind in ("dithered", "grey"):
        return single_plane_encoding(kind, pattern_set)
    return bitplane_encoding(bits, kind == "bitplanes-equal", pattern_set)


def plane_time_ns(plane_time_us: float) -> int:
    """µs → whole ns, refused below the DLP7000's 44 µs binary minimum."""
    return check_plane_time(us_to_ns(plane_time_us, "pattern time"))


def check_plane_time(plane_time_ns: int, pattern_time_us: float | None = None) -> int:
    """Refuse plane times below the DLP7000's binary minimum; returns the time as int.
    ``pattern_time_us``: the pattern time the plane time was divided from, named in the
    message when it differs."""
    t = int(plane_time_ns)
    if t < DLP7000_MIN_PLANE_NS:
        of = ("" if pattern_time_us is None or pattern_time_us * 1000 == t
              else f" (a pattern of {pattern_time_us:g} µs divided into its planes)")
        raise ValueError(f"plane time {t / 1000:g} µs{of} is below the DLP7000 / V7000 "
                         f"binary minimum of {DLP7000_MIN_PLANE_NS / 1000:g} µs (mirror global "
                         "reset and settling); use >= 44 µs a plane")
    return t





def _levels(bits: int) -> int:
    n = check_int("bits", bits, 1, MAX_BITS, error=ValueError,
                  message=f"bit-plane count must be an integer 1..{MAX_BITS}, got {{value!r}}")
    return 2 ** n - 1


def _frozen(array: np.ndarray) -> np.ndarray:
    array.setflags(write=False)
    return array
