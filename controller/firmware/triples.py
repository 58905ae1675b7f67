"""Slots → whole triples (S1, S2, S3 of one pass), aligned on S1, with resync on a broken slot.

Slots come numbered by the clock the detector observes (``n``, schedule.SlotClock): the number
of slots between two reported slots is their start-time difference over the tracked period.
A slot is *good* when its marker arrived and it spans one tracked slot (``ok``, from
segmentation and the clock) and the slot indices around it step by one (a slot followed by a
jump of two swallowed a missed trigger; one that does not advance is out of order or repeated).
A triple is P consecutive good slots whose first carries S1's marker (MARK_FIRST) and whose
others do not: anything else is discarded and the stream realigns on the next S1 — once at the
start (a run that starts mid-triple) and once per break afterwards (counted as a resync, with
the passes it cost: a gap of g slots between two triples' S1 is ⌈g/P⌉ − 1 passes).

A display program whose steps last several ticks (bit-planes: ``program`` of (plane, units))
numbers its slots by ticks: the assembler maps a slot's tick n to its step s = pass·S + j from
the tick of the first S1 seen (the pass phase φ): (n − φ) mod U must be the start of step j
(U ticks a pass), else the slot is broken. The rest works on steps as on one-tick slots.

Each triple carries its slots' observed start times and ends: a slot ends where the next one
starts (DMD 2's slots are back to back); the run's very last slot, with no next one, ends one
tracked period after its start.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from dmdbench.controller.firmware.schedule import SlotSchedule


@dataclass
class AlignStats:
    slots: int = 0  # slots taken from the slot ring
    broken_slots: int = 0  # of which broken (see the module docstring)
    leading_slots: int = 0  # slots before the first whole triple (initial alignment on S1)
    triples: int = 0
    resyncs: int = 0  # breaks after the first triple, each realigned on the next S1
    discarded_triples: int = 0  # passes lost to those breaks

    def as_dict(self) -> dict:
        return dict(self.__dict__)


@dataclass(frozen=True)
class Triples:
    n0: np.ndarray  # (k,) int64 slot index of each triple's S1
    values: np.ndarray  # (k, P) float64, as the detector measured them
    saturated: np.ndarray  # (k, P) bool
    corrected: np.ndarray | None = None  # (k, P) the values after the controller's slot
    # corrections (deconvolution); the measured values when there are none
    start_ns: np.ndarray | None = None  # (k, P) int64 observed start of each slot
    end_ns: np.ndarray | None = None  # (k, P) int64 its end: the next slot's observed start
    off: np.ndarray | None = None  # (k, P) a two-channel detector's off-state readings (NaN:
    # one channel), None where not carried

    def __post_init__(self):
        if self.corrected is None:
            object.__setattr__(self, "corrected", self.values)
        for name in ("start_ns", "end_ns"):
            if getattr(self, name) is None:
                object.__setattr__(self, name, np.zeros(self.values.shape, np.int64))


class TripleAssembler:
    """Stateful across blocks: the last slot index and the last triple's S1 index."""

    def __init__(self, schedule: SlotSchedule, program=()):
        self.schedule = schedule
        self.stats = AlignStats()
        self._prev_n: int | None = None  # index of the last slot consumed
        self._last_n0: int | None = None
        units = np.array([u for _, u in program] or [1] * schedule.pattern_count, np.int64)
        self._units = units  # ticks of each step
        self._step_of_tick = None  # (U,) step starting at each tick of a pass, −1 inside one
        if np.any(units != 1):
            self._step_of_tick = np.full(int(units.sum()), -1, np.int64)
            self._step_of_tick[np.concatenate([[0], np.cumsum(units)[:-1]])] = np.arange(
                len(units))
        self._phase: int | None = None  # tick of an S1 (programs of several ticks a step)

    def assemble(self, slots: dict[str, np.ndarray], *, final: bool, period_ns: float
                 ) -> tuple[Triples, int]:
        """Whole triples among ``slots`` (oldest first, numbered: ``n``); returns them and the
        slots used. ``period_ns``: the tracked period (the end of the run's last slot).

        The last slot is held back (unless ``final``) so that a jump after it can be seen, and
        so are the last P − 1 slots that might still begin a triple."""
        p = self.schedule.pattern_count
        if self._step_of_tick is not None:
            slots = self._steps(slots)
        n = slots["n"]
        if len(n) == 0:
            return Triples(n, np.zeros((0, p)), np.zeros((0, p), bool)), 0
        usable = len(n) if final else len(n) - 1
        good = self._good(slots, n)
        pos = self._triple_starts(good, slots["first"], n, usable)
        used = len(n) if final else max(usable - p + 1, int(pos[-1]) + p if pos.size else 0, 0)
        self._count(good[:used], n, pos)
        if used:
            self._prev_n = int(n[used - 1])
        idx = pos[:, None] + np.arange(p)
        corrected = slots["corrected"][idx] if "corrected" in slots else None
        start, end = self._times(slots["t_ns"], n, idx, period_ns * self._units[-1])
        off = slots["value_off"][idx] if "value_off" in slots else None
        return Triples(n[pos], slots["value"][idx], slots["saturated"][idx], corrected, start,
                       end, off), used

    def _steps(self, slots: dict) -> dict:
        """Slots numbered by steps instead of ticks (see the module docstring)."""
        n = slots["n"]
        if self._phase is None:
            s1 = np.flatnonzero(slots["first"] & slots["ok"])
            if s1.size == 0:  # no pass has begun: every slot is before the first S1
                return {**slots, "ok": np.zeros(len(n), bool)}
            self._phase = int(n[s1[0]])
        u, s = len(self._step_of_tick), len(self._units)
        rel = n - self._phase
        step = self._step_of_tick[rel % u]
        return {**slots, "n": (rel // u) * s + np.maximum(step, 0), "ok": slots["ok"] & (step >= 0)}

    def _good(self, slots, n) -> np.ndarray:
        good = slots["ok"].copy()
        prev = n[0] - 1 if self._prev_n is None else self._prev_n
        step = np.diff(n, prepend=prev)
        good &= step >= 1  # out of order or repeated
        good[:-1] &= step[1:] <= 1  # followed by a jump: it swallowed a missed trigger
        return good

    def _triple_starts(self, good, first, n, usable) -> np.ndarray:
        p = self.schedule.pattern_count
        m = usable - p + 1
        if m <= 0:
            return np.zeros(0, dtype=np.int64)
        run = np.concatenate([[0], np.cumsum(good[:usable], dtype=np.int64)])
        whole = (run[p : p + m] - run[:m]) == p
        aligned = first[:m] & (n[p - 1 : p - 1 + m] - n[:m] == p - 1)
        for k in range(1, p):
            aligned &= ~first[k : k + m]
        return np.flatnonzero(whole & aligned)

    @staticmethod
    def _times(t, n, idx, period_ns) -> tuple[np.ndarray, np.ndarray]:
        """(start, end) of the triples' slots: a slot ends where the next slot starts; the last
        slot of a triple whose next slot is not the next index (the run's last slot, or a
        repeated one) ends one tracked period after its start."""
        start = t[idx]
        end = np.empty_like(start)
        end[:, :-1] = start[:, 1:]
        last = idx[:, -1]
        nxt = np.minimum(last + 1, len(t) - 1)
        follows = (last + 1 < len(t)) & (n[nxt] == n[last] + 1)
        end[:, -1] = np.where(follows, t[nxt], start[:, -1] + round(period_ns))
        return start, end

    def _count(self, good_used, n, pos) -> None:
        s, p = self.stats, self.schedule.pattern_count
        s.slots += len(good_used)
        s.broken_slots += int(np.count_nonzero(~good_used))
        s.triples += len(pos)
        if self._last_n0 is None:
            s.leading_slots += int(pos[0]) if pos.size else len(good_used)
        n0 = n[pos]
        if n0.size:
            if self._last_n0 is not None:
                n0_all = np.concatenate([[self._last_n0], n0])
            else:
                n0_all = n0
            gaps = (np.diff(n0_all) - 1) // p  # passes (partly) lost between two triples
            s.resyncs += int(np.count_nonzero(gaps))
            s.discarded_triples += int(gaps.sum())
            self._last_n0 = int(n0[-1])
