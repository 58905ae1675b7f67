"""Metrics against values computed another way (issue 30, item 4): the crossover's log-log
interpolation against a power law's closed-form crossing, angle wrapping against a brute
minimum over multiples of 180°, the filter spans against a search over odd counts, the dark
reference's kept passes and span against loops, the plausibility check's frame boundaries
inside a pass against a count of frame starts, and tradeoff's best points and crossover
figures against the definitions written out. Edge values included: a crossing at a grid
point, errors of exactly ±90°, ties between two odd counts, a pass starting on a frame edge.

What it expects: the crossover against a power law's closed-form crossing and the line's
intercept (a crossing on a grid point once), crossover's ratio, z and winner and the best
points against the definitions over seeds; axis errors against a minimum over multiples of 180°
(exactly ±90°, near 90° and its supplement); `median_for_span` at every tie against an exact
search; the dark reference's kept passes (any slot saturated), mean, std and span (passes × P +
1 slots) against loops; frame starts inside a pass against a count, with verdicts that hinge on
it
"""

from __future__ import annotations

import math
from fractions import Fraction
from types import SimpleNamespace

import numpy as np
import pytest
from dmdbench.controller.firmware.background import (
    dark_frames_needed,
    dark_triples,
    mean_per_pattern,
    std_per_pattern,
)
from dmdbench.controller.firmware.controller import median_for_span
from dmdbench.controller.plausibility import FIELD_EDGES_PX, SceneLight
from hypothesis import given, settings
from hypothesis import strategies as st

from dmdbench.metrics import orientation_errors
from dmdbench.results import filter_of
from dmdbench.workflows import tradeoff

pytestmark = pytest.mark.oracle

# --- the crossover ----------------------------------------------------------------------------


def budget_entry(photons, ratio, kind="filtered"):
    return {"photons": photons, kind: {} if ratio is None else {"fast_over_slow": ratio}}


def power_law_ratios(budgets, crossing, slope):
    """ratio(p) = (p / p*)^slope: log ratio is linear in log p and is 0 at p*."""
    return [(p / crossing) ** slope for p in budgets]


@pytest.mark.parametrize("crossing", [1.3e3, 2.0e3, 7.7e3, 9.99e3, 4.2e4])
@pytest.mark.parametrize("slope", [0.4, -0.25, 3.0])
def test_a_power_law_crosses_one_where_its_closed_form_says(crossing, slope):
    budgets = [1e3, 1e4, 1e5]
    per_budget = [budget_entry(p, r) for p, r in
                  zip(budgets, power_law_ratios(budgets, crossing, slope), strict=True)]
    got = tradeoff._crossings(per_budget, "filtered")
    assert len(got) == 1
    assert got[0] == pytest.approx(crossing, rel=1e-12)  # either end's slope is the same law


def log_interpolated_crossing(p0, r0, p1, r1) -> float:
    """Where the straight line through (log p0, log r0), (log p1, log r1) meets log r = 0,
    written as the line's intercept (not as a fraction from one end)."""
    x0, y0, x1, y1 = math.log(p0), math.log(r0), math.log(p1), math.log(r1)
    return math.exp((x0 * y1 - x1 * y0) / (y1 - y0))


@settings(max_examples=200, deadline=None)
@given(st.lists(st.floats(0.2, 5.0), min_size=2, max_size=7),
       st.lists(st.floats(1.1, 20.0), min_size=7, max_size=7))
def test_crossings_of_any_curve_are_the_brute_force_ones(ratios, steps):
    budgets = [1e2]
    for s in steps[:len(ratios) - 1]:
        budgets.append(budgets[-1] * s)
    per_budget = [budget_entry(p, r) for p, r in zip(budgets, ratios, strict=True)]
    expected = []
    for i in range(len(ratios) - 1):
        (p0, r0), (p1, r1) = (budgets[i], ratios[i]), (budgets[i + 1], ratios[i + 1])
        if r0 == 1.0:
            expected.append(p0)
        elif (r0 - 1) * (r1 - 1) < 0:
            expected.append(log_interpolated_crossing(p0, r0, p1, r1))
    got = tradeoff._crossings(per_budget, "filtered")
    assert got == pytest.approx(expected, rel=1e-9)


