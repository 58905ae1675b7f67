import numpy as np
import pytest

from dmdbench.metrics import error_summary, rmse, tracking_differences, window_mid_ns


def test_rmse_of_known_differences():
    r = rmse(np.array([[3.0, 4.0], [3.0, 4.0], [np.nan, 0.0]]))
    assert r == {"x": 3.0, "y": 4.0, "r": 5.0}
    assert np.isnan(rmse(np.zeros((0, 2)))["r"])


def test_tracking_error_is_zero_for_a_linear_path_sampled_anywhere():
    period = 10
    truth = np.stack([np.arange(100.0), 2 * np.arange(100.0)], axis=1)  # at frame mid times
    mids = np.array([55.0, 235.0, 505.0])  # ns; truth(t) = (t/10 - 0.5, 2(t/10 - 0.5))
    xy = np.stack([mids / 10 - 0.5, 2 * (mids / 10 - 0.5)], axis=1)
    d = tracking_differences(xy, np.ones(3, bool), mids, truth, period)
    assert len(d) == 46 and np.abs(d).max() < 1e-12


def test_tracking_error_sees_a_wiggle_that_sparse_samples_miss():
    period = 10
    t = (np.arange(1000) + 0.5) * period
    truth = np.stack([np.sin(2 * np.pi * t / 400), np.zeros_like(t)], axis=1)
    mids = np.arange(0, 10000, 400.0) + 100  # samples at the sine's crest: all equal 1
    xy = np.stack([np.ones_like(mids), np.zeros_like(mids)], axis=1)
    d = tracking_differences(xy, np.ones(len(mids), bool), mids, truth, period)
    assert rmse(d)["x"] > 1.0


def test_error_summary_keys():
    sched = np.array([[0, 10, 0], [10, 20, 1], [20, 30, 2], [30, 40, 0], [40, 50, 1], [50, 60, 2]])
    assert window_mid_ns(sched).tolist() == [15.0, 45.0]
    truth = np.full((6, 2), 128.0)  # inside the moment field: (0, 0) is outside it
    s = error_summary(np.full((2, 2), 128.0), np.ones(2, bool), sched, np.full((2, 2), 128.0),
                      truth, 10)
    assert set(s) == {"rmse_px", "rmse_mid_px", "rmse_window_px", "max_error_px"}
    assert s["max_error_px"] == pytest.approx(0.0)


@pytest.mark.parametrize("missing", [None, float("nan"), float("inf"), -float("inf"),
                                     np.float64("nan"), "1.0"])
def test_figure_text_never_prints_nan_or_inf(missing):
    from dmdbench.metrics import MISSING, figure_text

    assert figure_text(missing) == MISSING
    assert figure_text(missing, reason="no valid centroid") == "— (no valid centroid)"
    assert figure_text(missing, width=8) == f"{MISSING:>8}"


def test_figure_text_formats_a_figure_with_its_unit():
    from dmdbench.metrics import figure_text

    assert figure_text(1.2604, ".3f", " px") == "1.260 px"
    assert figure_text(np.float32(2.5), ".1f", "°", reason="unused") == "2.5°"
    assert figure_text(0, "d", width=4) == "   0"


def test_error_summary_gives_the_reason_beside_every_missing_figure():
    sched = np.array([[0, 10, 0], [10, 20, 1], [20, 30, 2], [30, 40, 0], [40, 50, 1], [50, 60, 2]])
    truth = np.full((6, 2), 128.0)  # inside the moment field: (0, 0) is outside it
    one = error_summary(np.full((2, 2), 128.0), np.array([True, False]), sched,
                        np.full((2, 2), 128.0), truth, 10)
    assert one["rmse_px"]["reason"] == "1 valid centroid: a tracking error needs two"
    assert "reason" not in one["rmse_window_px"]  # one centroid has a window error
    assert one["max_error_reason"] == one["rmse_px"]["reason"]
    none = error_summary(np.full((2, 2), 128.0), np.zeros(2, bool), sched,
                         np.full((2, 2), 128.0), truth, 10)
    assert {none[k]["reason"] for k in ("rmse_px", "rmse_mid_px", "rmse_window_px")} == {
        "no valid centroid"}


def test_missing_reason_names_the_controller_reasons():
    from dmdbench.metrics import missing_reason

    assert missing_reason(0, {"saturated": 9}, total=9) == "no valid centroid (all saturated)"
    assert missing_reason(0, {"no light": 5, "light changed": 5}) == \
        "no valid centroid (5 no light, 5 light changed)"
    assert missing_reason(3) == "no truth where the centroids are (no light in the field)"


def test_a_round_object_has_no_orientation():
    from dmdbench.metrics import ROUND_TEXT, orientation_errors

    nan = np.full(4, np.nan)
    out = orientation_errors({"orientation_deg": nan, "truth_orientation_deg": nan,
                              "orientation_valid": np.zeros(4, bool)})
    assert np.isnan(out["orientation_rmse_deg"]) and out["orientation_reason"] == ROUND_TEXT
    turned = orientation_errors({"orientation_deg": nan, "truth_orientation_deg": np.zeros(4),
                                 "orientation_valid": np.zeros(4, bool)})
    assert turned["orientation_reason"] == "no pass with an orientation"
