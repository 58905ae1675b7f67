"""One writer per output folder (issue 28): the folder's claim (contracts.files.claim_folder)
held by a sweep, compare and tradeoff; two sweeps into one folder; every output inside opened
as a regular file only; a sweep that fails to start leaves nothing; a resumed sweep recomputes
the rows whose inputs changed; pattern, time and file names in one spelling before duplicates
are looked for. Generated members of each class, not only the issue's examples."""

from __future__ import annotations

import hashlib
import json
import os
import socket
import subprocess
import sys
import threading
from pathlib import Path

import pytest
from dmdbench.contracts.files import (
    FOLDER_WRITER,
    OutputBusy,
    claim_folder,
    open_regular,
    refuse_busy_folder,
)
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from dmdbench.cli import main as cli_main
from dmdbench.workflows.sweep import (
    JOURNAL,
    OUTPUT_NAMES,
    RESULTS,
    Cluster,
    Journal,
    SweepSpecError,
    canonical_encoding,
    load_spec,
    point_key,
    read_results,
    reproducible,
    run_sweep,
)
from tests.paths import REPO_ROOT
from tests.sweep_helpers import configs_of, no_hang, write_spec

LOCK = f".{FOLDER_WRITER}.lock"
WAIT_S = 120  # bounded waits on a shared machine


def _one_line(capsys) -> str:
    err = capsys.readouterr().err.strip()
    assert err and "\n" not in err and "Traceback" not in err, err
    return err


def _snapshot(folder: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir()) if p.is_file()}


# -- the claim itself ---------------------------------------------------------------------------


def _holder(folder: Path) -> subprocess.Popen:
    """Another process holding ``folder``'s claim until it is killed."""
    code = ("import sys, time\nfrom dmdbench.contracts.files import claim_folder\n"
            "with claim_folder(sys.argv[1]):\n    print('held', flush=True)\n"
            "    time.sleep(600)\n")
    proc = subprocess.Popen([sys.executable, "-c", code, str(folder)], stdout=subprocess.PIPE,
                            text=True, cwd=REPO_ROOT)
    assert proc.stdout.readline().strip() == "held"
    return proc


def test_a_held_folder_is_refused_to_every_writer_naming_the_holder(tmp_path, capsys):
    out = tmp_path / "out"
    holder = _holder(out)
    try:
        with pytest.raises(OutputBusy, match=rf"pid {holder.pid}\)"):
            with claim_folder(out):
                pass
        with pytest.raises(OutputBusy, match=rf"pid {holder.pid}\)"):
            refuse_busy_folder(out)
        spec = write_spec(tmp_path)
        for argv in (["sweep", str(spec), "-o", str(out)],
                     ["sweep", str(spec), "-o", str(out), "--force"],
                     ["sweep", str(spec), "-o", str(out), "--resume"],
                     ["compare", "-o", str(out)], ["compare", "-o", str(out), "--force"],
                     ["tradeoff", "-o", str(out)], ["tradeoff", "-o", str(out), "--force"]):
            assert cli_main(argv) == 2, argv
            err = _one_line(capsys)
            assert f"pid {holder.pid}" in err and str(out) in err, err
        assert sorted(p.name for p in out.iterdir()) == [LOCK]  # nothing written meanwhile
    finally:
        holder.kill()
        holder.wait(timeout=WAIT_S)
        holder.stdout.close()
    with claim_folder(out):  # a killed holder's lock is free: no stale-lock state to clean
        with pytest.raises(OutputBusy, match=rf"pid {os.getpid()}\)"):
            refuse_busy_folder(out)
    assert not (out / LOCK).exists()


def test_a_claim_makes_the_folder_and_removes_it_only_if_left_empty(tmp_path):
    made = tmp_path / "a" / "b"
    with claim_folder(made):
        assert made.is_dir()
    assert not (tmp_path / "a").exists()  # a failed start leaves nothing, parents included
    with claim_folder(made):
        (made / "result").write_text("x")
    assert (made / "result").read_text() == "x" and not (made / LOCK).exists()
    with claim_folder(tmp_path):  # a folder that was there stays, empty or not
        pass
    assert tmp_path.is_dir()


