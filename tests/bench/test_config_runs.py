"""Bench configs through the controller path, and the controller's bench corrections.

The emulated instruments model the bench config (bench.instruments.world), so a run through the
firmware equals the direct EmulatedBench acquisition bit for bit for the same seed, in process
and over ptys; the controller's background subtraction and detector deconvolution are its own
configuration (controller.firmware, controller.dsp)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from dmdbench.bench.config import load_config
from dmdbench.bench.emulator import EmulatedBench
from dmdbench.bench.pmt.stages import FirstOrderLowPass
from dmdbench.contracts.patterns import moment_patterns
from dmdbench.contracts.ports import HardwareError
from dmdbench.contracts.timeline import Clock
from dmdbench.controller.dsp import StreamingDeconvolution, first_order_inverse, triple_centroids
from dmdbench.controller.run_file import read_run
from dmdbench.controller.settings import RunSettings
from dmdbench.sequences import Sequence, load_sequence, parse_scene, render

from dmdbench.workflows.run import RunOptions, bench_config_of, run_with_controller
from tests.oracle import direct_run
from tests.scenes import static_disk

# not_under_mutants: bench configs through the CLI and served instruments
pytestmark = pytest.mark.not_under_mutants

NUMPY = "emulated://?backend=numpy"
OFF_CENTRE_DISK = static_disk(400, 10, (60.5, 190.5))


@pytest.fixture(scope="module")
def fig5_head(fig5):
    """The first 150 frames of fig5 (moving), small enough for the ptys."""
    n = 150
    return Sequence(fig5.frames[:n], fig5.packing, fig5.frame_period_ns,
                    fig5.truth_centroid_grid[:n], fig5.bbox[:n], fig5.scene, "fig5[:150]")


@pytest.fixture(scope="module")
def disk():
    """A static disk away from the field centre, where a background biases the centroid."""
    return render(parse_scene(OFF_CENTRE_DISK))


@pytest.fixture(scope="module")
def bright():
    """``paper`` with 10× the flux (and 1/10 the PMT gain: same volts), for small noise."""
    return load_config("paper").with_changes(light={"flux_pe_per_mirror_us": 0.05},
                                             pmt={"gain_e_per_pe": 1e5})


def _direct(sequence, period_ns, config, seed):
    bench = EmulatedBench(sequence, moment_patterns().binary, backend="numpy", config=config)
    return bench.acquire(Clock(period_ns), np.random.default_rng(seed))


def _bias(result) -> np.ndarray:
    """Mean (x, y) error of the valid raw centroids against the truth."""
    return (result.centroid[result.valid] - result.truth[result.valid]).mean(axis=0)


# -- the emulated instruments model the bench config ---------------------------------------------


@pytest.mark.parametrize("how", ["url", "keyword"])
def test_paper_through_the_controller_equals_the_direct_bench(fig5, how):
    hardware, options = ((f"{NUMPY}&config=paper&seed=3", {}) if how == "url"
                         else (NUMPY, {"config": load_config("paper"), "seed": 3}))
    ctrl = run_with_controller(fig5, 45, settings=RunSettings(median=5), hardware=hardware,
                               **options)
    acq = _direct(fig5, 45_000, load_config("paper"), 3)
    assert ctrl.intensities.dtype == acq.intensities.dtype
    np.testing.assert_array_equal(ctrl.intensities, acq.intensities)
    assert ctrl.controller["triples"] == len(acq.intensities) // 3 == 536
    direct = direct_run(fig5, 45, backend="numpy", config=load_config("paper"), seed=3)
    np.testing.assert_array_equal(ctrl.valid, direct.valid)
    np.testing.assert_array_equal(ctrl.centroid, direct.centroid)


def test_saturated_slots_reach_the_controller_and_invalidate_their_triples(fig5_head):
    clipping = load_config("paper").with_changes(digitizer={"input_range_v": 0.04})
    ctrl = run_with_controller(fig5_head, 45, settings=RunSettings(median=5), hardware=NUMPY,
                               config=clipping, seed=1)
    acq = _direct(fig5_head, 45_000, clipping, 1)
    assert 0 < acq.saturated.sum() < len(acq.saturated)
    np.testing.assert_array_equal(ctrl.intensities, acq.intensities)
    np.testing.assert_array_equal(ctrl.valid, ~acq.saturated.reshape(-1, 3).any(axis=1))


def test_over_ptys_the_served_config_equals_the_direct_bench(fig5_head):
    from dmdbench.bench.serve import serve

    with serve("pty", backend="numpy", config="paper", seed=5) as bench:
        ctrl = run_with_controller(fig5_head, 45, settings=RunSettings(median=5),
                                   hardware=bench.hardware_spec)
    np.testing.assert_array_equal(ctrl.intensities,
                                  _direct(fig5_head, 45_000, load_config("paper"), 5).intensities)
    corrections = RunSettings(median=5, background="measure", background_passes=16,
                              deconvolve_tau_us="auto")
    with serve("pty", backend="numpy", config="paper", seed=6) as bench:
        tau_us = FirstOrderLowPass(20_000.0).tau_ns / 1000  # "auto" needs the config: given
        ctrl = run_with_controller(fig5_head, 45,
                                   settings=corrections.replace(deconvolve_tau_us=tau_us),
                                   hardware=bench.hardware_spec)
    local = run_with_controller(fig5_head, 45, settings=corrections, hardware=NUMPY,
                                config=load_config("paper"), seed=6)
    assert ctrl.corrections["background_values"] == local.corrections["background_values"]
    np.testing.assert_array_equal(ctrl.centroid, local.centroid)


def test_ideal_config_is_no_config_bit_for_bit(fig5_head, ideal_config):
    plain = run_with_controller(fig5_head, 45, settings=RunSettings(median=5), hardware=NUMPY)
    ideal = run_with_controller(fig5_head, 45, settings=RunSettings(median=5), hardware=NUMPY,
                                config=ideal_config, seed=7)
    for name in ("intensities", "centroid", "centroid_filtered", "valid", "truth", "schedule"):
        a, b = getattr(ideal, name), getattr(plain, name)
        assert a.dtype == b.dtype
        np.testing.assert_array_equal(a, b, err_msg=name)
    assert ideal.errors == plain.errors


def test_workflows_take_a_loaded_config_not_a_name(fig5_head):
    """A config is loaded once, where it enters (bench.config.load_config): the workflows
    refuse a preset name rather than load it again."""
    from dmdbench.hardware import open_hardware
    from dmdbench.workflows import tradeoff
    from dmdbench.workflows.fidelity import effects_report

    calls = [lambda: run_with_controller(fig5_head, 45, settings=RunSettings(median=5),
                                         hardware=NUMPY, config="paper"),
             lambda: tradeoff.sweep(fig5_head, tradeoff.Grid((45.0,), ("dithered",), (None,)),
                                    config="paper"),
             lambda: effects_report(fig5_head, "paper", (45.0,)),
             lambda: open_hardware(NUMPY, config="paper")]
    for call in calls:
        with pytest.raises(TypeError, match="load_config"):
            call()


def test_a_config_is_refused_on_real_instruments_and_where_it_contradicts():
    from dmdbench.hardware import open_hardware

    real = "projector=/dev/a,pattern_dmd=/dev/b,detector=/dev/c"
    for config in (load_config("paper"), load_config("harsh")):
        with pytest.raises(ValueError, match="real instruments"):
            open_hardware(real, config=config)
    with pytest.raises(ValueError, match="config=paper in the URL"):
        open_hardware(f"{NUMPY}&config=paper", config=load_config("harsh"))
    with pytest.raises(ValueError, match="seed"):
        open_hardware(f"{NUMPY}&seed=1", seed=2)
    with pytest.raises(ValueError, match="real"):
        run_with_controller(None, 45, settings=RunSettings(median=5, deconvolve_tau_us="auto"),
                            hardware=real)
    with open_hardware(f"{NUMPY}&config=paper", config=load_config("paper"), seed=4) as hw:
        assert hw.world.config == load_config("paper") and hw.world.seed == 4
        with pytest.raises(HardwareError, match="per slot"):
            hw.detector.configure(sample_period_ns=1000)


# -- the controller's corrections ------------------------------------------------------------------


def test_measured_background_removes_the_bias_of_a_static_disk(disk, bright):
    no_bandwidth = bright.with_changes(pmt={"bandwidth_hz": None})
    raw = run_with_controller(disk, 90, settings=RunSettings(median=1), hardware=NUMPY,
                              config=no_bandwidth, seed=2)
    fixed = run_with_controller(disk, 90, settings=RunSettings(median=1, background="measure"),
                                hardware=NUMPY, config=no_bandwidth, seed=2)
    assert raw.valid.all() and fixed.valid.all() and len(raw.valid) == 66
    assert abs(_bias(raw)[0]) > 5 and np.hypot(*_bias(raw)) > 8  # pulled to the field centre
    assert np.all(np.abs(_bias(fixed)) < 1.0)
    assert fixed.corrections["background"] == "measured"
    b1, b2, b3 = fixed.corrections["background_values"]
    assert b1 > b2 > 0 and b1 > b3 > 0  # S1 (all ones) collects the most background


def test_background_and_deconvolution_remove_the_bias_of_the_detector_too(disk, bright):
    runs = {name: run_with_controller(disk, 90, settings=RunSettings(median=1, **options),
                                      hardware=NUMPY, config=bright, seed=2)
            for name, options in [("raw", {}), ("background", {"background": "measure"}),
                                  ("both", {"background": "measure",
                                            "deconvolve_tau_us": "auto"})]}
    assert abs(_bias(runs["raw"])[0]) > 15
    assert abs(_bias(runs["background"])[0]) > 10  # the 20 kHz detector's slot leakage stays
    assert np.all(np.abs(_bias(runs["both"])) < 1.0)
    tau = runs["both"].corrections["detector_tau_ns"]
    assert tau == FirstOrderLowPass(bright.pmt.bandwidth_hz).tau_ns


def test_a_given_background_is_subtracted_as_given(disk, bright):
    plain = run_with_controller(disk, 90, settings=RunSettings(median=1), hardware=NUMPY,
                                config=bright, seed=2)
    given = run_with_controller(disk, 90,
                                settings=RunSettings(median=1, background=(200.0, 110.0, 120.0)),
                                hardware=NUMPY, config=bright, seed=2)
    np.testing.assert_array_equal(given.intensities, plain.intensities)
    expect = triple_centroids(plain.intensities.reshape(-1, 3), moment_patterns().binary_scale,
                              background=np.array([200.0, 110.0, 120.0]))
    np.testing.assert_array_equal(given.centroid, expect.xy)
    assert given.corrections["background"] == "given"
    with pytest.raises(ValueError, match="one per pattern"):
        run_with_controller(disk, 90, settings=RunSettings(median=5, background=(1.0, 2.0)),
                            hardware=NUMPY)


def test_streaming_deconvolution_equals_the_whole_run_inverse():
    rng = np.random.default_rng(0)
    lowpass = FirstOrderLowPass(20_000.0)
    y = lowpass.apply(rng.uniform(0, 1000, 300), np.full(300, 45_000))
    whole = first_order_inverse(y, np.full(300, 45_000), lowpass.tau_ns)[0]
    stream = StreamingDeconvolution(lowpass.tau_ns, 45_000)
    cuts = [0, 1, 2, 50, 51, 177, 300]
    parts = [stream.push(y[a:b], np.arange(a, b) + 9) for a, b in zip(cuts, cuts[1:],
                                                                        strict=False)]
    np.testing.assert_array_equal(np.concatenate(parts), whole)
    restarted = StreamingDeconvolution(lowpass.tau_ns, 45_000)
    out = restarted.push(y, np.concatenate([np.arange(100), np.arange(101, 301)]))
    np.testing.assert_array_equal(out[:100], whole[:100])
    tail = first_order_inverse(y[100:], np.full(200, 45_000), lowpass.tau_ns)[0]
    np.testing.assert_array_equal(out[100:], tail)


def test_the_controller_deconvolves_block_wise_as_the_whole_run(fig5_head):
    tau = FirstOrderLowPass(20_000.0).tau_ns
    ctrl = run_with_controller(fig5_head, 45,
                               settings=RunSettings(deconvolve_tau_us=(tau) / 1000, median=1),
                               hardware=NUMPY, config=load_config("paper"), seed=1,
                               options=RunOptions(controller_options={"block_samples": 7}))
    assert ctrl.controller["leading_slots"] == 0 and ctrl.controller["broken_slots"] == 0
    corrected = first_order_inverse(ctrl.intensities, np.full(len(ctrl.intensities), 45_000),
                                    tau)[0]
    expect = triple_centroids(corrected.reshape(-1, 3), moment_patterns().binary_scale)
    np.testing.assert_array_equal(ctrl.centroid, np.where(expect.valid[:, None], expect.xy, 0))


# -- the command line ------------------------------------------------------------------------------


def test_cli_run_with_a_config_records_it_and_the_corrections(tmp_path, capsys):
    from dmdbench.cli import main

    plain, corrected = tmp_path / "paper.h5", tmp_path / "corrected.h5"
    base = ["run", "--sequence", "static-disk", "--backend", "numpy", "--config", "paper",
            "--seed", "1"]
    assert main([*base, "-o", str(plain)]) == 0
    assert main([*base, "--background", "measure", "--deconvolve-tau-us", "auto",
                 "-o", str(corrected)]) == 0
    assert "bench config paper" in capsys.readouterr().out
    run = read_run(plain)
    assert run.status == "complete" and len(run.valid) == 99  # DMD 2 runs 20 ppm slow
    assert bench_config_of(run.config) == load_config("paper")
    assert 'bench_config = "paper"' in run.config and "seed = 1" in run.config
    assert 'background = "none"' in run.config and 'deconvolution = "none"' in run.config
    acq = _direct(load_sequence("static-disk"), 45_000, load_config("paper"), 1)
    np.testing.assert_array_equal(run.intensities, acq.intensities)
    fixed = read_run(corrected)
    assert 'background = "measured"' in fixed.config and 'deconvolution = "auto"' in fixed.config
    assert "detector_tau_ns = 7957.74" in fixed.config


def test_cli_refuses_a_config_on_real_instruments_and_auto_without_one(tmp_path, capsys):
    from dmdbench.cli import main

    real = "projector=/dev/a,pattern_dmd=/dev/b,detector=/dev/c"
    out = str(tmp_path / "r.h5")
    assert main(["run", "--sequence", "static-disk", "--config", "paper", "--hardware", real,
                 "-o", out]) == 2
    assert "real instruments" in capsys.readouterr().err
    assert main(["run", "--sequence", "static-disk", "--encoding", "grey", "--hardware", real,
                 "-o", out]) == 2
    assert "binary" in capsys.readouterr().err


def test_compare_passes_config_seed_and_corrections_and_shares_g(fig5_head, tmp_path):
    from dmdbench import bench
    from dmdbench.workflows import compare

    fresh = replace(fig5_head)
    built = []
    real = bench.effects.pipeline.InnerProducts

    def counting(*args, **kwargs):
        built.append(args[0].shape)
        return real(*args, **kwargs)

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(bench.effects.pipeline, "InnerProducts", counting)
        results = compare.run_rates(fresh, (45.0, 166.0), hardware=NUMPY,
                                    config=load_config("paper"), seed=4,
                                    settings=RunSettings(deconvolve_tau_us="auto"))
    assert built == [(4, 768, 1024)]  # S1..S3 and the all-on pattern of the leakage, once
    np.testing.assert_array_equal(results[0].intensities,
                                  _direct(fresh, 45_000, load_config("paper"), 4).intensities)
    report = compare.summary(fresh, results, load_config("paper"), 4)
    assert {r["bench_config"] for r in report["runs"]} == {"paper"}
    assert {r["corrections"]["deconvolution"] for r in report["runs"]} == {"auto"}


def test_serve_and_tradeoff_take_a_config():
    from dmdbench.bench.serve import VirtualBench

    from dmdbench.cli import build_parser
    from dmdbench.workflows import tradeoff

    args = build_parser().parse_args(["serve", "--config", "paper"])
    assert args.config == "paper"
    assert VirtualBench(config="paper").world.config == load_config("paper")
    seq = load_sequence("static-disk")
    report = tradeoff.sweep(seq, tradeoff.Grid((45.0, 90.0), ("dithered",), (None,), seeds=(1,)),
                            config=load_config("paper"), backend="numpy")
    assert report["bench_config"] == "paper" and len(report["points"]) == 2
    with pytest.raises(ValueError, match="uniform pattern clock"):
        tradeoff.sweep(seq, tradeoff.Grid((45.0,), ("bitplanes:2",), (None,)),
                       config=load_config("paper"))
