"""Object shapes in their own frame: which points they cover, and how far they reach.

A shape is centred on the object's position. Its frame is the moment frame (px, y up) rotated
counter-clockwise by the object's angle θ: a point at offset (dx, dy) px from the centre has
shape coordinates u = dx·cos θ + dy·sin θ, v = −dx·sin θ + dy·cos θ.

Every shape gives ``half_extent_px(theta)``: the half width and height, along x and y, of the
axis-aligned box that holds it at angle θ (radians). Convex shapes (disk, rectangle, ellipse)
give ``row_span_px(dy, theta)``: the interval [lo, hi] of dx inside the shape on the line at
offset dy (lo > hi when empty), which lets the renderer count subsamples per mirror without
testing each one. A sprite gives ``value(u, v)``, its grey level (0..1) at those points.
All are vectorised; dy and theta broadcast together.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np
from dmdbench.contracts.strict_toml import Number
from dmdbench.sequences.fields import Text, check_fields, size_px

_EMPTY = (np.inf, -np.inf)


def _rectangle_half_extent(half_w: float, half_h: float, theta):
    """Half extents (hx, hy) of a rectangle of half sizes half_w × half_h rotated by theta."""
    c, s = np.abs(np.cos(theta)), np.abs(np.sin(theta))
    return half_w * c + half_h * s, half_w * s + half_h * c


def _slab(p, q, half):
    """Interval of dx with |p·dx + q| <= half (p, q arrays that broadcast; p may be 0)."""
    flat = np.abs(p) < 1e-12
    if not flat.any():  # the general case below, without its selections: the same values
        a, b = (-half - q) / p, (half - q) / p
        return np.minimum(a, b), np.maximum(a, b)
    p, q = np.broadcast_arrays(p, q)
    flat = np.abs(p) < 1e-12
    safe_p = np.where(flat, 1.0, p)
    a, b = (-half - q) / safe_p, (half - q) / safe_p
    keep = np.abs(q) <= half
    lo = np.where(flat, np.where(keep, -np.inf, np.inf), np.minimum(a, b))
    hi = np.where(flat, np.where(keep, np.inf, -np.inf), np.maximum(a, b))
    return lo, hi


@dataclass(frozen=True)
class Disk:
    """A disk of radius ``radius_px`` (TOML ``shape = "disk"``)."""

    radius_px: float

    RULES: ClassVar[dict] = {"radius_px": size_px()}

    def __post_init__(self):
        check_fields(self)

    def half_extent_px(self, theta):
        r = np.full(np.shape(theta), self.radius_px, dtype=np.float64)
        return r, r

    def row_span_px(self, dy, theta):
        half = np.sqrt(np.maximum(self.radius_px**2 - dy * dy, 0.0))
        hit = np.abs(dy) <= self.radius_px
        return np.where(hit, -half, _EMPTY[0]), np.where(hit, half, _EMPTY[1])


@dataclass(frozen=True)
class Rectangle:
    """``width_px`` along the shape's u axis (x at angle 0), ``height_px`` along v."""

    width_px: float
    height_px: float

    RULES: ClassVar[dict] = {"width_px": size_px(), "height_px": size_px()}

    def __post_init__(self):
        check_fields(self)

    def half_extent_px(self, theta):
        return _rectangle_half_extent(self.width_px / 2, self.height_px / 2, theta)

    def row_span_px(self, dy, theta):
        c, s = np.cos(theta), np.sin(theta)
        lo_u, hi_u = _slab(c, dy * s, self.width_px / 2)
        lo_v, hi_v = _slab(-s, dy * c, self.height_px / 2)
        return np.maximum(lo_u, lo_v), np.minimum(hi_u, hi_v)


@dataclass(frozen=True)
class Ellipse:
    """Semi-axes ``a_px`` along u (x at angle 0) and ``b_px`` along v."""

    a_px: float
    b_px: float

    RULES: ClassVar[dict] = {"a_px": size_px(), "b_px": size_px()}

    def __post_init__(self):
        check_fields(self)

    def half_extent_px(self, theta):
        c2, s2 = np.cos(theta) ** 2, np.sin(theta) ** 2
        a2, b2 = self.a_px**2, self.b_px**2
        return np.sqrt(a2 * c2 + b2 * s2), np.sqrt(a2 * s2 + b2 * c2)

    def row_span_px(self, dy, theta):
        # (u/a)² + (v/b)² <= 1 is A·dx² + B·dx + C <= 0 with A > 0.
        c, s = np.cos(theta), np.sin(theta)
        ia2, ib2 = 1.0 / self.a_px**2, 1.0 / self.b_px**2
        a = c * c * ia2 + s * s * ib2
        b = 2.0 * dy * c * s * (ia2 - ib2)
        cc = dy * dy * (s * s * ia2 + c * c * ib2) - 1.0
        disc = b * b - 4.0 * a * cc
        root = np.sqrt(np.maximum(disc, 0.0))
        hit = disc >= 0
        return (np.where(hit, (-b - root) / (2 * a), _EMPTY[0]),
                np.where(hit, (-b + root) / (2 * a), _EMPTY[1]))


@dataclass(frozen=True, eq=False)
class Sprite:
    """A grey image (2-D float64, 0..1, row 0 at the top), centred, each image pixel
    ``scale_px_per_pixel`` moment px wide; sampled nearest-neighbour."""

    image: np.ndarray
    scale_px_per_pixel: float = 1.0
    file: str = ""

    RULES: ClassVar[dict] = {"scale_px_per_pixel": Number(gt=0), "file": Text()}

    def __post_init__(self):
        check_fields(self)

    def half_extent_px(self, theta):
        h, w = self.image.shape
        s = self.scale_px_per_pixel
        return _rectangle_half_extent(w * s / 2, h * s / 2, theta)

    def value(self, u, v):
        h, w = self.image.shape
        j = np.floor(u / self.scale_px_per_pixel + w / 2).astype(np.int64)
        i = np.floor(h / 2 - v / self.scale_px_per_pixel).astype(np.int64)
        inside = (i >= 0) & (i < h) & (j >= 0) & (j < w)
        return np.where(inside, self.image[np.clip(i, 0, h - 1), np.clip(j, 0, w - 1)], 0.0)


Shape = Disk | Rectangle | Ellipse | Sprite

ROW_SPAN_SHAPES = (Disk, Rectangle, Ellipse)
"""The shapes that give ``row_span_px`` (convex: each row of the shape is one interval)."""