def test_a_crossing_on_a_grid_point_is_that_budget_once():
    budgets = [1e3, 1e4, 1e5, 1e6]
    got = tradeoff._crossings([budget_entry(p, r) for p, r in
                               zip(budgets, [0.5, 1.0, 2.0, 3.0], strict=True)], "filtered")
    assert got == [1e4]  # not twice (once as the end of one pair, once as the start)
    first = tradeoff._crossings([budget_entry(p, r) for p, r in
                                 zip(budgets, [1.0, 2.0, 2.5, 3.0], strict=True)], "filtered")
    assert first == [1e3]
    assert tradeoff._crossings([budget_entry(p, r) for p, r in
                                zip(budgets, [2.0, 1.5, 1.2, 1.1], strict=True)],
                               "filtered") == []


def test_budgets_without_a_ratio_and_the_configs_own_flux_are_left_out():
    per_budget = [budget_entry(None, 0.5), budget_entry(1e3, 0.5), budget_entry(3e3, None),
                  budget_entry(1e4, 2.0)]
    # the neighbours are 1e3 and 1e4 (3e3 has no figure, None is the config's own flux)
    assert tradeoff._crossings(per_budget, "filtered") == pytest.approx(
        [log_interpolated_crossing(1e3, 0.5, 1e4, 2.0)], rel=1e-12)


def tradeoff_point(budget, plane_us, seed, r, raw=None, enc="binary", gate=0.0):
    return {"encoding": enc, "photons": budget, "gate_delay_us": gate,
            "plane_time_us": plane_us, "pattern_time_us": plane_us, "seed": seed,
            "rmse_px": {"r": r}, "rmse_raw_px": {"r": r if raw is None else raw}}


def test_crossover_figures_are_the_definitions_over_seeds():
    """ratio = mean_fast / mean_slow and z = (mean_fast − mean_slow) / sqrt(s_f²/n + s_s²/n),
    sample std over the seeds, from the per-seed errors written out."""
    fast = {1e3: [2.0, 2.4, 2.2], 1e5: [0.5, 0.7, 0.6]}
    slow = {1e3: [1.0, 1.1, 1.3], 1e5: [0.9, 1.0, 1.1]}
    points = [tradeoff_point(b, t, seed, r) for b in fast
              for t, rs in ((45.0, fast[b]), (166.0, slow[b])) for seed, r in enumerate(rs)]
    (curve,) = tradeoff.crossover(points)
    for entry in curve["budgets"]:
        b = entry["photons"]
        mf, ms = sum(fast[b]) / 3, sum(slow[b]) / 3
        sf = math.sqrt(sum((x - mf) ** 2 for x in fast[b]) / 2)
        ss = math.sqrt(sum((x - ms) ** 2 for x in slow[b]) / 2)
        f = entry["filtered"]
        assert f["fast_over_slow"] == pytest.approx(mf / ms, rel=1e-12)
        assert f["z"] == pytest.approx((mf - ms) / math.sqrt(sf**2 / 3 + ss**2 / 3), rel=1e-12)
        assert f["winner_plane_time_us"] == (45.0 if mf < ms else 166.0)
        assert f["runner_up_over_winner"] == pytest.approx(max(mf, ms) / min(mf, ms))
    r0, r1 = (sum(fast[b]) / sum(slow[b]) for b in (1e3, 1e5))
    assert curve["crossings"]["filtered"] == pytest.approx(
        [log_interpolated_crossing(1e3, r0, 1e5, r1)], rel=1e-12)


def test_best_points_are_the_lowest_seed_means_by_brute_force():
    rng = np.random.default_rng(3)
    points = []
    for enc in ("binary", "grey"):
        for budget in (1e3, 1e4):
            for t in (45.0, 90.0, 166.0, 300.0):
                for seed in range(3):
                    points.append(tradeoff_point(budget, t, seed, float(rng.uniform(0.5, 3)),
                                                 enc=enc))
    best = tradeoff.best_points(points)
    means = {}
    for p in points:
        key = (p["encoding"], p["photons"], p["plane_time_us"])
        means.setdefault(key, []).append(p["rmse_px"]["r"])
    for curve in best["curves"]:
        mine = {t: sum(v) / len(v) for (e, b, t), v in means.items()
                if (e, b) == (curve["encoding"], curve["photons"])}
        t_best = min(mine, key=mine.get)
        assert curve["plane_time_us"] == t_best
        assert curve["rmse_px"]["r"] == pytest.approx(mine[t_best], rel=1e-12)
        assert curve["interior"] == (t_best not in (45.0, 300.0))
        assert curve["points"] == 4
    overall = min(((k, sum(v) / len(v)) for k, v in means.items()), key=lambda kv: kv[1])
    assert best["overall"]["rmse_px"]["r"] == pytest.approx(overall[1], rel=1e-12)
    assert len(best["curves"]) == 4 and best["without_figure"] == []


