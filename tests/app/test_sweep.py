"""dmdbench sweep (workflows.sweep): the spec, a point equal to ``run`` on the same parameters,
and on a LocalCluster of worker processes (127.0.0.1 only): identical results on 1 and 2
workers, a failing point recorded and the sweep going on, a worker killed mid-point, resume
after a killed client, the no-overwrite rule."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from dmdbench.bench.config import load_config
from dmdbench.controller.settings import RunSettings
from dmdbench.sequences.sequence_file import load_sequence

from dmdbench.cli import main as cli_main
from dmdbench.workflows.run import run_with_controller
from dmdbench.workflows.sweep import (
    JOURNAL,
    RESULTS,
    Cluster,
    SweepSpecError,
    compute_point,
    execute,
    load_spec,
    point_key,
    point_seed,
    read_results,
    reproducible,
    run_sweep,
    tasks_for,
)
from tests.scenes import static_disk

# not_under_mutants: the sweep's CLI in subprocesses, which import the unmutated code
pytestmark = pytest.mark.not_under_mutants

SCENE = static_disk(40, 10, (120.5, 131.5))
CLUSTER_TIMEOUT_S = 180  # generous, bounded: the machine is shared


def _spec(folder: Path, body: str, name: str = "spec.toml") -> Path:
    (folder / "disk.toml").write_text(SCENE)
    path = folder / name
    path.write_text(body)
    return path


SMALL = """[sweep]
sequences = ["disk.toml"]
plane_times_us = [45, 90]
configs = ["ideal", "paper"]
photons = ["none", 1e3]
seeds = [0, 1]
"""


def _configs(spec):
    return {name: load_config(spec.resolve(name)) for name in spec.configs}


def _local(spec) -> list[dict]:
    """Every point computed in this process, no Dask: the reference."""
    return [compute_point(t) for t in tasks_for(spec, _configs(spec), "numpy")]


@pytest.fixture(scope="module")
def small(tmp_path_factory):
    """The SMALL spec (16 points of a 40-frame static disk) and its rows computed in this
    process (the reference), once for the module."""
    spec = load_spec(_spec(tmp_path_factory.mktemp("small"), SMALL))
    return spec, [reproducible(r) for r in _local(spec)]


@pytest.fixture(scope="module")
def cluster2():
    from dmdbench.workflows.sweep import close_client, open_client

    client = open_client(workers=2)
    client.wait_for_workers(2, timeout=CLUSTER_TIMEOUT_S)
    yield client
    close_client(client)


# -- the spec -----------------------------------------------------------------------------------


def test_spec_is_the_full_product_in_order(tmp_path):
    spec = load_spec(_spec(tmp_path, SMALL))
    points = spec.points()
    assert len(points) == 1 * 2 * 2 * 2 * 2
    assert points[0] == {"sequence": "disk.toml", "plane_time_us": 45.0, "config": "ideal",
                         "photons": None, "encoding": "dithered", "seed": 0, "median": None}
    assert [p["seed"] for p in points[:2]] == [0, 1]
    assert spec.resolve("disk.toml") == str((tmp_path / "disk.toml").resolve())
    assert spec.resolve("paper") == "paper"


@pytest.mark.parametrize("body, field", [
    ("[sweep]\nplane_times_us = [30]\n", "sweep.plane_times_us[0]"),
    ("[sweep]\nplane_times_us = []\n", "sweep.plane_times_us"),
    ("[sweep]\nseeds = [1, 1]\n", "sweep.seeds"),
    ("[sweep]\nseeds = [-1]\n", "sweep.seeds[0]"),
    ("[sweep]\nphotons = [0]\n", "sweep.photons[0]"),
    ("[sweep]\nencodings = [\"bitplanes:99\"]\n", "sweep.encodings[0]"),
    ("[sweep]\ngate_delays_us = [1]\n", "sweep.gate_delays_us"),
    ("[sweep]\nframes = 3\n", "sweep.frames"),
    ("[sweep]\n[other]\n", "other"),
    ("x = 1\n", "sweep"),
])
def test_spec_errors_name_the_field(tmp_path, body, field):
    with pytest.raises(SweepSpecError) as err:
        load_spec(_spec(tmp_path, body))
    assert err.value.field == field


def test_cli_input_errors_exit_2_with_one_line(tmp_path, capsys):
    path = _spec(tmp_path, "[sweep]\nsequences = [\"missing.h5\"]\n")
    assert cli_main(["sweep", str(path), "-o", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "sweep.sequences[0]" in err and "missing.h5" in err


# -- one point ----------------------------------------------------------------------------------


def test_point_seed_is_a_stable_hash_of_the_parameters():
    p = {"sequence": "fig5", "pattern_time_us": 45.0, "config": "paper", "photons": None,
         "pattern": "dithered", "seed": 0, "median": 5}  # a dict: the hash of any parameters
    assert point_key(p) == point_key(dict(reversed(list(p.items()))))
    assert point_seed(p) == int(point_key(p)[:16], 16) >> 1
    assert point_seed(p) == 9061414032956912683  # the same in every process and release
    assert point_seed({**p, "seed": 1}) != point_seed(p)


def test_a_point_is_dmdbench_run_with_the_point_seed(tmp_path):
    spec = load_spec(_spec(tmp_path, SMALL))
    task = next(t for t in tasks_for(spec, _configs(spec), "numpy")
                if t["params"]["config"] == "paper" and t["params"]["photons"] is None)
    row = compute_point(task)
    assert row["error"] is None and row["worker"] == "local"
    seq = load_sequence(tmp_path / "disk.toml")
    run = run_with_controller(seq, 45.0, settings=RunSettings(),  # the default filter, both
                              hardware="emulated://?backend=numpy", config=load_config("paper"),
                              seed=row["point_seed"])
    assert row["rmse_px"] == run.errors["rmse_px"]
    assert row["max_error_px"] == run.errors["max_error_px"]
    assert row["centroids"] == len(run.valid)
    assert row["valid_centroids"] == int(run.valid.sum())


@pytest.mark.parametrize("photons", [None, 1e3])
def test_a_sweep_point_is_the_tradeoff_point(tmp_path, photons):
    """One point engine and one seeding rule: the sweep's row of a point and the tradeoff's
    (dmdbench.workflows.tradeoff.run_point) of the same point have the same seed and figures,
    at the config's own flux and with a photon budget."""
    from dmdbench.contracts.patterns.strategies import plan_for

    from dmdbench.workflows import tradeoff

    spec = load_spec(_spec(tmp_path, SMALL))
    task = next(t for t in tasks_for(spec, _configs(spec), "numpy")
                if t["params"]["config"] == "paper" and t["params"]["photons"] == photons
                and t["params"]["plane_time_us"] == 90.0 and t["params"]["seed"] == 1)
    row = compute_point(task)
    seq = load_sequence(tmp_path / "disk.toml")
    enc = plan_for("dithered")
    point = tradeoff.Point("dithered", 90.0, photons, seed=1)
    own = tradeoff.run_point(seq, enc, point, tradeoff.inner_for(seq, enc, "numpy"),
                             config=load_config("paper"), backend="numpy")
    assert row["error"] is None and own["point_seed"] == row["point_seed"]
    assert {k: own["rmse_px"][k] for k in "xyr"} == row["rmse_px"]
    assert own["centroids"] == row["centroids"] and own["pattern_time_us"] == 90.0


