"""How a reconstructed trajectory is compared with the truth (README, "Errors against the truth").

(a) tracking error (the headline): the reconstructed trajectory, linearly interpolated between
    centroids placed at their windows' mid times, against the true centroid of every projector
    frame whose mid time lies between the first and last centroid;
(b) mid-time error: each centroid against the truth at its window's mid time (interpolated
    between the frames' mid times);
(c) window error: each centroid against the true centroid averaged over its window (the
    estimator's own error, with motion blur forgiven).

Each is reported as RMSE in x, y and radial r = sqrt(dx² + dy²), in moment-grid pixels.

A figure that cannot be had (no valid centroid, one only, no truth where they are) is NaN in
the numbers, with its ``reason`` beside it in the dict; JSON writes the NaN as null
(dmdbench.output_files) and text writes ``—`` and the reason (``figure_text``), never "nan".
"""

from __future__ import annotations

import math

import numpy as np

from dmdbench.contracts.geometry import in_moment_field

MISSING = "—"
"""What text shows for a figure that is missing (never "nan" or "inf")."""
_WORDS = {1: "one", 2: "two"}
ROUND_TEXT = "no orientation (round)"
"""The reason an orientation is missing when the object's second moments are isotropic."""


def is_figure(value) -> bool:
    """True for a finite number (a figure that can be printed); False for None, NaN, inf."""
    if value is None or isinstance(value, bool):
        return False
    try:
        return math.isfinite(value)
    except TypeError:
        return False


def figure_text(value, spec: str = ".3f", unit: str = "", reason: str | None = None,
                width: int = 0) -> str:
    """``value`` formatted with ``spec`` and ``unit`` (``"1.260 px"``), or ``—`` when it is
    missing (None, NaN, inf), followed by `` (reason)`` when one is given; right-aligned to
    ``width``. The one way every table, progress line and label prints a figure that may be
    missing."""
    if is_figure(value):
        text = f"{value:{spec}}{unit}"
    else:
        text = MISSING + (f" ({reason})" if reason else "")
    return f"{text:>{width}}"


def missing_reason(valid_centroids: int, invalid: dict | None = None, *,
                   needs: int = 2, total: int | None = None) -> str:
    """Why an error figure is missing: no valid centroid (with the controller's reasons for
    the invalid ones, ``{"saturated": 536}``; "all saturated" when one reason covers all
    ``total``), or fewer than ``needs`` of them (2 for the tracking error, which interpolates
    between centroids), else no truth where they are."""
    counts = {name: n for name, n in (invalid or {}).items() if n}
    if total and list(counts.values()) == [total]:
        why = f"all {next(iter(counts))}"
    else:
        why = ", ".join(f"{n} {name}" for name, n in counts.items())
    if valid_centroids == 0:
        return "no valid centroid" + (f" ({why})" if why else "")
    if valid_centroids < needs:
        return (f"{valid_centroids} valid centroid: a tracking error needs "
                f"{_WORDS.get(needs, needs)}")
    return "no truth where the centroids are (no light in the field)"


def with_reason(figure: dict, reason: str) -> dict:
    """``figure`` ({"x", "y", "r"}) with ``reason`` beside it when its r is missing."""
    return figure if is_figure(figure.get("r")) else {**figure, "reason": reason}


def rmse(dxy: np.ndarray) -> dict:
    """{"x", "y", "r"} RMSE of (n, 2) differences; NaN rows are skipped; NaN if none left."""
    d = np.asarray(dxy, dtype=np.float64).reshape(-1, 2)
    d = d[np.all(np.isfinite(d), axis=1)]
    if d.size == 0:
        return {"x": float("nan"), "y": float("nan"), "r": float("nan")}
    return {"x": float(np.sqrt(np.mean(d[:, 0] ** 2))),
            "y": float(np.sqrt(np.mean(d[:, 1] ** 2))),
            "r": float(np.sqrt(np.mean(np.sum(d**2, axis=1))))}


def window_mid_ns(schedule: np.ndarray, patterns_per_centroid: int = 3) -> np.ndarray:
    """Mid time (float ns) of each centroid's window, from the slot schedule."""
    w = np.asarray(schedule).reshape(-1, patterns_per_centroid, 3)
    return (w[:, 0, 0] + w[:, -1, 1]) / 2.0


