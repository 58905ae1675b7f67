"""The detector's light integral over arbitrary sample intervals, exact.

Between the breakpoints of the two clocks the light on the PMT is constant: during the piece
[a_i, b_i) = slot n ∩ frame k it arrives at the rate r_i = G[k, p(n)] (lit mirrors; times the
flux for photoelectrons per ns), and nothing arrives outside the pattern slots of the schedule.
Its cumulative integral

    F(t) = Σ_{i: a_i < t} r_i · (min(t, b_i) − a_i)

is piecewise linear, an exact int64 at every integer t when G is integer. A sample over
[t_j, t_{j+1}) receives F(t_{j+1}) − F(t_j), so the samples of consecutive intervals telescope:
the samples covering a slot (when slot and sample boundaries align) sum exactly to that slot's
ideal intensity Σ_k W[n, k]·G[k, p(n)] (bench.pmt.ideal.slot_sums).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from dmdbench.contracts.timeline import Clock


@dataclass(frozen=True)
class PiecewiseLight:
    """Light constant on each piece [start_ns[i], start_ns[i] + length_ns[i]) at ``rate[i]``
    per ns; pieces sorted by start and not overlapping (gaps are dark)."""

    start_ns: np.ndarray  # (m,) int64
    length_ns: np.ndarray  # (m,) int64 > 0
    rate: np.ndarray  # (m,) int64 (exact) or float64

    def __post_init__(self):
        if self.start_ns.size and np.any(self.start_ns[1:] < self.start_ns[:-1]
                                         + self.length_ns[:-1]):
            raise ValueError("pieces must be sorted by start_ns and must not overlap")

    def cumulative(self, t_ns) -> np.ndarray:
        """F(t): the light received before time(s) ``t_ns`` (int64 ns); dtype of ``rate``."""
        t = np.asarray(t_ns, dtype=np.int64)
        dtype = self.rate.dtype
        if self.start_ns.size == 0:
            return np.zeros(t.shape, dtype)
        before = np.concatenate([np.zeros(1, dtype), np.cumsum(self.rate * self.length_ns)])
        i = np.searchsorted(self.start_ns, t, side="right") - 1  # last piece starting <= t
        j = np.maximum(i, 0)
        inside = np.clip(t - self.start_ns[j], 0, self.length_ns[j])
        return np.where(i >= 0, before[j] + self.rate[j] * inside, 0).astype(dtype)

    def integrals(self, edges_ns) -> np.ndarray:
        """Light received in each interval [edges[j], edges[j+1]) (edges ascending)."""
        f = self.cumulative(edges_ns)
        return f[1:] - f[:-1]


def slot_light(schedule: np.ndarray, weights, inner: np.ndarray, frames: Clock,
               flux: float = 1.0) -> PiecewiseLight:
    """The pieces slot ∩ frame of ``schedule`` ((n, 3) [start_ns, end_ns, pattern]), from the
    CSR overlaps ``weights`` (contracts.timeline.overlap_weights, no loop) and G = ``inner`` (F, P).
    Exact int64 rates when G is integer and ``flux`` is 1."""
    schedule = np.asarray(schedule, dtype=np.int64)
    rows = np.repeat(np.arange(schedule.shape[0]), np.diff(weights.indptr))
    k = weights.indices.astype(np.int64)
    start = np.maximum(schedule[rows, 0], frames.start_ns(k))
    rate = inner[k, schedule[rows, 2]]
    if flux != 1.0 or not np.issubdtype(rate.dtype, np.integer):
        rate = rate.astype(np.float64) * flux
    else:
        rate = rate.astype(np.int64)
    keep = weights.data > 0
    return PiecewiseLight(start[keep], weights.data[keep].astype(np.int64), rate[keep])


def sample_edges(t0_ns: int, t1_ns: int, sample_period_ns: int) -> np.ndarray:
    """Boundaries t0, t0 + T, … of the samples that cover [t0, t1): ceil((t1 − t0)/T) + 1."""
    if sample_period_ns <= 0:
        raise ValueError(f"sample_period_ns must be > 0, got {sample_period_ns}")
    count = max(0, -(-(t1_ns - t0_ns) // sample_period_ns))
    return t0_ns + sample_period_ns * np.arange(count + 1, dtype=np.int64)


def sampled_light(schedule: np.ndarray, weights, inner: np.ndarray, frames: Clock,
                  sample_period_ns: int, flux: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """(t_ns, values): start and light integral of every sample from the first slot's start
    until the last slot's end is covered, samples ``sample_period_ns`` long."""
    if len(schedule) == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    edges = sample_edges(int(schedule[0, 0]), int(schedule[-1, 1]), sample_period_ns)
    light = slot_light(schedule, weights, inner, frames, flux)
    return edges[:-1], light.integrals(edges)


def samples_of_slots(schedule: np.ndarray, t0_ns: int, sample_period_ns: int) -> np.ndarray:
    """Index of the sample (grid t0 + j·T) containing each slot's start."""
    return (np.asarray(schedule, dtype=np.int64)[:, 0] - t0_ns) // sample_period_ns


def sample_slots(schedule: np.ndarray, t_ns: np.ndarray, period_ns: int) -> np.ndarray:
    """(m, 3) [start_ns, end_ns, pattern index of the slot holding the start, or -1] of each
    sample: the ``slot_ns`` a DetectorStage receives in sampled mode."""
    slot = np.searchsorted(schedule[:, 0], t_ns, side="right") - 1
    inside = (slot >= 0) & (t_ns < schedule[np.maximum(slot, 0), 1])
    pattern = np.where(inside, schedule[np.maximum(slot, 0), 2], -1)
    return np.stack([t_ns, t_ns + period_ns, pattern], axis=1).astype(np.int64)
