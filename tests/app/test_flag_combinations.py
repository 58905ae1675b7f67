"""Every flag alone and with each flag it interacts with (issue 30, item 3): ``--force`` ×
``--resume`` × what the sweep's folder holds, ``--force`` × an existing output × another
writer's lock, ``--median`` × ``--median-us``, ``--background`` × ``--background-passes`` ×
``--deconvolve-tau-us``. Each combination's outcome is written out in the test (a table),
not taken from the code: a flag lost in a combination (``force or resume`` read as
``force``) fails a row.

What it expects: each flag alone and with those it interacts with, against tables in the test:
`--force` × `--resume` × the sweep folder's outputs (none, all, one, a link) and another
writer's claim, start over only with `--force` alone; one output × `--force` × an existing file
× a lock; `--median` × `--median-us`; `--background` × `--background-passes` ×
`--deconvolve-tau-us`
"""

from __future__ import annotations

import itertools
from types import SimpleNamespace

import pytest
from dmdbench.contracts.files import OutputBusy, OutputClaim, claim_folder
from dmdbench.contracts.limits import DEFAULT_MEDIAN_SPAN_US

from dmdbench.cli import build_parser
from dmdbench.cli.arguments import run_settings
from dmdbench.workflows import sweep

# --- sweep: --force × --resume × the folder's outputs -----------------------------------------


def folder_with(tmp_path, holds: str):
    out = tmp_path / "out"
    out.mkdir()
    if holds == "outputs":
        for name in sweep.OUTPUT_NAMES:
            (out / name).write_text("earlier\n")
    elif holds == "one output":
        (out / sweep.JOURNAL).write_text("{}\n")
    elif holds == "a link":
        (tmp_path / "elsewhere").write_text("x")
        (out / sweep.JOURNAL).symlink_to(tmp_path / "elsewhere")
    return out


# (what the folder holds, force, resume) -> refused?  Written out: existing outputs are
# refused unless --force or --resume (either alone or both); a link is never replaced
SWEEP_TABLE = {
    ("nothing", False, False): False, ("nothing", True, False): False,
    ("nothing", False, True): False, ("nothing", True, True): False,
    ("outputs", False, False): True, ("outputs", True, False): False,
    ("outputs", False, True): False, ("outputs", True, True): False,
    ("one output", False, False): True, ("one output", True, False): False,
    ("one output", False, True): False, ("one output", True, True): False,
    ("a link", False, False): True, ("a link", True, False): True,
    ("a link", False, True): True, ("a link", True, True): True,
}


@pytest.mark.parametrize("holds,force,resume", sorted(SWEEP_TABLE))
def test_sweep_outputs_under_force_and_resume(tmp_path, holds, force, resume):
    out = folder_with(tmp_path, holds)
    spec = SimpleNamespace(sequences=[], source="s.toml")
    if SWEEP_TABLE[holds, force, resume]:
        with pytest.raises(FileExistsError) as err:
            sweep.preflight(spec, out, force=force, resume=resume)
        if holds == "a link":
            assert "never replaced" in str(err.value)
        else:
            assert "--force" in str(err.value)
    else:
        sweep.preflight(spec, out, force=force, resume=resume)


@pytest.mark.parametrize("force,resume", list(itertools.product([False, True], repeat=2)))
def test_a_sweep_folder_another_writer_holds_is_refused_whatever_the_flags(tmp_path, force,
                                                                          resume):
    out = folder_with(tmp_path, "outputs")
    spec = SimpleNamespace(sequences=[], source="s.toml")
    with claim_folder(out):
        with pytest.raises(OutputBusy):
            sweep.preflight(spec, out, force=force, resume=resume)
    sweep.preflight(spec, out, force=True, resume=resume)  # released: only the outputs count


