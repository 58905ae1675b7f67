"""Projection blur: the image of DMD 1 on DMD 2 convolved with a Gaussian PSF."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

PSF_TRUNCATE_SIGMAS = 4.0


@dataclass
class ProjectionBlur:
    """Gaussian PSF of σ mirrors (on DMD 2), applied to the patterns by the adjoint.

    With B the convolution by the (truncated, normalised, symmetric) kernel
    k(Δr, Δc) ∝ exp(−(Δr² + Δc²)/(2σ²)), Bᵀ = B, so for any frame image g on DMD 2

        <B g, p> = <g, Bᵀ p> = <g, B p>.

    Light blurred beyond the DMD's edge is lost (zero padding: scipy.ndimage.gaussian_filter,
    mode "constant", truncated at 4σ).
    """

    sigma_mirrors: float
    name: str = "optics_blur"

    def apply(self, patterns: np.ndarray) -> np.ndarray:
        """(P, H, W) patterns on DMD 2 → (P, H, W) float64 blurred patterns B p."""
        p = np.asarray(patterns, dtype=np.float64)
        from scipy import ndimage  # when a config blurs: its import costs ~0.3 s

        return np.stack([ndimage.gaussian_filter(q, self.sigma_mirrors, mode="constant",
                                                 cval=0.0, truncate=PSF_TRUNCATE_SIGMAS)
                         for q in p])
