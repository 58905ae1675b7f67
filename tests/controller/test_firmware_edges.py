"""Tests for the firmware's mutation survivors (benchmarks/mutation.py): the step mapping of
display programs whose steps last several ticks, repeated slots across blocks, the clock's
plausibility bound at its edges, a late trigger at a chunk's start, and the truth's
orientation over a window of frames. Every expectation is worked out by hand or by plain
numpy here, not taken from the code under test."""

from __future__ import annotations

import numpy as np
import pytest
from dmdbench.controller.firmware.pipeline import TruthTable
from dmdbench.controller.firmware.schedule import ClockMismatch, SlotClock, SlotSchedule
from dmdbench.controller.firmware.triples import TripleAssembler

pytestmark = pytest.mark.mutation

PROGRAM = [(0, 1), (1, 2), (2, 1)]  # S1 one tick, S2 two, S3 one: U = 4 ticks, S = 3 steps


def slots(ticks, first, ok=None):
    ticks = np.asarray(ticks, np.int64)
    m = len(ticks)
    return {"n": ticks, "t_ns": 1000 * ticks, "value": 10.0 * np.arange(1, m + 1),
            "saturated": np.zeros(m, bool), "first": np.isin(ticks, first),
            "ok": np.ones(m, bool) if ok is None else np.asarray(ok, bool)}


def assemble(assembler, s, final=True):
    return assembler.assemble(s, final=final, period_ns=1000.0)


def test_steps_are_counted_from_the_first_s1_even_when_the_run_starts_mid_pass():
    # ticks 1 (S2) and 3 (S3) come before the first S1 at tick 4; passes start every 4 ticks
    a = TripleAssembler(SlotSchedule(1000, pattern_count=3), PROGRAM)
    triples, used = assemble(a, slots([1, 3, 4, 5, 7, 8, 9, 11], first=[4, 8]))
    assert triples.n0.tolist() == [0, 3]  # passes 0 and 1, in steps from the first S1
    assert triples.values.tolist() == [[30, 40, 50], [60, 70, 80]]
    assert a.stats.leading_slots == 2 and a.stats.broken_slots == 0 and used == 8


def test_one_s1_is_enough_to_start():
    a = TripleAssembler(SlotSchedule(1000, pattern_count=3), PROGRAM)
    triples, _ = assemble(a, slots([4, 5, 7], first=[4]))
    assert triples.n0.tolist() == [0] and triples.values.tolist() == [[10, 20, 30]]


def test_before_any_s1_every_slot_is_broken():
    a = TripleAssembler(SlotSchedule(1000, pattern_count=3), PROGRAM)
    triples, _ = assemble(a, slots([1, 3, 5, 7], first=[]))
    assert len(triples.n0) == 0 and a.stats.broken_slots == 4


@pytest.mark.parametrize("ticks, ok, passes", [
    # S2 of pass 0 lost its marker: pass 0 is lost, pass 1 (step 3) stands
    ([0, 1, 3, 4, 5, 7], [True, False, True, True, True, True], [3]),
    # tick 2 is inside S2's two ticks, where no step starts: broken, and 0, 1, [2], 3 is no
    # whole pass, nor is 4, 5 without its S3
    ([0, 1, 2, 3, 4, 5], [True] * 6, []),
])
def test_a_broken_slot_or_one_inside_a_step_breaks_its_pass(ticks, ok, passes):
    a = TripleAssembler(SlotSchedule(1000, pattern_count=3), PROGRAM)
    triples, _ = assemble(a, slots(ticks, first=[0, 4], ok=ok))
    assert a.stats.broken_slots == 1 and triples.n0.tolist() == passes


def test_a_last_slot_inside_a_step_is_broken_though_it_follows_on():
    # tick 6 is inside pass 1's S2 (ticks 5, 6): it maps to step 3, one after pass 0's S3
    a = TripleAssembler(SlotSchedule(1000, pattern_count=3), PROGRAM)
    triples, _ = assemble(a, slots([0, 1, 3, 6], first=[0]))
    assert triples.n0.tolist() == [0] and a.stats.broken_slots == 1


