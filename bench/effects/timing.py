"""Timing effects: they change the schedule and the overlaps W, never the pixels.

All times stay integer ns on the projector's time axis (t = 0 at the start of DMD 1's frame 0).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from dmdbench.contracts.timeline import Clock


@dataclass
class ClockOffset:
    """DMD 2's clock against DMD 1's: a start offset φ and a rate error δ (ppm). Tick n of the
    pattern clock (period T, phase φ₀) starts at

        t_n = φ₀ + φ + round(n·T·(1 + δ·1e-6))         (integer ns)

    and shows pattern n mod P; the schedule keeps the whole passes over the set inside [t0, t1).
    """

    phase_ns: int = 0
    drift_ppm: float = 0.0
    name: str = "clock_offset"

    def apply(self, pattern_count: int, clock: Clock, t0_ns: int, t1_ns: int) -> np.ndarray:
        period = clock.period_ns * (1.0 + self.drift_ppm * 1e-6)
        phase = clock.phase_ns + self.phase_ns
        n0 = int(np.floor((t0_ns - phase) / period)) - 1
        n1 = int(np.ceil((t1_ns - phase) / period)) + 1
        n = np.arange(n0, n1 + 1, dtype=np.int64)
        edges = phase + np.rint(n * period).astype(np.int64)
        start, end, tick = edges[:-1], edges[1:], n[:-1]
        inside = (start >= t0_ns) & (end <= t1_ns)
        start, end, tick = start[inside], end[inside], tick[inside]
        p = pattern_count
        skip = int(-tick[0] % p) if tick.size else 0
        keep = slice(skip, skip + (tick.size - skip) // p * p)
        return np.stack([start[keep], end[keep], tick[keep] % p], axis=1).astype(np.int64)


@dataclass
class TriggerJitter:
    """Every slot edge moves by an independent round(σ·z) ns, z ~ N(0, 1); back-to-back slots
    share their common edge (the trigger that ends one slot starts the next). Slots keep at
    least 1 ns; light outside the sequence is dark (the overlaps drop it)."""

    sigma_ns: float
    name: str = "trigger_jitter"

    def apply(self, schedule: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        if not isinstance(rng, np.random.Generator):
            raise ValueError(f"{self.name} is random: pass a seeded numpy.random.Generator")
        s = np.asarray(schedule, dtype=np.int64)
        if len(s) == 0:
            return s.copy()
        shift = np.rint(self.sigma_ns * rng.standard_normal(len(s) + 1)).astype(np.int64)
        start = s[:, 0] + shift[:-1]
        shared = np.concatenate([s[1:, 0] == s[:-1, 1], [True]])
        own = np.rint(self.sigma_ns * rng.standard_normal(len(s))).astype(np.int64)
        end = s[:, 1] + np.where(shared, shift[1:], own)
        end = np.maximum(end, start + 1)
        return np.stack([start, end, s[:, 2]], axis=1)


@dataclass
class TransitionDarkTime:
    """DMD 2's mirrors are dark for t_tr at each pattern switch: slot n = [s_n, e_n) integrates
    light over [s_n + t_tr, e_n) only, so W[n, k] = |[s_n + t_tr, e_n) ∩ frame k|."""

    transition_ns: int
    name: str = "transition_dark_time"

    def apply(self, schedule: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(lit_start_ns, end_ns) of every slot's light window."""
        s = np.asarray(schedule, dtype=np.int64)
        short = (s[:, 1] - s[:, 0]) <= self.transition_ns
        if np.any(short):
            n = int(np.argmax(short))
            raise ValueError(f"pattern_dmd.transition_ns = {self.transition_ns} is not shorter "
                             f"than slot {n} ({s[n, 1] - s[n, 0]} ns): no light would remain; "
                             "use a longer pattern time or a shorter transition")
        return s[:, 0] + self.transition_ns, s[:, 1].copy()
