"""Triples of slot intensities -> moments -> centroid, with guarded division; median filters
(whole-run and streaming); the detector's first-order response undone slot by slot (streaming).

For a triple (I1, I2, I3) measured with S1, S2, S3 whose normalisations are (a1, a2, a3):

    m00 = a1·I1,  m10 = a2·I2,  m01 = a3·I3,   x_c = m10 / m00,   y_c = m01 / m00

A triple whose m00 is below ``min_m00`` (no light, or background subtracted to ~0) is
invalid: its centroid is stored as NaN-free zeros with valid = False, never inf or NaN.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from dmdbench.contracts.limits import MEDIAN_WINDOW_VALUES
from dmdbench.contracts.timeline import slot_gaps_ns, slot_lengths_ns


@dataclass(frozen=True)
class Centroids:
    xy: np.ndarray  # (m, 2) float64, (x, y) in moment coordinates; 0 where invalid
    valid: np.ndarray  # (m,) bool
    m00: np.ndarray  # (m,) float64


def triple_centroids(triples: np.ndarray, scale: np.ndarray, *, min_m00: float = 0.0,
                     background: np.ndarray | None = None) -> Centroids:
    """Centroids of (m, P) intensities (P >= 3, the first three m00, m10, m01's readings).
    ``background`` (P,) is subtracted from each row first.

    ``valid`` is False where m00 <= min_m00 or any value is not finite; those rows get xy = 0.
    """
    scale = np.asarray(scale, dtype=np.float64)
    t = np.asarray(triples, dtype=np.float64).reshape(-1, len(scale))[:, :3]
    scale = scale[:3]
    if background is not None:
        background = np.asarray(background, dtype=np.float64)[:3]
    with np.errstate(over="ignore", invalid="ignore"):  # beyond float64: not finite, invalid
        if background is not None:
            t = t - np.asarray(background, dtype=np.float64)
        moments = t * np.asarray(scale, dtype=np.float64)
    m00 = moments[:, 0]
    finite = np.all(np.isfinite(moments), axis=1)
    valid = finite & (m00 > min_m00)
    safe = np.where(valid, m00, 1.0)
    xy = np.where(valid[:, None], moments[:, 1:] / safe[:, None], 0.0)
    return Centroids(xy=xy, valid=valid, m00=np.where(finite, m00, 0.0))


class DualGain:
    """``dual``: the off detector's gain g relative to the on one, measured from the run's
    own passes as they come (stateful across blocks).

    For a pass with on readings A_2, A_3 and off readings B_2, B_3 (S2's and S3's slots),
    B_j = g·(I1_j·top − A_j) + b', so B_2 − B_3 = −g·(A_2 − A_3) + g·top·(I1_2 − I1_3): every
    background cancels in the differences, and the light's change between the two slots is
    noise about 0. A least-squares slope of ΔB on ΔA would be pulled towards 0 by ΔA's own
    noise (errors in variables: by var(signal)/(var(signal) + var(noise)), 0.64 on fig5 under
    the paper's light), so g is the instrumental-variable slope with the instrument
    z_k = ΔA of the pass LAG passes earlier (its noise independent of pass k's: four slots and
    more apart, beyond the detector's memory; its signal correlated with pass k's while the
    object moves smoothly or stands still):

        g = −Σ_k ΔB_k·z_k / Σ_k ΔA_k·z_k

    over every finite pass so far, used for the block that brought them (causal); 1 until
    Σ ΔA·z ≠ 0 (no light yet, or an object on the field's diagonal)."""

    LAG = 2

    def __init__(self):
        self._bz, self._az = 0.0, 0.0
        self._tail = np.zeros(0)  # ΔA of the last LAG passes of the previous block

    def update(self, on: np.ndarray, off: np.ndarray) -> float:
        """Add the passes of (k, 2) ``on`` and ``off`` readings; return g."""
        on = np.asarray(on, dtype=np.float64).reshape(-1, 2)
        off = np.asarray(off, dtype=np.float64).reshape(-1, 2)
        da, db = on[:, 0] - on[:, 1], off[:, 0] - off[:, 1]
        history = np.concatenate([self._tail, da])
        z = history[: len(history) - self.LAG] if len(history) > self.LAG else np.zeros(0)
        da_k, db_k = da[len(da) - len(z):], db[len(db) - len(z):]
        keep = np.isfinite(da_k) & np.isfinite(db_k) & np.isfinite(z)
        self._bz += float(db_k[keep] @ z[keep])
        self._az += float(da_k[keep] @ z[keep])
        self._tail = history[-self.LAG:]
        return self.gain

    @property
    def gain(self) -> float:
        g = -self._bz / self._az if self._az != 0 else 1.0
        return g if math.isfinite(g) and g > 0 else 1.0


def dual_centroids(on: np.ndarray, off: np.ndarray, scale: np.ndarray, tops: np.ndarray,
                   gain: float, *, min_m00: float = 0.0) -> Centroids:
    """``dual``'s centroids from (k, 2) background-free ``on`` and ``off`` readings of the S2
    and S3 slots (contracts.patterns.strategies): each slot's own S1 light
    I1_j = (A_j + B_j/g)/top_j, x = a2·A_2/(a1·I1_2), y = a3·A_3/(a1·I1_3), m00 = a1 × the
    slots' mean I1. Invalid where m00 <= min_m00, an S1 is not > 0, or a value is not finite."""
    a = np.asarray(scale, dtype=np.float64)[:3]
    on = np.asarray(on, dtype=np.float64).reshape(-1, 2)
    off = np.asarray(off, dtype=np.float64).reshape(-1, 2)
    with np.errstate(over="ignore", invalid="ignore"):
        s1 = (on + off / float(gain)) / np.asarray(tops, dtype=np.float64)
        m00 = a[0] * s1.mean(axis=1)
        finite = np.all(np.isfinite(s1), axis=1) & np.all(np.isfinite(on), axis=1)
        valid = finite & (m00 > min_m00) & np.all(s1 > 0, axis=1)
        safe = np.where(valid[:, None], a[0] * s1, 1.0)
        xy = np.where(valid[:, None], a[1:3] * on / safe, 0.0)
    return Centroids(xy=xy, valid=valid, m00=np.where(finite, m00, 0.0))


@dataclass(frozen=True)
class FringeCentroids:
    """``fourier``: the centroids decoded from the phases, and per axis the fringe's
    modulus |C| and its visibility |C| / ((3/2)·m00) (≤ 1 for any non-negative light)."""

    centroids: Centroids
    modulus: np.ndarray  # (m, 2) |C_x|, |C_y| in moment units (light)
    visibility: np.ndarray  # (m, 2); 0 where m00 <= 0


def fourier_centroids(moments: np.ndarray, n: int, *, min_m00: float = 0.0
                      ) -> FringeCentroids:
    """Zhang 2019's phase-shift decoding of (m, 5) moments (m00, Re C_x, Im C_x, Re C_y,
    Im C_y) (contracts.patterns.strategies ``fourier``):

        a = ½ + N·(−arg C_a mod 2π)/(2π)        (a = x, y; N = ``n``)

    the pattern's phase θ_a = 2π·(a − ½)/N being 0 at the field's outer edge; with
    P = [1 + cos(θ + φ)]/2, C_a = (3/2)·conj(G_a), G_a = Σ f·e^{iθ_a}, hence the sign. ``valid`` as
    ``triple_centroids``: m00 > min_m00 and every moment finite; invalid rows get xy = 0."""
    m = np.asarray(moments, dtype=np.float64).reshape(-1, 5)
    finite = np.all(np.isfinite(m), axis=1)
    m00 = np.where(finite, m[:, 0], 0.0)
    valid = finite & (m00 > min_m00)
    re = np.where(finite[:, None], m[:, [1, 3]], 0.0)
    im = np.where(finite[:, None], m[:, [2, 4]], 0.0)
    # I_φ = m00/2 + Re(e^{iφ}·G)/2 gives I₁ − I₂ = −(√3/2)·Im G: C = (3/2)·conj(G), so the
    # object's phase is −arg C (checked on a point at several positions in the tests)
    phase = np.mod(-np.arctan2(im, re), 2 * np.pi)
    xy = np.where(valid[:, None], 0.5 + n * phase / (2 * np.pi), 0.0)
    modulus = np.hypot(re, im)
    safe = np.where(m00 > 0, 1.5 * m00, np.inf)
    return FringeCentroids(Centroids(xy=xy, valid=valid, m00=m00), modulus,
                           modulus / safe[:, None])


@dataclass(frozen=True)
class Fourier2Moments:
    """``fourier2``: the centroids from the fringes' phases, the central second moments from
    their moduli, and per fringe |G_w| and its visibility |G_w|/m00 (<= 1 for any
    non-negative light)."""

    centroids: Centroids
    covariance: np.ndarray  # (m, 3) var_x, var_y, cov (px²); 0 where not valid
    modulus: np.ndarray  # (m, 3) |G_w| in moment units (light)
    visibility: np.ndarray  # (m, 3); 0 where m00 <= 0

    def about(self, centre: float) -> np.ndarray:
        """(m, 6) m00, m10, m01 and the moments about (centre, centre) that give this
        covariance about the phases' centroid (``second_moments``' input)."""
        c = self.centroids
        d = c.xy - centre
        about = self.covariance + np.stack([d[:, 0] ** 2, d[:, 1] ** 2, d[:, 0] * d[:, 1]],
                                           axis=1)
        return np.column_stack([c.m00, c.m00[:, None] * c.xy, c.m00[:, None] * about])


def fourier2_moments(moments: np.ndarray, n: int, waves, gamma: float, *,
                     min_m00: float = 0.0) -> Fourier2Moments:
    """``fourier2``'s decoding of (m, 7) moments (m00, then Re G_w, Im G_w for each of the
    three ``waves`` w, G_w = Σ f·e^{iθ_w}, θ_w = 2π·w·(r − ½)/N; contracts.patterns.strategies).

    Centroid: φ_w = arg G_w = w·(a, b) mod 2π, a = 2π(x − ½)/N, b likewise. An integer
    (2, 3) C with C·W = I (W the waves' rows) gives a coarse (a, b) = C·φ mod 2π, unique on
    the field; each φ_w is then unwrapped to the nearest w·(a, b) and (a, b) refit by least
    squares weighted by |G_w|² (a phase's noise goes as 1/|G_w|). For a centrally symmetric
    object this is its centroid; otherwise the phase adds its odd cumulants, −(2π|k|)²·κ3/6
    along each k to leading order.

    Covariance: q_w = −ln(|G_w|/m00) = u/2 + γ·u²/24 + O(u³), u = (2π)²·kᵀΣk (k = w/N; the
    fourth cumulant taken as −γ·κ2² along k), solved for u; then wᵀΣw = N²·u/(2π)² for the
    three waves, a 3 × 3 linear system for (σxx, σyy, σxy). It does not depend on where the
    object is. ``valid`` as ``fourier_centroids``: m00 > min_m00, every moment finite and every
    |G_w| > 0; invalid rows get xy = 0 and covariance 0."""
    w = np.asarray(waves, dtype=np.float64).reshape(3, 2)
    m = np.asarray(moments, dtype=np.float64).reshape(-1, 7)
    finite = np.all(np.isfinite(m), axis=1)
    m = np.where(finite[:, None], m, 0.0)
    m00 = m[:, 0]
    g = m[:, 1::2] + 1j * m[:, 2::2]
    modulus = np.abs(g)
    valid = finite & (m00 > min_m00) & np.all(modulus > 0, axis=1)
    phase = np.angle(g)
    coarse = np.mod(phase @ wave_inverse(w).T, 2 * np.pi)  # (m, 2) a, b
    turns = np.round((coarse @ w.T - phase) / (2 * np.pi))
    unwrapped = phase + 2 * np.pi * turns
    weight = modulus**2
    normal = np.einsum("mj,ja,jb->mab", weight, w, w)
    rhs = np.einsum("mj,mj,ja->ma", weight, unwrapped, w)
    normal[~valid] = np.eye(2)
    ab = np.linalg.solve(normal, rhs[..., None])[..., 0]
    xy = np.where(valid[:, None], 0.5 + n * np.mod(ab, 2 * np.pi) / (2 * np.pi), 0.0)
    safe = np.where(m00 > 0, m00, np.inf)
    visibility = modulus / safe[:, None]
    with np.errstate(divide="ignore", invalid="ignore"):
        q = -np.log(np.where(valid[:, None], visibility, 1.0))
    u = 2 * q if not gamma else (np.sqrt(0.25 + gamma * q / 6) - 0.5) * 12 / gamma
    quad = n**2 * u / (2 * np.pi) ** 2  # wᵀΣw
    rows = np.column_stack([w[:, 0] ** 2, w[:, 1] ** 2, 2 * w[:, 0] * w[:, 1]])
    cov = quad @ np.linalg.inv(rows).T
    cov = np.where(valid[:, None] & np.isfinite(cov), cov, 0.0)
    return Fourier2Moments(Centroids(xy=xy, valid=valid, m00=np.where(valid, m00, 0.0)),
                           cov, modulus, visibility)


def wave_inverse(w: np.ndarray) -> np.ndarray:
    """(2, 3) integer C with C·w = I (w (3, 2) integer waves spanning Z²), by search over
    small coefficients; raises if the waves do not span Z² (two positions per phase set)."""
    import itertools

    found = {}
    for c in itertools.product(range(-3, 4), repeat=3):
        row = np.asarray(c, dtype=np.float64) @ w
        for axis in (0, 1):
            unit = np.eye(2)[axis]
            if axis not in found and np.array_equal(row, unit):
                found[axis] = c
    if len(found) < 2:
        raise ValueError(f"the waves {w.tolist()} do not span Z²: the phases give no one "
                         f"position on the field")
    return np.asarray([found[0], found[1]], dtype=np.float64)


def fourier2_motion(speed: np.ndarray, accel: np.ndarray, waves, slot_times: np.ndarray,
                    n: int) -> np.ndarray:
    """(m,) B: the most a rigid motion within a ``fourier2`` pass can add to the anisotropy
    sqrt(((σxx − σyy)/2)² + σxy²) (px²). ``slot_times`` (3, 2): each wave's cos and sin
    slots, in slots from the pass's middle; ``speed``/``accel`` (m, 2) |v| px per slot, |a| px
    per slot².

    A shift d(t) turns G_w by α(t) = 2π·w·d(t)/N; the cos slot reads Re(G·e^{iα_c}), the sin
    slot Im(G·e^{iα_s}), so |G|² reads cos²(ψ + α_c) + sin²(ψ + α_s) times it, within
    |sin(α_s − α_c)| of 1: |δq_w| <= −½·ln(1 − Δ_w) with Δ_w = min(1, 2π·|w|·|d(t_s) −
    d(t_c)|/N) (the modulus is shift-invariant only when the two slots see the same shift),
    |d(t_s) − d(t_c)| <= |v|·|t_s − t_c| + |a|·|t_s² − t_c²|/2 per axis. Then |δ(wᵀΣw)| <=
    N²/(2π²)·|δq_w| (du/dq <= 2), and |δσ| <= |M⁻¹|·|δ(wᵀΣw)|, every sign taken at its
    worst: B = sqrt(((|δσxx| + |δσyy|)/2)² + |δσxy|²), as ``motion_anisotropy``'s."""
    w = np.asarray(waves, dtype=np.float64).reshape(3, 2)
    v = np.abs(np.asarray(speed, dtype=np.float64).reshape(-1, 2))
    a = np.abs(np.asarray(accel, dtype=np.float64).reshape(-1, 2))
    t = np.asarray(slot_times, dtype=np.float64).reshape(3, 2)
    gap = np.abs(t[:, 1] - t[:, 0])
    square_gap = np.abs(t[:, 1] ** 2 - t[:, 0] ** 2) / 2
    shift = v[:, None, :] * gap[None, :, None] + a[:, None, :] * square_gap[None, :, None]
    delta = np.minimum(1.0, 2 * np.pi * np.einsum("mja,ja->mj", shift, np.abs(w)) / n)
    with np.errstate(divide="ignore"):
        dq = np.where(delta < 1.0, -0.5 * np.log1p(-delta), np.inf)
    return _fourier2_anisotropy(n**2 / (2 * np.pi**2) * dq, w)


def fourier2_light(visibility: np.ndarray, change: np.ndarray, waves, n: int) -> np.ndarray:
    """(m,) the most a change of the object's light between a ``fourier2`` pass's slots can
    add to the anisotropy (px²). ``change`` (m, 3, 2): |ℓ/ℓ1 − 1| of each wave's cos and sin
    slots (ℓ the field's light a slot saw, ℓ1 S1's slot's; known to the controller).

    A cos slot whose light is (1 + ε)·ℓ1 reads 2·I − I_S1 = Re G + ε·(m00 + Re G): |δG| <=
    (ε_c + ε_s)·(m00 + |G|), so |δq_w| <= −ln(1 − (ε_c + ε_s)·(1 + V)/V) (V the visibility,
    the bracket taken as 1 at most), and the covariance as ``fourier2_motion``'s."""
    w = np.asarray(waves, dtype=np.float64).reshape(3, 2)
    vis = np.asarray(visibility, dtype=np.float64).reshape(-1, 3)
    eps = np.abs(np.asarray(change, dtype=np.float64).reshape(-1, 3, 2)).sum(axis=2)
    with np.errstate(divide="ignore", invalid="ignore"):
        rel = np.where(vis > 0, eps * (1 + vis) / vis, np.inf)
        dq = np.where(rel < 1.0, -np.log1p(-np.minimum(rel, 1.0)), np.inf)
    return _fourier2_anisotropy(n**2 / (2 * np.pi**2) * dq, w)


def _fourier2_anisotropy(dquad: np.ndarray, w: np.ndarray) -> np.ndarray:
    """(m,) the anisotropy bound from (m, 3) bounds on |δ(wᵀΣw)|: |δσ_i| <= Σ_w |M⁻¹_iw|·
    |δ(wᵀΣw)| (a zero coefficient takes nothing, an infinite bound gives inf), then
    sqrt(((|δσxx| + |δσyy|)/2)² + |δσxy|²)."""
    rows = np.column_stack([w[:, 0] ** 2, w[:, 1] ** 2, 2 * w[:, 0] * w[:, 1]])
    coef = np.abs(np.linalg.inv(rows))  # (i, w)
    with np.errstate(invalid="ignore"):
        terms = np.where(coef[None] > 0, dquad[:, None, :] * coef[None], 0.0)
    dsig = terms.sum(axis=2)
    return np.hypot((dsig[:, 0] + dsig[:, 1]) / 2, dsig[:, 2])


ANISOTROPY_MIN = 0.02
"""Orientation is reported only where (λ1 − λ2)/(λ1 + λ2) > ANISOTROPY_MIN: below it the
object is round to within the dithering and noise, and its long axis is undefined."""
MIN_VARIANCE_PX2 = 1e-6
"""The minor variance λ2 must exceed this (px²) for the moment matrix to count as positive
definite: a one-mirror object (λ = 0) or noise can give λ2 <= 0."""


DITHER_SIGMAS = 4.0
"""The orientation needs λ1 − λ2 above this many σ of the dithering (``second_moments``)."""

ORIENTED, NO_AXES, ROUND, WITHIN_DITHERING, WITHIN_MOTION = range(5)
ORIENTATION_REASONS = {ORIENTED: "oriented", NO_AXES: "no axes", ROUND: "round",
                       WITHIN_DITHERING: "within dithering", WITHIN_MOTION: "within motion"}
"""Why a pass has no orientation (``SecondMoments.orientation_reason``): no axes (the pass
invalid, or its moment matrix not positive definite), round ((λ1 − λ2)/(λ1 + λ2) <=
ANISOTROPY_MIN), within dithering (λ1 − λ2 <= DITHER_SIGMAS·σ) or within motion (λ1 − λ2 <=
DITHER_SIGMAS·σ + 2·B, B the anisotropy the object's motion within the pass can put in:
``motion_anisotropy``)."""


@dataclass(frozen=True)
class PassTimes:
    """When a second-order pass's slots see the object, in slots from the pass's middle:
    S2's and S3's slots (``x``, ``y``) and the half-separations of the symmetric pairs that
    measure a20, a02 and the cross pattern (``t20``, ``t02``, ``t11``; RMS over the pair)."""

    x: float
    y: float
    t20: float
    t02: float
    t11: float


def pass_times(combine: np.ndarray) -> PassTimes:
    """The PassTimes of a (6, S) second-order ``combine`` (rows m00, m10, m01, a20, a02, a11;
    contracts.patterns.strategies ``moments2``): a slot's time is its index less (S − 1)/2;
    a row's time is the weighted mean of its slots' times (m10, m01) or the RMS of them (the
    pairs; for a11, over its own positive weights, the cross pattern's pair)."""
    c = np.asarray(combine, dtype=np.float64)
    t = np.arange(c.shape[1]) - (c.shape[1] - 1) / 2

    def mean(row):
        return float(row @ t / row.sum())

    def rms(row):
        row = np.clip(row, 0.0, None)
        return float(np.sqrt(row @ t**2 / row.sum()))

    return PassTimes(mean(c[1]), mean(c[2]), rms(c[3]), rms(c[4]), rms(c[5]))


def motion_anisotropy(xy: np.ndarray, speed: np.ndarray, accel: np.ndarray, centre: float,
                      times: PassTimes) -> np.ndarray:
    """(m,) B: the most the object's motion within a pass can add to the anisotropy
    sqrt(((μ20 − μ02)/2)² + μ11²) (px²), for a rigid body whose centroid moves by
    d(t) = v·t + a·t²/2 at slot time t (``speed`` (m, 2) |v| px per slot, ``accel`` (m, 2)
    |a| px per slot²), measured at X = x − c, Y = y − c from ``centre`` (``xy``, (m, 2)).

    A pair at ±T reads the moment about c at var + mean over ±T of (X + d)²
    = var + X² + X·a·T² + Q(T), Q(T) = v²·T² + a²·T⁴/4 (the odd terms cancel), but the
    centring takes the centroid from S2's slot (d_x = d(t_x)) and S3's (d_y), so

        δ20 = X·(a_x·t20² − 2·d_x) + Q_x(t20) − d_x²        (δ02 likewise in y)
        δ11 = ½·(S·a_s·t11² − X·a_x·t20² − Y·a_y·t02²) − X·d_y − Y·d_x − d_x·d_y
              + ½·(Q_s(t11) − Q_x(t20) − Q_y(t02))

    (S = X + Y, a_s = a_x + a_y, v_s = v_x + v_y: the cross pattern reads the sum
    coordinate; a11 = 2·E[((dx + dy)/2)²] − (E[dx²] + E[dy²])/2). The signs of v and a are
    not known, so every term is taken at its largest (|S·a_s| ≤ (|X| + |Y|)·(|a_x| + |a_y|),
    |Q − d²| ≤ max(Q, d²), ...): B = sqrt(((|δ20| + |δ02|)/2)² + |δ11|²), an upper bound."""
    xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    v = np.abs(np.asarray(speed, dtype=np.float64).reshape(-1, 2))
    a = np.abs(np.asarray(accel, dtype=np.float64).reshape(-1, 2))
    big_x, big_y = np.abs(xy[:, 0] - centre), np.abs(xy[:, 1] - centre)
    vx, vy, ax, ay = v[:, 0], v[:, 1], a[:, 0], a[:, 1]
    dx = vx * abs(times.x) + ax * times.x**2 / 2
    dy = vy * abs(times.y) + ay * times.y**2 / 2

    def q(speed_, accel_, t):
        return speed_**2 * t**2 + accel_**2 * t**4 / 4

    qx, qy = q(vx, ax, times.t20), q(vy, ay, times.t02)
    d20 = big_x * (ax * times.t20**2 + 2 * dx) + np.maximum(qx, dx**2)  # |Q − d²| ≤ max
    d02 = big_y * (ay * times.t02**2 + 2 * dy) + np.maximum(qy, dy**2)
    d11 = ((big_x + big_y) * (ax + ay) * times.t11**2 + big_x * ax * times.t20**2
           + big_y * ay * times.t02**2) / 2 + big_x * dy + big_y * dx + dx * dy \
        + np.maximum(q(vx + vy, ax + ay, times.t11), qx + qy) / 2
    return np.hypot((d20 + d02) / 2, d11)


def light_anisotropy(about_c: np.ndarray, xy: np.ndarray, change: np.ndarray,
                     centre: float) -> np.ndarray:
    """(m,) the most a change of the object's light between the pass's slots can add to the
    anisotropy (px²). ``change`` (m, 5): |ℓ/ℓ1 − 1| for S2's slot, S3's, and the a20, a02 and
    cross pairs' mean (ℓ the field's light a slot saw, ℓ1 S1's: what DMD 1 showed, known to
    the controller); ``about_c`` (m, 3) the normalised moments about (c, c) (E20 = E[(x −
    c)²], E02, E11), ``xy`` the centroid.

    Each slot reads its own frame's light: x = N·I2/I1 is off by ε_x·x (S2 weighs the whole
    coordinate x, not x − c), a pair by ε_20·E20, the cross pattern's reading
    2·E_w − (E20 + E02)/2 (E_w = E[((dx + dy)/2)²]) by 2·ε_w·E_w − (ε_20·E20 + ε_02·E02)/2,
    so with X = x − c, Y = y − c

        |δ20| <= ε_20·E20 + 2·|X|·ε_x·x + (ε_x·x)²       (δ02 likewise in y)
        |δ11| <= 2·ε_w·|E_w| + (ε_20·E20 + ε_02·E02)/2 + |X|·ε_y·y + |Y|·ε_x·x + ε_x·ε_y·x·y

    and the bound is sqrt(((|δ20| + |δ02|)/2)² + |δ11|²), as ``motion_anisotropy``'s."""
    about = np.asarray(about_c, dtype=np.float64).reshape(-1, 3)
    xy = np.abs(np.asarray(xy, dtype=np.float64).reshape(-1, 2))
    eps = np.abs(np.asarray(change, dtype=np.float64).reshape(-1, 5))
    e20, e02 = np.abs(about[:, 0]), np.abs(about[:, 1])
    ew = np.abs(about[:, 0] + about[:, 1] + 2 * about[:, 2]) / 4
    big_x, big_y = np.abs(xy[:, 0] - centre), np.abs(xy[:, 1] - centre)
    ex, ey = eps[:, 0] * xy[:, 0], eps[:, 1] * xy[:, 1]
    d20 = eps[:, 2] * e20 + 2 * big_x * ex + ex**2
    d02 = eps[:, 3] * e02 + 2 * big_y * ey + ey**2
    d11 = (2 * eps[:, 4] * ew + (eps[:, 2] * e20 + eps[:, 3] * e02) / 2 + big_x * ey
           + big_y * ex + ex * ey)
    return np.hypot((d20 + d02) / 2, d11)


def pair_speeds(slots: np.ndarray, combine: np.ndarray, scale: np.ndarray, cents: Centroids,
                centre: float) -> np.ndarray:
    """(m, 2) |v_x|, |v_y| (px per slot) that the pass's own pairs show: the a20 pair at ±t20
    reads var_x + (X + v_x·t)², so half its difference, over m00, is 2·X·v_x·t20 (a02's
    likewise), hence |v_x| = |half difference| / (2·t20·max(|X|, 1 px)). ``slots`` (m, S)
    are the pass's slot readings less the background; the dithering's difference between the
    two planes of a pair reads as speed too (the bound only grows). 0 where m00 <= 0."""
    c = np.asarray(combine, dtype=np.float64)
    t = np.arange(c.shape[1]) - (c.shape[1] - 1) / 2
    times = pass_times(c)
    values = np.asarray(slots, dtype=np.float64).reshape(-1, c.shape[1])
    half = values @ (c[3:5] * np.sign(t)).T * np.asarray(scale, dtype=np.float64)[3:5]
    m00 = np.where(cents.m00 > 0, cents.m00, np.inf)
    arm = np.maximum(np.abs(np.asarray(cents.xy, dtype=np.float64) - centre), 1.0)
    with np.errstate(invalid="ignore"):
        speed = np.abs(half) / m00[:, None] / (2 * np.array([times.t20, times.t02]) * arm)
    return np.where(np.isfinite(speed), speed, 0.0)


@dataclass(frozen=True)
class SecondMoments:
    """Per pass: the equivalent ellipse of the central second moments (NaN where not valid)."""

    orientation_deg: np.ndarray  # (m,) long axis, degrees CCW from +x (y up), in (−90, 90]
    axes_px: np.ndarray  # (m, 2) major, minor semi-axes (2·sqrt(λ)), moment-grid px
    covariance: np.ndarray  # (m, 3) var_x, var_y, cov_xy (px²); NaN where not valid
    axes_valid: np.ndarray  # (m,) bool: the matrix is positive definite (and the pass valid)
    orientation_valid: np.ndarray  # (m,) bool: axes_valid and not round
    orientation_reason: np.ndarray | None = None  # (m,) uint8 ORIENTATION_REASONS code


def central_from_origin(mean_xy: np.ndarray, about_c: np.ndarray, centre: float
                        ) -> np.ndarray:
    """(m, 3) var_x, var_y, cov from the means (x, y) and the normalised moments about
    (centre, centre): E[(x − c)²], E[(y − c)²], E[(x − c)(y − c)]."""
    dx, dy = mean_xy[:, 0] - centre, mean_xy[:, 1] - centre
    return np.stack([about_c[:, 0] - dx * dx, about_c[:, 1] - dy * dy,
                     about_c[:, 2] - dx * dy], axis=1)


def second_moments(moments: np.ndarray, cents: Centroids, centre: float,
                   valid: np.ndarray | None = None, dither_px2: float = 0.0,
                   motion_px2: np.ndarray | None = None) -> SecondMoments:
    """Orientation and semi-axes from (m, 6) moments (m00, m10, m01, a20, a02, a11), the a's
    about (centre, centre) in px², and the passes' centroids.

    The central moments μ = a/m00 − (mean − c)² (var_x, var_y, cov) give the ellipse:
    λ1,2 = (var_x + var_y)/2 ± sqrt(((var_x − var_y)/2)² + cov²), semi-axes 2·sqrt(λ) (a
    uniform ellipse of semi-axis a has variance a²/4 along it), θ = ½·atan2(2·cov, var_x −
    var_y). Guarded: a pass that is invalid, not finite, or whose λ2 <= MIN_VARIANCE_PX2 (not
    positive definite) has NaN axes and orientation and axes_valid False; a round one
    (anisotropy <= ANISOTROPY_MIN) keeps its axes, orientation NaN, orientation_valid False.

    ``dither_px2`` (binary patterns: h², the error one mirror of dithering makes in a second
    moment times the object's mirror count; a scalar or one per pass) sets the resolution:
    σ = dither_px2 / n, n the mirrors of the equivalent ellipse (9π·4·sqrt(λ1·λ2)). The axes
    then need λ2 > σ and the orientation λ1 − λ2 > DITHER_SIGMAS·σ, so a small round object
    whose dithering makes it look elongated gets NaN, not an angle.

    ``motion_px2`` (m,) (None: 0) is B, the anisotropy the object's motion within the pass can
    put in (``motion_anisotropy``): the orientation then needs λ1 − λ2 > DITHER_SIGMAS·σ + 2·B
    (λ1 − λ2 is twice the anisotropy), so a fast round object whose slots saw different
    frames gets NaN. ``orientation_reason`` says which rule failed (ORIENTATION_REASONS).
    """
    m = np.asarray(moments, dtype=np.float64).reshape(-1, 6)
    ok = cents.valid.copy() if valid is None else np.asarray(valid, bool).copy()
    safe = np.where(ok, cents.m00, 1.0)
    about = m[:, 3:6] / safe[:, None]
    cov = central_from_origin(cents.xy, about, centre)
    ok &= np.all(np.isfinite(cov), axis=1)
    cov = np.where(ok[:, None], cov, 0.0)
    half_sum = (cov[:, 0] + cov[:, 1]) / 2
    root = np.hypot((cov[:, 0] - cov[:, 1]) / 2, cov[:, 2])
    lam1, lam2 = half_sum + root, half_sum - root
    mirrors = 9 * np.pi * 4 * np.sqrt(np.clip(lam1 * lam2, 0.0, None))
    scale = np.broadcast_to(np.asarray(dither_px2, dtype=np.float64), lam1.shape)
    with np.errstate(invalid="ignore"):
        sigma = np.where(scale > 0, scale / np.where(mirrors > 0, mirrors, np.inf), 0.0)
    sigma = np.where((mirrors > 0) | ~(scale > 0), sigma, np.inf)
    axes_ok = ok & (lam2 > MIN_VARIANCE_PX2) & (lam2 > sigma)
    motion = 0.0 if motion_px2 is None else np.asarray(motion_px2, dtype=np.float64)
    shape_round = 2 * root <= ANISOTROPY_MIN * np.where(axes_ok, 2 * half_sum, 1.0)
    dithered = 2 * root <= DITHER_SIGMAS * sigma
    moved = ~(2 * root > DITHER_SIGMAS * sigma + 2 * motion)  # NaN bound: not oriented
    orient_ok = axes_ok & ~shape_round & ~dithered & ~moved
    why = np.select([~axes_ok, shape_round, dithered, moved],
                    [NO_AXES, ROUND, WITHIN_DITHERING, WITHIN_MOTION], ORIENTED)
    theta = np.degrees(0.5 * np.arctan2(2 * cov[:, 2], cov[:, 0] - cov[:, 1]))
    theta = np.where(theta <= -90.0, theta + 180.0, theta)
    axes = 2 * np.sqrt(np.stack([np.where(axes_ok, lam1, 0.0), np.where(axes_ok, lam2, 0.0)],
                                axis=1))
    nan = np.nan
    return SecondMoments(
        orientation_deg=np.where(orient_ok, theta, nan),
        axes_px=np.where(axes_ok[:, None], axes, nan),
        covariance=np.where(axes_ok[:, None], cov, nan),
        axes_valid=axes_ok, orientation_valid=orient_ok,
        orientation_reason=why.astype(np.uint8))


def orientation_of(covariance: np.ndarray) -> np.ndarray:
    """(m,) the long axis (degrees, (−90, 90]) of (m, 3) var_x, var_y, cov; NaN where NaN or
    round (anisotropy <= ANISOTROPY_MIN, as ``second_moments``)."""
    c = np.asarray(covariance, dtype=np.float64).reshape(-1, 3)
    with np.errstate(invalid="ignore"):  # a pass whose variances overflowed: inf − inf is NaN
        theta = np.degrees(0.5 * np.arctan2(2 * c[:, 2], c[:, 0] - c[:, 1]))
        round_ = np.hypot(c[:, 0] - c[:, 1], 2 * c[:, 2]) <= ANISOTROPY_MIN * (c[:, 0] + c[:, 1])
    theta = np.where(theta <= -90.0, theta + 180.0, theta)
    return np.where(round_, np.nan, theta)


def angle_difference_deg(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a − b for axis angles (period 180°), wrapped into [−90, 90)."""
    return (np.asarray(a, dtype=np.float64) - b + 90.0) % 180.0 - 90.0


def median_filter(xy: np.ndarray, valid: np.ndarray, size: int) -> np.ndarray:
    """Median filter along time of the valid centroids, as in the paper (scipy.ndimage's
    median_filter, size (size, 1), mode "nearest", is the reference the tests hold it to);
    invalid rows are filled from their valid neighbours first (nearest) so that a dropout does
    not drag the median to 0. ``size`` 1 returns a copy. Computed as the stream the firmware
    runs (StreamingMedian), block by block, so memory stays bounded by the block."""
    xy = np.asarray(xy).reshape(-1, 2)  # rows to cut in blocks; the stream does the rest
    valid = np.asarray(valid)
    stream = StreamingMedian(size)
    parts = [stream.push(xy[k:k + _MEDIAN_BLOCK], valid[k:k + _MEDIAN_BLOCK])
             for k in range(0, len(xy), _MEDIAN_BLOCK)]
    return np.concatenate([*parts, stream.flush()])


_MEDIAN_BLOCK = 1 << 16


class StreamingMedian:
    """``median_filter`` as a stream: push blocks of (xy, valid), get the filtered rows out.

    The concatenation of every ``push`` output and the final ``flush`` equals
    ``median_filter(all_xy, all_valid, size)`` bit for bit. The window of output row i is rows
    i − size//2 … i + size − 1 − size//2 (scipy's centring; ``nearest`` at both ends), and an
    invalid row takes the value of the next valid row (the last valid one at the end), so row i
    comes out once its whole window is known: a delay of size − 1 − size//2 rows, longer while
    a run of invalid rows waits for the valid row that fills it. Only the rows still needed are
    carried between blocks.
    """

    def __init__(self, size: int):
        self.size = int(size)
        self._left = self.size // 2
        self._right = self.size - 1 - self._left
        self._pending_xy = np.zeros((0, 2))  # raw rows after the last valid one (unfilled)
        self._pending_valid = np.zeros(0, bool)
        self._filled = np.zeros((0, 2))  # filled rows from global index self._base on
        self._base = 0
        self._n_filled = 0
        self._emitted = 0

    def push(self, xy: np.ndarray, valid: np.ndarray) -> np.ndarray:
        """Add rows; returns the filtered rows that are now final (possibly none)."""
        xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
        valid = np.asarray(valid, dtype=bool).reshape(-1)
        if self.size <= 1:
            return xy.copy()
        self._pending_xy = np.concatenate([self._pending_xy, xy])
        self._pending_valid = np.concatenate([self._pending_valid, valid])
        hits = np.flatnonzero(self._pending_valid)
        if hits.size:
            last = int(hits[-1]) + 1
            self._append_filled(_fill_from_next_valid(self._pending_xy[:last],
                                                      self._pending_valid[:last]))
            self._pending_xy = self._pending_xy[last:]
            self._pending_valid = self._pending_valid[last:]
        return self._emit(self._n_filled - self._right, clamp_end=False)

    def flush(self) -> np.ndarray:
        """The remaining rows, at the end of the run (trailing invalid rows filled from the last
        valid one; a run with no valid row at all is returned unfiltered, as median_filter does)."""
        if self.size <= 1:
            return np.zeros((0, 2))
        if self._n_filled == 0:  # never a valid row
            out, self._pending_xy = self._pending_xy, np.zeros((0, 2))
            self._emitted += len(out)
            return out
        if len(self._pending_xy):
            tail = np.repeat(self._filled[-1:], len(self._pending_xy), axis=0)
            self._append_filled(tail)
            self._pending_xy = np.zeros((0, 2))
            self._pending_valid = np.zeros(0, bool)
        return self._emit(self._n_filled, clamp_end=True)

    def _append_filled(self, rows: np.ndarray) -> None:
        self._filled = np.concatenate([self._filled, rows])
        self._n_filled += len(rows)

    def _emit(self, stop: int, *, clamp_end: bool) -> np.ndarray:
        """Filtered rows ``self._emitted`` … ``stop`` − 1 (windows clamped at 0, and at the last
        row when ``clamp_end``), then drop the filled rows no later window needs."""
        if stop <= self._emitted:
            return np.zeros((0, 2))
        per_slice = max(1, MEDIAN_WINDOW_VALUES // self.size)  # windows held at once: bounded
        out = np.concatenate([self._medians(np.arange(k, min(k + per_slice, stop)), clamp_end)
                              for k in range(self._emitted, stop, per_slice)])
        self._emitted = stop
        keep_from = max(0, stop - self._left)
        self._filled = self._filled[keep_from - self._base :]
        self._base = keep_from
        return out

    def _medians(self, rows: np.ndarray, clamp_end: bool) -> np.ndarray:
        """The filtered values of ``rows`` (each its window's rank size//2, as scipy's)."""
        window = rows[:, None] + np.arange(-self._left, self._right + 1)
        window = np.clip(window, 0, self._n_filled - 1 if clamp_end else None)
        values = self._filled[window - self._base]  # (k, size, 2)
        rank = self.size // 2  # the element scipy's sort puts there; a copy, not a view
        return np.partition(values, rank, axis=1)[:, rank].copy()  # that keeps the slice


def _fill_from_next_valid(xy: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """Each invalid row replaced by the next valid row (the last row must be valid)."""
    idx = np.flatnonzero(valid)
    nxt = idx[np.searchsorted(idx, np.arange(len(xy)))]
    return xy[nxt]


class StreamingDeconvolution:
    """The exact inverse of a first-order detector response (time constant ``tau_ns``), applied
    to the slot stream block by block with the filter state carried between blocks.

    A detector of response τ·y' = u − y turns the charge X_n of slot n (length T) into

        Y_n = X_n + (y_n − X_n/T)·τ·(1 − e^(−T/τ))       (y_n: output rate at the slot's start)

    so each slot leaks into the next; ``first_order_inverse`` (the inverse of
    bench.pmt.stages.FirstOrderLowPass, the same equations) recovers X. The controller knows
    only its configured timing, so every slot is ``period_ns`` long and back to back. The first
    slot, and the first after a break in the slot indices (a lost slot, whose charge is
    unknown), restarts the inverse with the detector settled at that slot's rate, as at the
    start of a run. With no break, the concatenated outputs of ``push`` equal
    ``first_order_inverse`` over the whole run bit for bit.
    """

    def __init__(self, tau_ns: float, period_ns: int):
        if not np.isfinite(tau_ns) or tau_ns <= 0:
            raise ValueError(f"detector_tau_ns must be a number > 0, got {tau_ns!r}")
        self.tau_ns, self.period_ns = float(tau_ns), int(period_ns)
        self._y: float | None = None  # output rate at the start of slot self._next_n
        self._next_n: int | None = None

    def push(self, values: np.ndarray, slot_n: np.ndarray) -> np.ndarray:
        """Deconvolved charges of consecutive slots ``slot_n`` (int64 indices, oldest first)."""
        x = np.asarray(values, dtype=np.float64)
        n = np.asarray(slot_n, dtype=np.int64)
        out = np.empty_like(x)
        cuts = np.concatenate([[0], np.flatnonzero(np.diff(n) != 1) + 1, [len(n)]])
        for s, e in zip(cuts[:-1], cuts[1:], strict=False):
            if e <= s:
                continue
            y0 = self._y if self._next_n is not None and n[s] == self._next_n else None
            lengths = np.full(e - s, self.period_ns, dtype=np.int64)
            out[s:e], self._y = first_order_inverse(x[s:e], lengths, self.tau_ns, y0)
            self._next_n = int(n[e - 1]) + 1
        return out


def first_order_inverse(values, slot_ns, tau_ns: float, y0: float | None = None
                        ) -> tuple[np.ndarray, float | None]:
    """(X, y_end): the slot charges X_n that gave the first-order outputs Y_n (the inverse of
    the bench's ``FirstOrderLowPass.apply``), and the output rate y after the last slot's gap.

    From Y_n = u_n·T_n + (y_n − u_n)·τ·(1 − a_n), with L_n = τ·(1 − a_n):

        u_n = (Y_n − y_n·L_n) / (T_n − L_n),   X_n = u_n·T_n,
        y_{n+1} = (u_n + (y_n − u_n)·a_n) · exp(−g_n/τ)

    ``y0`` is the output rate at the first slot's start; None means settled at that slot's own
    rate (y_0 = Y_0/T_0, as ``apply`` starts). Feeding y_end back as the next call's ``y0``
    makes block-wise calls equal one call over the whole run, bit for bit.
    """
    yv = np.asarray(values, dtype=np.float64)
    t = slot_lengths_ns(slot_ns).astype(np.float64)
    if len(yv) == 0:
        return yv.copy(), y0
    r = t / tau_ns
    a, keep = np.exp(-r), np.exp(-slot_gaps_ns(slot_ns) / tau_ns)
    leak = t * _held_fraction(r)  # τ·(1 − a), as the bench's forward stage forms it
    out = np.empty_like(yv)
    y = yv[0] / t[0] if y0 is None else float(y0)
    for n in range(len(yv)):  # a linear recurrence: sequential by nature, O(n)
        u = (yv[n] - y * leak[n]) / (t[n] - leak[n])
        out[n] = u * t[n]
        y = (u + (y - u) * a[n]) * keep[n]
    return out, float(y)


def _held_fraction(r: np.ndarray) -> np.ndarray:
    """(1 − e^(−r))/r, 1 at r = 0 (bench.pmt.stages' equation, which the controller may not
    import): τ·(1 − a)/T without 1 − a rounding to 0 for τ ≫ T."""
    r = np.asarray(r, dtype=np.float64)
    safe = np.where(r > 0, r, 1.0)
    return np.where(r > 0, -np.expm1(-safe) / safe, 1.0)