def test_a_slot_repeated_across_blocks_is_broken():
    a = TripleAssembler(SlotSchedule(1000, pattern_count=3))
    first, used = assemble(a, slots([0, 1, 2, 3], first=[0, 3]), final=False)
    assert first.n0.tolist() == [0] and used == 3
    broken = a.stats.broken_slots
    second, _ = assemble(a, slots([2, 3, 4, 5], first=[0, 3]))  # slot 2 again, then a pass
    assert second.n0.tolist() == [3]
    assert a.stats.broken_slots - broken == 1  # the repeated slot, and only it


# -- the clock's plausibility bound: |ppm| − 4 se > max_ppm faults -----------------------------

NOMINAL = 1_000_000  # ns: a slope of s ns a slot is s ppm


@pytest.mark.parametrize("ppm, se, faults", [
    (10_400.0, 100.0, False),        # exactly on the bound: still plausible
    (10_450.0, 100.0, True),         # 4 se past it
    (10_350.0, 100.0, False),        # within 4 se of it
    (10_400.0002, 100.0, True),      # a hair past the bound
    (-10_450.0, 100.0, True),        # either way
])
def test_the_clock_bound_at_its_edge(ppm, se, faults):
    clock = SlotClock(NOMINAL, max_ppm=10_000)
    if faults:
        with pytest.raises(ClockMismatch):
            clock._check(ppm, se * se, 100)
    else:
        clock._check(ppm, se * se, 100)


def test_the_fault_reports_ppm_and_its_standard_error():
    clock = SlotClock(NOMINAL, max_ppm=10_000)
    with pytest.raises(ClockMismatch, match=r"\+500000 ppm \(± 2\)"):
        clock._check(500_000.4, 2.499999 ** 2, 100)


# -- a trigger more than half a period late at the start of a chunk ---------------------------

@pytest.mark.parametrize("late", [0.55, 0.7])
def test_a_late_trigger_at_a_chunk_start_takes_the_free_index(late):
    period = 45_000
    t = np.arange(80, dtype=np.int64) * period
    t[39] += int(late * period)  # the first slot the second chunk numbers
    clock = SlotClock(period)
    first = clock.index(slots_of(t[:40]), final=False)  # 39 numbered (one held): a chunk
    assert len(first["n"]) == 39
    second = clock.index(slots_of(t[40:]), final=True)
    n = np.concatenate([first["n"], second["n"]])
    assert n.tolist() == list(range(80))


def numbered(t, blocks=(40,)):
    clock, out, i = SlotClock(45_000), [], 0
    for j in [*blocks, len(t)]:
        out.append(clock.index(slots_of(t[i:j]), final=j == len(t))["n"])
        i = j
    return np.concatenate(out)


def test_only_a_free_index_beside_it_takes_a_late_slot():
    """Slots 38 and 39 both 0.55 periods late: 38 takes 39 (nothing collides there), 39
    collides with 40 and the index before it is taken, so it stays: a trigger misnumbered,
    never two slots moved onto one index."""
    t = np.arange(80, dtype=np.int64) * 45_000
    t[[38, 39]] += int(0.55 * 45_000)
    n = numbered(t)
    assert n[36:42].tolist() == [36, 37, 39, 40, 40, 41]


def test_an_early_slot_takes_the_free_index_after_it_and_its_neighbour_keeps_its_own():
    """Slot 38 missing, slot 40 0.6 periods early: 39 and 40 both round to 39; only 40 is
    far enough off to move (to the free 40); 39, on time, keeps 39 though 38 is free."""
    t = np.arange(80, dtype=np.int64) * 45_000
    t[40] -= int(0.6 * 45_000)
    t = np.delete(t, 38)
    n = numbered(t)
    assert n[36:41].tolist() == [36, 37, 39, 40, 41]


def slots_of(t):
    m = len(t)
    return {"t_ns": t, "value": np.zeros(m), "saturated": np.zeros(m, bool),
            "first": np.zeros(m, bool), "ok": np.ones(m, bool),
            "end_ns": np.full(m, -1, np.int64)}


# -- the truth's orientation over a window -----------------------------------------------------

