"""G (inner products, over lit rows when the bbox says so) and the temporal integration ΣW·G."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from dmdbench.bench.compute.inputs import result_dtype
from dmdbench.bench.effects.facts import RowGroup
from dmdbench.bench.pmt.ideal import slot_sums
from dmdbench.contracts.timeline import row_sums

CHUNK_FRAMES = 128


@dataclass
class LitRows:
    """The row bands of the inner products: each group of frames only over its lit rows.

    G[k, p] = Σ_{r0 ≤ r < r1} Σ_c f_k[r, c]·p[r, c] equals the full sum when f_k is dark outside
    [r0, r1); a group that is all dark has G = 0.
    """

    groups: tuple[RowGroup, ...]
    name: str = "lit_rows"

    def apply(self, frames: int) -> tuple[RowGroup, ...]:
        """The groups covering frames [0, frames)."""
        out = [RowGroup(g.k0, min(g.k1, frames), g.r0, g.r1) for g in self.groups
               if g.k0 < frames]
        covered = out[-1].k1 if out else 0
        if covered != frames:
            raise ValueError(f"lit_rows: bands cover {covered} frames, need {frames}")
        return tuple(out)


@dataclass
class InnerProductStage:
    """G[k, p] = <frame k, pattern p> with an InnerProducts engine, by row band or in full."""

    engine: object  # bench.compute.InnerProducts
    name: str = "inner_products"

    def apply(self, frames, packing: str, groups: tuple[RowGroup, ...] | None = None
              ) -> np.ndarray:
        n = len(frames)
        if groups is None:
            groups = tuple(RowGroup(k, min(k + CHUNK_FRAMES, n), 0, frames.shape[1])
                           for k in range(0, n, CHUNK_FRAMES))
        blocks = [self._band(frames, packing, g) for g in groups]
        if not blocks:
            return np.zeros((0, self.engine.shape[0]), result_dtype(self.engine.kind, packing))
        return np.concatenate(blocks)

    def _band(self, frames, packing, g: RowGroup) -> np.ndarray:
        if g.r1 <= g.r0:
            dtype = result_dtype(self.engine.kind, packing)
            return np.zeros((g.k1 - g.k0, self.engine.shape[0]), dtype=dtype)
        parts = [self.engine(frames[k:min(k + CHUNK_FRAMES, g.k1)], packing, rows=(g.r0, g.r1))
                 for k in range(g.k0, g.k1, CHUNK_FRAMES)]
        return np.concatenate(parts)


@dataclass
class TemporalIntegration:
    """S[n] = Σ_k W[n, k]·G[k, p(n)] over the frames slot n overlaps (exact int64 for integer
    G): see bench.pmt.ideal.slot_sums."""

    name: str = "temporal_integration"

    def apply(self, weights, inner: np.ndarray, pattern_index: np.ndarray) -> np.ndarray:
        return slot_sums(weights, inner, pattern_index)


def static_slot_sums(weights, inner_one: np.ndarray, pattern_index: np.ndarray) -> np.ndarray:
    """The temporal integration collapsed for a static scene (every G[k] = G[0]):

        S[n] = (Σ_k W[n, k])·G[0, p(n)]     (exact int64 for integer G)
    """
    g0 = np.asarray(inner_one)[0]
    lit_ns = row_sums(weights)
    p = np.asarray(pattern_index, dtype=np.int64)
    if np.issubdtype(g0.dtype, np.integer):
        return lit_ns * g0.astype(np.int64)[p]
    return lit_ns.astype(np.float64) * g0[p]
