"""The controller follows the pattern clock it observes (issue 9, part 1).

DMD 2's crystal drifts against DMD 1's and its triggers jitter: the firmware numbers the slots
by their observed start times (controller.firmware.schedule.SlotClock), never by the configured
period. Long drifting runs are cheap here: a small static disk on few long frames, DMD 2 at
5 µs patterns (10^5 slots in half a second), an ideal bench whose only effects are the
[clocks] of a bench config written by the test. Expectations come from the slots the emulated
detector produced (the world's ``Run``), never from pinned counts.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from dmdbench.bench.config import load_config
from dmdbench.contracts.patterns import moment_patterns
from dmdbench.contracts.ports import MARK_SLOT, HardwareError
from dmdbench.controller.firmware import Controller, ControllerFault, FaultCause
from dmdbench.controller.firmware.schedule import ClockMismatch, SlotClock
from dmdbench.controller.run_file import RunWriter, read_run
from dmdbench.controller.settings import RunSettings
from dmdbench.sequences import load_sequence, parse_scene, render

from dmdbench.hardware import Faults, open_hardware
from tests.fakes import FakeSequence, TinyPatterns, stream_hardware, triple_values

PERIOD = 5_000  # ns: 10^5 slots in 0.5 s
JITTER = PERIOD / 10  # rms: a tenth of a slot
SAMPLE = PERIOD // 8  # sampled mode: 8 samples per slot
MODES = {"per-slot": 0, "sampled": SAMPLE}
SMALL_DISK = """
[sequence]
frames = {frames}
frame_period_us = {frame_us}
encoding = "binary"
[[objects]]
shape = "disk"
radius_px = 4
[objects.trajectory]
kind = "static"
position_px = [100.5, 140.5]
"""


@pytest.fixture(scope="module")
def long_disk():
    """200 frames × 2.6 ms: 0.52 s, 104 000 slots of 5 µs."""
    return render(parse_scene(SMALL_DISK.format(frames=200, frame_us=2600)))


@pytest.fixture(scope="module")
def short_disk():
    """20 frames × 1 ms: 4 000 slots of 5 µs."""
    return render(parse_scene(SMALL_DISK.format(frames=20, frame_us=1000)))


def _clock_config(tmp_path, drift_ppm, jitter_ns=JITTER, phase_ns=1234):
    """A bench config TOML: ideal but for DMD 2's clock."""
    cfg = replace(load_config("ideal").with_changes(
        clocks={"drift_ppm": drift_ppm, "trigger_jitter_ns_rms": jitter_ns,
                "phase_ns": phase_ns}), name="drifting", description="ideal, drifting DMD 2")
    path = tmp_path / f"clock_{drift_ppm:+g}.toml"
    path.write_text(cfg.to_toml())
    return load_config(path)


def _run(sequence, config, *, seed=3, sample_period_ns=0, faults=None, block_samples=16384,
         path=None):
    """A run through the Controller on emulated:// instruments: (report, the world's Run,
    the streams of every block)."""
    hw = open_hardware("emulated://?backend=numpy", config=config, seed=seed)
    if faults is not None:
        hw.world.faults = faults
    controller = Controller(hw, block_samples=block_samples)
    patterns = moment_patterns()
    controller.configure(sequence, patterns, PERIOD,
                         RunSettings(sample_period_ns=sample_period_ns, median=1))
    controller.arm()
    runs, blocks = [], []

    def keep(block):
        runs.append(hw.world.run)  # what the emulated detector produced
        blocks.append(block)

    if path is None:
        report = controller.run(on_block=keep)
    else:
        binary, scale = patterns.weights("dithered")
        with RunWriter(path, config_toml="[run]\n", patterns_binary=binary,
                       patterns_scale=scale) as writer:
            report = controller.run(writer, on_block=keep)
    streams = {k: np.concatenate([getattr(b, k) for b in blocks])
               for k in ("schedule", "intensities", "centroid", "valid", "truth")}
    return report, runs[0], streams


