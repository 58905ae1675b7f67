"""DMD 1 → DMD 2 imaging (mapping and blur), applied once to the patterns by the adjoint.

The light reaching the PMT through pattern p from DMD 1 frame f imaged by the optics O is
<O f, p> = <f, Oᵀ p>, so instead of imaging every frame the bench projects the frames on the
patterns Oᵀ p, expressed in DMD 1 coordinates (float weights: the compute float path).
"""

from dmdbench.bench.optics.blur import ProjectionBlur
from dmdbench.bench.optics.mapping import AffineMapping

__all__ = ["AffineMapping", "ProjectionBlur"]
