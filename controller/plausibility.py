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
    8     unresolved     the object is below the dithering's resolution: the error the
                         dithered S2 and S3 planes (``fourier``, ``fourier2``: fringes) alone
                         give its centroid (standard deviation, either axis) exceeds
                         RESOLUTION_PX (below: "The dithering's resolution")

The first that applies is recorded. Four of them are physical bounds, not tuned thresholds;
their derivations are in docs/validity.md.

Notes
-----
The moment field. The patterns cover the field's mirrors only, so a centroid of any light
they see lies in [0.5, N + 0.5] px on both axes (``in_field``).

The scene's light. With ℓ_s the mean light in the field slot s saw (exact ns overlaps of the
frames the controller uploaded), b the frame boundaries inside the pass's window and ΔL the
largest change between consecutive lit frames, the pass saw light appear or vanish when
(``SceneLight.changed``)

    max_s ℓ_s − min_s ℓ_s > b·ΔL + max_s ℓ_s/(N + 0.5)

The dark level. The pass's m00 reading R = Σ_s w_s·I_s is light in the field only if
(``DarkLevel``; Bernstein's bound on gamma-multiplied Poisson counts)

    R − Σ_s w_s·μ_s > t,   t = b·L + sqrt((b·L)² + 2·v·L) + ρ,
    v = (Σ_s |w_s|·σ_s)², b = max_s |w_s|·c_s, ρ = Σ_s |w_s|·ρ_s,
    L = ln(LONGEST_RUN_PASSES / FALSE_VALID_PER_RUN)

The dithering's resolution. Floyd–Steinberg's error on <f, pattern> sums by parts to
Σ_i q_i·g_i, g_i = Σ_j c_ij·(f_j − f_i), |q_i| <= ½: a frame is resolved outright when
N·½·Σ|g_i|/Σf_i <= RESOLUTION_PX (``edge_sum``); else its error is the RMS of N·<f_t, e>/Σf over
a lattice of placements t of its lit box against the planes' own error e = b − w
(``placed_error_px``, ``dither_resolution``: a coarse lattice first, ``SCREEN_PX``). A pass
takes its frames' errors weighted by light and overlap, and is ``unresolved`` above
RESOLUTION_PX on either axis. Fringes (``fourier``, ``fourier2``; ``fringe_resolution``): the
dithering moves wave k's G_k = Σ f·e^{iθ_k} by δG_k = Σ_a <f, e_a> (e_a the readings' errors,
contracts.patterns.strategies ``centroid_resolution_model``), its phase by δθ_k = |δG_k|/|G_k|
(|G_k| the frame's own, exact), and the position, the phases' least squares weighted by |G_k|²,
by σ_i² = (N/2π)²·Σ_k (M·w_k)_i²·|G_k|²·|δG_k|², M = (Σ_k |G_k|²·w_k·w_kᵀ)⁻¹, with |δG_k|²
the mean over the same lattice (``FringeSigma``; docs/validity.md).
"""

from __future__ import annotations

import functools
import math
import threading
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np
from dmdbench.contracts.geometry import GRID_N, SUPER
from dmdbench.contracts.limits import MAX_RUN_SAMPLES
from dmdbench.contracts.timeline import Clock, overlap_weights
from dmdbench.sequences.measure import THREADS
from scipy import sparse

VALID, NOT_FINITE, NO_LIGHT, SATURATED, LIGHT_CHANGED, OUTSIDE_FIELD = range(6)
WEAK_FRINGE, PHASE_WRAP, UNRESOLVED = 6, 7, 8
REASONS = {VALID: "valid", NOT_FINITE: "not finite", NO_LIGHT: "no light",
           SATURATED: "saturated", LIGHT_CHANGED: "light changed",
           OUTSIDE_FIELD: "outside field", WEAK_FRINGE: "weak fringe",
           PHASE_WRAP: "phase wrap", UNRESOLVED: "unresolved"}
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
    resolution: np.ndarray | None = None  # (F, 2) dither_resolution, None: not known

    @classmethod
    def of(cls, per_frame, frame_period_ns: int, resolution=None) -> SceneLight:
        light = np.asarray(per_frame, dtype=np.float64).reshape(-1)
        lit = light > 0
        both = lit[1:] & lit[:-1]
        steps = np.abs(np.diff(light))[both]
        res = None if resolution is None else np.asarray(resolution, np.float64).reshape(-1, 2)
        if res is not None and len(res) != len(light):
            raise ValueError(f"resolution has {len(res)} frames, the light {len(light)}")
        return cls(light, int(frame_period_ns), float(steps.max()) if steps.size else 0.0,
                   res)

    def dither_sigma(self, start_ns: np.ndarray, end_ns: np.ndarray) -> np.ndarray:
        """(k, 2) the dithering's RMS error on x and y (px) of each pass's centroid: its
        frames' (``resolution``) weighted by their light times their overlap with the pass's
        window [start of its first slot, end of its last) (k, P) (errors added as if fully
        correlated); 0 where the window saw no light or the resolution is not known."""
        s = np.asarray(start_ns, dtype=np.int64)
        e = np.asarray(end_ns, dtype=np.int64)
        if self.resolution is None or s.size == 0:
            return np.zeros((len(s), 2))
        w = overlap_weights(s[:, 0], e[:, -1], Clock(self.frame_period_ns),
                            len(self.per_frame))
        light = w @ self.per_frame
        error = w @ (self.per_frame[:, None] * self.resolution)
        return error / np.where(light > 0, light, np.inf)[:, None]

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
            changed: np.ndarray, xy: np.ndarray, unresolved: np.ndarray | None = None
            ) -> np.ndarray:
    """(m,) uint8 reason codes: the first that applies of not finite, no light (``lit``
    False), saturated, light changed, unresolved (None: not known, none), outside field
    (a one-mirror object's centroid can fall outside it: unresolved says why); VALID
    otherwise."""
    finite = np.asarray(finite, bool)
    unresolved = (np.zeros(len(finite), bool) if unresolved is None
                  else np.asarray(unresolved, bool))
    return np.select([~finite, ~np.asarray(lit, bool), np.asarray(saturated, bool),
                      np.asarray(changed, bool), unresolved, ~in_field(xy)],
                     [NOT_FINITE, NO_LIGHT, SATURATED, LIGHT_CHANGED, UNRESOLVED,
                      OUTSIDE_FIELD], VALID).astype(np.uint8)


RESOLUTION_PX = 1.0
"""The most dithering error (RMS, each axis, moment-grid px) a valid centroid may carry (the
module docstring, "The dithering's resolution")."""
FLOYD_STEINBERG = ((0, 1, 7 / 16), (1, -1, 3 / 16), (1, 0, 5 / 16), (1, 1, 1 / 16))
"""(row step, column step, weight) of Floyd–Steinberg's kernel, as contracts.patterns.moments
diffuses S1–S3's errors."""
PLACEMENTS = 32
"""The placements per axis (32 × 32 at most) over which a frame's dithering error is taken."""


def edge_sum(light: np.ndarray, kernel=FLOYD_STEINBERG) -> float:
    """Σ_i |g_i|, g_i = Σ_j c_ij·(f_j − f_i), of ``light`` (2-D, everything beyond it dark)
    under an error-diffusion ``kernel``: with |q_i| <= ½ the dithering error of <f, pattern>,
    Σ q_i·g_i, is at most half of it (the module docstring)."""
    return float(edge_sums(np.asarray(light, dtype=np.float64)[None], kernel)[0])


def edge_sums(light: np.ndarray, kernel=FLOYD_STEINBERG) -> np.ndarray:
    """(n,) ``edge_sum`` of each of the n crops of ``light`` (n, h, w)."""
    f = np.asarray(light)
    n, h, w = f.shape
    # uint8 levels under a kernel of sixteenths (Floyd–Steinberg's): 16·g in int16, exact
    # (|16·g| <= 255·32 while the sixteenths' sizes add up to 16 at most), and the same sums
    # as in float64 (multiples of 1/16), with an eighth of the memory
    sixteenths = [16 * weight for _, _, weight in kernel]
    exact = (f.dtype == np.uint8 and all(float(v).is_integer() for v in sixteenths)
             and sum(abs(v) for v in sixteenths) <= 16)
    dtype, scale = (np.int16, 16) if exact else (np.float64, 1)
    weights = [int(v) for v in sixteenths] if exact else [weight for _, _, weight in kernel]
    reach = max(max(abs(dr), abs(dc)) for dr, dc, _ in kernel)
    padded = np.zeros((n, h + 4 * reach, w + 4 * reach), dtype)
    padded[:, 2 * reach:2 * reach + h, 2 * reach:2 * reach + w] = f
    rows, cols = h + 2 * reach, w + 2 * reach  # every i with a g_i ≠ 0
    core = padded[:, reach:reach + rows, reach:reach + cols]

    def shifted(dr: int, dc: int) -> np.ndarray:
        return padded[:, reach + dr:reach + dr + rows, reach + dc:reach + dc + cols]

    if exact:  # integers: 16·g = Σ_j 16c_j·f_j − (Σ_j 16c_j)·f_i, the same sums, in place
        g = np.multiply(core, -sum(weights), dtype=dtype)
        term = np.empty_like(g)
        for (dr, dc, _), weight in zip(kernel, weights, strict=True):
            g += np.multiply(shifted(dr, dc), weight, out=term)
        return np.abs(g, out=g).reshape(n, -1).sum(axis=1, dtype=np.int64) / scale
    g = np.zeros((n, rows, cols), dtype)
    for (dr, dc, _), weight in zip(kernel, weights, strict=True):
        g += weight * (shifted(dr, dc) - core)
    return np.abs(g).reshape(n, -1).sum(axis=1, dtype=np.float64)


def placed_error_px(crop: np.ndarray, prefix: np.ndarray, n: int = GRID_N) -> np.ndarray:
    """(2,) the RMS centroid error (px) the dithering gives the light ``crop`` (h, w) over up
    to PLACEMENTS² placements on the field (a lattice spanning every position it fits):
    N·sqrt(mean_t <f_t, e>²)/Σf, e = b − w of S2 and S3 on the field, from ``prefix``
    (2, rows, cols + 1), e's sums along each row (``error_prefix``), so a crop costs one look-up
    per run of equal levels in its rows and placement. Not where the object is: what the
    encoding does to its shape. (One crop; ``PlacedErrors`` measures many faster.)"""
    return PlacedErrors(prefix).px(crop, n=n)


SCREEN_PLACEMENTS = 8
"""The coarse lattice (8 × 8 placements) that screens a frame before the full one."""
SCREEN_PX = RESOLUTION_PX / 2
"""A frame whose coarse estimate is within this on both axes keeps it (``dither_resolution``):
over disks, rectangles, lines and random blobs the coarse estimate was at least 0.49 of the
full one (tests/controller/test_resolution_validity.py), so such a frame is resolved on the
full lattice too."""
RUN_MIRRORS = 1 << 22
"""The most mirrors (4 Mi, 32 MiB as float64) whose runs PlacedErrors.rms_many finds at once."""
RUN_LOOKUPS = 1 << 21
"""The most look-ups (2 Mi, 16 MiB of indices) PlacedErrors.rms_many gathers at once."""
SPARSE_SHARE = 1 / 16
"""PlacedErrors.coarse_rms multiplies the crops' level steps as a sparse matrix when at most
this share of them is non-zero (a binary shape's: its edges, a few per cent), as a dense one
otherwise."""
LATTICE_BYTES = 64 << 20
"""The most memory (64 MiB) PlacedErrors keeps for its by-width column lattices."""


class PlacedErrors:
    """``placed_error_px`` for many crops: the error's row sums at each crop width's lattice of
    columns are kept, laid out (axis, row, column offset, placement), so a crop's look-ups read
    whole placement rows at once (the same values as one crop's, to the bit). The prefix holds
    A error arrays (S2 and S3: 2, ``px``; a fringe encoding's readings: ``rms``)."""

    def __init__(self, prefix: np.ndarray):
        self.prefix = np.asarray(prefix, dtype=np.float64)
        self._columns: dict = {}
        self._by_place: np.ndarray | None = None
        self._lock = threading.Lock()  # the caches, for crops measured on threads

    def _lattice(self, h: int, w: int, placements: int) -> tuple[np.ndarray, np.ndarray]:
        return _lattice(self.prefix.shape[1], self.prefix.shape[2] - 1, h, w, placements)

    def _columns_at(self, w: int, c0: np.ndarray, placements: int) -> np.ndarray | None:
        """(A, rows, w + 1, len(c0)) the row sums at columns c0 + j, kept while they fit in
        LATTICE_BYTES (oldest dropped first); None for a width too wide to keep."""
        key = (w, placements)
        size = self.prefix.shape[0] * self.prefix.shape[1] * (w + 1) * len(c0) * 8
        if size > LATTICE_BYTES:
            return None
        with self._lock:
            got = self._columns.get(key)
            if got is None:
                while self._columns and size + sum(a.nbytes for a in self._columns.values()) \
                        > LATTICE_BYTES:
                    self._columns.pop(next(iter(self._columns)))
                got = np.ascontiguousarray(
                    self.prefix[:, :, np.arange(w + 1)[:, None] + c0[None, :]])
                self._columns[key] = got
            return got

    def px(self, crop: np.ndarray, placements: int = PLACEMENTS, n: int = GRID_N) -> np.ndarray:
        """(2,) the RMS centroid error (px) of ``crop`` over up to placements² placements."""
        f = np.asarray(crop, dtype=np.float64)
        return n * self.rms(f, placements) / f.sum()

    def rms(self, crop: np.ndarray, placements: int = PLACEMENTS) -> np.ndarray:
        """(A,) sqrt(mean_t <f_t, e_a>²) of ``crop`` for each of the A error arrays, over up
        to placements² placements (``px`` before its scale N/Σf)."""
        f = np.asarray(crop, dtype=np.float64)
        h, w = f.shape
        r0, c0 = self._lattice(h, w, placements)
        run_row, start, stop, level = _level_runs(f)
        columns = self._columns_at(w, c0, placements)
        at = r0[:, None] + run_row[None, :]  # (A, runs): each placement row's rows
        out = np.empty(self.prefix.shape[0])
        for axis in range(len(out)):
            if columns is None:  # gathered one placement at a time: (A·B, runs)
                width = self.prefix.shape[2]
                base = ((r0[:, None] * width + c0[None, :]).reshape(-1, 1)
                        + (run_row * width)[None, :])
                flat = self.prefix[axis].reshape(-1)
                spans = flat.take(base + stop) - flat.take(base + start)
            else:  # (A, runs, B) read a placement row at a time, then as (A·B, runs)
                q = columns[axis].reshape(-1, len(c0))  # (rows·(w + 1), B)
                row = (at * (w + 1)).ravel()
                spans = (q.take(row + np.tile(stop, len(r0)), axis=0)
                         - q.take(row + np.tile(start, len(r0)), axis=0))
                spans = spans.reshape(len(r0), len(level), len(c0)).transpose(0, 2, 1)
                spans = np.ascontiguousarray(spans).reshape(-1, len(level))
            sums = spans @ level
            out[axis] = np.sqrt(np.mean(sums**2))
        return out

    def coarse_rms(self, crops: np.ndarray, placements: int = SCREEN_PLACEMENTS
                   ) -> np.ndarray:
        """(m, A) ``rms`` of each of the m crops (m, h, w) of one shape at once, on up to
        placements² placements: <f_t, e> = Σ_j P_j·(f_(j−1) − f_j) along each row (P the row
        sums, f beyond the crop 0) as one product of the crops' coefficients and the
        lattice's row sums (the same estimate as rms', not its bits)."""
        f = np.asarray(crops)
        m, h, w = f.shape
        r0, c0 = self._lattice(h, w, placements)
        # uint8 levels: their steps exact in int16 (an eighth of float64's memory)
        dtype = np.int16 if f.dtype == np.uint8 else np.float64
        coefficients = np.zeros((m, h, w + 1), dtype)
        coefficients[:, :, 1:] += f
        coefficients[:, :, :w] -= f
        coefficients = coefficients.reshape(m, -1)
        rows = r0[:, None, None, None] + np.arange(h)[None, :, None, None]
        cols = c0[None, None, None, :] + np.arange(w + 1)[None, None, :, None]
        a_count = self.prefix.shape[0]
        window = self.prefix[:, rows, cols]  # (axes, A, h, w + 1, B): every axis at once
        window = window.transpose(2, 3, 0, 1, 4).reshape(h * (w + 1), -1)
        if np.count_nonzero(coefficients) <= SPARSE_SHARE * coefficients.size:
            sums = _rows_as_csr(coefficients) @ window  # a shape's edges: few steps
        else:
            sums = coefficients.astype(np.float64, copy=False) @ window
        return np.sqrt(np.mean(sums.reshape(m, a_count, -1) ** 2, axis=2))


    def rms_many(self, crops: list[np.ndarray], placements: int = SCREEN_PLACEMENTS
                 ) -> np.ndarray:
        """(m, A) ``rms`` of each of the m crops (2-D, of any shapes), on up to placements²
        placements: the runs of equal levels of RUN_MIRRORS of the crops' mirrors found at
        once, then each run's two look-ups at every placement of its crop's lattice as one
        gather, RUN_LOOKUPS at a time (the same estimate as rms crop by crop, not its
        bits)."""
        out = np.zeros((len(crops), self.prefix.shape[0]))
        start = 0
        while start < len(crops):
            stop, held = start + 1, crops[start].size
            while stop < len(crops) and held + crops[stop].size <= RUN_MIRRORS:
                held += crops[stop].size
                stop += 1
            out[start:stop] = self._rms_of_runs(crops[start:stop], placements)
            start = stop
        return out

    def _interleaved(self) -> np.ndarray:
        """The error arrays' prefixes place by place, S2's and S3's as one complex value (a
        look-up reads both; the fringes' readings, A of them, in pairs, the last with 0)."""
        with self._lock:
            if self._by_place is None:
                a_count = self.prefix.shape[0]
                table = np.zeros((self.prefix[0].size, a_count + a_count % 2))
                table[:, :a_count] = self.prefix.reshape(a_count, -1).T
                self._by_place = table.view(np.complex128)
            return self._by_place

    def _rms_of_runs(self, crops: list[np.ndarray], placements: int) -> np.ndarray:
        """rms_many of a few crops at once."""
        m, (a_count, rows, width) = len(crops), self.prefix.shape
        shapes = np.array([c.shape for c in crops], np.int64).reshape(m, 2)
        w = shapes[:, 1]
        r0 = np.zeros((m, placements), np.int64)
        c0 = np.zeros((m, placements), np.int64)
        used = np.zeros((m, placements, placements), bool)
        for k, (hk, wk) in enumerate(shapes.tolist()):
            rk, ck = _lattice(rows, width - 1, hk, wk, placements)
            r0[k, :len(rk)], c0[k, :len(ck)] = rk, ck
            used[k, :len(rk), :len(ck)] = True
        # the crops' rows one after another, each closed by a 0, so a run ends with its row
        flat = np.zeros(int(np.sum(shapes[:, 0] * (w + 1))),
                        np.result_type(*(c.dtype for c in crops)))  # uint8: an eighth of it
        base = np.concatenate([[0], np.cumsum(shapes[:, 0] * (w + 1))])
        for k, c in enumerate(crops):
            flat[base[k]:base[k + 1]].reshape(c.shape[0], -1)[:, :-1] = c
        change = np.ones(len(flat), bool)
        change[1:] = flat[1:] != flat[:-1]
        at = np.flatnonzero(change)
        length = np.diff(np.append(at, len(flat)))
        lit = flat[at] != 0  # the closing 0s and the dark runs add nothing
        at, length = at[lit], length[lit]
        level = flat[at].astype(np.float64)
        crop = np.searchsorted(base, at, side="right") - 1
        row, col = np.divmod(at - base[crop], w[crop] + 1)
        pairs = a_count + a_count % 2
        sums = np.zeros((m, placements * placements * pairs))
        interleaved = self._interleaved()  # a look-up reads every array
        if interleaved.shape[1] == 1:
            interleaved = interleaved[:, 0]  # one pair: take's fast path
        step = max(1, RUN_LOOKUPS // placements**2)
        for s0 in range(0, len(crop), step):
            k, piece = crop[s0:s0 + step], slice(s0, s0 + step)
            # (runs, a, b): each run's first look-up, at its row of placement a, column b
            first = (((r0[k] + row[piece, None]) * width)[:, :, None]
                     + (c0[k] + col[piece, None])[:, None, :]).reshape(len(k), -1)
            spans = (interleaved.take(first + length[piece, None], axis=0)
                     - interleaved.take(first, axis=0)).view(np.float64).reshape(len(k), -1)
            # each crop's runs summed, weighted by their levels: one sparse product
            runs_of = sparse.csr_matrix((level[piece], (k, np.arange(len(k)))),
                                        shape=(m, len(k)))
            sums += runs_of @ spans
        sums = sums.reshape(m, placements, placements, pairs)[..., :a_count]
        sums = sums.transpose(0, 3, 1, 2)
        squares = (sums**2 * used[:, None]).reshape(m, a_count, -1).sum(axis=2)
        return np.sqrt(squares / used.reshape(m, -1).sum(axis=1)[:, None])


@functools.lru_cache(maxsize=256)
def _lattice(rows: int, cols: int, h: int, w: int, placements: int
             ) -> tuple[np.ndarray, np.ndarray]:
    """The placements' first rows and columns: up to ``placements`` each, spanning the field."""
    r0 = np.unique(np.linspace(0, rows - h, placements).round().astype(np.int64))
    c0 = np.unique(np.linspace(0, cols - w, placements).round().astype(np.int64))
    r0.flags.writeable = c0.flags.writeable = False
    return r0, c0


def _level_runs(f: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(row, start, stop, level) of every run of equal non-zero levels along the rows of f."""
    h, w = f.shape
    change = np.ones((h, w + 1), bool)  # run boundaries: where a row's level changes
    change[:, 1:w] = f[:, 1:] != f[:, :-1]
    at = np.flatnonzero(change)  # row-major: each row's boundaries, ending with column w
    row, col = at // (w + 1), at % (w + 1)
    first = col < w  # a run starts at every boundary but the row's last; it stops at the next
    run_row, start, stop = row[first], col[first], col[np.flatnonzero(first) + 1]
    level = f[run_row, start]
    keep = level != 0
    return run_row[keep], start[keep], stop[keep], level[keep]


def error_prefix(errors: np.ndarray) -> np.ndarray:
    """(2, rows, cols + 1) float64 the running sums of ``errors`` (2, rows, cols) along each
    row, from 0 (``placed_error_px``)."""
    e = np.asarray(errors, dtype=np.float64)
    return np.concatenate([np.zeros(e.shape[:2] + (1,)), np.cumsum(e, axis=2)], axis=2)


def dither_resolution(frames: np.ndarray, packing: str, bbox: np.ndarray,
                      errors: np.ndarray) -> np.ndarray:
    """(F, 2) each frame's dithering error on x and y (px, RMS; 0 where dark in the field):
    0 where the hard bound N·½·Σ|g|/Σf (``edge_sum``) is within RESOLUTION_PX (its error is
    then at most that, wherever it is); else the estimate on SCREEN_PLACEMENTS² placements
    where that is within SCREEN_PX, else ``placed_error_px`` of its lit box (frames of the
    same lit box measured once). ``errors`` (2, rows, cols) as placed_error_px's."""
    from dmdbench.sequences.measure import distinct_lit_crops

    placed = PlacedErrors(error_prefix(errors))
    index, values = distinct_lit_crops(frames, packing, bbox,
                                       measure=lambda crops: _crop_resolutions(crops, placed))
    out = np.zeros((len(bbox), 2))
    lit = index >= 0
    out[lit] = values[index[lit]]
    return out


def fringe_resolution(frames: np.ndarray, packing: str, bbox: np.ndarray, model
                      ) -> np.ndarray:
    """(F, 2) ``dither_resolution`` for an encoding whose centroid is the phases of dithered
    fringes (``model``: contracts.patterns.strategies.ResolutionModel): each frame's
    centroid error on x and y (px, RMS; 0 where dark in the field, or where the hard bound is
    within RESOLUTION_PX), from its waves' phase errors (``FringeSigma``), on the same lattice
    of placements and screens."""
    from dmdbench.sequences.measure import distinct_lit_crops

    placed, fringe = PlacedErrors(error_prefix(model.errors)), FringeSigma(model)
    index, values = distinct_lit_crops(
        frames, packing, bbox, measure=lambda crops: _crop_resolutions(crops, placed, fringe))
    out = np.zeros((len(bbox), 2))
    lit = index >= 0
    out[lit] = values[index[lit]]
    return out


class FringeSigma:
    """A fringe encoding's centroid error from its readings' errors (the module docstring):
    wave k's phase errs δθ_k = |δG_k|/|G_k|, |δG_k|² = Σ_(a in group k) <f, e_a>², and the
    position, the phases' least squares weighted by |G_k|² (``fourier``: one wave an axis,
    the same), errs σ_i² = (N/2π)²·Σ_k (M·w_k)_i²·|G_k|²·|δG_k|², M = (Σ_k |G_k|²·w_k·w_kᵀ)⁻¹.
    Where a wave's |G_k| is 0, σ is GRID_N (nothing known of the position)."""

    def __init__(self, model):
        self.waves = np.asarray(model.waves, dtype=np.float64)
        self.groups = tuple(tuple(g) for g in model.groups)
        self.bounds = np.asarray(model.bounds, dtype=np.float64)

    def moduli(self, crops: np.ndarray) -> np.ndarray:
        """(m, K) |G_k| = |Σ f·e^{iθ_k}| of each crop (m, h, w): exact, and the same wherever
        the crop lies (moving it turns G_k's phase only)."""
        f = np.asarray(crops, dtype=np.float64)
        _, h, w = f.shape
        out = np.empty((len(f), len(self.waves)))
        for k, (wx, wy) in enumerate(self.waves):
            across = np.exp(2j * np.pi * wx * np.arange(w) / (SUPER * GRID_N))
            down = np.exp(2j * np.pi * wy * np.arange(h) / (SUPER * GRID_N))
            out[:, k] = np.abs(np.einsum("mhw,h,w->m", f, down, across))
        return out

    def px(self, rms: np.ndarray, moduli: np.ndarray, n: int = GRID_N) -> np.ndarray:
        """(m, 2) σ on x and y (px) from the readings' RMS errors ``rms`` (m, A) and the
        crops' ``moduli`` (m, K)."""
        rms = np.asarray(rms, dtype=np.float64)
        moduli = np.asarray(moduli, dtype=np.float64)
        delta2 = np.stack([np.sum(rms[:, list(g)] ** 2, axis=1) for g in self.groups], axis=1)
        out = np.full((len(rms), 2), float(n))
        ok = np.all(moduli > 0, axis=1)
        if ok.any():
            g2 = moduli[ok] ** 2
            normal = np.einsum("mk,ka,kb->mab", g2, self.waves, self.waves)
            lever = np.einsum("mab,kb->mka", np.linalg.inv(normal), self.waves)  # (M·w_k)
            var = np.einsum("mka,mk,mk->ma", lever**2, g2, delta2[ok])
            out[ok] = np.minimum(n / (2 * np.pi) * np.sqrt(var), n)
        return out

    def bound(self, edge: np.ndarray, moduli: np.ndarray) -> np.ndarray:
        """(m, 2) the most σ can be, wherever the crop lies: |<f, e_a>| <= bounds_a·½·Σ|g|
        (``edge_sum``) in place of the RMS."""
        half = 0.5 * np.asarray(edge, dtype=np.float64)
        return self.px(half[:, None] * self.bounds[None, :], moduli)


BATCH_CROPS = 4096
"""The most crops of one shape measured together (``_crop_resolutions``)."""
BATCH_BYTES = 32 << 20
"""The most bytes (32 MiB) of one batch's coefficients, float64 (m, h, w + 1): fewer crops of
a large shape a batch."""


def _crop_resolutions(crops: list[np.ndarray], placed: PlacedErrors,
                      fringe: FringeSigma | None = None) -> np.ndarray:
    """(U, 2) each distinct lit box's dithering error, ``dither_resolution``'s three steps:
    the hard bound for a batch of crops of one shape at once (BATCH_CROPS, BATCH_BYTES); the
    coarse estimate as one matrix product for a batch with enough crops to pay for its
    lattice's reads, for the crops of every other batch together (PlacedErrors.rms_many); the
    full lattice crop by crop where the coarse estimate is over SCREEN_PX. The batches, then
    the pooled crops in THREADS parts, are measured on THREADS threads (their numpy and
    sparse products run without the interpreter's lock). ``fringe``: a fringe encoding's
    (``fringe_resolution``), None: S2 and S3's ratio to S1."""
    out = np.zeros((len(crops), 2))
    by_shape: dict = {}
    for i, crop in enumerate(crops):
        by_shape.setdefault(crop.shape, []).append(i)
    batches = []
    for ids in by_shape.values():
        h, w = crops[ids[0]].shape
        step = max(1, min(BATCH_CROPS, BATCH_BYTES // (8 * h * (w + 1))))
        batches += [np.asarray(ids[start:start + step]) for start in range(0, len(ids), step)]

    def screened(batch: np.ndarray) -> _Measured:
        """A batch's hard bound, and its coarse estimate kept where the product pays (what
        is left to pool returned)."""
        h, w = crops[batch[0]].shape
        f = np.stack([crops[i] for i in batch])  # uint8 (distinct_lit_crops)
        measured = _Measured(fringe).of_hard_screen(f, batch)
        if len(measured.ids) >= max(8, h * (w + 1) // 200):  # the lattice's reads pay
            rows = np.searchsorted(batch, measured.ids)
            measured.keep(out, placed.coarse_rms(f[rows]), crops, placed)
            return _Measured(fringe)
        return measured

    def pooled_part(part: _Measured) -> None:
        part.keep(out, placed.rms_many([crops[i] for i in part.ids]), crops, placed)

    with ThreadPoolExecutor(min(THREADS, max(1, len(batches))),
                            thread_name_prefix="resolution") as pool:
        pooled = _Measured(fringe)
        for measured in pool.map(screened, batches):
            pooled.join(measured)
        list(pool.map(pooled_part, pooled.parts(crops, THREADS)))
    return out


def _rows_as_csr(dense: np.ndarray) -> sparse.csr_matrix:
    """``dense`` (m, K) as a CSR matrix, its non-zero entries found in one pass over the flat
    array (csr_matrix(dense) finds them as (row, column) pairs: 1.7 times as long)."""
    m, k = dense.shape
    flat = dense.reshape(-1)
    at = np.flatnonzero(flat)
    return sparse.csr_matrix((flat[at], at % k, np.searchsorted(at, np.arange(m + 1) * k)),
                             shape=(m, k))


class _Measured:
    """Crops the hard bound leaves to be measured: their numbers (``ids``) and what turns
    their readings' RMS errors into px on x and y: their light (S2 and S3's ratio to S1:
    N·rms/Σf) or, for a fringe encoding, their waves' moduli (FringeSigma.px)."""

    def __init__(self, fringe: FringeSigma | None):
        self.fringe = fringe
        self.ids = np.zeros(0, np.int64)
        self.scale = np.zeros((0, 0 if fringe is None else len(fringe.waves)))

    def of_hard_screen(self, f: np.ndarray, batch: np.ndarray) -> _Measured:
        """The crops ``f`` (numbered ``batch``) whose hard bound is over RESOLUTION_PX."""
        edge = edge_sums(f)
        if self.fringe is None:
            total = f.reshape(len(f), -1).sum(axis=1, dtype=np.int64)
            over = GRID_N * 0.5 * edge / total > RESOLUTION_PX
            scale = total[:, None]
        else:
            scale = self.fringe.moduli(f)
            over = ~np.all(self.fringe.bound(edge, scale) <= RESOLUTION_PX, axis=1)
        self.ids, self.scale = batch[over], scale[over]
        return self

    def join(self, other: _Measured) -> None:
        if not len(other.ids):
            return
        self.ids = np.concatenate([self.ids, other.ids])
        self.scale = np.concatenate([self.scale, other.scale]) if len(self.scale) \
            else other.scale

    def parts(self, crops: list[np.ndarray], count: int) -> list[_Measured]:
        """These crops in up to ``count`` runs of about equal mirrors (none when empty)."""
        if not len(self.ids):
            return []
        mirrors = np.cumsum([crops[i].size for i in self.ids])
        cuts = np.searchsorted(mirrors, mirrors[-1] * np.arange(1, count) / count, "right")
        out = []
        for a, b in zip(np.r_[0, cuts], np.r_[cuts, len(self.ids)], strict=True):
            if a < b:
                part = _Measured(self.fringe)
                part.ids, part.scale = self.ids[a:b], self.scale[a:b]
                out.append(part)
        return out

    def px(self, rms: np.ndarray, rows) -> np.ndarray:
        if self.fringe is None:
            return GRID_N * rms / self.scale[rows]
        return self.fringe.px(rms, self.scale[rows])

    def keep(self, out: np.ndarray, coarse_rms: np.ndarray, crops: list[np.ndarray],
             placed: PlacedErrors) -> None:
        """out[ids]: the coarse estimate from ``coarse_rms``, or the full lattice's where it
        is over SCREEN_PX on either axis."""
        coarse = self.px(coarse_rms, slice(None))
        out[self.ids] = coarse
        for j in np.flatnonzero(~np.all(coarse <= SCREEN_PX, axis=1)):
            out[self.ids[j]] = self.px(placed.rms(crops[self.ids[j]])[None], [j])[0]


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