def test_a_planted_lock_that_is_a_link_is_refused_and_left(tmp_path, capsys):
    out = tmp_path / "out"
    out.mkdir()
    target = tmp_path / "elsewhere"
    (out / LOCK).symlink_to(target)
    assert cli_main(["sweep", str(write_spec(tmp_path)), "-o", str(out)]) == 2
    assert LOCK in _one_line(capsys)
    assert (out / LOCK).is_symlink() and not target.exists()


# -- two sweeps into one folder -----------------------------------------------------------------


def test_two_sweeps_into_one_folder_the_second_is_refused_the_first_finishes(tmp_path,
                                                                             sweep_client):
    """Sweep A runs in this process and stops after its first row; B (another process) with
    --force, --resume and neither is refused naming A's pid, and A then completes with every
    point (the issue: B --force unlinked A's journal and A lost 83 points)."""
    spec = load_spec(write_spec(tmp_path, "[sweep]\nsequences = [\"disk.toml\"]\n"
                                          "plane_times_us = [45, 90]\nseeds = [0, 1, 2]\n"))
    out = tmp_path / "out"
    first_row, go_on, result = threading.Event(), threading.Event(), {}

    def progress(line: str) -> None:
        first_row.set()
        assert go_on.wait(WAIT_S)

    def sweep_a() -> None:
        result["a"] = run_sweep(spec, out, configs=configs_of(spec), backend="numpy",
                                cluster=Cluster(client=sweep_client), progress=progress)

    a = threading.Thread(target=sweep_a)
    a.start()
    try:
        assert first_row.wait(WAIT_S)
        for extra in (["--force"], ["--resume"], []):
            b = subprocess.run([sys.executable, "-m", "dmdbench.cli", "sweep", spec.source, "-o",
                                str(out), "--workers", "1", "--backend", "numpy", *extra],
                               capture_output=True, text=True, timeout=WAIT_S)
            err = b.stderr.strip()
            assert b.returncode == 2 and "\n" not in err, (extra, err)
            assert f"pid {os.getpid()}" in err and str(out) in err
            assert (out / JOURNAL).exists()
    finally:
        go_on.set()
        a.join(WAIT_S)
    points = spec.points()
    rows = result["a"]["points"]
    assert len(rows) == len(points) and all(r["error"] is None for r in rows)
    journal_keys = [json.loads(line)["key"] for line in (out / JOURNAL).read_text().splitlines()]
    assert sorted(journal_keys) == sorted(point_key(p) for p in points)
    assert [r["key"] for r in read_results(out / RESULTS)] == [point_key(p) for p in points]
    assert not (out / LOCK).exists()


# -- regular files only -------------------------------------------------------------------------

KINDS = ("fifo", "link to a file", "dangling link", "folder")


def _plant(path: Path, kind: str, outside: Path) -> None:
    if kind == "fifo":
        os.mkfifo(path)
    elif kind == "link to a file":
        path.symlink_to(outside)
    elif kind == "dangling link":
        path.symlink_to(outside.with_name("nothing-here"))
    else:
        path.mkdir()


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("name", OUTPUT_NAMES)
def test_an_output_that_is_not_a_regular_file_is_refused_on_resume_and_force(tmp_path, capsys,
                                                                             name, kind):
    spec = write_spec(tmp_path)
    out = tmp_path / "out"
    out.mkdir()
    outside = tmp_path / "outside.txt"
    outside.write_text("not the sweep's\n")
    _plant(out / name, kind, outside)
    for mode in ("--resume", "--force"):
        with no_hang():
            assert cli_main(["sweep", str(spec), "-o", str(out), mode]) == 2
        assert str(out / name) in _one_line(capsys)
    assert outside.read_text() == "not the sweep's\n"
    assert sorted(p.name for p in out.iterdir()) == [name]


