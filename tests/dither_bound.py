"""The largest error Floyd–Steinberg dithering can make in a moment, derived from the algorithm
(not measured): used by the centroid-accuracy tests in place of measured bounds.

Dithering a grey pattern S (values in the field) to binary b, the error diffusion keeps for
every mirror m, with v_m the value after the diffused errors arrive and e_m = v_m − b_m,

    b_m − S_m = Σ_d w_d · e_{m−d} − e_m,    w = 7/16 → (0, +1), 3/16 → (+1, −1),
                                                5/16 → (+1, 0), 1/16 → (+1, +1)

(an error sent beyond the field is lost). For a frame f (0..1 per mirror, 0 outside the field)
the moment error is therefore a sum over the errors, each weighted by how much of its spread
lands on lit mirrors minus whether its own mirror is lit:

    <f, b − S> = Σ_n e_n · (Σ_d w_d f_{n+d} − f_n),   |<f, b − S>| <= ε · B(f),
    B(f) = Σ_n |Σ_d w_d f_{n+d} − f_n|

Inside a uniformly lit (or dark) region the bracket is 0: only the mirrors at the frame's
edges count. ε bounds |e|: if every earlier |e| <= ε, v ∈ [S − ε, S + ε] (the weights into a
mirror add up to at most 1) and thresholding at 1/2 leaves |e| <= max(1/2, ε + max(S − 1, −S)).
The moment patterns' S lie in [1/768, 1] except S2 in the field's last column and S3 in its
first row (769/768), where at most 13/16 (7/16) of the weights arrive, so those stay within
1/2; the bicubic upsampling that makes S is exact to 1e-6 (the pattern build checks it), which
768 mirrors of S = 1 can add at most 768e-6 to: ε = 1/2 + 1e-3. One mirror of dither error
moves x by N / (lit mirrors) (x = N·<f, b2>/<f, 1>, and b1 = 1 on the whole field), so

    |x_dithered − x_grey| <= N · (ε · B(f) + 1e-6 · Σ f) / Σ f          (and y with S3)

What it expects: the largest moment error Floyd–Steinberg can leave: ε·B(f) mirrors, B(f) from
the frame's edges, ε = 1/2 + 1e-3 (derived in its docstring); one mirror of error moves x by N
/ lit mirrors
"""

from __future__ import annotations

import numpy as np
from dmdbench.contracts import geometry as geo

EPSILON = 0.5 + 1e-3
SPLINE_ERROR = 1e-6  # |upsampled S − exact S|, checked when the patterns are built
WEIGHTS = (((0, 1), 7 / 16), ((1, -1), 3 / 16), ((1, 0), 5 / 16), ((1, 1), 1 / 16))


def edge_weight(field: np.ndarray) -> float:
    """B(f) of the module docstring for one (768, 768) field of values in [0, 1]."""
    f = np.asarray(field, dtype=np.float64)
    padded = np.zeros((f.shape[0] + 2, f.shape[1] + 2))
    padded[1:-1, 1:-1] = f
    spread = np.zeros_like(f)
    for (dr, dc), w in WEIGHTS:
        spread += w * padded[1 + dr : 1 + dr + f.shape[0], 1 + dc : 1 + dc + f.shape[1]]
    return float(np.abs(spread - f).sum())


def field_values(frame: np.ndarray, packing: str) -> np.ndarray:
    """The frame's (768, 768) pattern field as values in [0, 1] (binary or uint8 / 255)."""
    if packing == "alp_binary_topdown":
        frame = geo.unpack_binary(frame)
        return frame[geo.FIELD].astype(np.float64)
    return frame[geo.FIELD].astype(np.float64) / 255.0


def moment_error_bound(field: np.ndarray) -> float:
    """Largest |<f, b_p − S_p>| in mirrors (p = S2 or S3) for the field values ``field``."""
    return EPSILON * edge_weight(field) + SPLINE_ERROR * float(np.sum(field))


def centroid_error_bound_px(frame: np.ndarray, packing: str) -> float:
    """Largest |dithered − grey centroid| along x or y (px) of one frame."""
    f = field_values(frame, packing)
    lit = float(f.sum())
    return geo.GRID_N * moment_error_bound(f) / lit
