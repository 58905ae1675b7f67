"""Object paths in moment coordinates: where an object's centre is at time t.

Every path is a small frozen dataclass with ``at(t_us) -> (x_px, y_px)``, vectorised over a
1-D float64 array of times in µs (t = 0 at the start of frame 0). Positions are moment-grid
pixels (x = 1..256 left to right, y = 1..256 bottom to top, y up); angles are degrees,
counter-clockwise from +x in that y-up frame.

    static       x = x0
    linear       x = x0 + v·t
    circle       x = c + r·(cos φ(t), ±sin φ(t)),  φ(t) = 2π·t/T + φ0   (+ ccw, − cw)
    lissajous    x = cx + ax·sin(2π·t/Tx + φx),  y = cy + ay·sin(2π·t/Ty + φy)
    polyline     piecewise linear through waypoints at given times; held before/after
    spline       scipy CubicSpline through the waypoints; held (or wrapped, if periodic)
    random_walk  Gaussian steps every step_us, linear in between, optionally reflected
                 at bounds (folding the free walk, which is exactly the reflected walk)
    vibration    offset A·sin(2π·t/T + φ)·(cos d, sin d), added to any path
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np
from dmdbench.contracts.strict_toml import Number, Numbers
from dmdbench.sequences.fields import ANY, Choice, Points, check_fields

_POINT = Numbers(2)

_TWO_PI = 2.0 * np.pi


def _as_times(t_us) -> np.ndarray:
    """Times as a 1-D float64 array (µs)."""
    return np.atleast_1d(np.asarray(t_us, dtype=np.float64))


@dataclass(frozen=True)
class Static:
    """An object at rest at ``position_px``."""

    position_px: tuple[float, float]

    RULES: ClassVar[dict] = {"position_px": _POINT}

    def __post_init__(self):
        check_fields(self)

    def at(self, t_us):
        t = _as_times(t_us)
        return np.full_like(t, self.position_px[0]), np.full_like(t, self.position_px[1])


@dataclass(frozen=True)
class Linear:
    """Uniform motion from ``start_px`` (at t = 0) with ``velocity_px_per_ms``."""

    start_px: tuple[float, float]
    velocity_px_per_ms: tuple[float, float]

    RULES: ClassVar[dict] = {"start_px": _POINT, "velocity_px_per_ms": _POINT}

    def __post_init__(self):
        check_fields(self)

    def at(self, t_us):
        t_ms = _as_times(t_us) / 1000.0
        x0, y0 = self.start_px
        vx, vy = self.velocity_px_per_ms
        return x0 + vx * t_ms, y0 + vy * t_ms


@dataclass(frozen=True)
class Circle:
    """Uniform circular motion; ``phase_deg`` is the angle at t = 0."""

    center_px: tuple[float, float]
    radius_px: float
    period_us: float
    phase_deg: float = 0.0
    direction: str = "ccw"

    RULES: ClassVar[dict] = {"center_px": _POINT, "radius_px": Number(ge=0),
                             "period_us": Number(gt=0), "phase_deg": ANY,
                             "direction": Choice(("ccw", "cw"))}

    def __post_init__(self):
        check_fields(self)

    def at(self, t_us):
        phi = _TWO_PI * _as_times(t_us) / self.period_us + np.deg2rad(self.phase_deg)
        sign = -1.0 if self.direction == "cw" else 1.0
        cx, cy = self.center_px
        return cx + self.radius_px * np.cos(phi), cy + sign * self.radius_px * np.sin(phi)


@dataclass(frozen=True)
class Lissajous:
    """Independent sinusoids in x and y."""

    center_px: tuple[float, float]
    amplitude_px: tuple[float, float]
    period_us: tuple[float, float]
    phase_deg: tuple[float, float] = (0.0, 0.0)

    RULES: ClassVar[dict] = {"center_px": _POINT, "amplitude_px": Numbers(2, Number(ge=0)),
                             "period_us": Numbers(2, Number(gt=0)), "phase_deg": _POINT}

    def __post_init__(self):
        check_fields(self)

    def at(self, t_us):
        t = _as_times(t_us)
        out = []
        for c, a, p, ph in zip(self.center_px, self.amplitude_px, self.period_us, self.phase_deg,
                               strict=True):
            out.append(c + a * np.sin(_TWO_PI * t / p + np.deg2rad(ph)))
        return out[0], out[1]


@dataclass(frozen=True)
class Polyline:
    """Straight segments between waypoints reached at ``times_us``; held outside them."""

    waypoints_px: tuple[tuple[float, float], ...]
    times_us: tuple[float, ...]

    RULES: ClassVar[dict] = {"waypoints_px": Points(2)}

    def __post_init__(self):
        check_fields(self)

    def at(self, t_us):
        t = _as_times(t_us)
        pts = np.asarray(self.waypoints_px, dtype=np.float64)
        knots = np.asarray(self.times_us, dtype=np.float64)
        return np.interp(t, knots, pts[:, 0]), np.interp(t, knots, pts[:, 1])


@dataclass(frozen=True)
class Spline:
    """Cubic spline through waypoints at ``times_us`` (scipy CubicSpline, ``bc_type``).

    Outside [times_us[0], times_us[-1]] the end points are held, except for a periodic spline,
    which repeats."""

    waypoints_px: tuple[tuple[float, float], ...]
    times_us: tuple[float, ...]
    bc_type: str = "not-a-knot"

    RULES: ClassVar[dict] = {"waypoints_px": Points(2),
                             "bc_type": Choice(("not-a-knot", "natural", "clamped", "periodic"))}

    def __post_init__(self):
        check_fields(self)

    def at(self, t_us):
        from scipy.interpolate import CubicSpline  # slow to import; only splines need it

        t = _as_times(t_us)
        knots = np.asarray(self.times_us, dtype=np.float64)
        pts = np.asarray(self.waypoints_px, dtype=np.float64)
        if self.bc_type == "periodic":
            spline = CubicSpline(knots, pts, bc_type="periodic", extrapolate="periodic")
            xy = spline(t)
        else:
            spline = CubicSpline(knots, pts, bc_type=self.bc_type)
            xy = spline(np.clip(t, knots[0], knots[-1]))
        return xy[:, 0], xy[:, 1]


def _fold(p: np.ndarray, lo: float, hi: float) -> np.ndarray:
    """Fold positions into [lo, hi] as mirror reflections at both walls."""
    span = hi - lo
    q = np.mod(p - lo, 2.0 * span)
    return lo + np.where(q > span, 2.0 * span - q, q)


@dataclass(frozen=True)
class RandomWalk:
    """Gaussian random walk: a step every ``step_us`` whose 2-D length has rms ``step_px_rms``
    (σ = step_px_rms/√2 per axis), linear between steps; seeded, so reproducible.
    ``bounds_px`` = (x_min, x_max, y_min, y_max) reflects the walk at those walls."""

    start_px: tuple[float, float]
    step_px_rms: float
    step_us: float
    seed: int
    bounds_px: tuple[float, float, float, float] | None = None

    RULES: ClassVar[dict] = {"start_px": _POINT, "step_px_rms": Number(ge=0),
                             "step_us": Number(gt=0), "seed": Number(ge=0, integer=True),
                             "bounds_px": Numbers(4)}

    def __post_init__(self):
        check_fields(self)

    def at(self, t_us):
        t = _as_times(t_us)
        n_steps = int(np.ceil(max(float(t.max(initial=0.0)), 0.0) / self.step_us)) + 1
        rng = np.random.default_rng(self.seed)
        steps = rng.standard_normal((n_steps, 2)) * (self.step_px_rms / np.sqrt(2.0))
        steps[0] = 0.0
        path = np.asarray(self.start_px, dtype=np.float64) + np.cumsum(steps, axis=0)
        if self.bounds_px is not None:
            x0, x1, y0, y1 = self.bounds_px
            path[:, 0] = _fold(path[:, 0], x0, x1)
            path[:, 1] = _fold(path[:, 1], y0, y1)
        knots = np.arange(n_steps, dtype=np.float64) * self.step_us
        return np.interp(t, knots, path[:, 0]), np.interp(t, knots, path[:, 1])


@dataclass(frozen=True)
class Vibration:
    """A sinusoidal offset along ``direction_deg``, added to a path."""

    amplitude_px: float
    period_us: float
    direction_deg: float = 90.0
    phase_deg: float = 0.0

    RULES: ClassVar[dict] = {"amplitude_px": Number(ge=0), "period_us": Number(gt=0),
                             "direction_deg": ANY, "phase_deg": ANY}

    def __post_init__(self):
        check_fields(self)

    def offset(self, t_us):
        """(dx_px, dy_px) at each time."""
        s = self.amplitude_px * np.sin(
            _TWO_PI * _as_times(t_us) / self.period_us + np.deg2rad(self.phase_deg))
        d = np.deg2rad(self.direction_deg)
        return s * np.cos(d), s * np.sin(d)


@dataclass(frozen=True)
class SpinNoise:
    """An irregular turn added to a steady spin: the spin rate's deviation r(t) is a seeded
    Ornstein–Uhlenbeck process sampled every ``step_us`` (stationary rms ``rate_rms_deg_per_ms``,
    correlation time ``correlation_us``), r_0 = 0,

        r_{k+1} = a·r_k + √(1 − a²)·σ·N(0, 1),     a = exp(−step/τ),

    and the angle is its integral, Σ r_k·step, linear between steps (degrees)."""

    rate_rms_deg_per_ms: float
    correlation_us: float
    step_us: float
    seed: int

    RULES: ClassVar[dict] = {"rate_rms_deg_per_ms": Number(ge=0), "correlation_us": Number(gt=0),
                             "step_us": Number(gt=0), "seed": Number(ge=0, integer=True)}

    def __post_init__(self):
        check_fields(self)

    def angle_deg(self, t_us):
        t = _as_times(t_us)
        n_steps = int(np.ceil(max(float(t.max(initial=0.0)), 0.0) / self.step_us)) + 1
        draws = np.random.default_rng(self.seed).standard_normal(n_steps)
        a = np.exp(-self.step_us / self.correlation_us)
        drive = np.sqrt(1.0 - a * a) * self.rate_rms_deg_per_ms * draws
        rate = np.zeros(n_steps)
        r = 0.0
        for k in range(1, n_steps):  # a recursion, one Python float step per frame: cheap
            r = a * r + drive[k]
            rate[k] = r
        angle = np.concatenate([[0.0], np.cumsum(rate[:-1] * (self.step_us / 1000.0))])
        knots = np.arange(n_steps, dtype=np.float64) * self.step_us
        return np.interp(t, knots, angle)


Trajectory = Static | Linear | Circle | Lissajous | Polyline | Spline | RandomWalk
