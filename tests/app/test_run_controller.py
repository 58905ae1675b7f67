"""``dmdbench run`` through the controller equals the direct emulated path bit for bit."""

import numpy as np
import pytest
from dmdbench.bench.config import load_config
from dmdbench.contracts.patterns import moment_patterns
from dmdbench.controller.run_file import read_run
from dmdbench.controller.settings import RunSettings

from dmdbench.workflows.run import RunOptions, run_with_controller
from tests.fakes import world_hardware
from tests.oracle import direct_run

# not_under_mutants: `dmdbench run` through the CLI and served instruments
pytestmark = pytest.mark.not_under_mutants

STREAMS = ("schedule", "intensities", "centroid", "centroid_filtered", "valid", "truth")
RESULT_FIELDS = {"schedule": "schedule", "intensities": "intensities", "centroid": "centroid",
                 "centroid_filtered": "centroid_filtered", "valid": "valid", "truth": "truth"}
SUMMARY_KEYS = {"pattern_time_us", "plane_time_us", "frame_rate_hz", "centroids",
                "valid_centroids", "rmse_px", "rmse_mid_px", "rmse_window_px", "max_error_px",
                "wall_s", "run_file",
                "rmse_raw_px", "rmse_mid_raw_px", "rmse_window_raw_px", "max_error_raw_px",
                "filter", "gate_delay_us", "truth_outside_field"}


def _assert_same_results(a, b):
    for field in RESULT_FIELDS.values():
        x, y = getattr(a, field), getattr(b, field)
        assert x.dtype == y.dtype and x.shape == y.shape, field
        np.testing.assert_array_equal(x, y, err_msg=field)
    assert a.errors == b.errors


def _assert_same_files(path_a, path_b):
    a, b = read_run(path_a), read_run(path_b)
    assert a.status == b.status == "complete"
    for name in STREAMS:
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
    np.testing.assert_array_equal(a.patterns_binary, b.patterns_binary)
    np.testing.assert_array_equal(a.patterns_scale, b.patterns_scale)
    return a, b


@pytest.mark.parametrize("pattern_time_us, phase_ns", [(45, 0), (166, 20_000)])
def test_controller_on_fake_world_equals_direct_path(fig5, tmp_path, pattern_time_us, phase_ns):
    direct = direct_run(fig5, pattern_time_us, tmp_path / "direct.h5", phase_ns=phase_ns)
    ctrl = run_with_controller(fig5, pattern_time_us, tmp_path / "ctrl.h5",
                               settings=RunSettings(median=5, pattern_phase_ns=phase_ns),
                               hardware=world_hardware("opencl"),
                               options=RunOptions(controller_options={"block_samples": 200}))
    _assert_same_results(ctrl, direct)
    _, run = _assert_same_files(tmp_path / "ctrl.h5", tmp_path / "direct.h5")
    assert set(ctrl.summary()) == SUMMARY_KEYS
    assert ctrl.controller["resyncs"] == 0 and ctrl.controller["status"] == "complete"
    assert read_run(tmp_path / "ctrl.h5").attrs["detector_url"] == "fake://"


def test_grey_encoding_and_no_output_file(fig5):
    direct = direct_run(fig5, 45, encoding="grey")
    ctrl = run_with_controller(fig5, 45, settings=RunSettings(median=5, encoding="grey"),
                               hardware=world_hardware("opencl"))
    _assert_same_results(ctrl, direct)
    assert ctrl.path is None and ctrl.summary()["run_file"] is None


def test_emulated_drivers_equal_direct_path(fig5, tmp_path):
    direct = direct_run(fig5, 45, tmp_path / "direct.h5")
    ctrl = run_with_controller(fig5, 45, tmp_path / "ctrl.h5", settings=RunSettings(median=5),
                               hardware="emulated://")
    _assert_same_results(ctrl, direct)
    run, _ = _assert_same_files(tmp_path / "ctrl.h5", tmp_path / "direct.h5")
    assert run.attrs["projector_url"].startswith("emulated")
    assert run.attrs["compute_device"] == read_run(tmp_path / "direct.h5").attrs["compute_device"]


