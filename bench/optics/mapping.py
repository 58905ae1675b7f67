"""The DMD 1 → DMD 2 mapping (scale, rotation, offset), applied to the patterns by the adjoint."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from dmdbench.contracts import geometry as geo

CENTRE_MIRRORS = ((geo.DMD_ROWS - 1) / 2, (geo.DMD_COLS - 1) / 2)
"""(row, col) of the DMD's centre, about which the mapping scales and rotates."""


@dataclass
class AffineMapping:
    """DMD 1 mirror x = (row, col) lands on DMD 2 at q = c + s·R(θ)·(x − c) + o, with c the
    DMD centre and R(θ) a counter-clockwise rotation as seen with y up (rows grow downward):

        R(θ) = [[cos θ, −sin θ], [sin θ, cos θ]]   acting on (row, col).

    A frame f imaged this way, g(q) = f(A⁻¹(q − o'))/|det A|, gives through pattern p

        Σ_q g(q)·p(q) = Σ_x f(x)·p(A x + o')       (change of variables q = A x + o'),

    so the adjoint pattern in DMD 1 coordinates is p̃(x) = p(A x + o'), resampled with
    scipy.ndimage.affine_transform (bilinear, zero outside DMD 2: light that misses it is lost).
    """

    scale: float = 1.0
    rotation_deg: float = 0.0
    offset_mirrors: tuple[float, float] = (0.0, 0.0)
    name: str = "optics_mapping"

    def matrix_offset(self) -> tuple[np.ndarray, np.ndarray]:
        """(A, o'): q = A·x + o' for x, q as (row, col) mirrors."""
        t = math.radians(self.rotation_deg)
        a = self.scale * np.array([[math.cos(t), -math.sin(t)], [math.sin(t), math.cos(t)]])
        c = np.asarray(CENTRE_MIRRORS)
        return a, c - a @ c + np.asarray(self.offset_mirrors, dtype=np.float64)

    def apply(self, patterns: np.ndarray) -> np.ndarray:
        """(P, H, W) patterns on DMD 2 → (P, H, W) float64 patterns p̃ = p∘A on DMD 1."""
        a, o = self.matrix_offset()
        p = np.asarray(patterns, dtype=np.float64)
        from scipy import ndimage  # when a config blurs: its import costs ~0.3 s

        return np.stack([ndimage.affine_transform(q, a, offset=o, output_shape=q.shape, order=1,
                                                  mode="constant", cval=0.0) for q in p])