# --- angle wrapping ---------------------------------------------------------------------------


def axial_error(est: float, truth: float) -> float:
    """The smallest |est − truth − 180·k| over whole k: axes have no direction, so two
    orientations 180° apart are the same axis (brute force over a range of k)."""
    return min(abs(est - truth - 180.0 * k) for k in range(-6, 7))


def orientation_rms(est, truth, valid=None):
    n = len(est)
    return orientation_errors({"orientation_deg": np.asarray(est, float),
                               "truth_orientation_deg": np.asarray(truth, float),
                               "orientation_valid": np.ones(n, bool) if valid is None
                               else np.asarray(valid, bool),
                               "axes_px": np.ones((n, 2))})


@pytest.mark.parametrize("delta", [90.0, -90.0, 89.999, -89.999, 90.001, -90.001, 179.0, 180.0,
                                   -180.0, 270.0, -270.0, 359.5, 0.0, 45.0, 135.0, -135.0])
@pytest.mark.parametrize("truth", [0.0, 30.0, -80.0, 89.5])
def test_an_axis_error_is_wrapped_on_180_degrees(delta, truth):
    out = orientation_rms([truth + delta], [truth])
    assert out["orientation_rmse_deg"] == pytest.approx(axial_error(truth + delta, truth),
                                                        abs=1e-9)
    assert out["orientation_rmse_deg"] <= 90.0 + 1e-12
    assert out["orientation_valid_frames"] == 1


def test_near_90_degrees_an_error_and_its_supplement_read_the_same():
    a = orientation_rms([10.0 + 90.25], [10.0])["orientation_rmse_deg"]
    b = orientation_rms([10.0 + 89.75], [10.0])["orientation_rmse_deg"]
    assert a == pytest.approx(89.75, abs=1e-9) and b == pytest.approx(89.75, abs=1e-9)


@settings(max_examples=200, deadline=None)
@given(st.lists(st.tuples(st.floats(-720, 720), st.floats(-90, 90), st.booleans()),
                min_size=1, max_size=20))
def test_the_rms_over_valid_passes_is_the_brute_force_rms(rows):
    est, truth, valid = (list(c) for c in zip(*rows, strict=True))
    out = orientation_rms(est, truth, valid)
    errors = [axial_error(e, t) for e, t, v in rows if v]
    assert out["orientation_valid_frames"] == len(errors)
    if errors:
        assert out["orientation_rmse_deg"] == pytest.approx(
            math.sqrt(sum(x * x for x in errors) / len(errors)), rel=1e-9, abs=1e-9)
    else:
        assert math.isnan(out["orientation_rmse_deg"])


# --- the filters' spans -----------------------------------------------------------------------


