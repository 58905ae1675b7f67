"""Gate delays from 0 to the slot: each one runs, or is refused before any work naming the
bound (issue 25, item 4). Inside DMD 2's transition the gate sees what the detector sees then:
no light before it (the mirrors are dark), the slot's whole light inside it."""

from __future__ import annotations

import numpy as np
import pytest
from dmdbench.bench.config import load_config
from dmdbench.bench.emulator import EmulatedBench
from dmdbench.contracts.patterns import moment_patterns
from dmdbench.contracts.timeline import Clock
from dmdbench.sequences.sequence_file import load_sequence

from dmdbench.cli import main

SLOT_NS = 45_000
TRANSITION_NS = 4_000  # the paper config's DMD 2 transition
DELAYS_NS = (0, 1_000, TRANSITION_NS - 1, TRANSITION_NS, TRANSITION_NS + 1, 20_000,
             SLOT_NS - 1)


@pytest.fixture(scope="module")
def short_fig5():
    seq = load_sequence("fig5")
    return type(seq)(seq.frames[:120], seq.packing, seq.frame_period_ns,
                     seq.truth_centroid_grid[:120], None if seq.bbox is None else seq.bbox[:120],
                     seq.scene, "fig5[:120]")


def _bench(seq, config):
    return EmulatedBench(seq, moment_patterns().binary, backend="numpy", config=config)


def test_the_paper_config_has_the_transition_these_cases_straddle():
    assert load_config("paper").pattern_dmd.transition_ns == TRANSITION_NS


@pytest.mark.parametrize("delay_ns", DELAYS_NS)
def test_a_transition_only_bench_integrates_what_the_gate_sees(short_fig5, delay_ns,
                                                                ideal_config):
    """No detector stage: the gate's value is the light of [max(s + D, s + t_tr), e), exactly:
    a gate inside the transition keeps the whole slot's light, one past it loses what it
    skips."""
    cfg = ideal_config.with_changes(pattern_dmd={"transition_ns": TRANSITION_NS})
    bench = _bench(short_fig5, cfg)
    clock = Clock(SLOT_NS, 0)
    whole = bench.acquire(clock, np.random.default_rng(0), truth=False)
    gated = bench.acquire(clock, np.random.default_rng(0), truth=False, gate_delay_ns=delay_ns)
    np.testing.assert_array_equal(gated.schedule, whole.schedule)  # the slots as triggered
    if delay_ns <= TRANSITION_NS:
        np.testing.assert_array_equal(gated.intensities, whole.intensities)
    else:
        s = whole.schedule
        expect = bench._effects().window_sums(s[:, 0] + delay_ns, s[:, 1], s[:, 2])
        np.testing.assert_array_equal(gated.intensities, expect)
        assert np.all(gated.intensities < whole.intensities + 1e-9)
        assert gated.intensities.sum() < whole.intensities.sum()


def test_a_slot_shorter_than_the_gate_keeps_its_last_ns(short_fig5):
    """Trigger jitter can make a slot shorter than a gate of the period less 1 ns: the gate
    then opens 1 ns before the next trigger (never an empty or reversed window)."""
    from dmdbench.bench.effects.pipeline import gate_windows

    sched = np.array([[0, 45_000, 0], [45_000, 89_990, 1], [89_990, 135_000, 2]])
    gate = gate_windows(sched, SLOT_NS - 1)
    assert gate[:, 0].tolist() == [44_999, 89_989, 134_989]
    assert np.all(gate[:, 1] > gate[:, 0])
    with pytest.raises(ValueError, match=">= 0"):
        gate_windows(sched, -1)


def test_the_ideal_bench_refuses_a_gate_as_long_as_a_slot(short_fig5):
    """The ideal bench's slots are as programmed, so one no longer than the gate is refused
    (``refuse_short``), naming the first such slot; one ns shorter runs, a 1 ns gate."""
    from dmdbench.bench.effects.pipeline import gate_windows

    sched = np.array([[0, 45_000, 0], [45_000, 89_990, 1], [89_990, 135_000, 2]])
    with pytest.raises(ValueError, match=r"not shorter than slot 1 \(44990 ns\)"):
        gate_windows(sched, 44_990, refuse_short=True)
    assert gate_windows(sched, 44_989, refuse_short=True)[:, 0].tolist() == [
        44_989, 89_989, 134_979]
    np.testing.assert_array_equal(gate_windows(sched, 0, refuse_short=True), sched)
    bench = _bench(short_fig5, None)
    with pytest.raises(ValueError, match="not shorter than slot 0"):
        bench.acquire(Clock(SLOT_NS, 0), truth=False, gate_delay_ns=SLOT_NS)
    one_ns = bench.acquire(Clock(SLOT_NS, 0), truth=False, gate_delay_ns=SLOT_NS - 1)
    assert np.all(one_ns.intensities >= 0)


def _run(tmp_path, delay_us, config="paper"):
    out = tmp_path / f"gate_{delay_us}.h5"
    rc = main(["run", "--sequence", "static-disk", "--config", config, "--gate-delay-us",
               str(delay_us), "--backend", "numpy", "-o", str(out)])
    return rc, out


@pytest.mark.parametrize("delay_us", [0, 1, 4, 4.001, 20, 44.999])
def test_dmdbench_run_takes_every_gate_up_to_the_slot(tmp_path, capsys, delay_us):
    """Each gate runs to the end. Up to 20 µs every figure is there; 1 ns of gate under
    `paper` leaves the static disk too little light to tell from the dark level, which the
    run says (exit 1, the reason), never an internal error."""
    from dmdbench.controller.run_file import read_run

    rc, out = _run(tmp_path, delay_us)
    text = capsys.readouterr()
    assert rc == (0 if delay_us <= 20 else 1), text.err
    assert read_run(out).status == "complete"
    assert f"gate {delay_us:g} µs" in text.out
    assert "nan" not in text.out and "inf" not in text.out and "Traceback" not in text.err
    if rc:
        assert "no valid centroid of" in text.err and "no light" in text.err


@pytest.mark.parametrize("delay_us", [45, 46, 1000])
@pytest.mark.parametrize("config", ["paper", "ideal"])
def test_a_gate_as_long_as_the_slot_is_refused_before_any_work(tmp_path, capsys, delay_us,
                                                               config):
    rc, out = _run(tmp_path, delay_us, config)
    err = capsys.readouterr().err
    assert rc == 2 and len(err.strip().splitlines()) == 1, err
    assert "shorter than the pattern period (45 µs)" in err  # the bound, named
    assert not out.exists()


def test_ideal_bench_at_the_slot_less_1_ns_tracks(tmp_path, capsys):
    """1 ns of light per slot, exact on the ideal bench: every centroid valid and at the
    static disk's truth."""
    rc, out = _run(tmp_path, 44.999, "ideal")
    assert rc == 0, capsys.readouterr().err
    import h5py

    with h5py.File(out, "r") as f:
        assert f["valid"][:].all()
        np.testing.assert_allclose(f["centroid"][:], f["truth"][:], atol=1.5)