def test_the_window_orientation_is_that_of_the_frames_mixture():
    """Two frames, each an ellipse of its own orientation and centre; a window over both sees
    their mixture: covariance = mean of (cov_k + d_k d_kᵀ) − d̄ d̄ᵀ (worked in numpy here)."""
    xy = np.array([[100.0, 120.0], [110.0, 90.0], [50.0, 50.0]])
    cov = np.array([[30.0, 10.0, 4.0], [12.0, 25.0, -6.0], [5.0, 5.0, 0.0]])
    table = TruthTable(xy, 1000, cov)
    centre = 128.5
    got = table.window_orientation(np.array([0, 0, 1000]), np.array([2000, 1000, 2000]),
                                   centre)
    for (a, b), angle in zip([(0, 2), (0, 1), (1, 2)], got, strict=True):
        d = xy[a:b] - xy[a:b].mean(axis=0)
        c = np.mean([[[v[0], v[2]], [v[2], v[1]]] for v in cov[a:b]], axis=0)
        c = c + np.mean([np.outer(e, e) for e in d], axis=0)
        w, vec = np.linalg.eigh(c)
        want = np.degrees(np.arctan2(vec[1, -1], vec[0, -1]))
        want = (want + 90.0) % 180.0 - 90.0
        assert abs(((angle - want) + 90.0) % 180.0 - 90.0) < 1e-9, (a, b, angle, want)


def test_without_second_moments_or_windows_the_orientation_is_nan():
    xy = np.array([[100.0, 120.0]])
    assert np.isnan(TruthTable(xy, 1000, None).window_orientation(
        np.array([0, 0]), np.array([1000, 1000]), 128.5)).tolist() == [True, True]
    assert np.isnan(TruthTable(None, 1000, np.ones((1, 3))).window_orientation(
        np.array([0]), np.array([1000]), 128.5)).tolist() == [True]
    out = TruthTable(xy, 1000, np.ones((1, 3))).window_orientation(
        np.zeros(0, np.int64), np.zeros(0, np.int64), 128.5)
    assert out.shape == (0,)
    one = TruthTable(xy, 1000, np.array([[30.0, 10.0, 0.0]])).window_orientation(
        np.array([0]), np.array([1000]), 128.5)
    assert one.tolist() == [0.0]  # one window: x is the long axis


@pytest.mark.parametrize("late, moves", [(0.74, True), (0.75, False)])
def test_a_late_slot_moves_only_less_than_rescue_from_the_free_index(late, moves):
    """Slot 50 ``late`` periods late rounds onto 51's index; 50 is free. Its distance to 50
    is ``late``: it moves back only below RESCUE (0.75), else it stays and collides."""
    t = np.arange(80, dtype=np.int64) * 45_000
    t[50] += round(late * 45_000)
    assert numbered(t)[49:52].tolist() == ([49, 50, 51] if moves else [49, 51, 51])


@pytest.mark.parametrize("early, moves", [(0.74, True), (0.75, False)])
def test_an_early_slot_moves_only_less_than_rescue_from_the_free_index(early, moves):
    t = np.arange(80, dtype=np.int64) * 45_000
    t[50] -= round(early * 45_000)  # rounds onto 49's index; 50 is free
    assert numbered(t)[49:52].tolist() == ([49, 50, 51] if moves else [49, 49, 51])


def test_the_flush_at_the_end_of_a_run_has_the_streams_dtypes():
    """The rows flushed at the end carry the same dtypes as a processed block's, so that the
    run file's streams keep theirs (schedule int64, saturated and valid bool)."""
    from dmdbench.controller.firmware.pipeline import BlockDSP, Reconstruction

    dsp = BlockDSP(SlotSchedule(45_000), TruthTable(None, 45_000), Reconstruction((1.0,) * 3, 3))
    out = dsp.flush()
    assert out.schedule.dtype == np.int64 and out.schedule.shape == (0, 3)
    assert out.saturated.dtype == np.bool_ and out.valid.dtype == np.bool_
    assert out.intensities.dtype == np.float64 and out.centroid.shape == (0, 2)


@pytest.mark.parametrize("first, starts", [
    ([3], [3]),        # S1's marker lost at 0: slots 0..2 are no triple
    ([0, 1, 4], [1, 4]),  # a second S1 at 1 breaks the pass begun at 0
    ([0, 2, 3], [3]),  # ... or at 2
])
def test_a_triple_begins_with_s1_and_holds_no_other(first, starts):
    a = TripleAssembler(SlotSchedule(1000, pattern_count=3))
    triples, _ = assemble(a, slots(np.arange(7), first=first))
    assert triples.n0.tolist() == starts


