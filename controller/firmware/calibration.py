"""``dual``'s gain calibration: the off detector's gain against the on one, from two short
runs over the scene before the acquisition (DMD 2's field all on, then all off, on the run's
own timing). Why it works, its precision as measured and what it leaves: docs/calibration.md,
"dual's gain calibration".

Notes
-----
``dual`` reads each slot twice: A = <f, w> + b on DMD 2's on-state path and
B = g·<f, top − w> + b' on its off-state path (contracts.patterns.strategies); its centroid
x = N·A/(A + B/g) needs g. The two runs read

    all on:   A_on  = F + b,         B_on  = b'            (no light on the off path)
    all off:  A_off = b + ε·F,       B_off = g·(1 − ε)·F + b'

(F the field's light, the scene's and DMD 1's leakage alike: light that goes through DMD 2;
ε DMD 2's leakage into its on path, 1/contrast), so over every whole pass of each run

    g = (mean B_off − mean B_on) / (mean A_on − mean A_off)

Its standard error, from the paired differences d_i = B_off,i − g·A_on,i and
d'_i = B_on,i − g·A_off,i (s² from batch means of consecutive slots):

    σ_g² = (s²(d) + s²(d'))/(n·F²)

With g ≈ 1, lit readings (A_on, B_off) of variance v_lit and background readings (A_off, B_on)
of variance v_dark, (σ_g/g)² ≈ 2·(v_lit + v_dark)/(n·F²) (``calibration_slots_needed``); in
photoelectrons v_lit ≈ F_PMT·(F + b), v_dark ≈ F_PMT·b (shot and gain noise, excess noise
factor F_PMT).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from dmdbench.contracts import geometry as geo

LIGHT_SIGMAS = 5.0
"""A calibration run's light must stand this many standard errors above its background, or the
channel is said to have no light (a detector unplugged, a path blocked)."""


@dataclass(frozen=True)
class DualCalibration:
    """The off detector's gain g relative to the on one, with its standard error, and what
    the runs measured (in the detectors' units, per slot)."""

    gain: float
    gain_std: float  # standard error of g (the module docstring's formula)
    on_light: float  # mean A_on − mean A_off: the field's light on the on detector, a slot
    off_light: float  # mean B_off − mean B_on: the same light on the off detector
    on_background: float  # mean A_off: the on detector's reading with DMD 2 all off
    off_background: float  # mean B_on: the off detector's reading with DMD 2 all on
    slots: int  # slots of each run used (the smaller of the two)

    @property
    def relative_std(self) -> float:
        """σ_g / g."""
        return self.gain_std / self.gain

    def bias_px(self, u: float = 0.5, n: int = geo.GRID_N) -> float:
        """The centroid offset one σ_g gives at u = x/N: N·u·(1 − u)·σ_g/g (64·σ_g/g mid-field
        on the 256-px grid)."""
        return n * u * (1.0 - u) * self.relative_std

    def as_dict(self) -> dict:
        return {"gain": self.gain, "gain_std": self.gain_std, "on_light": self.on_light,
                "off_light": self.off_light, "on_background": self.on_background,
                "off_background": self.off_background, "slots": self.slots}


OFF_MARK = (0, 0)
"""The one mirror the all-off planes show at their top: outside the field (columns 0-127 are
not the moment field's), so it sends no field light to either path, and it tells the plane's
top to a pattern DMD that reads it from the plane's largest weight (the emulated bench's off
path is top·field − on: an all-zero plane would send it nothing)."""


def calibration_planes(planes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(all on, all off): ``planes``' shape and dtype, the field's mirrors of each plane at that
    plane's top (its largest weight, 1 when binary), and the field's mirrors all 0 with the
    mirror ``OFF_MARK`` outside it at the top. Outside the field both are 0, as the patterns
    are, but for that one mirror. As many planes as the strategy's, shown by its program (a
    bench that shows each plane once a pass, as the emulated one with effects, runs them)."""
    planes = np.asarray(planes)
    tops = planes.reshape(len(planes), -1).max(axis=1)
    on, off = np.zeros_like(planes), np.zeros_like(planes)
    for q, top in enumerate(tops):
        on[q][geo.FIELD] = top
        off[q][OFF_MARK] = top
    return on, off


def calibration_slots_needed(relative_std: float, light: float, lit_variance: float,
                             dark_variance: float) -> int:
    """Slots a run for σ_g/g = ``relative_std`` with g ≈ 1: ``light`` F a slot on each
    detector, ``lit_variance`` a lit reading's variance (A_on, B_off), ``dark_variance`` a
    background reading's (A_off, B_on), all in one unit: n = 2·(v_lit + v_dark)/(F²·δ²)."""
    if not relative_std > 0 or not light > 0:
        raise ValueError("relative_std and light must be > 0")
    return math.ceil(2.0 * (lit_variance + dark_variance) / (light * light * relative_std ** 2))


def dual_calibration(all_on: np.ndarray, all_off: np.ndarray) -> DualCalibration:
    """The calibration from the two runs' readings: (k, 2S) each, a pass's on readings then its
    off readings (as a two-channel run's ``corrected``), whole unsaturated passes only
    (controller.firmware.background.dark_triples).

    ValueError, naming the channel, when a detector saw no light: its light within
    ``LIGHT_SIGMAS`` standard errors of its background, or not finite."""
    runs = []
    for name, values in (("all on", all_on), ("all off", all_off)):
        v = np.asarray(values, dtype=np.float64)
        if v.ndim != 2 or v.shape[1] % 2 or v.shape[0] < 2:
            raise ValueError(f"the calibration run {name} gave {v.shape} readings: it needs "
                             "two passes or more of on and off readings")
        s = v.shape[1] // 2
        runs.append((v[:, :s].ravel(), v[:, s:].ravel()))
    (a_on, b_on), (a_off, b_off) = runs
    n = min(len(a_on), len(a_off))
    on_light = float(a_on.mean() - a_off.mean())
    off_light = float(b_off.mean() - b_on.mean())
    for channel, light, lit, dark in (("on", on_light, a_on, a_off),
                                      ("off", off_light, b_off, b_on)):
        sigma = math.sqrt(_mean_variance(lit) + _mean_variance(dark))
        if not (math.isfinite(light) and light > LIGHT_SIGMAS * sigma):
            raise ValueError(
                f"the {channel}-state detector saw no light in dual's calibration (field light "
                f"{light:.4g} ± {sigma:.3g} over its background): check that detector and its "
                f"path, or the scene's light")
    gain = off_light / on_light
    # slot i of one run and of the other see the same frames: pairing them takes the scene's
    # own changes out of the spread, which g does not see (they are in both of its means)
    lit_pair = b_off[:n] - gain * a_on[:n]
    dark_pair = b_on[:n] - gain * a_off[:n]
    std = math.sqrt(_mean_variance(lit_pair) + _mean_variance(dark_pair)) / on_light
    return DualCalibration(gain, std, on_light, off_light, float(a_off.mean()),
                           float(b_on.mean()), int(n))


BATCH_SLOTS = 16
"""Consecutive slots averaged together before their spread is taken (batch means): a detector's
bandwidth carries a slot's noise into the next ones, so single slots' spread would understate
the mean's error (by ~25 % at 20 kHz and 45 µs slots)."""


def _mean_variance(values: np.ndarray) -> float:
    """The variance of ``values``' mean (time order), from batch means; from single slots when
    there are fewer than 2 whole batches."""
    batches = len(values) // BATCH_SLOTS
    if batches < 2:
        return float(values.var(ddof=1) / len(values))
    means = values[: batches * BATCH_SLOTS].reshape(batches, BATCH_SLOTS).mean(axis=1)
    return float(means.var(ddof=1) / batches)
