"""Clocks and the exact overlap of pattern slots with projector frames (integer ns)."""

from dmdbench.contracts.timeline.averaging import time_average
from dmdbench.contracts.timeline.clock import Clock
from dmdbench.contracts.timeline.overlap import overlap_weights, row_sums, slots_of
from dmdbench.contracts.timeline.slots import slot_gaps_ns, slot_lengths_ns

__all__ = ["Clock", "overlap_weights", "row_sums", "slot_gaps_ns", "slot_lengths_ns", "slots_of",
           "time_average"]