def test_combined_passes_take_the_background_off_every_slot_before_combining():
    """A pass of S = 4 slots combined into the P = 3 moments (m00 = s0 + s1, m10 = s2,
    m01 = s3), with a dark background of 5 on every slot: the centroid is that of the slots
    minus 5, combined (worked by hand)."""
    from dmdbench.controller.firmware.pipeline import BlockDSP, Reconstruction
    from dmdbench.controller.firmware.triples import Triples

    combine = np.array([[1, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]], float)
    dsp = BlockDSP(SlotSchedule(1000, pattern_count=4), TruthTable(None, 1000),
                   Reconstruction((1.0,) * 3, combine=combine, background=np.full(4, 5.0)))
    values = np.array([[55.0, 55.0, 505.0, 305.0], [25.0, 45.0, 3005.0, 1205.0]])
    start = np.array([[0, 1000, 2000, 3000], [4000, 5000, 6000, 7000]])
    out = dsp.process(Triples(np.array([0, 4]), values, np.zeros((2, 4), bool), None, start,
                              start + 1000))
    np.testing.assert_allclose(out.centroid, [[500 / 100, 300 / 100], [3000 / 60, 1200 / 60]])
    assert out.valid.all() and out.corrected is not None
    assert out.schedule.tolist()[:4] == [[0, 1000, 0], [1000, 2000, 1], [2000, 3000, 2],
                                         [3000, 4000, 3]]


def test_a_block_without_corrections_reports_its_intensities_as_corrected():
    from dmdbench.controller.firmware.pipeline import BlockOutput

    z = np.zeros((0, 2))
    out = BlockOutput(np.zeros((0, 3), np.int64), np.arange(3.0), np.zeros(3, bool), z,
                      np.zeros(0, bool), z, z)
    assert out.corrected is out.intensities
    kept = BlockOutput(np.zeros((0, 3), np.int64), np.arange(3.0), np.zeros(3, bool), z,
                       np.zeros(0, bool), z, z, np.ones(3))
    assert kept.corrected.tolist() == [1, 1, 1]


def test_without_a_truth_every_window_averages_to_nan_pairs():
    table = TruthTable(None, 1000)
    got = table.window_average(np.array([0, 500]), np.array([1000, 1500]))
    assert got.shape == (2, 2) and np.isnan(got).all()
    assert TruthTable(np.ones((2, 2)), 1000).window_average(
        np.zeros(0, np.int64), np.zeros(0, np.int64)).shape == (0, 2)


def test_a_triples_last_slot_ends_at_the_next_slot_only_if_that_is_the_next_index():
    """Slot 2 is followed by a repeat of itself (broken, out of order): the triple's last slot
    then ends one tracked period after its start, as the run's very last slot does."""
    a = TripleAssembler(SlotSchedule(1000, pattern_count=3))
    s = slots([0, 1, 2, 2, 3, 4, 5], first=[0, 3])
    s["t_ns"] = np.array([0, 1000, 2000, 2500, 3000, 4000, 5000])
    triples, _ = a.assemble(s, final=True, period_ns=1010.0)
    assert triples.n0.tolist() == [0, 3]
    assert triples.end_ns.tolist() == [[1000, 2000, 3010], [4000, 5000, 6010]]


def test_counts_add_up_over_blocks():
    a = TripleAssembler(SlotSchedule(1000, pattern_count=3))
    # no S1 yet: of each block all but the last P slots (that might still begin one) are used
    assert assemble(a, slots(np.arange(0, 6), first=[]), final=False)[1] == 3
    assert assemble(a, slots(np.arange(3, 9), first=[]), final=False)[1] == 3
    assert a.stats.leading_slots == 6 and a.stats.triples == 0
    # passes at 9 and 13: S1s 4 apart, slot 12 in neither: a pass (partly) lost between them
    assemble(a, slots(np.arange(6, 16), first=[9, 13]))
    st = a.stats
    assert (st.slots, st.triples, st.leading_slots) == (3 + 3 + 10, 2, 6 + 3)
    assert (st.resyncs, st.discarded_triples, st.broken_slots) == (1, 1, 0)


def _moments2_readings(var=(30.0, 10.0, 5.0), xy=(100.0, 120.0), m00=1000.0, c=128.5):
    """One pass of the six moments (m00, m10, m01, a20, a02, a11 about (c, c)) of an object
    of central moments ``var`` at ``xy``, with unit pattern scales."""
    (vx, vy, cv), (x, y) = var, xy
    return np.array([m00, m00 * x, m00 * y, m00 * (vx + (x - c) ** 2),
                     m00 * (vy + (y - c) ** 2), m00 * (cv + (x - c) * (y - c))])


