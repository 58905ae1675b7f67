"""How a reconstructed trajectory is compared with the truth (README, "Errors against the truth").

(a) tracking error (the headline): the reconstructed trajectory, linearly interpolated between
    centroids placed at their windows' mid times, against the true centroid of every projector
    frame whose mid time lies between the first and last centroid;
(b) mid-time error: each centroid against the truth at its window's mid time (interpolated
    between the frames' mid times);
(c) window error: each centroid against the true centroid averaged over its window (the
    estimator's own error, with motion blur forgiven).

Each is reported as RMSE in x, y and radial r = sqrt(dx² + dy²), in moment-grid pixels.
"""

from __future__ import annotations

import numpy as np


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


def error_summary(xy, valid, schedule, window_truth, truth_frames, frame_period_ns) -> dict:
    """The three figures (a), (b), (c) and the max radial tracking error, as a dict."""
    slots = len(schedule) // len(valid) if len(valid) else 3  # slots of one centroid's pass
    mid = window_mid_ns(schedule, slots)
    track = tracking_differences(xy, valid, mid, truth_frames, frame_period_ns)
    mid_d = midtime_differences(xy, valid, mid, truth_frames, frame_period_ns)
    win_d = np.asarray(xy)[valid] - np.asarray(window_truth)[valid]
    r = np.sqrt(np.sum(track**2, axis=1)) if len(track) else np.array([np.nan])
    return {"rmse_px": rmse(track), "rmse_mid_px": rmse(mid_d), "rmse_window_px": rmse(win_d),
            "max_error_px": float(np.nanmax(r)) if np.any(np.isfinite(r)) else float("nan")}


def orientation_errors(second_order: dict) -> dict:
    """moments2: the orientation's RMS error (degrees, axis angles wrapped to ±90°) of the valid
    passes against the truth averaged over each pass's window, and how many passes had one."""
    est = np.asarray(second_order["orientation_deg"], dtype=np.float64)
    truth = np.asarray(second_order["truth_orientation_deg"], dtype=np.float64)
    ok = np.asarray(second_order["orientation_valid"], bool) & np.isfinite(truth) \
        & np.isfinite(est)
    d = (est[ok] - truth[ok] + 90.0) % 180.0 - 90.0
    return {"orientation_rmse_deg": float(np.sqrt(np.mean(d**2))) if d.size else float("nan"),
            "orientation_valid_frames": int(ok.sum())}