def tracking_differences(xy, valid, mid_ns, truth_frames, frame_period_ns) -> np.ndarray:
    """(a): reconstructed − true, at the mid time of every frame spanned by the valid centroids."""
    xy, mid_ns = np.asarray(xy)[valid], np.asarray(mid_ns, dtype=np.float64)[valid]
    if len(mid_ns) < 2:
        return np.zeros((0, 2))
    t_frames = (np.arange(len(truth_frames)) + 0.5) * frame_period_ns
    inside = (t_frames >= mid_ns[0]) & (t_frames <= mid_ns[-1])
    t = t_frames[inside]
    est = np.stack([np.interp(t, mid_ns, xy[:, j]) for j in range(2)], axis=1)
    return est - np.asarray(truth_frames)[inside]


def midtime_differences(xy, valid, mid_ns, truth_frames, frame_period_ns) -> np.ndarray:
    """(b): each valid centroid − the truth interpolated at its window's mid time."""
    truth = np.asarray(truth_frames, dtype=np.float64)
    t_frames = (np.arange(len(truth)) + 0.5) * frame_period_ns
    mids = np.asarray(mid_ns, dtype=np.float64)[valid]
    at_mid = np.stack([np.interp(mids, t_frames, truth[:, j]) for j in range(2)], axis=1)
    return np.asarray(xy)[valid] - at_mid


def truth_outside_field(truth) -> np.ndarray:
    """(n,) bool: a known (finite) truth that lies off the moment field (issue 26)."""
    xy = np.asarray(truth, dtype=np.float64).reshape(-1, 2)
    return np.isfinite(xy).all(axis=1) & ~in_moment_field(xy)


def error_summary(xy, valid, schedule, window_truth, truth_frames, frame_period_ns) -> dict:
    """The three figures (a), (b), (c) and the max radial tracking error, as a dict. Passes
    and frames whose truth lies off the moment field (a file's truth of an object leaving
    it: ``truth_outside_field``) are left out: no centroid of the light in the field can be
    compared with it."""
    valid = np.asarray(valid, bool) & ~truth_outside_field(window_truth)
    truth_frames = np.asarray(truth_frames, dtype=np.float64)
    truth_frames = np.where(truth_outside_field(truth_frames)[:, None], np.nan, truth_frames)
    slots = len(schedule) // len(valid) if len(valid) else 3  # slots of one centroid's pass
    mid = window_mid_ns(schedule, slots)
    track = tracking_differences(xy, valid, mid, truth_frames, frame_period_ns)
    mid_d = midtime_differences(xy, valid, mid, truth_frames, frame_period_ns)
    win_d = np.asarray(xy)[valid] - np.asarray(window_truth)[valid]
    r = np.sqrt(np.sum(track**2, axis=1)) if len(track) else np.array([np.nan])
    n = int(np.count_nonzero(valid))
    out = {"rmse_px": with_reason(rmse(track), missing_reason(n)),
           "rmse_mid_px": with_reason(rmse(mid_d), missing_reason(n, needs=1)),
           "rmse_window_px": with_reason(rmse(win_d), missing_reason(n, needs=1)),
           "max_error_px": float(np.nanmax(r)) if np.any(np.isfinite(r)) else float("nan")}
    if not is_figure(out["max_error_px"]):
        out["max_error_reason"] = out["rmse_px"]["reason"]
    return out


def orientation_errors(second_order: dict) -> dict:
    """moments2: the orientation's RMS error (degrees, axis angles wrapped to ±90°) of the valid
    passes against the truth averaged over each pass's window, and how many passes had one."""
    est = np.asarray(second_order["orientation_deg"], dtype=np.float64)
    truth = np.asarray(second_order["truth_orientation_deg"], dtype=np.float64)
    ok = np.asarray(second_order["orientation_valid"], bool) & np.isfinite(truth) \
        & np.isfinite(est)
    d = (est[ok] - truth[ok] + 90.0) % 180.0 - 90.0
    out = {"orientation_rmse_deg": float(np.sqrt(np.mean(d**2))) if d.size else float("nan"),
           "orientation_valid_frames": int(ok.sum())}
    if not d.size:
        out["orientation_reason"] = orientation_reason(second_order)
    return out


def orientation_reason(second_order: dict) -> str:
    """Why no pass has an orientation error: the object is round (its second moments
    isotropic: no long axis, the truth's angle undefined) or no pass had an orientation."""
    truth = np.asarray(second_order["truth_orientation_deg"], dtype=np.float64)
    valid = np.asarray(second_order["orientation_valid"], bool)
    if truth.size and not np.isfinite(truth).any():
        return ROUND_TEXT
    if not valid.any():
        return "no pass with an orientation"
    return "no truth orientation where the passes have one"