def _moments2_dsp(background=None):
    from dmdbench.controller.firmware.pipeline import BlockDSP, Reconstruction

    return BlockDSP(SlotSchedule(1000, pattern_count=6), TruthTable(None, 1000),
                    Reconstruction((1.0,) * 6, centre=128.5, background=background))


def _six_slot_triples(values, corrected=None):
    from dmdbench.controller.firmware.triples import Triples

    start = np.arange(6)[None, :] * 1000
    return Triples(np.array([0]), values[None, :], np.zeros((1, 6), bool),
                   None if corrected is None else corrected[None, :], start, start + 1000)


def test_second_moments_take_the_background_off_the_readings():
    """The same pass measured over a dark background b, with b subtracted, gives what the
    pass gives without any: the ellipse's long axis, ½·atan2(2·5, 30 − 10) = 13.28°."""
    r, b = _moments2_readings(), np.array([7.0, 11.0, 13.0, 17.0, 19.0, 23.0])
    plain = _moments2_dsp().process(_six_slot_triples(r))
    dark = _moments2_dsp(b).process(_six_slot_triples(r + b))
    want = np.degrees(0.5 * np.arctan2(10.0, 20.0))
    np.testing.assert_allclose(plain.orientation_deg, [want], atol=1e-9)
    np.testing.assert_allclose(dark.orientation_deg, plain.orientation_deg, atol=1e-9)
    np.testing.assert_allclose(dark.axes_px, plain.axes_px, rtol=1e-9)
    np.testing.assert_allclose(dark.centroid, [[100.0, 120.0]], rtol=1e-12)


def test_the_block_reports_the_corrected_readings_it_was_given():
    r = _moments2_readings()
    out = _moments2_dsp().process(_six_slot_triples(r, corrected=r * 0.5))
    np.testing.assert_array_equal(out.corrected, r * 0.5)
    np.testing.assert_array_equal(out.intensities, r)


def test_a_centre_without_six_moments_adds_no_orientation():
    from dmdbench.controller.firmware.pipeline import BlockDSP, Reconstruction
    from dmdbench.controller.firmware.triples import Triples

    dsp = BlockDSP(SlotSchedule(1000), TruthTable(None, 1000),
                   Reconstruction((1.0,) * 3, centre=128.5))
    start = np.array([[0, 1000, 2000]])
    out = dsp.process(Triples(np.array([0]), np.array([[100.0, 5000.0, 6000.0]]),
                              np.zeros((1, 3), bool), None, start, start + 1000))
    assert out.orientation_deg is None and out.axes_px is None
    np.testing.assert_allclose(out.centroid, [[50.0, 60.0]])


def test_a_pass_with_a_reading_that_is_not_finite_is_the_only_one_refused():
    from dmdbench.controller.firmware.pipeline import BlockDSP, Reconstruction
    from dmdbench.controller.firmware.triples import Triples
    from dmdbench.controller.plausibility import NOT_FINITE, VALID

    dsp = BlockDSP(SlotSchedule(1000), TruthTable(None, 1000), Reconstruction((1.0,) * 3))
    start = np.array([[0, 1000, 2000], [3000, 4000, 5000]])
    values = np.array([[100.0, 5000.0, 6000.0], [100.0, np.nan, 6000.0]])
    out = dsp.process(Triples(np.array([0, 3]), values, np.zeros((2, 3), bool), None, start,
                              start + 1000))
    assert out.reason.tolist() == [VALID, NOT_FINITE] and out.valid.tolist() == [True, False]


def test_a_saturated_pass_has_no_orientation():
    r = _moments2_readings()
    t = _six_slot_triples(r)
    sat = np.zeros((1, 6), bool)
    sat[0, 4] = True
    from dmdbench.controller.firmware.triples import Triples

    out = _moments2_dsp().process(Triples(t.n0, t.values, sat, None, t.start_ns, t.end_ns))
    assert out.valid.tolist() == [False] and np.isnan(out.orientation_deg).all()
    assert np.isfinite(_moments2_dsp().process(t).orientation_deg).all()


