"""Which passes give a centroid an object could have: a reason code per pass (the run file's
``/reason``, docs/DESIGN.md "Run"), 0 where the centroid is valid.

    code  name           the pass is invalid because
    0     valid          (it is not)
    1     not finite     a reading of the pass is NaN or inf
    2     no light       m00 = a1·(I1 − b1) <= min_m00 (no light, or the background took it;
                         with a known dark level min_m00 is its bound, below), or DMD 1 shows
                         nothing inside the field during the pass (its truth is outside)
    3     saturated      the digitizer clipped a slot of the pass
    4     light changed  the S1 light changed within the pass more than the scene allows
    5     outside field  the centroid lies outside the moment field
    6     weak fringe    ``fourier``: a fringe's modulus |C| is within the noise's bound of 0
                         (its phase is noise)
    7     phase wrap     ``fourier``: the decoded position lies within the noise's bound of
                         the field's edge, where the phase wraps: it may belong to the other
                         side

The first that applies is recorded. Three of them are physical bounds, not tuned thresholds
(the moment field, the scene's light and, below, the dark level):

- The moment field. Every moment pattern covers the field's mirrors only, so the centroid of
  any light the patterns see lies within the field: x and y in [0.5, N + 0.5] px (the outer
  edges of the first and last super-pixel). A centroid beyond them is no position an object
  can have: the estimate is broken (light that changed between the slots, noise, a
  background larger than the light), whatever its value.
- The scene's light. x = N·I2/I1 assumes that the S2 slot sees the light the S1 slot saw
  (and S3 likewise): a change δ of the S1 light between the slots moves x by δ·x. The
  controller knows what DMD 1 plays (it uploaded the sequence), so for every pass it takes
  the light L_k of each frame inside the field (lit mirrors; grey levels) and, with the exact
  ns overlaps of the pass's observed slots, the mean light ℓ_s each slot s saw. What the
  scene allows is what it does while its object stays lit: between two consecutive frames
  that both have light the field's light changes by at most ΔL = max_k |L_{k+1} − L_k|
  (a moving object's rasterisation, an object crossing the field's edge, a fade), so over a
  pass whose window holds b frame boundaries the slots' means differ by at most b·ΔL. A
  change below the grid's own unit is no error either: one of ℓ/(N + 0.5) moves no centroid
  (x <= N + 0.5) by as much as one moment-grid pixel. So a pass with
  max_s ℓ_s − min_s ℓ_s > b·ΔL + max_s ℓ_s/(N + 0.5) saw light appear or vanish within it (a
  frame dark between lit ones, a blink, the sequence's end): its centroid mixes light from
  different scenes. A static scene has ΔL = 0, and a pass within one frame (b = 0) must see
  one light, both to within that unit.

A third bound says when the light is the object's at all, whatever was subtracted: the dark
level. With DMD 1 dark each slot s still reads a level μ_s (stray light, dark counts, off
mirrors leaking: what the bench config implies, or the configured level of a real bench) with
a spread: its standard deviation σ_s, the scale c_s of one detected count (its Poisson
counts are multiplied by the PMT's gain; Bernstein's moment condition holds for the reading
of one count times max((2F − 1)/3, F − 1), F the excess noise factor: dmdbench.corrections
derives it), and the most the reading's rounding adds, ρ_s (half an ADC code, through a
deconvolution's gain). The pass's m00 reading R = Σ_s w_s·I_s (w the first row of the encoding's
reconstruction: I1 for S1–S3) is then light in the field only if

    R − Σ_s w_s·μ_s > t,   t = b·L + sqrt((b·L)² + 2·v·L) + ρ,
    v = (Σ_s |w_s|·σ_s)², b = max_s |w_s|·c_s, ρ = Σ_s |w_s|·ρ_s,

Bernstein's bound on a sum of gamma-multiplied Poisson counts (P(R − μ >= t − ρ) <= e^(−L);
v takes the slots as fully correlated, as the detector's memory can make them), with
L = ln(passes / FALSE_VALID_PER_RUN) for the longest run contracts.limits allows: over it, at
most FALSE_VALID_PER_RUN passes of dark light alone are expected valid. For large counts
t ≈ k·σ with k = sqrt(2L) = BACKGROUND_SIGMAS (6.2); for few counts the b·L term keeps one
stray photoelectron from being an object. The controller turns it into min_m00 (``min_m00``
below); a measured dark run gives its own threshold (controller.firmware.background).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from dmdbench.contracts.geometry import GRID_N
from dmdbench.contracts.limits import MAX_RUN_SAMPLES
from dmdbench.contracts.timeline import Clock, overlap_weights

VALID, NOT_FINITE, NO_LIGHT, SATURATED, LIGHT_CHANGED, OUTSIDE_FIELD = range(6)
WEAK_FRINGE, PHASE_WRAP = 6, 7
REASONS = {VALID: "valid", NOT_FINITE: "not finite", NO_LIGHT: "no light",
           SATURATED: "saturated", LIGHT_CHANGED: "light changed",
           OUTSIDE_FIELD: "outside field", WEAK_FRINGE: "weak fringe",
           PHASE_WRAP: "phase wrap"}
"""The codes of ``/reason`` and their names (the run file's ``/reason`` attribute ``codes``)."""
FIELD_EDGES_PX = (0.5, GRID_N + 0.5)
"""The moment field's outer edges in moment coordinates (x and y alike)."""


def codes_text() -> str:
    """``"0 valid, 1 not finite, ..."``: the codes as the run file documents them."""
    return ", ".join(f"{code} {name}" for code, name in REASONS.items())


def in_field(xy: np.ndarray) -> np.ndarray:
    """(m,) bool: (x, y) within the moment field's edges."""
    lo, hi = FIELD_EDGES_PX
    xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    return np.all((xy >= lo) & (xy <= hi), axis=1)


@dataclass(frozen=True)
class SceneLight:
    """The light of each projector frame inside the moment field, ``per_frame`` (F,), on the
    projector's clock, and ``step`` = ΔL, the most it changes between consecutive lit frames
    (the module docstring)."""

    per_frame: np.ndarray
    frame_period_ns: int
    step: float

    @classmethod
    def of(cls, per_frame, frame_period_ns: int) -> SceneLight:
        light = np.asarray(per_frame, dtype=np.float64).reshape(-1)
        lit = light > 0
        both = lit[1:] & lit[:-1]
        steps = np.abs(np.diff(light))[both]
        return cls(light, int(frame_period_ns), float(steps.max()) if steps.size else 0.0)

    def dark(self, start_ns: np.ndarray, end_ns: np.ndarray) -> np.ndarray:
        """(k,) bool: DMD 1 shows no light inside the field during the whole pass [start of
        its first slot, end of its last) (k, P): its truth lies outside the field (the run
        file's /truth_valid False), so whatever the detector reads is not the object's."""
        s = np.asarray(start_ns, dtype=np.int64)
        e = np.asarray(end_ns, dtype=np.int64)
        if s.size == 0:
            return np.zeros(len(s), bool)
        w = overlap_weights(s[:, 0], e[:, -1], Clock(self.frame_period_ns),
                            len(self.per_frame))
        return ~(w @ (self.per_frame > 0).astype(np.float64) > 0)

    def changed(self, start_ns: np.ndarray, end_ns: np.ndarray) -> np.ndarray:
        """(k,) bool: the pass whose P slots are [start_ns, end_ns) (k, P) saw the field's
        light change more than the scene allows (max − min of the slots' mean light above
        b·ΔL, b the frame boundaries inside the pass's window)."""
        s = np.asarray(start_ns, dtype=np.int64)
        e = np.asarray(end_ns, dtype=np.int64)
        if s.size == 0:
            return np.zeros(len(s), bool)
        w = overlap_weights(s.ravel(), e.ravel(), Clock(self.frame_period_ns),
                            len(self.per_frame))
        mean = (w @ self.per_frame / (e - s).ravel()).reshape(s.shape)
        spread = mean.max(axis=1) - mean.min(axis=1)
        period = self.frame_period_ns
        boundaries = (e[:, -1] - 1) // period - s[:, 0] // period  # frame starts inside
        allowed = boundaries * self.step + mean.max(axis=1) / FIELD_EDGES_PX[1]
        return spread > allowed


def reasons(finite: np.ndarray, lit: np.ndarray, saturated: np.ndarray,
            changed: np.ndarray, xy: np.ndarray) -> np.ndarray:
    """(m,) uint8 reason codes: the first that applies of not finite, no light (``lit``
    False), saturated, light changed, outside field; VALID otherwise."""
    return np.select([~np.asarray(finite, bool), ~np.asarray(lit, bool),
                      np.asarray(saturated, bool), np.asarray(changed, bool), ~in_field(xy)],
                     [NOT_FINITE, NO_LIGHT, SATURATED, LIGHT_CHANGED, OUTSIDE_FIELD],
                     VALID).astype(np.uint8)


FALSE_VALID_PER_RUN = 0.01
"""Passes of dark light alone expected valid over the longest run (the module docstring)."""
LONGEST_RUN_PASSES = MAX_RUN_SAMPLES // 3
"""The most passes of S1–S3 a run may have (contracts.limits.MAX_RUN_SAMPLES slots)."""
TAIL_LOG = math.log(LONGEST_RUN_PASSES / FALSE_VALID_PER_RUN)
"""L = ln(1/p), p the chance one dark pass is taken for light (19.4)."""
BACKGROUND_SIGMAS = math.sqrt(2 * TAIL_LOG)
"""k = sqrt(2L): the bound in standard deviations for many counts (6.24)."""


@dataclass(frozen=True)
class DarkLevel:
    """What each slot of a pass reads with no light in the field, in the detector's units
    (the module docstring): ``mean`` μ_s, ``std`` σ_s, ``count`` c_s (Bernstein's scale of one
    count's reading) and ``rounding`` ρ_s, one of each per slot of the display program.
    Given to the controller as plain numbers (Controller.configure(dark_level=)): from the
    emulated bench's config (dmdbench.corrections) or a real bench's configured level."""

    mean: tuple
    std: tuple
    count: tuple
    rounding: tuple

    def __post_init__(self):
        parts = [tuple(float(v) for v in getattr(self, k))
                 for k in ("mean", "std", "count", "rounding")]
        if len({len(p) for p in parts}) != 1 or not parts[0]:
            raise ValueError("dark_level: mean, std, count and rounding need one value per "
                             f"slot of the pass, got {[len(p) for p in parts]}")
        if not all(math.isfinite(v) for p in parts for v in p) \
                or any(v < 0 for p in parts[1:] for v in p):
            raise ValueError("dark_level: every value must be finite, and std, count and "
                             f"rounding >= 0; got {parts}")
        for key, values in zip(("mean", "std", "count", "rounding"), parts, strict=True):
            object.__setattr__(self, key, values)

    def bound(self, weights) -> float:
        """t: how far above Σ w_s·μ_s the reading Σ w_s·I_s must lie to be light."""
        w = np.abs(self._weights(weights))
        v = float(w @ np.asarray(self.std)) ** 2
        b = float((w * np.asarray(self.count)).max())
        rounding = float(w @ np.asarray(self.rounding))
        return b * TAIL_LOG + math.sqrt((b * TAIL_LOG) ** 2 + 2 * v * TAIL_LOG) + rounding

    def min_m00(self, a1: float, weights, background=None) -> float:
        """The threshold on m00 = a1·(R − Σ w_s·b_s) (b the background the controller
        subtracts, None: nothing) that holds R − Σ w_s·μ_s > ``bound``; a1 > 0."""
        w = self._weights(weights)
        if not a1 > 0:
            raise ValueError(f"dark_level needs a positive m00 scale a1, got {a1!r}")
        subtracted = 0.0 if background is None else float(w @ np.asarray(background, float))
        return float(a1) * (float(w @ np.asarray(self.mean)) - subtracted + self.bound(w))

    def _weights(self, weights) -> np.ndarray:
        w = np.asarray(weights, dtype=np.float64).reshape(-1)
        if len(w) != len(self.mean):
            raise ValueError(f"dark_level has {len(self.mean)} slots a pass, the encoding "
                             f"{len(w)}: give one value per slot of its display program")
        return w


def fringe_reasons(reason: np.ndarray, xy: np.ndarray, modulus: np.ndarray,
                   modulus_sigma: np.ndarray) -> np.ndarray:
    """``fourier``: the passes still VALID in ``reason`` given WEAK_FRINGE or PHASE_WRAP
    (the module docstring) from each axis's fringe modulus |C| (m, 2) and the standard
    deviation of |C|'s components, ``modulus_sigma`` (m, 2), in the same units (0: noise not
    known, then only |C| > 0 is asked).

    With k = BACKGROUND_SIGMAS: the phase is noise where |C| <= k·σ; a position's σ is
    N·σ/(2π·|C|) px, so one within k of them of the field's edge may have wrapped from the
    other side."""
    out = np.asarray(reason, dtype=np.uint8).copy()
    sigma = np.asarray(modulus_sigma, dtype=np.float64)
    spread = BACKGROUND_SIGMAS * sigma
    with np.errstate(divide="ignore", invalid="ignore"):
        relative = np.where(modulus > 0, spread / modulus, np.inf)
    weak = modulus <= spread
    lo, hi = FIELD_EDGES_PX
    edge_px = np.minimum(xy - lo, hi - xy)
    wrap = edge_px <= GRID_N * relative / (2 * np.pi)
    pending = out == VALID
    out[pending & weak.any(axis=1)] = WEAK_FRINGE
    out[(out == VALID) & wrap.any(axis=1)] = PHASE_WRAP
    return out