@pytest.mark.parametrize("force,resume", list(itertools.product([False, True], repeat=2)))
def test_start_over_only_with_force_alone(force, resume, monkeypatch, tmp_path):
    """--force starts over (the folder's outputs replaced); with --resume too the journal is
    kept and only the missing points run: run_sweep hands _sweep start_over = force and not
    resume (the table: only (True, False) starts over)."""
    seen = {}

    def fake_sweep(spec, out, journal, work, client, *, start_over, progress):
        seen["start_over"], seen["resumed"] = start_over, work[2]  # (tasks, todo, latest)
        return {"points": [], "summary": {}, "computed": 0}

    monkeypatch.setattr(sweep, "_sweep", fake_sweep)
    monkeypatch.setattr(sweep, "check_sequences", lambda spec: None)
    monkeypatch.setattr(sweep, "tasks_for", lambda spec, configs, backend: [])
    monkeypatch.setattr(sweep, "resumed_rows", lambda journal, tasks, say: {"resumed": 1})
    out = folder_with(tmp_path, "outputs" if force or resume else "nothing")
    sweep.run_sweep(SimpleNamespace(sequences=[], source="s.toml"), out, configs={},
                    resume=resume, force=force, cluster=sweep.Cluster(client=object()))
    assert seen["start_over"] == (force and not resume)
    assert seen["resumed"] == ({"resumed": 1} if resume else {})


# --- one output file: --force × an existing file × another writer -------------------------------

# (exists, force, another writer holds it) -> outcome
FILE_TABLE = {
    (False, False, False): "claimed", (False, True, False): "claimed",
    (True, False, False): "exists", (True, True, False): "claimed",
    (False, False, True): "busy", (False, True, True): "busy",
    (True, False, True): "exists", (True, True, True): "busy",
}


@pytest.mark.parametrize("exists,force,held", sorted(FILE_TABLE))
def test_an_output_under_force_an_existing_file_and_a_lock(tmp_path, exists, force, held):
    path = tmp_path / "run.h5"
    if exists:
        path.write_bytes(b"earlier")
    other = OutputClaim(path, force=True).acquire() if held else None
    try:
        outcome = FILE_TABLE[exists, force, held]
        if outcome == "claimed":
            OutputClaim(path, force).acquire().release()
        else:
            with pytest.raises(OutputBusy if outcome == "busy" else FileExistsError) as err:
                OutputClaim(path, force).acquire()
            if outcome == "exists":
                assert not isinstance(err.value, OutputBusy) and "--force" in str(err.value)
    finally:
        if other:
            other.release()
    assert path.exists() == exists  # a claim alone writes nothing, replaces nothing
    assert not exists or path.read_bytes() == b"earlier"


# --- --median × --median-us -----------------------------------------------------------------


def run_args(*words):
    return build_parser().parse_args(["run", "-o", "out.h5", *words])


@pytest.mark.parametrize("words,expected", [
    ((), {"median_us": DEFAULT_MEDIAN_SPAN_US}),
    (("--median", "1"), {"median": 1}), (("--median", "7"), {"median": 7}),
    (("--median-us", "0"), {"median_us": 0.0}), (("--median-us", "675"), {"median_us": 675.0}),
])
def test_the_filter_from_either_flag_alone(words, expected):
    assert run_settings(run_args(*words)).median_filter() == expected


@pytest.mark.parametrize("median,span", [("5", "400"), ("1", "0"), ("3", "135")])
def test_median_and_median_us_together_are_one_usage_error(capsys, median, span):
    with pytest.raises(SystemExit) as err:
        run_args("--median", median, "--median-us", span)
    assert err.value.code == 2
    lines = [x for x in capsys.readouterr().err.splitlines() if x.startswith("dmdbench")]
    assert len(lines) == 1 and "not allowed with" in lines[0]


# --- --background × --background-passes × --deconvolve-tau-us --------------------------------

BACKGROUNDS = {None: None, "measure": "measure", "none": None, "1,2,3": (1.0, 2.0, 3.0)}
PASSES = {None: None, "4": 4}
TAUS = {None: None, "auto": "auto", "none": None, "5": 5.0}


@pytest.mark.parametrize("background,passes,tau",
                         list(itertools.product(BACKGROUNDS, PASSES, TAUS)))
def test_every_correction_flag_survives_every_combination(background, passes, tau):
    words = []
    for flag, value in (("--background", background), ("--background-passes", passes),
                        ("--deconvolve-tau-us", tau)):
        if value is not None:
            words += [flag, value]
    settings = run_settings(run_args(*words))
    assert settings.background == BACKGROUNDS[background]
    assert settings.background_passes == PASSES[passes]
    assert settings.deconvolve_tau_us == TAUS[tau]