def test_the_truth_orientation_is_over_the_whole_pass():
    """A pass of six 1000 ns slots over six frames, each its own ellipse: the truth is that of
    the window from the first slot's start to the last one's end (window_orientation is
    checked against numpy above), not of any part of it."""
    from dmdbench.controller.firmware.pipeline import BlockDSP, Reconstruction

    xy = np.array([[100.0, 120.0], [101.0, 119.0], [103.0, 118.0], [104.0, 116.0],
                   [106.0, 115.0], [107.0, 113.0]])
    cov = np.array([[40.0, 5.0, 0.0], [30.0, 8.0, 6.0], [20.0, 10.0, 9.0], [12.0, 14.0, 10.0],
                    [8.0, 20.0, 6.0], [5.0, 30.0, -3.0]])
    table = TruthTable(xy, 1000, cov)
    dsp = BlockDSP(SlotSchedule(1000, pattern_count=6), table,
                   Reconstruction((1.0,) * 6, centre=128.5))
    out = dsp.process(_six_slot_triples(_moments2_readings()))
    whole = table.window_orientation(np.array([0]), np.array([6000]), 128.5)
    assert np.isfinite(whole).all()
    np.testing.assert_allclose(out.truth_orientation_deg, whole, atol=1e-12)
    for a, b in [(1000, 6000), (0, 2000), (0, 5000)]:  # any part of the pass differs
        part = table.window_orientation(np.array([a]), np.array([b]), 128.5)
        assert abs(part[0] - whole[0]) > 0.1


# -- the first line of the clock, and what the assembler passes on -----------------------------

@pytest.mark.parametrize("t0", [0, 7_000_003, 10**12 + 17])
def test_the_clock_numbers_from_its_first_slot_wherever_the_run_starts(t0):
    t = t0 + np.arange(70, dtype=np.int64) * 45_000 + 3 * (np.arange(70) % 5)
    n = numbered(t, blocks=(40,))
    assert n.tolist() == list(range(70))


@pytest.mark.parametrize("good", [2, 3, 5, 31])
def test_the_first_line_is_drawn_through_the_slots_that_arrived_whole(good):
    """The first 32 slots: only ``good`` of them whole (their markers arrived), the others
    stamped a third of a period late, all the same way. The line goes through the whole ones,
    so every slot keeps its index and the run's clock is the configured one."""
    period = 45_000
    t = np.arange(70, dtype=np.int64) * period
    ok = np.ones(70, bool)
    whole = np.rint(np.linspace(0, 31, good)).astype(int)
    bad = np.setdiff1d(np.arange(32), whole)
    ok[bad] = False
    t[bad] += period // 3
    clock = SlotClock(period)
    s = slots_of(t[:40])
    s["ok"] = ok[:40]
    first = clock.index(s, final=False)
    s2 = slots_of(t[40:])
    second = clock.index(s2, final=True)
    n = np.concatenate([first["n"], second["n"]])
    assert n.tolist() == list(range(70))
    assert abs(clock.period_ns - period) < 1.0


def test_the_assembler_passes_the_corrected_readings_with_their_triples():
    a = TripleAssembler(SlotSchedule(1000, pattern_count=3))
    s = slots([0, 1, 2, 3, 4, 5], first=[0, 3])
    s["corrected"] = s["value"] * 0.5
    triples, _ = assemble(a, s)
    assert triples.corrected.tolist() == [[5.0, 10.0, 15.0], [20.0, 25.0, 30.0]]
    assert triples.values.tolist() == [[10.0, 20.0, 30.0], [40.0, 50.0, 60.0]]


def test_no_slots_give_no_triples_of_every_field():
    a = TripleAssembler(SlotSchedule(1000, pattern_count=3))
    triples, used = assemble(a, slots(np.zeros(0, np.int64), first=[]), final=False)
    assert used == 0 and triples.values.shape == (0, 3) and triples.saturated.shape == (0, 3)
    assert triples.saturated.dtype == np.bool_
    assert triples.start_ns.dtype == np.int64 and triples.start_ns.shape == (0, 3)


@pytest.mark.parametrize("late", [0.3, -0.3, 0.45])
def test_a_jittered_first_slot_does_not_shift_the_line(late):
    """The first line is drawn in phase with all the first slots (their circular mean), not
    through the first one: slot 0 off by ``late`` periods, the rest on time, and every slot
    keeps its index."""
    t = np.arange(70, dtype=np.int64) * 45_000 + 90_000
    t[0] += round(late * 45_000)
    assert numbered(t).tolist() == list(range(70))
