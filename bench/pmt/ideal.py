"""The ideal detector: the exact light integral of each pattern slot.

For slot n showing pattern p(n), with W[n, k] the ns of overlap of the slot with projector
frame k and G[k, p] = <frame k, pattern p> (lit-mirror units):

    I[n] = flux · Σ_k W[n, k] · G[k, p(n)]

``flux`` is photoelectrons per lit mirror per ns, a finite number >= 0; the ideal bench uses
flux = 1, so I is in lit-mirror-ns and, for integer G, an exact integer. A flux so large that
some I overflows float64 is refused (ValueError) rather than handing on inf. Detector physics
(photon noise, gain noise, bandwidth, digitiser) are later stages that take I as their input:
see ``DetectorStage``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np
from dmdbench.bench.pmt.sampling import sample_slots


def slot_sums(weights, inner: np.ndarray, pattern_index: np.ndarray) -> np.ndarray:
    """Σ_k W[n, k]·G[k, p(n)] for every slot n; exact int64 when G is integer, else float64.

    ``weights`` is the CSR overlap matrix (contracts.timeline.overlap_weights), ``inner``
    is G (F, P).
    """
    pattern_index = np.asarray(pattern_index, dtype=np.int64)
    n = weights.shape[0]
    if pattern_index.shape != (n,):
        raise ValueError(f"pattern_index must have one entry per slot ({n}), "
                         f"got shape {pattern_index.shape}")
    rows = np.repeat(np.arange(n), np.diff(weights.indptr))
    dtype = np.int64 if np.issubdtype(inner.dtype, np.integer) else np.float64
    gathered = inner[weights.indices, pattern_index[rows]].astype(dtype)
    products = weights.data.astype(dtype) * gathered
    if dtype == np.int64:
        c = np.concatenate([[0], np.cumsum(products)])
        return c[weights.indptr[1:]] - c[weights.indptr[:-1]]
    return np.bincount(rows, weights=products, minlength=n)


class DetectorStage(Protocol):
    """One stage of the detector chain (photon scaling, noise, bandwidth, ADC, …).

    ``apply`` maps per-slot values to per-slot values; ``slot_ns`` gives the slot timing and
    ``rng`` the seeded numpy Generator (stages that are not random ignore it).
    """

    name: str

    def apply(self, values: np.ndarray, slot_ns: np.ndarray, rng: np.random.Generator
              ) -> np.ndarray: ...


@dataclass
class IdealPMT:
    """Photon scaling only: I = flux · Σ W·G; then any detector stages, in order."""

    flux_pe_per_mirror_ns: float = 1.0
    stages: list[DetectorStage] = field(default_factory=list)

    def __post_init__(self):
        flux = self.flux_pe_per_mirror_ns
        # a real number, not an integer: outside check_int
        if (isinstance(flux, bool) or not isinstance(flux, int | float | np.integer | np.floating)
                or not math.isfinite(flux) or flux < 0):
            raise ValueError(f"IdealPMT: flux_pe_per_mirror_ns must be a finite number >= 0 "
                             f"(photoelectrons per lit mirror per ns), got {flux!r}")

    def intensities(self, weights, inner, pattern_index, schedule=None, rng=None) -> np.ndarray:
        sums = slot_sums(weights, inner, pattern_index)
        values = sums.astype(np.float64)
        if self.flux_pe_per_mirror_ns != 1.0:
            with np.errstate(over="ignore"):
                values = values * self.flux_pe_per_mirror_ns
            if not np.isfinite(values).all():
                worst = float(np.max(np.abs(sums)))
                raise ValueError(f"IdealPMT: flux_pe_per_mirror_ns = "
                                 f"{self.flux_pe_per_mirror_ns!r} times a light sum of "
                                 f"{worst:g} lit-mirror-ns overflows float64: lower the flux")
        for stage in self.stages:
            values = stage.apply(values, schedule, rng)
        return values

    def sample_values(self, light, schedule, t_ns, sample_period_ns: int, rng=None
                      ) -> np.ndarray:
        """The detector's samples: flux · light integral of each sample, then the stages,
        which see each sample as a slot ``[t, t + T, pattern of the slot holding t, or −1]``."""
        values = np.asarray(light).astype(np.float64)
        if self.flux_pe_per_mirror_ns != 1.0:
            values = values * self.flux_pe_per_mirror_ns
        if self.stages:
            slots = sample_slots(schedule, np.asarray(t_ns), sample_period_ns)
            for stage in self.stages:
                values = stage.apply(values, slots, rng)
        return values

    def saturated(self, values) -> np.ndarray:
        """(n,) bool: the values a stage flags as clipped (``stage.saturated(values)``)."""
        mask = np.zeros(len(values), bool)
        for stage in self.stages:
            flag = getattr(stage, "saturated", None)  # optional: a stage that clips (Digitizer)
            if callable(flag):
                mask |= np.asarray(flag(values), bool)
        return mask
