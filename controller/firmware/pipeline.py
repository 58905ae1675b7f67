"""DSP of one block of whole triples: centroids, median filter (streamed), run-file rows, truth.

For triple j with S1 in slot n0_j and intensities (I1, I2, I3), with the PatternSet's scale:

    x_j = a2·(I2 − b2) / (a1·(I1 − b1)),   y_j = a3·(I3 − b3) / (a1·(I1 − b1))

(``controller.dsp.triple_centroids``; b the optional background; valid only where a1·(I1 − b1)
> min_m00 and no slot of the triple saturated). I are the triples' ``corrected`` values (the
detector deconvolved, when the controller is told its time constant); the run file keeps the
measured ones in ``intensities``. The filtered track is
``StreamingMedian(median)`` of (x, y), equal to the whole-run median filter.

The run-file rows ``/schedule`` [start_ns, end_ns, pattern_index] are the slots as they
happened: each slot's observed start, its end the next slot's observed start (the run's last
slot: start + the tracked period), pattern_index its place in the triple.

Truth is host-side bookkeeping, not device I/O: the true centroid averaged over the triple's
window [start of S1, end of S3) of those same rows, with exact ns overlaps of the projector
frames (``contracts.timeline.overlap_weights`` + ``time_average``), when the sequence carries it.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from dmdbench.contracts.geometry import GRID_N
from dmdbench.contracts.patterns.strategies import (
    CENTRE,
    FOURIER2_GAMMA,
    FOURIER2_ORDER,
    FOURIER2_WAVES,
)
from dmdbench.contracts.timeline import Clock, overlap_weights, time_average
from dmdbench.controller.dsp import (
    DualGain,
    StreamingMedian,
    central_from_origin,
    dual_centroids,
    fourier2_light,
    fourier2_moments,
    fourier2_motion,
    fourier_centroids,
    light_anisotropy,
    motion_anisotropy,
    orientation_of,
    pair_speeds,
    pass_times,
    second_moments,
    triple_centroids,
    wave_inverse,
)
from dmdbench.controller.firmware.schedule import SlotSchedule
from dmdbench.controller.firmware.triples import Triples
from dmdbench.controller.plausibility import (
    RESOLUTION_PX,
    SceneLight,
    fringe_reasons,
    reasons,
)


@dataclass
class BlockOutput:
    """Rows of one processed block, in run-file stream names (centroid_filtered lags)."""

    schedule: np.ndarray  # (3k, 3) int64
    intensities: np.ndarray  # (3k,) float64
    saturated: np.ndarray  # (3k,) bool
    centroid: np.ndarray  # (k, 2)
    valid: np.ndarray  # (k,)
    truth: np.ndarray  # (k, 2)
    centroid_filtered: np.ndarray  # (j, 2)
    corrected: np.ndarray | None = None  # (3k,) the intensities the centroids were made of
    stats: dict = field(default_factory=dict)
    orientation_deg: np.ndarray | None = None  # (k,) moments2 only: NaN where undefined
    axes_px: np.ndarray | None = None  # (k, 2) major, minor semi-axes; NaN where undefined
    orientation_valid: np.ndarray | None = None  # (k,)
    orientation_reason: np.ndarray | None = None  # (k,) controller.dsp.ORIENTATION_REASONS
    truth_orientation_deg: np.ndarray | None = None  # (k,) NaN where the sequence has none
    reason: np.ndarray | None = None  # (k,) uint8 controller.plausibility code, 0 where valid
    centroid_time_ns: np.ndarray | None = None  # (k,) int64 mid time of each pass's window:
    # (first slot's start + last slot's end) // 2, on the projector's time axis
    intensities_off: np.ndarray | None = None  # (Sk,) dual: the off-state detector's readings

    def __post_init__(self):
        if self.corrected is None:
            self.corrected = self.intensities

    def streams(self) -> dict[str, np.ndarray]:
        out = {k: getattr(self, k) for k in ("schedule", "intensities", "saturated",
                                             "centroid", "centroid_filtered", "valid", "truth")}
        for k in (*SECOND_ORDER_STREAMS, "reason", "centroid_time_ns", "intensities_off"):
            if getattr(self, k) is not None:
                out[k] = getattr(self, k)
        return out

    def __len__(self) -> int:
        return len(self.valid)


SECOND_ORDER_STREAMS = ("orientation_deg", "axes_px", "orientation_valid",
                        "truth_orientation_deg")


@dataclass
class TruthTable:
    """The sequence's per-frame true centroid on the projector's clock (no sequence: NaN), and
    its central second moments (var_x, var_y, cov) when the sequence carries them."""

    centroid_grid: np.ndarray | None
    frame_period_ns: int
    second_moments: np.ndarray | None = None

    def window_orientation(self, start_ns: np.ndarray, end_ns: np.ndarray,
                           centre: float) -> np.ndarray:
        """(k,) the long axis of the frames' time-averaged second moments over each window
        (the moments about (centre, centre) averaged, then taken about the mean centroid)."""
        if self.second_moments is None or self.centroid_grid is None or len(start_ns) == 0:
            return np.full(len(start_ns), np.nan)
        w = overlap_weights(start_ns, end_ns, Clock(self.frame_period_ns), len(self.centroid_grid))
        xy, cov = self.centroid_grid, self.second_moments
        d = xy - centre
        about = cov + np.stack([d[:, 0] ** 2, d[:, 1] ** 2, d[:, 0] * d[:, 1]], axis=1)
        return orientation_of(central_from_origin(time_average(xy, w),
                                                  time_average(about, w), centre))

    def window_average(self, start_ns: np.ndarray, end_ns: np.ndarray) -> np.ndarray:
        if self.centroid_grid is None or len(start_ns) == 0:
            return np.full((len(start_ns), 2), np.nan)
        w = overlap_weights(start_ns, end_ns, Clock(self.frame_period_ns), len(self.centroid_grid))
        return time_average(self.centroid_grid, w)


@dataclass(frozen=True)
class Reconstruction:
    """How the DSP makes a pass's readings into a centroid: the moments' scale (a_p), the
    median filter's length, the validity threshold on m00, the background to subtract, the
    encoding's (P, S) reconstruction (None: one slot per moment), the strategy (fourier
    decodes phases; the others are ratios), the centre of the second-order patterns
    (moments2, else None), the dithering's resolution scale (moments2 dithered) and the
    bench's dark level (controller.plausibility.DarkLevel, None: not known). The centroid's
    own resolution comes with the scene's light (SceneLight.resolution: the controller
    measures it for dithered centroid planes). ``dual_gain``: dual's off detector's gain g
    as calibrated (controller.firmware.calibration); None: estimated from the run's own
    passes as they come (controller.dsp.DualGain)."""

    scale: tuple
    median: int = 1
    min_m00: float = 0.0
    background: tuple | None = None
    combine: tuple | None = None
    strategy: str = "moments1"
    centre: float | None = None
    dither_px2: float = 0.0
    dark_level: object = None
    dual_gain: float | None = None


class BlockDSP:
    """Stateful across blocks only through the streaming median."""

    def __init__(self, schedule: SlotSchedule, truth: TruthTable, how: Reconstruction,
                 light: SceneLight | None = None):
        self.schedule, self.truth = schedule, truth
        self.strategy = str(how.strategy)  # fourier decodes phases; the others are ratios
        self.dark_level = how.dark_level  # controller.plausibility.DarkLevel or None: the noise
        self.light = light  # the scene's light in the field (None: not known, not checked)
        self.centre = how.centre  # moments2: the centre of the second-order patterns (else None)
        self.dither_px2 = float(how.dither_px2)  # moments2 dithered: the resolution's scale
        self.combine = None if how.combine is None else np.asarray(how.combine, dtype=np.float64)
        self.scale = np.asarray(how.scale, dtype=np.float64)
        self.min_m00, self.background = float(how.min_m00), how.background
        self.median = StreamingMedian(how.median)
        self.dual_gain = DualGain()  # dual: the off detector's gain, measured as the run goes
        self.times = (pass_times(self.combine) if self.centre is not None
                      and self.combine is not None and self.combine.shape[0] == 6 else None)
        self.last_passes = None  # moments2: the last two valid passes' (x, y, mid ns)
        self.calibrated_gain = how.dual_gain  # dual: g as calibrated before the run, or None

    def process(self, triples: Triples) -> BlockOutput:
        p = self.schedule.pattern_count
        readings, background = triples.corrected, self.background
        corrected = triples.corrected.ravel()
        if self.strategy == "dual":  # two channels: the pass's 2S readings, on then off
            slots = np.concatenate([triples.corrected, triples.off], axis=1)
            corrected = slots.ravel()
            readings, background = slots, None
        elif self.combine is not None:  # the pass's S slots → the P moments' readings
            if background is not None:
                readings = readings - np.asarray(background, dtype=np.float64)
            readings, background = readings @ self.combine.T, None
        fringe = f2 = None
        if self.strategy == "dual":
            cents = self._dual_centroids(readings)
        elif self.strategy == "fourier":
            fringe = fourier_centroids(np.asarray(readings) * self.scale, GRID_N,
                                       min_m00=self.min_m00)
            cents = fringe.centroids
        elif self.strategy == "fourier2":
            f2 = fourier2_moments(np.asarray(readings) * self.scale, GRID_N, FOURIER2_WAVES,
                                  FOURIER2_GAMMA, min_m00=self.min_m00)
            cents = f2.centroids
        else:
            cents = triple_centroids(readings, self.scale, min_m00=self.min_m00,
                                     background=background)
        k = len(triples.n0)
        reason = self._reasons(readings, cents, triples, k)
        if fringe is not None:
            reason = fringe_reasons(reason, cents.xy, fringe.modulus,
                                    self._fringe_sigma(triples.corrected))
        if f2 is not None:  # the weakest fringe; σ through the coarse phases' sums C·φ
            weakest = np.repeat(f2.modulus.min(axis=1, keepdims=True), 2, axis=1)
            sigma = self._fringe_sigma(triples.corrected).max(axis=1, keepdims=True)
            reason = fringe_reasons(reason, cents.xy, weakest, sigma * np.abs(
                wave_inverse(np.asarray(FOURIER2_WAVES, dtype=np.float64))).sum(axis=1))
        valid = reason == 0
        xy = np.where(valid[:, None], cents.xy, 0.0)
        rows = np.stack([triples.start_ns.ravel(), triples.end_ns.ravel(),
                         np.tile(np.arange(p, dtype=np.int64), k)], axis=1)
        truth = self.truth.window_average(triples.start_ns[:, 0], triples.end_ns[:, -1])
        out = BlockOutput(rows, triples.values.ravel(), triples.saturated.ravel(), xy, valid,
                          truth, self.median.push(xy, valid), corrected,
                          reason=reason,
                          centroid_time_ns=(triples.start_ns[:, 0] + triples.end_ns[:, -1]) // 2)
        if self.strategy == "dual":  # the run file keeps the off channel beside the on one
            out.intensities_off = np.asarray(triples.off, dtype=np.float64).ravel()
        if self.centre is not None and len(self.scale) == 6:
            moments = (np.asarray(readings, dtype=np.float64).reshape(-1, 6)
                       - (0.0 if background is None else np.asarray(background))) * self.scale
            bound = None
            if self.times is not None:
                slots = np.asarray(triples.corrected, dtype=np.float64)
                if self.background is not None:
                    slots = slots - np.asarray(self.background, dtype=np.float64)
                speed, accel = self._motion(cents.xy, valid, triples)
                speed = np.maximum(speed, pair_speeds(slots, self.combine, self.scale, cents,
                                                      self.centre))
                bound = motion_anisotropy(cents.xy, speed, accel, self.centre, self.times)
                if self.light is not None:
                    about = moments[:, 3:6] / np.where(cents.m00 > 0, cents.m00, 1.0)[:, None]
                    bound = bound + light_anisotropy(about, cents.xy,
                                                     self._light_change(triples), self.centre)
            sm = second_moments(moments, cents, self.centre, valid, self.dither_px2, bound)
            out.orientation_deg, out.axes_px = sm.orientation_deg, sm.axes_px
            out.orientation_valid = sm.orientation_valid
            out.orientation_reason = sm.orientation_reason
            out.truth_orientation_deg = self.truth.window_orientation(
                triples.start_ns[:, 0], triples.end_ns[:, -1], self.centre)
        if f2 is not None:
            self._fourier2_orientation(out, f2, valid, triples)
        return out

    def _fourier2_orientation(self, out: BlockOutput, f2, valid: np.ndarray,
                              triples: Triples) -> None:
        """``fourier2``'s second-order streams: the covariance from the fringes' moduli
        (controller.dsp.fourier2_moments) through ``second_moments``' guards, with the
        dithering's σ over the weakest fringe's visibility and the motion (and, where the
        scene's light is known, light) bound of controller.dsp.fourier2_motion."""
        cents = f2.centroids
        speed, accel = self._motion(cents.xy, valid, triples)
        slot = {plane: s for s, plane in enumerate(FOURIER2_ORDER)}
        middle = (len(FOURIER2_ORDER) - 1) / 2
        times = np.array([[slot[1 + 2 * j] - middle, slot[2 + 2 * j] - middle]
                          for j in range(3)])
        bound = fourier2_motion(speed, accel, FOURIER2_WAVES, times, GRID_N)
        if self.light is not None:
            bound = bound + fourier2_light(f2.visibility, self._fourier2_light_change(triples),
                                           FOURIER2_WAVES, GRID_N)
        vis = f2.visibility.min(axis=1)
        with np.errstate(divide="ignore"):
            dither = np.where(vis > 0, self.dither_px2 / vis, np.inf) if self.dither_px2 \
                else 0.0
        sm = second_moments(f2.about(CENTRE), cents, CENTRE, valid, dither, bound)
        out.orientation_deg, out.axes_px = sm.orientation_deg, sm.axes_px
        out.orientation_valid = sm.orientation_valid
        out.orientation_reason = sm.orientation_reason
        out.truth_orientation_deg = self.truth.window_orientation(
            triples.start_ns[:, 0], triples.end_ns[:, -1], CENTRE)

    def _fourier2_light_change(self, triples: Triples) -> np.ndarray:
        """(k, 3, 2) |ℓ/ℓ1 − 1| of each fringe's cos and sin slots (ℓ the field's light a
        slot saw, from DMD 1's frames and the slots' exact ns overlaps; ℓ1 S1's slot's); 0
        where S1 saw none."""
        s, e = np.asarray(triples.start_ns), np.asarray(triples.end_ns)
        if s.size == 0:
            return np.zeros((len(s), 3, 2))
        frames = self.light.per_frame
        w = overlap_weights(s.ravel(), e.ravel(), Clock(self.light.frame_period_ns),
                            len(frames))
        mean = (w @ frames / (e - s).ravel()).reshape(s.shape)
        slot = {plane: k for k, plane in enumerate(FOURIER2_ORDER)}
        s1 = mean[:, slot[0]]
        lit = s1 > 0
        cols = [[slot[1 + 2 * j], slot[2 + 2 * j]] for j in range(3)]
        ratio = mean[:, cols] / np.where(lit, s1, 1.0)[:, None, None]
        return np.where(lit[:, None, None], np.abs(ratio - 1.0), 0.0)

    def _motion(self, xy: np.ndarray, valid: np.ndarray, triples: Triples):
        """(k, 2) |v| px per slot and (k, 2) |a| px per slot² of each valid pass from its
        neighbours' centroids (0 for the others): the largest of the mean speeds from the
        previous valid pass (this block's or the last blocks') and to the next valid pass of
        this block, and the largest of the second differences centred on the pass, ending on it
        and starting on it, each in the pass's own slot pitch. A pass without the neighbours
        a difference needs gets 0 from it."""
        k = len(valid)
        speed, accel = np.zeros((k, 2)), np.zeros((k, 2))
        mid = (triples.start_ns[:, 0] + triples.end_ns[:, -1]) / 2.0
        pitch = (triples.end_ns[:, -1] - triples.start_ns[:, 0]) / triples.start_ns.shape[1]
        idx = np.flatnonzero(valid)
        if len(idx) == 0:
            return speed, accel
        pts = np.column_stack([xy[idx], mid[idx]])
        if self.last_passes is not None:
            pts = np.vstack([self.last_passes, pts])
        self.last_passes = pts[-2:].copy()
        lead = len(pts) - len(idx)  # the last blocks' passes that lead (0, 1 or 2)
        n = len(pts)
        pad = np.zeros((2, 2))
        rate = np.diff(pts[:, :2], axis=0) / np.diff(pts[:, 2])[:, None]  # (n − 1, 2) px/ns
        rate_p = np.vstack([pad[:1], rate, pad[:1]])  # rate_p[j]: into point j; [j + 1]: out
        mids = (pts[2:, 2] - pts[:-2, 2]) / 2
        second = np.diff(rate, axis=0) / mids[:, None] if n > 2 else np.zeros((0, 2))
        second_p = np.vstack([pad, second, pad])  # second_p[j + 1]: centred on point j
        at = np.arange(lead, n)
        speed[idx] = np.maximum(np.abs(rate_p[at]), np.abs(rate_p[at + 1])) * pitch[idx, None]
        acc = np.maximum.reduce([np.abs(second_p[at]), np.abs(second_p[at + 1]),
                                 np.abs(second_p[at + 2])])
        accel[idx] = acc * (pitch[idx] ** 2)[:, None]
        return speed, accel

    def _light_change(self, triples: Triples) -> np.ndarray:
        """(k, 5) |ℓ/ℓ1 − 1| of S2's slot, S3's, and the a20, a02 and cross pairs' mean (the
        combine rows' slots: m10, m01, a20, a02, and a11's positive weights), ℓ the field's
        light a slot saw (DMD 1's frames, the slots' exact ns overlaps), ℓ1 S1's slot's; 0
        where S1 saw none (controller.dsp.light_anisotropy)."""
        s, e = np.asarray(triples.start_ns), np.asarray(triples.end_ns)
        if s.size == 0:
            return np.zeros((len(s), 5))
        frames = self.light.per_frame
        w = overlap_weights(s.ravel(), e.ravel(), Clock(self.light.frame_period_ns),
                            len(frames))
        mean = (w @ frames / (e - s).ravel()).reshape(s.shape)
        rows = np.clip(self.combine[1:6], 0.0, None)  # a11's S6 pair: its positive weights
        rows = rows / rows.sum(axis=1, keepdims=True)
        s1 = mean[:, int(np.argmax(self.combine[0]))]  # the slot that reads S1
        lit = s1 > 0
        ratio = (mean @ rows.T) / np.where(lit, s1, 1.0)[:, None]
        return np.where(lit[:, None], np.abs(ratio - 1.0), 0.0)

    def _dual_centroids(self, slots: np.ndarray):
        """``dual``: the background (2S values, on then off) subtracted, the off detector's
        gain g as calibrated (else updated from this block's passes: controller.dsp.DualGain),
        then each slot's own S1 (controller.dsp.dual_centroids)."""
        values = np.asarray(slots, dtype=np.float64)
        if self.background is not None:
            values = values - np.asarray(self.background, dtype=np.float64)
        s = values.shape[1] // 2
        on, off = values[:, :s], values[:, s:]
        gain = self.dual_gain.update(on, off)
        if self.calibrated_gain is not None:
            gain = float(self.calibrated_gain)
        tops = 0.5 / self.combine[0, :s]
        return dual_centroids(on, off, self.scale, tops, gain, min_m00=self.min_m00)

    def _fringe_sigma(self, slots: np.ndarray) -> np.ndarray:
        """(k, 2) ``fourier`` (``fourier2``: (k, 3)): the standard deviation of each fringe's
        components (the larger of Re C and Im C) from the dark level's spread per slot and the
        light's shot noise (c_s per count: variance c_s·(I_s − μ_s)); 0 where the dark level
        is not known."""
        values = np.asarray(slots, dtype=np.float64).reshape(-1, self.combine.shape[1])
        if self.dark_level is None:
            return np.zeros((len(values), 2))
        level = self.dark_level
        light = np.clip(values - np.asarray(level.mean), 0.0, None)
        variance = np.asarray(level.std) ** 2 + np.asarray(level.count) * light
        rows = (self.combine[1:] * self.scale[1:, None]) ** 2  # Re C_x, Im C_x, Re C_y, Im C_y
        sigma = np.sqrt(variance @ rows.T)
        return np.maximum(sigma[:, 0::2], sigma[:, 1::2])

    def _reasons(self, readings, cents, triples: Triples, k: int) -> np.ndarray:
        """(k,) the controller.plausibility code of each pass of the block."""
        values = np.asarray(readings, dtype=np.float64)
        finite = np.all(np.isfinite(values.reshape(k, values.size // k if k else 0)), axis=1)
        changed = (np.zeros(k, bool) if self.light is None
                   else self.light.changed(triples.start_ns, triples.end_ns))
        lit = (cents.valid if self.light is None  # and DMD 1 lights the field in the pass
               else cents.valid & ~self.light.dark(triples.start_ns, triples.end_ns))
        unresolved = None
        if self.light is not None and self.light.resolution is not None:
            sigma = self.light.dither_sigma(triples.start_ns, triples.end_ns)
            unresolved = (sigma > RESOLUTION_PX).any(axis=1)
        return reasons(finite, lit, triples.saturated.any(axis=1), changed, cents.xy,
                       unresolved)

    def flush(self) -> BlockOutput:
        """The filtered rows still held back by the median's window, at the end of the run."""
        return BlockOutput(np.zeros((0, 3), np.int64), np.zeros(0), np.zeros(0, bool),
                           np.zeros((0, 2)), np.zeros(0, bool), np.zeros((0, 2)),
                           self.median.flush())