def test_cli_run_goes_through_the_controller(tmp_path, capsys):
    from dmdbench.cli import main

    out = tmp_path / "run.h5"
    assert main(["run", "--sequence", "static-disk", "--pattern-time-us", "45", "-o", str(out),
                 "--hardware", "emulated://"]) == 0
    run = read_run(out)
    assert run.status == "complete" and "controller" in run.config
    assert len(run.valid) == 100 and "centroids" in capsys.readouterr().out


@pytest.mark.parametrize("strategy", ["moments1", "moments2"])
def test_cli_run_makes_its_patterns_before_reading_the_sequence(tmp_path, monkeypatch,
                                                                strategy):
    """`dmdbench run` makes the run's patterns (workflows.run.patterns_for: dithered on a
    first run) before it loads the sequence, so a prefetched worker reads the file
    meanwhile, and the run shows those very patterns (they are not made again)."""
    from dmdbench.sequences import sequence_file

    from dmdbench.cli import main
    from dmdbench.workflows import run as workflow

    order, made = [], []
    patterns_for, load = workflow.patterns_for, sequence_file.load_sequence

    def spy_patterns(settings, patterns=None):
        order.append("patterns" if patterns is None else "given")
        made.append(patterns_for(settings, patterns))
        return made[-1]

    monkeypatch.setattr(workflow, "patterns_for", spy_patterns)
    monkeypatch.setattr(sequence_file, "load_sequence",
                        lambda spec: order.append("sequence") or load(spec))
    out = tmp_path / "run.h5"
    assert main(["run", "--sequence", "static-disk", "--strategy", strategy,
                 "-o", str(out)]) == 0
    assert order == ["patterns", "sequence", "given"]
    assert made[1] is made[0]
    np.testing.assert_array_equal(read_run(out).patterns_binary,
                                  np.asarray(made[0].planes).astype(bool))


def test_cli_refuses_a_bad_hardware_spec(tmp_path, capsys):
    from dmdbench.cli import main

    code = main(["run", "--sequence", "static-disk", "-o", str(tmp_path / "r.h5"),
                 "--hardware", "nonsense://x"])
    assert code != 0 and "nonsense" in capsys.readouterr().err


def test_patterns_default_is_the_moment_set(fig5):
    ctrl = run_with_controller(fig5, 45, settings=RunSettings(median=1),
                               hardware=world_hardware("opencl"))
    assert ctrl.controller["triples"] == 536 and ctrl.frame_rate_hz == pytest.approx(7407.4, 0.1)
    assert moment_patterns().count == 3


def test_serial_drivers_over_ptys_equal_direct_path(tmp_path):
    from dmdbench.bench.serve import serve

    from dmdbench.workflows.selftest import known_scene

    scene = known_scene(120)
    direct = direct_run(scene, 45, tmp_path / "direct.h5", backend="numpy")
    with serve("pty", backend="numpy") as bench:
        ctrl = run_with_controller(scene, 45, tmp_path / "ctrl.h5",
                                   settings=RunSettings(median=5), hardware=bench.hardware_spec)
    _assert_same_results(ctrl, direct)
    run, _ = _assert_same_files(tmp_path / "ctrl.h5", tmp_path / "direct.h5")
    assert run.attrs["detector_url"].startswith(("/dev/", "serial://"))
    assert run.attrs["compute_device"] == "n/a"


def test_a_bench_config_is_refused_on_real_instruments_and_ideal_is_the_controller_path(fig5):
    with pytest.raises(ValueError, match="real instruments"):
        run_with_controller(fig5, 45, settings=RunSettings(median=5),
                            hardware="projector=/dev/a,pattern_dmd=/dev/b,"
                                               "detector=/dev/c",
                            config=load_config("paper"))
    ideal = run_with_controller(fig5, 45, settings=RunSettings(median=5),
                                hardware=world_hardware("opencl"), config=load_config("ideal"))
    assert ideal.controller is not None
    _assert_same_results(ideal, direct_run(fig5, 45))


def test_run_refuses_pattern_times_below_the_dlp7000_minimum(tmp_path, capsys):
    from dmdbench.cli import main

    out = tmp_path / "fast.h5"
    assert main(["run", "--sequence", "static-disk", "--pattern-time-us", "30", "-o",
                 str(out)]) == 2
    err = capsys.readouterr().err
    assert "30 µs is below" in err and "44 µs" in err and not out.exists()
