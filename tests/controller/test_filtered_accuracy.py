"""Raw and filtered errors side by side, the filter chosen by time, gated integration.

Expected values come from definitions written out here in plain numpy (the tracking error (a)
as README defines it, a brute-force nearest odd count, a fine Euler integration of the
detector's τ·y' = u − y), never from the code under test.

What it expects: raw and filtered tracking errors = README's (a) written out as a loop over the
run file's `/centroid` and `/centroid_filtered` (held-out sequences, 1e-9); the span → odd
count = a brute-force search; the gate: ideal light = lit mirrors × (T − D), the gated
detector's mean = an Euler integration of τ·y' = u − y over the gate, `gate_budget` = the step
response; the gate over a pty equals in-process bit for bit
"""

from __future__ import annotations

import json
import math

import h5py
import numpy as np
import pytest
from dmdbench.bench.config import load_config
from dmdbench.bench.emulator import EmulatedBench
from dmdbench.contracts.patterns import moment_patterns
from dmdbench.contracts.timeline import Clock
from dmdbench.controller.firmware.controller import median_for_span
from dmdbench.controller.settings import RunSettings
from dmdbench.sequences import parse_scene, render

from dmdbench.cli import build_parser
from dmdbench.workflows.run import run_with_controller
from dmdbench.workflows.tradeoff import gate_budget
from tests.paths import REPO_ROOT
from tests.scenes import held_out_ellipse, static_disk

pytestmark = pytest.mark.oracle

NUMPY = "emulated://?backend=numpy"


@pytest.fixture(scope="module")
def held_out():
    """Two sequences no figure was chosen on: a disk on an ellipse with a ~1.2 kHz vibration,
    and the same at a slower vibration (short, so the suite stays fast)."""
    return [render(parse_scene(held_out_ellipse(240))),
            render(parse_scene(held_out_ellipse(200, vibration_period_us=1500)))]


def oracle_tracking_rmse(xy, valid, schedule, truth_frames, frame_period_ns) -> dict:
    """README's (a), written out: centroid j sits at the middle of its window (start of its
    first slot, end of its last); every frame whose middle lies between the first and the
    last valid centroid is compared with the straight line between the two valid centroids
    around it; RMSE in x, y and r."""
    slots = len(schedule) // len(valid)
    mids = [(schedule[slots * j, 0] + schedule[slots * j + slots - 1, 1]) / 2
            for j in range(len(valid)) if valid[j]]
    pts = [xy[j] for j in range(len(valid)) if valid[j]]
    d = []
    for k, truth in enumerate(truth_frames):
        t = (k + 0.5) * frame_period_ns
        if not mids or t < mids[0] or t > mids[-1]:
            continue
        i = max(j for j in range(len(mids)) if mids[j] <= t)
        if mids[i] == t or i == len(mids) - 1:
            est = pts[i]
        else:
            w = (t - mids[i]) / (mids[i + 1] - mids[i])
            est = (1 - w) * pts[i] + w * pts[i + 1]
        d.append(est - truth)
    d = np.array(d)
    return {"x": math.sqrt((d[:, 0] ** 2).mean()), "y": math.sqrt((d[:, 1] ** 2).mean()),
            "r": math.sqrt((d**2).sum(axis=1).mean())}


@pytest.mark.parametrize("options", [{"median": 3}, {"median_us": 700.0, "gate_delay_us": 8}],
                         ids=["median3", "span700-gated"])
def test_raw_and_filtered_errors_equal_an_independent_metric_on_the_run_file(
        held_out, tmp_path, options):
    paper = load_config("paper").with_changes(light={"flux_pe_per_mirror_us": 0.1},
                                              pmt={"gain_e_per_pe": 5e4})
    for i, seq in enumerate(held_out):
        out = tmp_path / f"run{i}.h5"
        r = run_with_controller(seq, 45, out,
                                settings=RunSettings(background="measure", **options),
                                hardware=NUMPY, config=paper, seed=i)
        with h5py.File(out, "r") as f:
            raw, filt = f["centroid"][:], f["centroid_filtered"][:]
            valid, schedule = f["valid"][:], f["schedule"][:]
        assert not np.array_equal(raw, filt)  # the filter did something: two figures
        for name, xy in (("rmse_raw_px", raw), ("rmse_px", filt)):
            expected = oracle_tracking_rmse(xy, valid, schedule, seq.truth_centroid_grid,
                                            seq.frame_period_ns)
            for axis in "xyr":
                assert r.errors[name][axis] == pytest.approx(expected[axis], rel=1e-9), name


