"""DMD 2 as a device model: stored binary planes shown by a display program on its own clock.

The clock's tick is the base slot (``pattern_period_ns``). The display program is a list of
steps (plane index, units): step j shows plane ``order[j]`` for ``units[j]`` ticks, and the
program repeats. The default program shows each stored plane once for one tick (S1, S2, S3 of
the moment patterns); a bit-plane encoding (contracts.patterns.bitplanes) holds its planes for
binary-weighted times. Every step is one trigger out, so one detector slot.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from dmdbench.contracts.limits import DEFAULT_PATTERN_PERIOD_NS
from dmdbench.contracts.timeline import Clock


@dataclass
class PatternDMDModel:
    """The DMD 2 model the emulated pattern DMD holds: ``binary`` (Q, 768, 1024) uint8 0/1 as
    uploaded (None before), their ``crc``, the clock (``pattern_period_ns``, ``phase_ns``), the
    display ``program`` ((plane, units), ...) (None: each plane once, one tick) and ``state``
    (idle | loaded | running)."""

    binary: np.ndarray | None = None
    crc: int = 0
    pattern_period_ns: int = DEFAULT_PATTERN_PERIOD_NS
    phase_ns: int = 0
    program: tuple[tuple[int, int], ...] | None = None
    state: str = "idle"

    @property
    def plane_count(self) -> int:
        return 0 if self.binary is None else int(self.binary.shape[0])

    @property
    def clock(self) -> Clock:
        return Clock(self.pattern_period_ns, self.phase_ns)

    @property
    def frame_rate_hz(self) -> float:
        """Passes over the program per second (centroids per second for the moments)."""
        return 1e9 / (self.pattern_period_ns * program_units(self.shown_program()))

    def shown_program(self) -> tuple[tuple[int, int], ...]:
        """The display program as shown: the default one when none was set."""
        if self.program is not None:
            return self.program
        return tuple((q, 1) for q in range(self.plane_count))

    def load(self, binary: np.ndarray, crc: int) -> None:
        """New planes: the program goes back to the default (each plane once)."""
        self.binary, self.crc, self.program, self.state = binary, crc, None, "loaded"

    def schedule(self, t0_ns: int, t1_ns: int, clock: Clock | None = None) -> np.ndarray:
        """The steps of whole passes of the program inside [t0, t1) (see ``program_schedule``)
        on ``clock`` (default: the DMD's own clock on its own axis)."""
        return program_schedule(self.shown_program(), clock or self.clock, t0_ns, t1_ns)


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


def program_units(program) -> int:
    """Ticks of one pass of the program."""
    return int(sum(units for _, units in program))


def program_schedule(program, clock: Clock, t0_ns: int, t1_ns: int) -> np.ndarray:
    """(n, 3) int64 ``[start_ns, end_ns, plane_index]`` of every step of the whole passes of
    the program inside [t0, t1): the tick schedule of U = Σ units ticks per pass, grouped."""
    ticks = pattern_schedule(program_units(program), clock, t0_ns, t1_ns)
    return group_ticks(ticks, program)


def group_ticks(ticks: np.ndarray, program) -> np.ndarray:
    """Steps from a schedule of ticks (whole passes of U ticks, ``ticks[:, 2]`` = tick mod U,
    as drifting or jittered clocks give them): step j of a pass starts with its first tick and
    ends with its last. The identity when every step is one tick."""
    units = np.array([u for _, u in program], dtype=np.int64)
    order = np.array([q for q, _ in program], dtype=np.int64)
    u_pass = int(units.sum())
    if np.all(units == 1):
        out = ticks.copy()
        out[:, 2] = order[ticks[:, 2]] if len(ticks) else out[:, 2]
        return out
    passes = len(ticks) // u_pass
    first = np.concatenate([[0], np.cumsum(units)[:-1]])
    base = (np.arange(passes, dtype=np.int64) * u_pass)[:, None]
    start = ticks[(base + first).ravel(), 0]
    end = ticks[(base + first + units - 1).ravel(), 1]
    plane = np.tile(order, passes)
    return np.stack([start, end, plane], axis=1).astype(np.int64)
