"""DMD 2 as a device model: a PatternSet shown on its own clock, repeating S1, S2, S3."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from contracts.limits import DEFAULT_PATTERN_PERIOD_NS
from contracts.patterns.moments import PatternSet
from contracts.timeline import Clock


@dataclass
class PatternDMD:
    """Slot n covers clock tick n and shows pattern ``n mod P`` of the set.

    ``pattern_period_ns`` of 45 000 gives 7407 centroids/s (3 slots each), 166 000 gives 2008/s.
    """

    patterns: PatternSet
    clock: Clock = Clock(DEFAULT_PATTERN_PERIOD_NS)

    def schedule(self, t0_ns: int, t1_ns: int) -> np.ndarray:
        """The slots of whole passes over the set inside [t0, t1): see ``pattern_schedule``."""
        return pattern_schedule(self.patterns.count, self.clock, t0_ns, t1_ns)

    @property
    def frame_rate_hz(self) -> float:
        """Centroids per second: one per full pass over the set."""
        return 1e9 / (self.clock.period_ns * self.patterns.count)


def pattern_schedule(pattern_count: int, clock: Clock, t0_ns: int, t1_ns: int) -> np.ndarray:
    """(n, 3) int64 ``[start_ns, end_ns, pattern_index]`` of the slots inside [t0, t1),
    from the first whole slot of pattern 0 to the end of the last whole pass over the set.
    Tick n of ``clock`` shows pattern n mod P."""
    ticks = clock.ticks_within(t0_ns, t1_ns)
    p = pattern_count
    ticks = ticks[(-ticks[0] % p) :] if ticks.size else ticks
    ticks = ticks[: ticks.size - ticks.size % p]
    start = clock.start_ns(ticks)
    return np.stack([start, start + clock.period_ns, ticks % p], axis=1).astype(np.int64)
