"""What a sequence calls for: is it static, and which rows of each frame are lit.

Facts come from the frames themselves (exact comparisons), with the bbox and the truth as cheap
first evidence and the scene's trajectories (when the sequence carries its scene TOML) as the
reason given to the user.
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass

import numpy as np
from dmdbench.contracts import geometry as geo
from dmdbench.sequences.protocol import SequenceLike

_COMPARE_FRAMES = 64
ROW_SLACK = 16
"""Rows a group of frames may grow beyond its tallest member's lit band."""
MAX_GROUP_FRAMES = 256
SPARSE_LIMIT = 0.9
"""Frames lit over more than this fraction of the rows (on average) are computed in full."""


@dataclass(frozen=True)
class RowGroup:
    """Frames [k0, k1) whose lit mirrors all lie in rows [r0, r1) (r0 == r1: all dark)."""

    k0: int
    k1: int
    r0: int
    r1: int


@dataclass(frozen=True)
class SceneFacts:
    """``static``: every frame equals frame 0; ``row_groups``: lit row bands, or None."""

    frames: int
    static: bool
    static_reason: str
    row_groups: tuple[RowGroup, ...] | None
    rows_reason: str


def _first_difference(sequence) -> tuple[int, str] | None:
    """(k, what) of the first frame that differs from frame 0, or None if all are identical."""
    n = len(sequence)
    for name, values in (("bbox", sequence.bbox), ("truth", sequence.truth_centroid_grid)):
        if values is None:
            continue
        v = np.asarray(values)
        same = np.all((v == v[0]) | (np.isnan(v) & np.isnan(v[0])) if v.dtype.kind == "f"
                      else v == v[0], axis=1)
        if not same.all():
            return int(np.argmin(same)), name
    first = np.asarray(sequence.frames[0])
    for k0 in range(1, n, _COMPARE_FRAMES):
        chunk = np.asarray(sequence.frames[k0:k0 + _COMPARE_FRAMES])
        same = (chunk == first).reshape(len(chunk), -1).all(axis=1)
        if not same.all():
            return k0 + int(np.argmin(same)), "frames"
    return None


def scene_says_static(scene_text: str | None) -> bool | None:
    """True when every object of the scene TOML has a static trajectory, no vibration and no
    spin; False when one moves; None when there is no (readable) scene."""
    if not scene_text:
        return None
    try:
        objects = tomllib.loads(scene_text).get("objects", [])
    except tomllib.TOMLDecodeError:
        return None
    if not objects:
        return None
    return all(isinstance(o, dict) and o.get("trajectory", {}).get("kind") == "static"
               and "vibration" not in o and "spin_noise" not in o
               and not o.get("spin_deg_per_ms", 0) for o in objects)


def static_facts(sequence: SequenceLike) -> tuple[bool, str]:
    """(static, reason) from the frames (authoritative) and the scene's trajectories."""
    n = len(sequence)
    diff = _first_difference(sequence) if n > 1 else None
    says = scene_says_static(sequence.scene)
    if diff is not None:
        k, what = diff
        return False, f"frames change: frame {k} differs from frame 0 ({what})"
    why = ("the scene's trajectories are static (no vibration, no spin) and "
           if says else "")
    return True, f"static scene: {why}all {n} frames are identical"


def lit_row_groups(bbox: np.ndarray, height: int = geo.DMD_ROWS) -> tuple[RowGroup, ...]:
    """Consecutive frames grouped so that each group's union band stays within ROW_SLACK rows of
    its tallest member (and at most MAX_GROUP_FRAMES frames); dark frames join any group."""
    groups: list[RowGroup] = []
    k0, lo, hi, tallest = 0, height, 0, 0
    for k, (r0, r1) in enumerate(np.asarray(bbox)[:, :2].tolist()):
        if r1 > r0:
            new_lo, new_hi = min(lo, r0), max(hi, r1)
            new_tallest = max(tallest, r1 - r0)
            if (k > k0 and (new_hi - new_lo > new_tallest + ROW_SLACK
                            or k - k0 >= MAX_GROUP_FRAMES)):
                groups.append(RowGroup(k0, k, lo if hi > lo else 0, hi if hi > lo else 0))
                k0, new_lo, new_hi, new_tallest = k, r0, r1, r1 - r0
            lo, hi, tallest = new_lo, new_hi, new_tallest
        elif k - k0 >= MAX_GROUP_FRAMES:
            groups.append(RowGroup(k0, k, lo if hi > lo else 0, hi if hi > lo else 0))
            k0, lo, hi, tallest = k, height, 0, 0
    n = len(bbox)
    if n > k0:
        groups.append(RowGroup(k0, n, lo if hi > lo else 0, hi if hi > lo else 0))
    return tuple(groups)


def row_facts(sequence: SequenceLike, frames: int) -> tuple[tuple[RowGroup, ...] | None, str]:
    """(row groups or None, reason) for the first ``frames`` frames of the sequence."""
    bbox = sequence.bbox
    if bbox is None:
        return None, "the sequence has no bbox of its lit mirrors: full frames"
    groups = lit_row_groups(np.asarray(bbox)[:frames])
    rows = sum((g.k1 - g.k0) * (g.r1 - g.r0) for g in groups) / max(1, frames)
    if rows > SPARSE_LIMIT * geo.DMD_ROWS:
        return None, (f"frames are lit over {rows:.0f} of {geo.DMD_ROWS} rows on average: "
                      "full frames")
    tallest = max((g.r1 - g.r0 for g in groups), default=0)
    return groups, (f"bbox: inner products over the lit rows only, {len(groups)} band(s) of "
                    f"<= {tallest} rows, {rows:.0f} of {geo.DMD_ROWS} rows per frame on "
                    "average (exact: the other rows are dark)")


def scene_facts(sequence: SequenceLike) -> SceneFacts:
    """Static? Which rows are lit? For the planner."""
    static, static_reason = static_facts(sequence)
    frames = 1 if static else len(sequence)
    groups, rows_reason = row_facts(sequence, frames)
    return SceneFacts(len(sequence), static, static_reason, groups, rows_reason)
