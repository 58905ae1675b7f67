"""Segmentation of the detector stream into pattern slots by DMD 2's trigger markers.

Per-slot mode (the detector's gated integrator, sample_period_ns = 0): every sample is one slot;
a sample without MARK_SLOT was not triggered and its slot is flagged broken. The integrator
reports only a slot's start (``end_ns`` = −1).

Sampled mode: a slot is the run of samples from one MARK_SLOT sample up to the next; its
intensity is the sum of those samples (``np.add.reduceat``: exact for integer-valued samples,
the ideal and ADC cases), its start the first sample's time and its ``end_ns`` the next
marker's sample time (the end of its samples for the run's last slot). The last run of a block
stays in the sample ring until the next marker closes it (or the run ends). Whether a run is
one slot long or swallowed a missed trigger (twice as long) is judged on the tracked clock, not
the configured one: by the index step to the next slot (schedule.SlotClock numbers the slots,
TripleAssembler breaks a step of two), and for the run's last slot by the index of its
``end_ns``.

Each function returns the slots as a dict of arrays (the slot ring's fields) and how many
samples it used; no per-sample Python loop.
"""

from __future__ import annotations

import numpy as np
from dmdbench.contracts.ports import MARK_FIRST, MARK_SLOT

SLOT_FIELDS = {"t_ns": np.int64, "value": np.float64, "saturated": np.bool_,
               "first": np.bool_, "ok": np.bool_, "end_ns": np.int64, "value_off": np.float64}
SAMPLE_FIELDS = {"values": np.float64, "markers": np.uint8, "t_ns": np.int64,
                 "saturated": np.bool_, "values_off": np.float64}
"""``values_off`` / ``value_off``: a two-channel detector's second channel (the off-state
path, contracts.ports.SampleBlock), NaN for a detector of one channel."""


def _off(samples: dict[str, np.ndarray]) -> np.ndarray:
    """The samples' second channel, NaN where the detector has one channel only."""
    off = samples.get("values_off")
    return np.full(len(samples["markers"]), np.nan) if off is None else off


def empty_slots() -> dict[str, np.ndarray]:
    return {k: np.zeros(0, dtype=dt) for k, dt in SLOT_FIELDS.items()}


def segment_per_slot(samples: dict[str, np.ndarray]) -> tuple[dict[str, np.ndarray], int]:
    """Every sample is a slot; slots whose sample lacks MARK_SLOT are broken."""
    markers = samples["markers"]
    slots = {"t_ns": samples["t_ns"], "value": samples["values"],
             "saturated": samples["saturated"], "first": (markers & MARK_FIRST) != 0,
             "ok": (markers & MARK_SLOT) != 0,
             "end_ns": np.full(len(markers), -1, dtype=np.int64),
             "value_off": _off(samples)}
    return slots, len(markers)


def segment_sampled(samples: dict[str, np.ndarray], sample_period_ns: int, *,
                    final: bool) -> tuple[dict[str, np.ndarray], int]:
    """Slots closed by a following MARK_SLOT (and, when ``final``, the last one too).

    Samples before the first marker belong to no whole slot and are used (dropped) at once.
    Returns (slots, samples used); the unused tail is the open slot.
    """
    markers = samples["markers"]
    starts = np.flatnonzero(markers & MARK_SLOT)
    if starts.size == 0:
        return empty_slots(), len(markers) if final else 0
    ends = np.append(starts[1:], len(markers)) if final else starts[1:]
    if ends.size == 0:  # one open slot: keep it, drop what came before its marker
        return empty_slots(), int(starts[0])
    starts = starts[: ends.size]
    stop = int(ends[-1])
    t = samples["t_ns"]
    end_ns = t[np.minimum(ends, len(t) - 1)]
    if final:  # the last slot ends with its last sample
        end_ns[-1] = t[-1] + sample_period_ns
    slots = {"t_ns": t[starts],
             "value": np.add.reduceat(samples["values"][:stop], starts),
             "saturated": np.logical_or.reduceat(samples["saturated"][:stop], starts),
             "first": (markers[starts] & MARK_FIRST) != 0,
             "ok": np.ones(len(starts), dtype=bool),
             "end_ns": end_ns,
             "value_off": np.add.reduceat(_off(samples)[:stop], starts)}
    return slots, stop