def _slot_times(run, sample_period_ns):
    """(start, end) of every slot as the detector reported it: per slot the slot's start (and
    the next slot's as its end); sampled, the time of the sample carrying each marker."""
    if sample_period_ns == 0:
        start = run.schedule[:, 0]
    else:
        start = run.t_ns[np.flatnonzero(run.markers & MARK_SLOT)]
    return start, np.append(start[1:], -1)


def _max_jitter(schedule):
    """Largest distance of a slot start from the straight line through all of them, in
    periods (a quarter-period tolerance about the tracked clock would drop those past 0.25)."""
    n = np.arange(len(schedule))
    line = np.polyval(np.polyfit(n, schedule[:, 0].astype(float), 1), n)
    return float(np.abs(schedule[:, 0] - line).max()) / PERIOD


# -- drift and jitter keep every triple -----------------------------------------------------------


@pytest.mark.parametrize("mode", MODES)
@pytest.mark.parametrize("drift_ppm", [500.0, -500.0])
def test_drift_and_jitter_keep_every_triple(long_disk, tmp_path, drift_ppm, mode):
    sample = MODES[mode]
    cfg = _clock_config(tmp_path, drift_ppm)
    report, run, out = _run(long_disk, cfg, sample_period_ns=sample, path=tmp_path / "run.h5")
    slots = len(run.schedule)
    assert slots >= 10**5 and _max_jitter(run.schedule) > 0.4  # the tails are in the run
    # a nominal clock would be off by drift × slots = 50 periods at the end of the run
    assert report.status == "complete"
    assert report.centroids == slots // 3 and report.stats["triples"] == slots // 3
    assert report.stats["broken_slots"] == report.stats["resyncs"] == 0
    assert report.stats["discarded_triples"] == report.stats["leading_slots"] == 0
    assert report.stats["clock_ppm"] == pytest.approx(drift_ppm, abs=10)
    assert report.stats["clock_jitter_ns_rms"] == pytest.approx(JITTER, rel=0.1)
    # /schedule: the slot times as the detector reported them, bit for bit
    recorded = read_run(tmp_path / "run.h5").schedule
    np.testing.assert_array_equal(recorded, out["schedule"])
    start, end = _slot_times(run, sample)
    np.testing.assert_array_equal(recorded[:, 0], start)
    np.testing.assert_array_equal(recorded[:-1, 1], end[:-1])
    np.testing.assert_array_equal(recorded[:, 2], np.tile([0, 1, 2], slots // 3))
    last = recorded[-1, 1] - recorded[-1, 0]  # the last slot: one tracked period
    assert last == round(report.stats["clock_period_ns"])
    if sample == 0:  # the slots as they happened on the projector's axis
        np.testing.assert_array_equal(recorded[:-1], run.schedule[:-1])


def test_a_clock_near_the_bound_is_followed_and_one_past_it_is_a_fault():
    # fakes: DMD 2 runs 0.9 % slow (followed), then 2 % slow (FAULT naming the measured ppm)
    period = 45_000
    hw = stream_hardware(triple_values(2000), period * 1009 // 1000, phase_ns=321)
    controller = Controller(hw, block_samples=1000)
    controller.configure(FakeSequence(), TinyPatterns(), period, RunSettings(median=1))
    controller.arm()
    report = controller.run()
    assert report.centroids == 2000 and report.stats["clock_ppm"] == pytest.approx(9000, abs=1)

    hw = stream_hardware(triple_values(200), period * 102 // 100)
    controller = Controller(hw, block_samples=1000)
    controller.configure(FakeSequence(), TinyPatterns(), period, RunSettings(median=1))
    controller.arm()
    with pytest.raises(ControllerFault, match=r"pattern clock mismatch.*\+20000 ppm"):
        controller.run()
    assert controller.fault.cause is FaultCause.CLOCK_MISMATCH


# -- breaks under drift cost exactly their own triples --------------------------------------------


@pytest.mark.parametrize("mode", MODES)
def test_a_missed_marker_under_drift_breaks_exactly_its_triple(long_disk, tmp_path, mode):
    sample = MODES[mode]
    cfg = _clock_config(tmp_path, 500.0)
    _, ref_run, ref = _run(long_disk, cfg, sample_period_ns=sample)
    passes = len(ref_run.schedule) // 3
    lost = passes * 9 // 10  # late in the run: a nominal clock would be 45 slots off by then
    report, run, out = _run(long_disk, cfg, sample_period_ns=sample,
                            faults=Faults(drop_marker_at=3 * lost + 1))
    np.testing.assert_array_equal(run.schedule, ref_run.schedule)  # the same slots
    assert report.centroids == passes - 1
    assert report.stats["resyncs"] == 1 and report.stats["discarded_triples"] == 1
    keep = np.arange(passes) != lost
    np.testing.assert_array_equal(out["schedule"].reshape(-1, 3, 3)[:-1],
                                  ref["schedule"].reshape(-1, 3, 3)[keep][:-1])
    np.testing.assert_array_equal(out["centroid"], ref["centroid"][keep])
    np.testing.assert_array_equal(out["truth"], ref["truth"][keep])


@pytest.mark.parametrize("mode", MODES)
@pytest.mark.parametrize("skip", [1, 2])
def test_a_run_starting_mid_triple_under_drift_aligns_on_the_first_s1(short_disk, tmp_path,
                                                                      mode, skip):
    sample = MODES[mode]
    cfg = _clock_config(tmp_path, -500.0)
    _, ref_run, ref = _run(short_disk, cfg, sample_period_ns=sample)
    passes = len(ref_run.schedule) // 3
    report, _, out = _run(short_disk, cfg, sample_period_ns=sample,
                          faults=Faults(skip_slots=skip))
    assert report.stats["leading_slots"] == 3 - skip and report.stats["resyncs"] == 0
    assert report.centroids == passes - 1
    np.testing.assert_array_equal(out["schedule"], ref["schedule"][3:])
    np.testing.assert_array_equal(out["centroid"], ref["centroid"][1:])


@pytest.mark.parametrize("edit", ["repeated", "out of order"])
def test_repeated_and_out_of_order_slots_still_break_under_drift(edit):
    period, passes, bad = 45_000, 600, 450

    def tamper(values, markers, t_ns, saturated):
        s = 3 * bad + 1
        if edit == "repeated":
            t_ns[s] = t_ns[s - 1]
        else:
            t_ns[[s, s + 1]] = t_ns[[s + 1, s]]

    hw = stream_hardware(triple_values(passes), period + 9, tamper=tamper)  # +200 ppm
    controller = Controller(hw, block_samples=64)
    controller.configure(FakeSequence(), TinyPatterns(), period, RunSettings(median=1))
    controller.arm()
    blocks = []
    report = controller.run(on_block=blocks.append)
    assert report.centroids == passes - 1
    assert report.stats["resyncs"] == 1 and report.stats["discarded_triples"] == 1
    starts = np.concatenate([b.schedule for b in blocks])[::3, 0]
    np.testing.assert_array_equal(starts, np.delete(np.arange(passes), bad) * 3 * (period + 9))


# -- streaming: the result does not depend on the blocks ------------------------------------------


@pytest.mark.parametrize("mode", MODES)
def test_results_do_not_depend_on_the_block_size(short_disk, tmp_path, mode):
    cfg = _clock_config(tmp_path, 500.0)
    faults = Faults(skip_slots=1, drop_marker_at=(301, 2000))
    runs = [_run(short_disk, cfg, sample_period_ns=MODES[mode], faults=faults, block_samples=b)
            for b in (16384, 4096, 7)]
    (ref_report, _, ref), others = runs[0], runs[1:]
    assert ref_report.stats["discarded_triples"] == 2
    for report, _, out in others:
        assert report.stats == ref_report.stats
        for key in ref:
            np.testing.assert_array_equal(out[key], ref[key], err_msg=key)


# -- fig5 on the harsh bench --------------------------------------------------------------------


def test_fig5_on_the_harsh_bench_at_45_us_keeps_its_triples():
    from dmdbench.workflows.run import run_with_controller
    from tests.oracle import direct_run

    fig5 = load_sequence("fig5")
    harsh = load_config("harsh")
    direct = direct_run(fig5, 45, backend="numpy", config=harsh, seed=0)
    ctrl = run_with_controller(fig5, 45, settings=RunSettings(median=5),
                               hardware="emulated://?backend=numpy", config=harsh, seed=0)
    passes = len(direct.valid)
    assert passes == 536 and len(ctrl.valid) >= 530
    assert len(ctrl.valid) == passes  # every one, in fact: 200 ppm, 300 ns rms
    np.testing.assert_array_equal(ctrl.intensities, direct.intensities)
    np.testing.assert_array_equal(ctrl.schedule[:-1], direct.schedule[:-1])
    np.testing.assert_array_equal(ctrl.truth[:-1], direct.truth[:-1])


def test_sampled_mode_runs_under_a_clocks_only_config_and_nothing_else(tmp_path):
    clocks = _clock_config(tmp_path, 300.0)
    with open_hardware("emulated://?backend=numpy", config=clocks) as hw:
        hw.detector.configure(sample_period_ns=SAMPLE)
        with pytest.raises(HardwareError, match="gain"):
            hw.detector.configure(gain=2.0, sample_period_ns=SAMPLE)
    dark_time = clocks.with_changes(pattern_dmd={"transition_ns": 100})
    with open_hardware("emulated://?backend=numpy", config=dark_time) as hw:
        with pytest.raises(HardwareError, match="per slot"):
            hw.detector.configure(sample_period_ns=SAMPLE)


# -- the slot clock on its own ------------------------------------------------------------------


def _drifting_starts(count, drift_ppm, jitter, seed, period=45_000, phase=17_000):
    rng = np.random.default_rng(seed)
    n = np.arange(count)
    t = phase + np.rint(n * period * (1 + drift_ppm * 1e-6) + jitter * period
                        * rng.standard_normal(count)).astype(np.int64)
    return n, t


def _slots(t, ok=None):
    m = len(t)
    return {"t_ns": t, "value": np.zeros(m), "saturated": np.zeros(m, bool),
            "first": np.zeros(m, bool), "ok": np.ones(m, bool) if ok is None else ok,
            "end_ns": np.full(m, -1, np.int64)}


@pytest.mark.parametrize("drift_ppm", [-500.0, 0.0, 500.0, 5000.0])
def test_the_slot_clock_numbers_every_slot_through_gaps_in_any_blocks(drift_ppm):
    n, t = _drifting_starts(200_000, drift_ppm, 0.1 if abs(drift_ppm) <= 500 else 0.02, 7)
    gone = np.random.default_rng(8).random(len(n)) < 0.01  # 1 % of the slots never reported
    n, t = n[~gone] - n[~gone][0], t[~gone]
    rng = np.random.default_rng(9)
    cuts = np.unique(np.r_[0, rng.integers(0, len(t), 40), 5, 6, len(t)])
    clock = SlotClock(45_000)
    got = [clock.index(_slots(t[a:b]), final=b == len(t))["n"]
           for a, b in zip(cuts[:-1], cuts[1:], strict=True)]
    np.testing.assert_array_equal(np.concatenate(got), n)
    assert clock.ppm == pytest.approx(drift_ppm, abs=5)


def test_the_slot_clock_refuses_a_clock_off_by_more_than_one_percent():
    _, t = _drifting_starts(500, -15_000.0, 0.01, 1)
    with pytest.raises(ClockMismatch, match=r"runs -1\d{4} ppm .* configured period of 45000 ns"):
        SlotClock(45_000).index(_slots(t), final=True)
    _, t = _drifting_starts(500, 9_000.0, 0.01, 1)
    assert SlotClock(45_000).index(_slots(t), final=True)["n"].tolist() == list(range(500))


def test_a_sampled_slot_spanning_two_tracked_slots_is_seen():
    _, t = _drifting_starts(300, 800.0, 0.05, 2)
    slots = _slots(np.delete(t, 101))  # slot 100's run swallowed slot 101 (missed trigger)
    slots["end_ns"] = np.append(slots["t_ns"][1:], t[-1] + 2 * 45_000)  # so did the last one
    out = SlotClock(45_000).index(slots, final=True)
    # the index steps by two after slot 100 (TripleAssembler breaks it); the last slot's own
    # samples span two tracked slots
    assert out["n"][99:102].tolist() == [99, 100, 102]
    assert np.flatnonzero(~out["ok"]).tolist() == [len(out["n"]) - 1]