# -- on the cluster -----------------------------------------------------------------------------


def test_identical_results_on_1_and_2_workers_and_in_process(tmp_path, cluster2, small):
    from dmdbench.workflows.sweep import close_client, open_client

    spec, reference = small
    two = run_sweep(spec, tmp_path / "two", configs=_configs(spec), backend="numpy",
                    cluster=Cluster(client=cluster2), progress=lambda _: None)
    one_client = open_client(workers=1)
    try:
        one = run_sweep(spec, tmp_path / "one", configs=_configs(spec), backend="numpy",
                        cluster=Cluster(client=one_client), progress=lambda _: None)
    finally:
        close_client(one_client)
    assert [reproducible(r) for r in two["points"]] == reference
    assert [reproducible(r) for r in one["points"]] == reference
    assert all(r["worker"].startswith("tcp://127.0.0.1:") for r in two["points"])
    table = read_results(tmp_path / "two" / RESULTS)
    assert [r["rmse_px_r"] for r in table] == [r["rmse_px"]["r"] for r in two["points"]]
    assert [r["key"] for r in table] == [point_key(p) for p in spec.points()]
    summary = json.loads((tmp_path / "two" / "summary.json").read_text())["groups"]
    assert len(summary) == len(spec.points()) // 2 and all(g["seeds"] == 2 for g in summary)
    assert (tmp_path / "two" / "summary.png").stat().st_size > 0


