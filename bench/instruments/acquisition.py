"""How the emulated detector's run is made from an acquisition: its samples, markers and
flags (``Run``), the faults a test injects (``Faults``), the run's size bound, and the
computation with the instruments' shared lock released (bench.instruments.world uses them).

Notes
-----
Per-slot mode (``sample_period_ns`` 0): one value per slot; a gate (``gate_delay_ns`` D > 0)
makes it the detector's output integrated over [start + D, end) of the slot
(bench.emulator). Sampled mode (``sample_period_ns`` T > 0): sample j covers
[t0 + jT, t0 + (j+1)T) from the first slot's start t0 until the last slot's end is covered,
with the exact light integral (bench.pmt.sampling); markers sit on the sample containing each
slot's start. Every slot carries MARK_SLOT, the first slot of each pass MARK_FIRST too.

Faults, set on the world at any time before the run starts::

    world.faults = Faults(drop_marker_at=7,           # slot 7's marker is lost (int or ints)
                          skip_slots=1,               # the detector starts 1 slot late
                          stall_after_samples=100)    # then stops answering: DeviceTimeout

``skip_slots`` drops the samples before slot k (mid-pass when k is not a multiple of P);
``drop_marker_at`` counts slots of the full schedule, before skipping; ``stall_after_samples``
counts delivered samples: fetches past it raise DeviceTimeout (over a serial link the server
does not answer, so the host's own timeout fires).
"""

from __future__ import annotations

import threading
from dataclasses import dataclass

import numpy as np
from dmdbench.bench.pmt.sampling import samples_of_slots
from dmdbench.contracts.limits import MAX_RUN_SAMPLES, check_size, run_samples
from dmdbench.contracts.ports import MARK_FIRST, MARK_SLOT, HardwareError, SampleBlock


@dataclass
class Faults:
    """Faults the emulated detector injects (see the module docstring)."""

    drop_marker_at: int | tuple[int, ...] | None = None
    skip_slots: int = 0
    stall_after_samples: int | None = None

    def dropped_slots(self) -> np.ndarray:
        d = self.drop_marker_at
        return np.atleast_1d(np.asarray([] if d is None else d, dtype=np.int64))

    def dropped(self, n_slots: int) -> np.ndarray:
        """The dropped markers' slots among ``n_slots``."""
        d = self.dropped_slots()
        return d[(d >= 0) & (d < n_slots)]


@dataclass
class Run:
    """One acquisition: the samples of the whole run, handed out by the world's ``fetch_at``."""

    schedule: np.ndarray
    values: np.ndarray
    markers: np.ndarray
    t_ns: np.ndarray
    saturated: np.ndarray
    cursor: int = 0
    released: int = 0
    values_off: np.ndarray | None = None  # the off-state detector's channel ([pmt_off])

    def __len__(self) -> int:
        return len(self.values)


def per_slot_run(acq, steps_per_pass: int, faults: Faults) -> Run:
    """The Run of a per-slot acquisition (bench.emulator.Acquisition), with ``faults``."""
    schedule = acq.schedule
    markers = slot_markers(len(schedule), steps_per_pass)
    markers[faults.dropped(len(schedule))] = 0
    first = min(faults.skip_slots, len(schedule))
    saturated = np.asarray(acq.saturated, dtype=bool)
    off = acq.intensities_off
    if off is not None:  # a pass whose off channel clipped is as lost as its on one
        saturated = saturated | np.asarray(acq.saturated_off, dtype=bool)
        off = off[first:]
    return Run(schedule, acq.intensities[first:], markers[first:],
               schedule[first:, 0].copy(), saturated[first:], values_off=off)


def sampled_run(acq, steps_per_pass: int, period: int, faults: Faults) -> Run:
    """The Run of a sampled acquisition (one sample every ``period`` ns), with ``faults``."""
    schedule, t_ns = acq.schedule, acq.t_ns
    markers = np.zeros(len(t_ns), np.uint8)
    if len(schedule):
        where = samples_of_slots(schedule, int(t_ns[0]), period)
        keep = np.ones(len(schedule), bool)
        keep[faults.dropped(len(schedule))] = False
        marks = slot_markers(len(schedule), steps_per_pass)
        np.bitwise_or.at(markers, where[keep], marks[keep])
        skip = faults.skip_slots
        first = int(where[skip]) if skip < len(schedule) else len(t_ns)
    else:
        first = 0
    saturated = np.asarray(acq.saturated, dtype=bool)
    return Run(schedule, acq.intensities[first:], markers[first:], t_ns[first:],
               saturated[first:])


def check_run_size(frames: int, frame_period_ns: int, pattern_period_ns: int,
                   sample_period_ns: int) -> None:
    """HardwareError (the run not started) when the run would yield more samples than
    contracts.limits.MAX_RUN_SAMPLES: decided before anything is allocated, so no request can
    hold the instruments for long or exhaust memory."""
    period = sample_period_ns or pattern_period_ns
    try:
        check_size(f"{'sample_period_ns' if sample_period_ns else 'pattern_period_ns'} = "
                   f"{period}", run_samples(frames * frame_period_ns, period), MAX_RUN_SAMPLES,
                   f"{'samples' if sample_period_ns else 'slots'} in a run of {frames} frames "
                   f"of {frame_period_ns} ns", "set a longer period (CONF:TIM) or load fewer "
                   "frames")
    except ValueError as exc:
        raise HardwareError("detector" if sample_period_ns else "pattern_dmd", "start",
                            str(exc)) from None


def computed_unlocked(lock, compute):
    """``compute()``; with a shared ``lock`` (held by this thread's request), computed by a
    worker while the lock is released, so the other instruments go on answering."""
    if lock is None:
        return compute()
    done: dict = {}
    ready = threading.Condition(lock)

    def work():
        try:
            done["run"] = compute()
        except BaseException as exc:  # handed to the request that started the run
            done["error"] = exc
        with ready:
            ready.notify_all()

    with ready:
        threading.Thread(target=work, daemon=True, name="world-acquire").start()
        ready.wait_for(lambda: done)  # releases the lock (every level) meanwhile
    if "error" in done:
        raise done["error"]
    return done["run"]


def slot_markers(slots: int, steps_per_pass: int) -> np.ndarray:
    """MARK_SLOT on every slot, | MARK_FIRST on the first step of each pass (S1), uint8: the
    schedule is whole passes from its first slot."""
    first = np.arange(slots) % steps_per_pass == 0
    return (MARK_SLOT | np.where(first, MARK_FIRST, 0)).astype(np.uint8)


def empty_block(last: bool) -> SampleBlock:
    return SampleBlock(np.zeros(0), np.zeros(0, np.uint8), np.zeros(0, np.int64),
                       np.zeros(0, bool), last)
