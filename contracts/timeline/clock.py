"""A free-running clock: tick n covers [phase_ns + n·period_ns, phase_ns + (n+1)·period_ns)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from dmdbench.contracts.checks import check_int


@dataclass(frozen=True)
class Clock:
    """Integer-ns clock. ``phase_ns`` is the start of tick 0 on the projector's time axis
    (t = 0 at the start of projector frame 0)."""

    period_ns: int
    phase_ns: int = 0

    def __post_init__(self):
        for name in ("period_ns", "phase_ns"):
            check_int(f"Clock.{name} (ns)", getattr(self, name))
        if self.period_ns <= 0:
            raise ValueError(f"Clock.period_ns must be > 0 ns, got {self.period_ns}")
        object.__setattr__(self, "period_ns", int(self.period_ns))
        object.__setattr__(self, "phase_ns", int(self.phase_ns))

    def start_ns(self, n):
        """Start of tick(s) n, int64."""
        return self.phase_ns + np.asarray(n, dtype=np.int64) * self.period_ns

    def tick_at(self, t_ns):
        """Index of the tick that contains time t_ns (floor division, exact)."""
        return (np.asarray(t_ns, dtype=np.int64) - self.phase_ns) // self.period_ns

    def ticks_within(self, t0_ns: int, t1_ns: int) -> np.ndarray:
        """Indices of the ticks lying wholly inside [t0_ns, t1_ns)."""
        first = -((self.phase_ns - t0_ns) // self.period_ns)  # ceil((t0 - phase) / period)
        last = (t1_ns - self.phase_ns) // self.period_ns  # exclusive
        return np.arange(first, max(first, last), dtype=np.int64)