def test_a_failing_point_is_recorded_and_the_sweep_goes_on(tmp_path, cluster2):
    (tmp_path / "broken.h5").write_bytes(b"not an HDF5 file")
    path = _spec(tmp_path, "[sweep]\nsequences = [\"disk.toml\", \"broken.h5\"]\n"
                           "plane_times_us = [45]\n")
    spec = load_spec(path)
    result = run_sweep(spec, tmp_path / "out", configs=_configs(spec), backend="numpy",
                       cluster=Cluster(client=cluster2), progress=lambda _: None)
    good, bad = result["points"]
    assert good["error"] is None and np.isfinite(good["rmse_px"]["r"])
    assert bad["sequence"] == "broken.h5" and "broken.h5" in bad["error"]
    assert bad["centroids"] == 0
    table = read_results(tmp_path / "out" / RESULTS)
    assert table[0]["error"] == "" and "broken.h5" in table[1]["error"]
    again = run_sweep(spec, tmp_path / "out", configs=_configs(spec), backend="numpy",
                      cluster=Cluster(client=cluster2), resume=True, progress=lambda _: None)
    assert again["computed"] == 1  # only the failed point is tried again


def test_points_are_submitted_a_few_at_a_time(cluster2, small):
    spec, reference = small
    rows = []
    execute(cluster2, tasks_for(spec, _configs(spec), "numpy"), rows.append, in_flight=3)
    by_key = {r["key"]: reproducible(r) for r in rows}
    assert len(rows) == len(reference) and [by_key[r["key"]] for r in reference] == reference


def _dies_once(task):
    """A point whose first try kills its worker process (the marker says it did)."""
    marker = Path(task["marker"])
    if not marker.exists():
        marker.write_text(str(os.getpid()))
        os._exit(1)
    return compute_point(task)


def test_a_point_whose_worker_dies_is_retried_elsewhere(tmp_path, cluster2):
    spec = load_spec(_spec(tmp_path, "[sweep]\nsequences = [\"disk.toml\"]\n"
                                     "plane_times_us = [45]\n"))
    task = {**tasks_for(spec, _configs(spec), "numpy")[0], "marker": str(tmp_path / "died")}
    rows = []
    execute(cluster2, [task], rows.append, fn=_dies_once)
    cluster2.wait_for_workers(2, timeout=CLUSTER_TIMEOUT_S)  # the nanny restarts it
    assert (tmp_path / "died").exists()
    assert len(rows) == 1 and rows[0]["error"] is None
    assert reproducible(rows[0]) == reproducible(_local(spec)[0])


def test_resume_computes_only_the_missing_points(tmp_path, cluster2, small):
    spec, reference = small
    out = tmp_path / "out"
    full = run_sweep(spec, out, configs=_configs(spec), backend="numpy",
                     cluster=Cluster(client=cluster2), progress=lambda _: None)
    lines = (out / JOURNAL).read_text().splitlines(keepends=True)
    (out / JOURNAL).write_text("".join(lines[:5]) + lines[5][:20])  # killed mid-line
    (out / RESULTS).unlink()
    with pytest.raises(FileExistsError):
        run_sweep(spec, out, configs=_configs(spec), cluster=Cluster(client=cluster2))
    resumed = run_sweep(spec, out, configs=_configs(spec), backend="numpy",
                        cluster=Cluster(client=cluster2), resume=True, progress=lambda _: None)
    assert resumed["computed"] == len(lines) - 5
    assert [reproducible(r) for r in resumed["points"]] == reference
    assert [reproducible(r) for r in full["points"]] == reference
    assert len(read_results(out / RESULTS)) == len(lines)


