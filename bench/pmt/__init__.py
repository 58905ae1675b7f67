"""The PMT chain: slot intensities from overlaps and inner products, then detector stages."""

from dmdbench.bench.pmt.ideal import IdealPMT, slot_sums

__all__ = ["IdealPMT", "slot_sums"]
