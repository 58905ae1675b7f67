"""Inner products of frames known as row runs (sequences.frames.RowRuns), exact, on the host.

A binary frame lit on runs [a, b) of its rows and at a few edge mirrors has

    G[p] = Σ_rows (C_p[row, b] − C_p[row, a]) + Σ_edges w_p[row, col],
    C_p[row, c] = Σ_{c' < c} w_p[row, c']

(C_p the row prefix sums of pattern p, int64): the cost of the rows and the edges, not of the
mirrors, and the same integers as the popcount or integer sum over the frame's bits.
"""

from __future__ import annotations

import numpy as np
from dmdbench.bench.compute.inputs import Patterns

_EXACT_FLOAT = 2**53


class RunInnerProducts:
    """G (n, P) int64 of RowRuns against binary or integer patterns (``Patterns``)."""

    device = "numpy (row runs)"

    def __init__(self, patterns: Patterns):
        if patterns.kind not in ("binary", "integer"):
            raise ValueError(f"row runs: exact for binary or integer patterns, not {patterns.kind}")
        values = patterns.values.astype(np.int64)
        p, h, w = values.shape
        self.values = values
        self.prefix = np.zeros((p, h, w + 1), np.int64)
        np.cumsum(values, axis=2, out=self.prefix[:, :, 1:])
        self.max_weight = int(np.abs(values).max())

    def __call__(self, runs) -> np.ndarray:
        out = np.zeros((runs.n, len(self.values)), np.int64)
        a = np.where(runs.core_lit, runs.core_a, 0)
        b = np.where(runs.core_lit, runs.core_b, 0)
        exact = self.max_weight * max(1, len(runs.edge_col)) < _EXACT_FLOAT
        for p, (prefix, values) in enumerate(zip(self.prefix, self.values, strict=True)):
            out[:, p] = (prefix[runs.rows, b] - prefix[runs.rows, a]).sum(axis=1)
            edges = values[runs.edge_row, runs.edge_col]
            if exact:  # bincount sums in float64: exact below 2^53
                out[:, p] += np.bincount(runs.edge_frame, weights=edges,
                                         minlength=runs.n).astype(np.int64)
            else:
                np.add.at(out[:, p], runs.edge_frame, edges)
        return out