@pytest.mark.parametrize("kind", KINDS[:3])
def test_the_journal_is_opened_as_a_regular_file_only(tmp_path, kind):
    """Planted after the checks, at the moment the journal is read, ended or appended to: a
    FIFO is not waited on, a link not followed (rows appended outside the folder, before)."""
    outside = tmp_path / "outside.jsonl"
    outside.write_text("{}\n")
    path = tmp_path / JOURNAL
    _plant(path, kind, outside)
    journal = Journal(path)
    with no_hang():
        for act in (journal.rows, journal.drop_torn_line, journal.open_for_append):
            with pytest.raises(FileExistsError, match="not a regular file"):
                act()
        with pytest.raises(FileExistsError):
            os.close(open_regular(path, os.O_RDONLY))
    assert outside.read_text() == "{}\n" and not outside.with_name("nothing-here").exists()


# -- a failed start leaves nothing --------------------------------------------------------------


def _closed_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.parametrize("scheduler", ["foo", "tls://127.0.0.1:1", "inproc://x",
                                       "tcp://127.0.0.1:99999", "closed"])
def test_a_sweep_that_fails_to_start_leaves_nothing(tmp_path, capsys, scheduler):
    if scheduler == "closed":
        scheduler = f"tcp://127.0.0.1:{_closed_port()}"
    spec = write_spec(tmp_path)
    fresh = tmp_path / "fresh"
    assert cli_main(["sweep", str(spec), "-o", str(fresh), "--scheduler", scheduler]) == 2
    assert "--scheduler" in _one_line(capsys)
    assert not fresh.exists()  # the issue: spec.toml stayed and the retry was refused
    old = tmp_path / "old"
    old.mkdir()
    for name in OUTPUT_NAMES:  # whole lines: --resume reads the journal's and names it
        (old / name).write_bytes(b"an earlier sweep's " + name.encode() + b"\n")
    before = _snapshot(old)
    for mode in ("--force", "--resume"):
        assert cli_main(["sweep", str(spec), "-o", str(old), "--scheduler", scheduler,
                         mode]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert "--scheduler" in err[-1]
        assert _snapshot(old) == before and sorted(os.listdir(old)) == sorted(OUTPUT_NAMES)


# -- a resumed sweep checks its inputs ----------------------------------------------------------


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def test_resume_recomputes_the_rows_whose_sequence_or_config_changed(tmp_path, sweep_client):
    from dmdbench.bench.config import load_config

    (tmp_path / "cfg.toml").write_text(load_config("paper").to_toml())
    spec = load_spec(write_spec(tmp_path, "[sweep]\nsequences = [\"disk.toml\"]\n"
                                          "plane_times_us = [45]\n"
                                          "configs = [\"ideal\", \"cfg.toml\"]\n"
                                          "seeds = [0, 1]\n"))
    out, said = tmp_path / "out", []

    def again():
        said.clear()
        return run_sweep(spec, out, configs=configs_of(spec), backend="numpy",
                         cluster=Cluster(client=sweep_client), resume=True, progress=said.append)

    first = again()
    assert first["computed"] == 4
    assert {r["sequence_sha256"] for r in first["points"]} == {_sha256(tmp_path / "disk.toml")}
    assert again()["computed"] == 0
    cfg = tmp_path / "cfg.toml"
    cfg.write_text(cfg.read_text().replace("ambient_background_pe_per_us = 0.2",
                                           "ambient_background_pe_per_us = 0.3"))
    edited = again()
    assert edited["computed"] == 2  # the issue: 0 recomputed after the config was edited
    assert edited["points"][:2] == first["points"][:2]  # the ideal rows kept as they were
    assert {r["config_sha256"] for r in edited["points"][2:]} != {
        r["config_sha256"] for r in first["points"][2:]}
    assert any("2 rows of config 'cfg.toml'" in line for line in said)
    assert [r["config"] for r in edited["points"]] == ["ideal", "ideal", "cfg.toml", "cfg.toml"]
    scene = tmp_path / "disk.toml"
    scene.write_text(scene.read_text().replace("120.5", "121.5"))
    moved = again()
    assert moved["computed"] == 4 and any("4 rows of sequence 'disk.toml'" in x for x in said)
    fresh = run_sweep(spec, tmp_path / "fresh", configs=configs_of(spec), backend="numpy",
                      cluster=Cluster(client=sweep_client), progress=said.append)
    assert [reproducible(r) for r in moved["points"]] == [reproducible(r)
                                                          for r in fresh["points"]]


# -- one spelling before duplicates -------------------------------------------------------------


def test_the_issues_patterns_are_two_choices_given_twice(tmp_path):
    path = write_spec(tmp_path, '[sweep]\nencodings = ["dithered", " dithered", "moments1", '
                                '"moments1+dithered"]\n')
    with pytest.raises(SweepSpecError, match="the same") as err:
        load_spec(path)
    assert err.value.field == "sweep.encodings"


SPELLINGS = {  # the one spelling -> ways of writing it
    "dithered": ["dithered", "moments1", "moments1+dithered", "Dithered", "MOMENTS1"],
    "grey": ["grey", "moments1+grey", "GREY"],
    "bitplanes:4": ["bitplanes:4", "bitplanes:04", "moments1+bitplanes:4", "bitplanes:٤"],
    "bitplanes-equal:2": ["bitplanes-equal:2", "moments1+bitplanes-equal:002"],
    "moments2+dithered": ["moments2", "moments2+dithered", "Moments2+Dithered"],
    "complementary+grey": ["complementary+grey", "COMPLEMENTARY+grey"],
}


def _blanks(draw, text: str) -> str:
    """``text`` with blanks (spaces, tabs) drawn around and inside it."""
    blank = st.text(alphabet=" \t", max_size=2)
    return "".join(draw(blank) + ch for ch in text) + draw(blank)


@settings(max_examples=60, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_generated_spellings_of_one_pattern_are_a_duplicate(tmp_path, data):
    canonical = data.draw(st.sampled_from(sorted(SPELLINGS)))
    a, b = (_blanks(data.draw, data.draw(st.sampled_from(SPELLINGS[canonical])))
            for _ in range(2))
    assert canonical_encoding(a) == canonical_encoding(b) == canonical
    assert canonical_encoding(canonical) == canonical  # one spelling is its own
    others = [c for c in sorted(SPELLINGS) if c != canonical]
    body = "[sweep]\nencodings = " + json.dumps([a, *others, b]) + "\n"
    with pytest.raises(SweepSpecError) as err:
        load_spec(write_spec(tmp_path, body))
    assert err.value.field == "sweep.encodings" and f"entries 0 and {len(others) + 1}" in str(
        err.value)
    distinct = "[sweep]\nencodings = " + json.dumps([a, *others]) + "\n"
    assert load_spec(write_spec(tmp_path, distinct)).encodings == (canonical, *others)


@pytest.mark.parametrize("key, values", [
    ("plane_times_us", [45, 45.0000000000001]),  # the same whole ns
    ("sequences", ["disk.toml", "./disk.toml"]),
    ("configs", ["cfg.toml", "sub/../cfg.toml"]),
    ("configs", ["paper", "paper"]),
])
def test_two_spellings_of_one_time_or_file_are_a_duplicate(tmp_path, key, values):
    (tmp_path / "sub").mkdir()
    (tmp_path / "cfg.toml").write_text("")
    path = write_spec(tmp_path, f"[sweep]\n{key} = {json.dumps(values)}\n")
    with pytest.raises(SweepSpecError, match="give each once") as err:
        load_spec(path)
    assert err.value.field == f"sweep.{key}"


def test_points_of_normalised_patterns_keep_their_seed_as_dithered(tmp_path):
    """A spelling is the point its one spelling is: the same key, so the same seed."""
    spec = load_spec(write_spec(tmp_path, '[sweep]\nencodings = [" Moments1 "]\n'))
    plain = load_spec(write_spec(tmp_path, '[sweep]\nencodings = ["dithered"]\n', "b.toml"))
    assert [point_key(p) for p in spec.points()] == [point_key(p) for p in plain.points()]