def test_summary_names_the_filter_and_counts_centroids(held_out):
    r = run_with_controller(held_out[0], 45, settings=RunSettings(median_us=700.0),
                            hardware=NUMPY)
    s = r.summary()
    assert s["centroids"] == len(r.valid) and s["valid_centroids"] == int(r.valid.sum())
    assert "frames" not in s and "valid_frames" not in s
    assert s["filter"] == {"name": "median", "centroids": 5, "span_us": 675.0,
                           "asked_span_us": 700.0}
    slow = run_with_controller(held_out[0], 166, settings=RunSettings(median_us=700.0),
                               hardware=NUMPY)
    assert slow.filter["centroids"] == 1 and slow.filter["name"] == "none"
    assert slow.errors["rmse_px"] == slow.errors["rmse_raw_px"]  # no filter: one figure


def nearest_odd(span_ns: int, period_ns: int) -> int:
    """Brute force: the odd k >= 1 whose k·period is nearest to the span (ties: the larger)."""
    best = 1
    for k in range(1, 2 * (span_ns // period_ns) + 4, 2):
        if abs(k * period_ns - span_ns) <= abs(best * period_ns - span_ns):
            best = k
    return best


@pytest.mark.parametrize("period_ns", [135_000, 498_000, 132_000, 3 * 44_000, 1_000])
def test_median_for_span_is_the_nearest_odd_count(period_ns):
    rng = np.random.default_rng(period_ns)
    spans = [0, 1, period_ns, 2 * period_ns, 3 * period_ns - 1, 675_000, 400_000,
             *rng.integers(0, 40 * period_ns, 50).tolist()]
    for span in spans:
        assert median_for_span(int(span), period_ns) == nearest_odd(int(span), period_ns), span
    for bad in (-1, 1.5, True):
        with pytest.raises(ValueError, match="median_span_ns"):
            median_for_span(bad, period_ns)


# -- gated integration ----------------------------------------------------------------------


@pytest.fixture(scope="module")
def disk():
    return render(parse_scene(static_disk(60, 10, (100.5, 140.5))))


@pytest.mark.parametrize("gate_ns", [0, 1, 7_000, 20_000, 44_999])
def test_ideal_gate_integrates_the_light_after_the_delay(disk, gate_ns):
    r = run_with_controller(disk, 45,
                            settings=RunSettings(median=5, gate_delay_us=gate_ns / 1000),
                            hardware=NUMPY)
    s1 = r.intensities[0::3]  # S1 is all ones over the field, the disk lies inside it
    expected = np.unpackbits(disk.frames[0], axis=-1).sum() * (45_000 - gate_ns)
    np.testing.assert_array_equal(s1, np.full(len(s1), float(expected)))
    assert r.gate_delay_us == gate_ns / 1000


def euler_gated(u: np.ndarray, slot_ns: int, gate_ns: int, tau_ns: float, dt: float = 1.0):
    """∫ over [gate, slot) of each slot of y, τ·y' = u − y, by explicit steps of dt ns (the
    rate u piecewise constant per slot, y settled at u[0] at the start)."""
    y, out = u[0], []
    steps = int(slot_ns / dt)
    for rate in u:
        acc = 0.0
        for i in range(steps):
            if i * dt >= gate_ns:
                acc += y * dt
            y += (rate - y) * dt / tau_ns
        out.append(acc)
    return np.array(out)


def test_gated_detector_mean_is_the_integral_of_the_response_over_the_gate(disk):
    quiet = load_config("paper").with_changes(
        light={"ambient_background_pe_per_us": 0.0, "flux_pe_per_mirror_us": 1.0},
        pmt={"excess_noise_factor": 1.0, "dark_count_rate_hz": 0.0},
        projector={"contrast_ratio": math.inf}, pattern_dmd={"contrast_ratio": math.inf,
                                                           "transition_ns": 0},
        optics={"blur_sigma_mirrors": 0.0}, digitizer={"bits": None},
        clocks={"drift_ppm": 0.0, "trigger_jitter_ns_rms": 0.0})
    bench = EmulatedBench(disk, moment_patterns().binary, backend="numpy", config=quiet)
    light = EmulatedBench(disk, moment_patterns().binary, backend="numpy").acquire(
        Clock(45_000)).intensities[:12]  # lit-mirror-ns per slot: the rate is that / 45 µs
    tau = 1e9 / (2 * math.pi * quiet.pmt.bandwidth_hz)

    class NoNoise(np.random.Generator):  # Poisson of a mean: replaced by the mean itself
        def poisson(self, lam, size=None):
            return np.asarray(lam, dtype=np.float64)

    for gate in (5_000, 12_000):
        got = bench.acquire(Clock(45_000), NoNoise(np.random.PCG64(0)),
                            gate_delay_ns=gate).intensities[:12]
        expected = euler_gated(light / 1000 / 45_000, 45_000, gate, tau, dt=2.0)
        np.testing.assert_allclose(got, expected, rtol=2e-3)


def test_gate_budget_against_the_step_response():
    paper = load_config("paper")
    tau = 1e9 / (2 * math.pi * paper.pmt.bandwidth_hz)
    for slot, gate in ((45_000, 0), (45_000, 10_000), (166_000, 20_000), (45_000, 30_000)):
        b = gate_budget(slot, gate, paper)
        after = euler_gated(np.array([1.0, 1.0, 0.0]), slot, gate, tau, dt=5.0)
        assert b["leakage"] == pytest.approx(after[2] / (slot - gate), rel=2e-3)
        tr = paper.pattern_dmd.transition_ns
        assert b["light_kept"] == pytest.approx((slot - max(gate, tr)) / (slot - tr))
    assert gate_budget(45_000, 10_000)["leakage"] == 0.0  # no bandwidth limit: no leakage


def test_gating_removes_leakage_at_the_cost_of_noise(disk):
    """On a static disk under paper physics the gate cuts the S1 → S2 leakage (the x bias)
    and keeps less light (a larger relative spread of S1)."""
    paper = load_config("paper").with_changes(light={"flux_pe_per_mirror_us": 0.2},
                                              pmt={"gain_e_per_pe": 2.5e4})
    runs = {g: run_with_controller(
                disk, 45, settings=RunSettings(background="measure", gate_delay_us=g, median=1),
                hardware=NUMPY, config=paper, seed=4)
            for g in (0, 15)}
    bias = {g: abs(np.mean(r.centroid[r.valid, 0] - r.truth[r.valid, 0]))
            for g, r in runs.items()}
    assert bias[15] < 0.5 * bias[0]


@pytest.mark.parametrize("kwargs, match", [
    ({"gate_delay_us": 45}, "shorter than the pattern period"),
    ({"gate_delay_us": 5, "deconvolve_tau_us": 8.0}, "deconvolution"),
    ({"gate_delay_us": 5, "sample_period_ns": 1000}, "per-slot"),
    ({"gate_delay_us": -1}, "gate_delay_us"),
    ({"gate_delay_us": 0.0001}, "whole number of ns"),
])
def test_bad_gates_are_refused_before_any_run(disk, kwargs, match):
    with pytest.raises(ValueError, match=match):
        run_with_controller(disk, 45, settings=RunSettings(**kwargs), hardware=NUMPY)


def test_the_gate_crosses_the_serial_protocol_bit_for_bit(disk):
    from dmdbench.bench.serve import serve

    paper = load_config("paper")
    with serve("pty", backend="numpy", config="paper", seed=2) as bench:
        served = run_with_controller(disk, 45, settings=RunSettings(median=5, gate_delay_us=9),
                                     hardware=bench.hardware_spec)
        assert bench.world.detector.gate_delay_ns == 9_000
    local = run_with_controller(disk, 45, settings=RunSettings(median=5, gate_delay_us=9),
                                hardware=NUMPY, config=paper, seed=2)
    np.testing.assert_array_equal(served.intensities, local.intensities)


def cli(argv):
    args = build_parser().parse_args(argv)
    return args.func(args)


def test_compare_records_the_gate_per_run_in_json_and_run_files(disk, tmp_path, capsys):
    out = tmp_path / "c"
    scene = tmp_path / "disk.toml"
    scene.write_text(static_disk(60, 10, (100.5, 140.5)))
    assert cli(["compare", "--sequence", str(scene), "--config", "paper", "--gate-delay-us",
                "10", "--json", "--hardware", NUMPY, "--seed", "1", "-o", str(out)]) == 0
    report = json.loads(capsys.readouterr().out)
    assert [r["gate_delay_us"] for r in report["runs"]] == [10.0, 10.0]
    # the one-time costs: dithering, G, and each frame's resolution under dithered patterns
    assert set(report["setup_s"]) == {"patterns_s", "inner_products_s", "resolution_s"}
    for r in report["runs"]:
        assert {"rmse_raw_px", "rmse_px", "filter", "centroids"} <= set(r)
        with h5py.File(r["run_file"], "r") as f:
            assert f.attrs["gate_delay_us"] == 10.0
            assert "gate_delay_us = 10.0" in f["config"][()].decode()


def test_tradeoff_sweeps_gate_delays(disk, tmp_path, capsys):
    scene = tmp_path / "disk.toml"
    scene.write_text(static_disk(60, 10, (100.5, 140.5)))
    assert cli(["tradeoff", "--sequence", str(scene), "--config", "paper", "--gate-delays-us",
                "0", "10", "--plane-times-us", "45", "166", "--encodings", "dithered",
                "--photons", "1e3", "1e4", "--seeds", "0", "1", "--json", "-o",
                str(tmp_path / "t")]) == 0
    report = json.loads(capsys.readouterr().out)
    assert {p["gate_delay_us"] for p in report["points"]} == {0.0, 10.0}
    assert len(report["points"]) == 2 * 2 * 2 * 2
    kept = {p["gate_delay_us"]: p["gate"]["light_kept"] for p in report["points"]
            if p["plane_time_us"] == 45.0}
    assert kept[10.0] < kept[0.0] == 1.0
    (c0, c10) = sorted(report["crossover"], key=lambda c: c["gate_delay_us"])
    for c in (c0, c10):
        assert [b["seeds"] for b in c["budgets"]] == [2, 2]
        for b in c["budgets"]:
            m = b["filtered"]["rmse_r_mean"]
            assert b["filtered"]["fast_over_slow"] == pytest.approx(m[0] / m[1])
    assert (tmp_path / "t" / "crossover.png").stat().st_size > 10_000


def test_config_photons_are_the_flux_times_the_lit_mirrors_times_45us(held_out):
    from dmdbench.contracts.patterns.bitplanes import encoding_for

    from dmdbench.workflows.tradeoff import config_photons, inner_for

    seq = held_out[1]
    cfg = load_config("paper-exp3")
    lit = np.mean([np.unpackbits(f, axis=-1)[:, 128:896].sum() for f in seq.frames])
    inner = inner_for(seq, encoding_for("dithered"), "numpy")
    assert config_photons(cfg, inner, seq.packing) == pytest.approx(
        cfg.light.flux_pe_per_mirror_us * lit * 45, rel=1e-12)


def test_plan_fig5_runs_with_the_third_experiments_config(capsys):
    from dmdbench.cli import main

    assert main(["plan", "fig5", "--config", "paper-exp3"]) == 0
    out = capsys.readouterr().out
    assert "paper-exp3" in out and "1.558 pe per lit mirror per µs" in out


def test_guard_paper_exp3_holds_its_chains_derivation():
    """A guard, not physics: bench/configs/paper-exp3.toml's flux and gain are what
    benchmarks/exp3_budget.py derives (change both together)."""
    import importlib.util

    path = REPO_ROOT / "benchmarks" / "exp3_budget.py"
    spec = importlib.util.spec_from_file_location("exp3_budget", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    b = module.budget()
    assert module.check_preset(b) == []
    assert b["low"]["flux_pe_per_mirror_us"] < b["central"]["flux_pe_per_mirror_us"] \
        < b["high"]["flux_pe_per_mirror_us"]


def test_tradeoff_under_a_config_defaults_to_the_encodings_it_runs(tmp_path, capsys):
    scene = tmp_path / "disk.toml"
    scene.write_text(static_disk(30, 10, (100.5, 140.5)))
    assert cli(["tradeoff", "--sequence", str(scene), "--config", "paper", "--gate-delays-us",
                "0", "10", "--plane-times-us", "45", "--photons", "1e3", "--json", "-o",
                str(tmp_path / "t")]) == 0
    report = json.loads(capsys.readouterr().out)
    assert {(p["encoding"], p["gate_delay_us"]) for p in report["points"]} == {
        ("dithered", 0.0), ("dithered", 10.0)}
