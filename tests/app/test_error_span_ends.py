"""What hand-made mutants of dmdbench/metrics.py (issue 30) showed untested: the tracking error's
frames at both ends of the centroids' span (a frame whose mid time is a centroid's own mid time
is compared, at the first as at the last) against a brute-force loop, and a pass whose window
truth lies off the moment field left out of every figure."""

from __future__ import annotations

import math

import numpy as np
import pytest

from dmdbench.metrics import error_summary, tracking_differences

pytestmark = pytest.mark.mutation  # found by hand-made mutants (issue 30)


def brute_tracking(xy, mids, truth, period):
    """Every frame whose mid time lies in [first mid, last mid], by a loop: the centroids'
    straight line at that time minus the frame's truth."""
    out = []
    for k, true in enumerate(truth):
        t = (k + 0.5) * period
        if not mids[0] <= t <= mids[-1]:
            continue
        j = max(i for i in range(len(mids) - 1) if mids[i] <= t) if t < mids[-1] \
            else len(mids) - 2
        w = (t - mids[j]) / (mids[j + 1] - mids[j])
        est = [(1 - w) * xy[j][a] + w * xy[j + 1][a] for a in range(2)]
        out.append([est[0] - true[0], est[1] - true[1]])
    return np.array(out).reshape(-1, 2)


@pytest.mark.parametrize("first,last", [(0, 9), (2, 7), (3, 4)])
def test_the_frames_at_the_centroids_own_mid_times_are_compared(first, last):
    """Centroids whose mid times fall exactly on frame mid times: both end frames count."""
    period = 10
    rng = np.random.default_rng(first * 10 + last)
    truth = rng.normal(128.0, 3.0, (12, 2))
    frames = np.arange(first, last + 1)
    mids = np.sort(rng.choice(frames, size=min(3, len(frames)), replace=False))
    mids = np.unique(np.concatenate([[first], mids, [last]])) * period + period / 2
    xy = rng.normal(128.0, 3.0, (len(mids), 2))
    got = tracking_differences(xy, np.ones(len(mids), bool), mids, truth, period)
    want = brute_tracking(xy.tolist(), mids.tolist(), truth.tolist(), period)
    assert len(got) == last - first + 1 == len(want)
    assert np.allclose(got, want, rtol=0, atol=1e-9)


def test_a_pass_whose_window_truth_is_off_the_field_is_left_out():
    """Four passes of three slots; the third's window truth is off the moment field ((0, 0)):
    the window and mid-time errors are the brute-force RMS over the other three."""
    period = 10
    sched = np.array([[10 * i, 10 * i + 10, i % 3] for i in range(12)])
    mids = np.array([(30 * p + 30 * p + 30) / 2 for p in range(4)])  # 15, 45, 75, 105
    xy = np.array([[130.0, 128.0], [128.0, 131.0], [127.0, 127.0], [129.0, 126.0]])
    window_truth = np.array([[128.0, 128.0], [128.0, 128.0], [0.0, 0.0], [128.0, 128.0]])
    truth = np.full((12, 2), 128.0)
    s = error_summary(xy, np.ones(4, bool), sched, window_truth, truth, period)
    keep = [0, 1, 3]
    d = [(xy[i][0] - 128.0) ** 2 + (xy[i][1] - 128.0) ** 2 for i in keep]
    assert s["rmse_window_px"]["r"] == pytest.approx(math.sqrt(sum(d) / 3), rel=1e-12)
    assert s["rmse_mid_px"]["r"] == pytest.approx(math.sqrt(sum(d) / 3), rel=1e-12)
    want = brute_tracking(xy[keep].tolist(), mids[keep].tolist(), truth.tolist(), period)
    assert s["rmse_px"]["r"] == pytest.approx(math.sqrt(np.mean(np.sum(want**2, axis=1))),
                                              rel=1e-12)
