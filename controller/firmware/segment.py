"""Segmentation of the detector stream into pattern slots by DMD 2's trigger markers.

Per-slot mode (the detector's gated integrator, sample_period_ns = 0): every sample is one slot;
a sample without MARK_SLOT was not triggered and its slot is flagged broken.

Sampled mode: a slot is the run of samples from one MARK_SLOT sample up to the next; its
intensity is the sum of those samples (``np.add.reduceat``: exact for integer-valued samples,
the ideal and ADC cases). The last run of a block stays in the sample ring until the next
marker closes it (or the run ends). A run whose length is not the expected samples-per-slot
(a missed trigger makes it twice as long) is flagged broken.

Each function returns the slots as a dict of arrays (the slot ring's fields) and how many
samples it used; no per-sample Python loop.
"""

from __future__ import annotations

import numpy as np

from contracts.ports import MARK_FIRST, MARK_SLOT

SLOT_FIELDS = {"t_ns": np.int64, "value": np.float64, "saturated": np.bool_,
               "first": np.bool_, "ok": np.bool_, "length": np.int64}
SAMPLE_FIELDS = {"values": np.float64, "markers": np.uint8, "t_ns": np.int64,
                 "saturated": np.bool_}


def empty_slots() -> dict[str, np.ndarray]:
    return {k: np.zeros(0, dtype=dt) for k, dt in SLOT_FIELDS.items()}


def segment_per_slot(samples: dict[str, np.ndarray]) -> tuple[dict[str, np.ndarray], int]:
    """Every sample is a slot; slots whose sample lacks MARK_SLOT are broken."""
    markers = samples["markers"]
    slots = {"t_ns": samples["t_ns"], "value": samples["values"],
             "saturated": samples["saturated"], "first": (markers & MARK_FIRST) != 0,
             "ok": (markers & MARK_SLOT) != 0,
             "length": np.ones(len(markers), dtype=np.int64)}
    return slots, len(markers)


def segment_sampled(samples: dict[str, np.ndarray], samples_per_slot: float, *,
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
    length = ends - starts
    slots = {"t_ns": samples["t_ns"][starts],
             "value": np.add.reduceat(samples["values"][:stop], starts),
             "saturated": np.logical_or.reduceat(samples["saturated"][:stop], starts),
             "first": (markers[starts] & MARK_FIRST) != 0,
             "ok": np.rint(length / samples_per_slot) == 1,
             "length": length}
    return slots, stop