def nearest_odd_count(span_ns: int, period_ns: int) -> int:
    """The odd n >= 1 with n·period nearest to the span, exactly (Fractions); a tie goes to
    the longer filter, as the docstring's examples and the default filter have it."""
    best = None
    for n in range(1, 2 * (span_ns // period_ns) + 5, 2):
        d = abs(Fraction(n * period_ns) - span_ns)
        if best is None or d <= best[0]:
            best = (d, n)
    return best[1]


@pytest.mark.parametrize("period_ns", [135_000, 498_000, 1, 7, 1_000_003])
def test_median_for_span_at_and_around_every_tie(period_ns):
    for k in range(0, 12):
        tie = 2 * k * period_ns  # equidistant from (2k − 1) and (2k + 1) centroids
        for span in (tie - 1, tie, tie + 1, (2 * k + 1) * period_ns):
            if span >= 0:
                assert median_for_span(span, period_ns) == nearest_odd_count(span, period_ns)


@settings(max_examples=300, deadline=None)
@given(st.integers(0, 10**9), st.integers(1, 10**7))
def test_median_for_span_is_the_nearest_odd_count(span_ns, period_ns):
    if span_ns // period_ns > 2000:
        return  # the brute search's range
    assert median_for_span(span_ns, period_ns) == nearest_odd_count(span_ns, period_ns)


@pytest.mark.parametrize("median", [1, 2, 3, 5, 10**4])
@pytest.mark.parametrize("period_ns", [135_000, 498_000, 3])
def test_filter_of_names_the_span_the_count_covers(median, period_ns):
    out = filter_of(median, period_ns, asked_span_ns=400_000)
    assert out["name"] == ("none" if median == 1 else "median")
    assert out["centroids"] == median
    assert Fraction(out["span_us"]).limit_denominator(10**6) == Fraction(median * period_ns,
                                                                         1000)
    assert out["asked_span_us"] == 400.0
    assert filter_of(median, period_ns)["asked_span_us"] is None


# --- the dark reference (controller/firmware/background.py) ------------------------------------


class Block:
    def __init__(self, corrected, saturated):
        self.corrected, self.saturated = np.asarray(corrected), np.asarray(saturated)

    def __len__(self):
        return len(self.corrected) // 3


def kept_passes_by_loop(blocks, pattern_count=3):
    kept = []
    for b in blocks:
        for i in range(len(b.corrected) // pattern_count):
            slots = range(i * pattern_count, (i + 1) * pattern_count)
            if not any(bool(b.saturated[j]) for j in slots):
                kept.append([float(b.corrected[j]) for j in slots])
    return kept


@pytest.mark.parametrize("seed", range(6))
def test_a_pass_with_any_slot_saturated_is_left_out(seed):
    rng = np.random.default_rng(seed)
    blocks = [Block(rng.normal(100, 5, 3 * k), rng.random(3 * k) < 0.25) for k in (4, 0, 7, 1)]
    blocks.append(Block([1.0, 2.0, 3.0, 4.0, 5.0, 6.0], [False, True, False, False, False, False]))
    kept = kept_passes_by_loop(blocks)
    assert dark_triples(blocks, 3).tolist() == kept
    mean = [sum(t[p] for t in kept) / len(kept) for p in range(3)]
    assert mean_per_pattern(blocks, 3) == pytest.approx(mean, rel=1e-12)
    std = [math.sqrt(sum((t[p] - mean[p]) ** 2 for t in kept) / (len(kept) - 1))
           for p in range(3)]
    assert std_per_pattern(blocks, 3) == pytest.approx(std, rel=1e-9)


def test_only_some_slots_saturated_in_every_pass_leaves_none():
    blocks = [Block([1.0] * 6, [True, False, False, False, False, True])]
    with pytest.raises(ValueError, match="saturated"):
        dark_triples(blocks, 3)
    one = [Block([1.0, 2.0, 3.0, 9.0, 9.0, 9.0], [False, False, False, False, True, False])]
    assert dark_triples(one, 3).tolist() == [[1.0, 2.0, 3.0]]
    assert std_per_pattern(one, 3) == (0.0, 0.0, 0.0)  # one pass: no spread
    two = [Block([1.0, 2.0, 3.0, 9.0, 9.0, 9.0, 2.0, 4.0, 7.0], [False] * 3 + [True] + [False] * 5)]
    # two passes kept: the ddof-1 spread of two values is |a − b| / sqrt(2)
    assert std_per_pattern(two, 3) == pytest.approx([1 / math.sqrt(2), 2 / math.sqrt(2),
                                                     4 / math.sqrt(2)], rel=1e-12)


def frames_for_passes_by_loop(passes, pattern_count, pattern_period_ns, phase_ns,
                              frame_period_ns) -> int:
    """The fewest frames whose time holds the phase, ``passes`` whole passes and one slot to
    spare (the docstring), counted up frame by frame."""
    need = abs(phase_ns) + (passes * pattern_count + 1) * pattern_period_ns
    n = 1
    while n * frame_period_ns < need:
        n += 1
    return n


@pytest.mark.parametrize("passes", [1, 2, 3, 10, 33])
@pytest.mark.parametrize("pattern_period_ns,frame_period_ns", [(45_000, 45_000),
                                                              (45_000, 90_000),
                                                              (166_000, 45_000), (7, 3)])
@pytest.mark.parametrize("phase_ns", [0, 1, -45_000, 44_999])
def test_the_dark_run_spans_its_passes_and_one_slot(passes, pattern_period_ns, frame_period_ns,
                                                    phase_ns):
    seq = SimpleNamespace(frame_period_ns=frame_period_ns)
    got = dark_frames_needed(seq, passes, 3, pattern_period_ns, phase_ns)
    assert got == frames_for_passes_by_loop(passes, 3, pattern_period_ns, phase_ns,
                                            frame_period_ns)


# --- frame boundaries inside a pass (controller/plausibility.py) --------------------------------


def frame_starts_inside(start_ns: int, end_ns: int, period_ns: int) -> int:
    """Frame starts k·T with start < k·T < end, counted one by one."""
    return sum(1 for k in range(start_ns // period_ns, end_ns // period_ns + 2)
               if start_ns < k * period_ns < end_ns)


def slot_means_by_loop(light, period_ns, starts, ends):
    means = []
    for s, e in zip(starts, ends, strict=True):
        total = 0
        for k, level in enumerate(light):
            overlap = max(0, min(e, (k + 1) * period_ns) - max(s, k * period_ns))
            total += overlap * level
        means.append(total / (e - s))
    return means


def changed_by_loop(light, period_ns, step, starts, ends, boundaries=None):
    means = slot_means_by_loop(light, period_ns, starts, ends)
    b = frame_starts_inside(starts[0], ends[-1], period_ns) if boundaries is None else boundaries
    return max(means) - min(means) > b * step + max(means) / FIELD_EDGES_PX[1]


def edge_hinges(light, period, step, s, e) -> tuple[bool, bool, bool]:
    """Whether the verdict would flip with one boundary more, one fewer, or with a frame
    starting where the pass ends counted inside: the cases a count one off gets wrong."""
    verdict = changed_by_loop(light, period, step, s, e)
    b = frame_starts_inside(s[0], e[-1], period)
    inclusive = b + (e[-1] % period == 0)
    return (changed_by_loop(light, period, step, s, e, b + 1) != verdict,
            b > 0 and changed_by_loop(light, period, step, s, e, b - 1) != verdict,
            changed_by_loop(light, period, step, s, e, inclusive) != verdict)


@pytest.mark.parametrize("seed", range(4))
def test_light_changed_counts_the_frame_starts_inside_the_pass(seed):
    """A scene whose object comes and goes (dark frames between lit ones: a jump to dark is
    not a step of the lit light), passes at every offset against the frames, some starting
    or ending on a frame edge; each verdict = the loop's, and enough verdicts hinge on the
    count (one boundary more, one fewer, the end's frame counted) that a count one off fails."""
    rng = np.random.default_rng(seed)
    period = 1000
    light = np.where(rng.random(60) < 0.3, 0.0, 100.0 + 40.0 * rng.integers(0, 3, size=60))
    scene = SceneLight.of(light, period)
    lit_pairs = [abs(a - b) for a, b in zip(light[1:], light[:-1], strict=False)
                 if a > 0 and b > 0]
    step = max(lit_pairs, default=0.0)
    assert scene.step == step
    passes = [(first, int(rng.integers(200, 1500))) for first in range(0, 50_000, 89)]
    passes += [(4100, 300), (5000, 300), (5000, 1000), (6001, 333), (2000, 1000)]  # edges
    starts = [[first + i * slot for i in range(3)] for first, slot in passes]
    ends = [[x + slot for x in s] for s, (_, slot) in zip(starts, passes, strict=True)]
    expected = [changed_by_loop(light, period, step, s, e)
                for s, e in zip(starts, ends, strict=True)]
    got = scene.changed(np.array(starts), np.array(ends))
    assert got.tolist() == expected
    hinges = np.array([edge_hinges(light, period, step, s, e)
                       for s, e in zip(starts, ends, strict=True)])
    assert hinges.sum(axis=0).min() >= 1, hinges.sum(axis=0)
    assert 0 < sum(expected) < len(expected)


@pytest.mark.parametrize("s,e,expected", [(0, 1000, 0), (0, 1001, 1), (1, 1000, 0),
                                          (998, 1001, 1), (1000, 2000, 0), (1000, 3000, 1),
                                          (500, 3500, 3), (0, 3000, 2)])
def test_frame_starts_inside_a_pass_at_its_edges(s, e, expected):
    """The loop's count at the edges: a frame starting where the pass starts or ends is not
    inside it (the light before it is the pass's own)."""
    assert frame_starts_inside(s, e, 1000) == expected
    # SceneLight.changed with two frames differing by more than any spread: the verdict
    # follows the count exactly (one boundary inside allows the step)
    light = np.array([100.0, 200.0, 300.0, 400.0])
    scene = SceneLight.of(light, 1000)
    third = (e - s) // 3
    bounds = [s, s + third, s + 2 * third, e]
    starts, ends = np.array([bounds[:3]]), np.array([bounds[1:]])
    assert scene.changed(starts, ends).tolist() == [
        changed_by_loop(light, 1000, scene.step, bounds[:3], bounds[1:])]


# --- the field's edges and the fringe checks (controller/plausibility.py) -----------------------


def test_the_codes_text_names_every_code_in_order():
    from dmdbench.controller.plausibility import REASONS, codes_text

    text = codes_text()
    assert text == ("0 valid, 1 not finite, 2 no light, 3 saturated, 4 light changed, "
                    "5 outside field, 6 weak fringe, 7 phase wrap, 8 unresolved")
    assert len(REASONS) == 9


@pytest.mark.parametrize("value,inside", [(0.5 - 1e-9, False), (0.5, True), (0.5 + 1e-9, True),
                                          (32.0, True), (FIELD_EDGES_PX[1] - 1e-9, True),
                                          (FIELD_EDGES_PX[1], True),
                                          (FIELD_EDGES_PX[1] + 1e-9, False)])
def test_in_field_at_the_fields_edges(value, inside):
    from dmdbench.controller.plausibility import in_field

    mid = 32.0
    assert in_field(np.array([[value, mid], [mid, value]])).tolist() == [inside, inside]


def fringe_by_loop(reason, xy, modulus, sigma):
    """The docstring's rules row by row: weak where some axis's |C| <= k·σ; else a wrap where
    some axis's distance to the nearer field edge is <= N·k·σ/(2π·|C|)."""
    from dmdbench.contracts.geometry import GRID_N
    from dmdbench.controller.plausibility import BACKGROUND_SIGMAS, PHASE_WRAP, VALID, WEAK_FRINGE

    lo, hi = FIELD_EDGES_PX
    out = []
    for r, p, c, s in zip(reason, xy, modulus, sigma, strict=True):
        if r != VALID:
            out.append(int(r))
            continue
        k_sigma = [BACKGROUND_SIGMAS * float(v) for v in s]
        if any(float(c[a]) <= k_sigma[a] for a in range(2)):
            out.append(WEAK_FRINGE)
            continue
        reach = [GRID_N * k_sigma[a] / (2 * math.pi * float(c[a])) for a in range(2)]
        edge = [min(float(p[a]) - lo, hi - float(p[a])) for a in range(2)]
        out.append(PHASE_WRAP if any(edge[a] <= reach[a] for a in range(2)) else VALID)
    return out


def test_fringe_reasons_at_their_bounds():
    from dmdbench.contracts.geometry import GRID_N
    from dmdbench.controller.plausibility import BACKGROUND_SIGMAS, fringe_reasons

    k = BACKGROUND_SIGMAS
    sigma = 1.0
    c_edge = k * sigma  # |C| exactly k·σ: noise
    rows = []
    for c in (c_edge * (1 - 1e-12), c_edge, c_edge * (1 + 1e-9), 10 * c_edge, 0.0):
        rows.append(((32.0, 32.0), (c, 1e6), (sigma, sigma)))
    c = 20 * c_edge
    reach = GRID_N * k * sigma / (2 * math.pi * c)
    # either side of the reach by 1e-9 of it (exactly at it, N·kσ/(2π|C|) and the edge's
    # distance are each rounded once, in either order: no verdict to test there)
    for d in (reach * (1 - 1e-9), reach * (1 + 1e-9), 0.0):
        rows.append(((0.5 + d, 32.0), (c, 1e6), (sigma, sigma)))
        rows.append(((32.0, FIELD_EDGES_PX[1] - d), (1e6, c), (sigma, sigma)))
    rows.append(((32.0, 32.0), (1.0, 1.0), (0.0, 0.0)))  # noise not known: |C| > 0 is enough
    rows.append(((32.0, 32.0), (0.0, 1.0), (0.0, 0.0)))
    reason = np.zeros(len(rows) + 1, np.uint8)
    reason[-1] = 3  # an earlier reason stays
    rows.append(((32.0, 32.0), (0.0, 0.0), (1.0, 1.0)))
    xy = np.array([r[0] for r in rows])
    modulus = np.array([r[1] for r in rows])
    sig = np.array([r[2] for r in rows])
    got = fringe_reasons(reason, xy, modulus, sig).tolist()
    assert got == fringe_by_loop(reason, xy, modulus, sig)
    assert {6, 7, 0, 3} <= set(got)


# --- the dark run's request: its passes checked, its frames (background.py) -------------------


@pytest.mark.parametrize("passes", [0, -1, True, False, 1.0, 2.5, "3", np.float64(3.0)])
def test_background_passes_that_are_not_a_whole_count_are_refused(passes):
    seq = SimpleNamespace(frame_period_ns=45_000)
    with pytest.raises(ValueError, match="background passes must be an integer >= 1"):
        dark_frames_needed(seq, passes, 3, 45_000, 0)


def test_background_passes_at_the_run_size_limit():
    """passes × P slots against MAX_RUN_SAMPLES: at the limit taken, one pass beyond refused,
    the message naming the passes, the slots a pass and the fix."""
    from dmdbench.contracts.limits import MAX_RUN_SAMPLES, LimitError

    seq = SimpleNamespace(frame_period_ns=45_000)
    most = MAX_RUN_SAMPLES // 3
    assert dark_frames_needed(seq, most, 3, 45_000, 0) == most * 3 + 1
    assert dark_frames_needed(seq, np.int64(most), 3, 45_000, 0) == most * 3 + 1
    with pytest.raises(LimitError) as err:
        dark_frames_needed(seq, most + 1, 3, 45_000, 0)
    assert str(err.value) == (f"background_passes = {most + 1}: {(most + 1) * 3:,} slots in the "
                              f"dark run (3 a pass), more than the limit of "
                              f"{MAX_RUN_SAMPLES:,}; measure the background over fewer passes")


def test_a_dark_run_shorter_than_a_frame_is_one_frame():
    seq = SimpleNamespace(frame_period_ns=1_000_000)
    assert dark_frames_needed(seq, 1, 3, 7, 0) == 1  # 4 slots of 7 ns inside one frame
    assert dark_frames_needed(SimpleNamespace(frame_period_ns=28), 1, 3, 7, 0) == 1  # exactly
    assert dark_frames_needed(SimpleNamespace(frame_period_ns=27), 1, 3, 7, 0) == 2
    assert dark_frames_needed([0] * 9, None, 3, 7, 0) == 9  # None: as long as the sequence


@pytest.mark.parametrize("packing,shape", [("alp_binary_topdown", (768, 128)),
                                           ("uint8", (768, 1024))])
def test_the_dark_sequence_is_the_runs_shape_with_nothing_lit(packing, shape):
    from dmdbench.controller.firmware.background import dark_sequence

    seq = SimpleNamespace(frames=np.ones((4,) + shape, np.uint8), packing=packing,
                          frame_period_ns=45_000)
    dark = dark_sequence(seq, 7)
    assert len(dark) == 7 and dark.frames.shape == (7,) + shape
    assert dark.frames.dtype == np.uint8 and not dark.frames.any()
    assert not dark.frames.flags.writeable
    assert dark.packing == packing and dark.frame_period_ns == 45_000
    assert dark.duration_ns == 7 * 45_000
    assert dark.truth_centroid_grid.shape == (7, 2)
    assert dark.truth_centroid_grid.dtype == np.float64
    assert np.isnan(dark.truth_centroid_grid).all()
    assert dark.bbox.shape == (7, 4) and dark.bbox.dtype == np.int32 and not dark.bbox.any()


# --- the dark level's bound (controller/plausibility.py DarkLevel) ------------------------------


def bernstein_bound(weights, std, count, rounding) -> float:
    """t = b·L + sqrt((b·L)² + 2·v·L) + ρ, v = (Σ|w|σ)², b = max |w|·c, ρ = Σ|w|ρ, written out
    with Python floats (the module docstring)."""
    from dmdbench.controller.plausibility import TAIL_LOG

    aw = [abs(w) for w in weights]
    v = sum(a * s for a, s in zip(aw, std, strict=True)) ** 2
    b = max(a * c for a, c in zip(aw, count, strict=True))
    rho = sum(a * r for a, r in zip(aw, rounding, strict=True))
    return b * TAIL_LOG + math.sqrt((b * TAIL_LOG) ** 2 + 2 * v * TAIL_LOG) + rho


@pytest.mark.parametrize("weights", [(1.0, 0.0, 0.0), (1.0, -1.0, 0.5), (2.0, 2.0, 2.0)])
@pytest.mark.parametrize("count", [(0.0, 0.0, 0.0), (0.5, 3.0, 1.0), (4.0, 4.0, 4.0)])
def test_the_dark_bound_is_bernsteins(weights, count):
    from dmdbench.controller.plausibility import DarkLevel

    std, rounding, mean = (2.0, 1.0, 3.0), (0.5, 0.5, 0.0), (10.0, 20.0, 30.0)
    level = DarkLevel(mean, std, count, rounding)
    t = bernstein_bound(weights, std, count, rounding)
    assert level.bound(list(weights)) == pytest.approx(t, rel=1e-12)
    sub = sum(w * b for w, b in zip(weights, (1.0, 2.0, 4.0), strict=True))
    mu = sum(w * m for w, m in zip(weights, mean, strict=True))
    assert level.min_m00(1.5, weights, (1, 2, 4)) == pytest.approx(1.5 * (mu - sub + t),
                                                                   rel=1e-12)
    assert level.min_m00(2.0, weights) == pytest.approx(2.0 * (mu + t), rel=1e-12)


@pytest.mark.parametrize("a1", [0.0, -1.0, math.nan])
def test_the_dark_level_needs_a_positive_scale(a1):
    from dmdbench.controller.plausibility import DarkLevel

    level = DarkLevel((1.0,), (1.0,), (1.0,), (0.0,))
    with pytest.raises(ValueError, match="positive m00 scale"):
        level.min_m00(a1, (1.0,))
    assert level.min_m00(1e-300, (1.0,)) > 0


@pytest.mark.parametrize("parts", [((), (), (), ()), ((1.0,), (1.0, 2.0), (1.0,), (1.0,)),
                                   ((1.0, 2.0), (1.0, 2.0), (1.0, 2.0), (1.0,))])
def test_a_dark_level_needs_one_value_of_each_per_slot(parts):
    from dmdbench.controller.plausibility import DarkLevel

    with pytest.raises(ValueError, match="one value per slot"):
        DarkLevel(*parts)


@pytest.mark.parametrize("bad", [("std", -1e-300), ("count", -1.0), ("rounding", -0.5),
                                 ("mean", math.inf), ("std", math.nan)])
def test_a_dark_level_refuses_negative_spreads_and_non_finite_values(bad):
    from dmdbench.controller.plausibility import DarkLevel

    values = {"mean": (-5.0, 1.0), "std": (0.0, 1.0), "count": (0.0, 1.0),
              "rounding": (0.0, 1.0)}
    DarkLevel(**values)  # a negative mean (a background above the dark level) is fine
    key, v = bad
    values[key] = (1.0, v)
    with pytest.raises(ValueError, match="finite"):
        DarkLevel(**values)


def test_fringe_reasons_zero_modulus_and_noise_warn_nothing_and_keep_uint8():
    import warnings

    from dmdbench.controller.plausibility import WEAK_FRINGE, fringe_reasons

    with warnings.catch_warnings():
        warnings.simplefilter("error")  # 0/0 and x/0 are computed and must stay silent
        got = fringe_reasons([0, 0, 2], np.full((3, 2), 32.0),
                             np.array([[0.0, 1.0], [0.0, 0.0], [0.0, 0.0]]),
                             np.array([[1.0, 1.0], [0.0, 0.0], [1.0, 1.0]]))
    assert got.dtype == np.uint8
    assert got.tolist() == [WEAK_FRINGE, WEAK_FRINGE, 2]