def test_resume_after_the_client_is_killed(tmp_path, small):
    """The CLI (its own LocalCluster) killed with SIGKILL once a point is on disk; --resume
    finishes the sweep with the same results as an uninterrupted one."""
    spec, reference = small
    spec_path = Path(spec.source)
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "dmdbench.cli", "sweep", str(spec_path), "-o", str(out),
           "--workers", "1", "--backend", "numpy"]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            start_new_session=True)
    try:
        deadline = time.monotonic() + CLUSTER_TIMEOUT_S
        while proc.poll() is None and not _journal_lines(out):
            assert time.monotonic() < deadline
            time.sleep(0.05)
    finally:
        try:
            os.killpg(proc.pid, signal.SIGKILL)  # the client and the cluster it started
        except ProcessLookupError:
            pass  # it had finished
        proc.wait(timeout=60)
    before = _journal_lines(out)
    done = subprocess.run([*cmd, "--resume", "--json"], capture_output=True, text=True,
                          timeout=CLUSTER_TIMEOUT_S)
    assert done.returncode == 0, done.stderr
    points = json.loads(done.stdout)["points"]
    assert len(points) == len(spec.points()) and before >= 1
    assert [reproducible(r) for r in points] == reference


def _journal_lines(out: Path) -> int:
    path = out / JOURNAL
    return len(path.read_text().splitlines()) if path.exists() else 0


@pytest.mark.slow
def test_a_scheduler_started_by_hand_gives_the_same_results(tmp_path, small):
    """``dask scheduler`` + ``dask worker --nworkers 2`` on 127.0.0.1, and ``--scheduler``."""
    spec, reference = small
    bindir = Path(sys.executable).parent
    info = tmp_path / "scheduler.json"
    common = ["--no-dashboard", "--scheduler-file", str(info)]
    sched = subprocess.Popen([str(bindir / "dask"), "scheduler", "--host", "127.0.0.1",
                              "--port", "0", *common], stdout=subprocess.DEVNULL,
                             stderr=subprocess.DEVNULL, start_new_session=True)
    workers = None
    try:
        deadline = time.monotonic() + CLUSTER_TIMEOUT_S
        while not info.exists() or not info.read_text().strip():
            assert sched.poll() is None and time.monotonic() < deadline
            time.sleep(0.1)
        address = json.loads(info.read_text())["address"]
        assert address.startswith("tcp://127.0.0.1:")
        workers = subprocess.Popen([str(bindir / "dask"), "worker", "--nworkers", "2",
                                    "--nthreads", "1", "--host", "127.0.0.1", *common],
                                   stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                                   start_new_session=True)
        done = subprocess.run([sys.executable, "-m", "dmdbench.cli", "sweep", spec.source,
                               "-o", str(tmp_path / "out"), "--scheduler", address,
                               "--backend", "numpy", "--json"],
                              capture_output=True, text=True, timeout=CLUSTER_TIMEOUT_S)
        assert done.returncode == 0, done.stderr
        points = json.loads(done.stdout)["points"]
        assert [reproducible(r) for r in points] == reference
    finally:
        for proc in (workers, sched):
            if proc is not None:
                try:
                    os.killpg(proc.pid, signal.SIGKILL)
                except ProcessLookupError:
                    pass
                proc.wait(timeout=60)


def test_a_sweep_spec_takes_pattern_strategies(tmp_path):
    """``encodings`` takes the strategies (each as its dithered encoding) as well as the
    encodings; a bad one names the key."""
    from dmdbench.workflows.sweep import _encoding, load_spec

    spec = tmp_path / "s.toml"
    spec.write_text('[sweep]\nsequences = ["static-disk"]\nencodings = ["dithered", "moments2", '
                    '"complementary+grey", "bitplanes:2"]\n')
    names = load_spec(spec).encodings
    assert [len(_encoding(n).program) for n in names] == [3, 9, 6, 5]
    spec.write_text('[sweep]\nencodings = ["moments3"]\n')
    with pytest.raises(ValueError, match=r"encodings\[0\]"):
        load_spec(spec)
