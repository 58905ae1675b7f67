"""Results are never overwritten without --force: ``compare``, ``tradeoff`` and ``patterns``
(``author`` and ``run`` are in tests/app/test_nothing_lost.py). Each refuses before any work, in one
line naming the file and --force, writes nothing else, and with --force replaces the file.
An output folder that exists as a file is refused too, even with --force.
"""

from __future__ import annotations

import json

import pytest

from dmdbench.cli import main as cli

pytestmark = pytest.mark.hard

PRECIOUS = b"precious results"
COMMANDS = {
    "compare": ["compare", "--sequence", "static-disk", "--hardware",
                "emulated://?backend=numpy", "--pattern-time-us", "45"],
    "tradeoff": ["tradeoff", "--sequence", "static-disk", "--plane-times-us", "45",
                 "--encodings", "dithered", "--photons", "ideal", "--backend", "numpy"],
    "patterns": ["patterns"],
}
OUTPUTS = {
    "compare": ["run_45us.h5", "summary.json", "fig5_trajectory.png", "fig5_xy.png"],
    "tradeoff": ["tradeoff.json", "tradeoff.png", "crossover.png"],
    "patterns": ["S1.png", "S2.png", "S3.png", "patterns.npy", "patterns.alp.bin"],
}
CASES = [(command, name) for command, names in OUTPUTS.items() for name in names]


def one_line(capsys, command) -> str:
    captured = capsys.readouterr()
    assert captured.out == "" and "Traceback" not in captured.err
    assert captured.err.count("\n") == 1 and captured.err.startswith(f"dmdbench {command}: ")
    return captured.err


@pytest.mark.parametrize("command, existing", CASES, ids=[f"{c}-{n}" for c, n in CASES])
def test_an_existing_output_is_refused_and_left_alone(tmp_path, capsys, command, existing):
    out = tmp_path / "out"
    out.mkdir()
    (out / existing).write_bytes(PRECIOUS)
    assert cli([*COMMANDS[command], "-o", str(out)]) == 2
    err = one_line(capsys, command)
    assert f"{out / existing} exist" in err and "--force" in err
    assert (out / existing).read_bytes() == PRECIOUS
    assert [p.name for p in out.iterdir()] == [existing]  # nothing else written


@pytest.mark.parametrize("command", sorted(COMMANDS))
def test_force_replaces_every_output(tmp_path, capsys, command):
    out = tmp_path / "out"
    out.mkdir()
    for name in OUTPUTS[command]:
        (out / name).write_bytes(PRECIOUS)
    assert cli([*COMMANDS[command], "-o", str(out), "--force"]) == 0
    capsys.readouterr()
    for name in OUTPUTS[command]:
        assert (out / name).read_bytes() != PRECIOUS, name
    assert sorted(p.name for p in out.iterdir()) == sorted(OUTPUTS[command])  # no temporaries
    if command == "compare":
        assert json.loads((out / "summary.json").read_text())["runs"][0]["centroids"] == 100


@pytest.mark.parametrize("command", sorted(COMMANDS))
def test_an_output_folder_that_is_a_file_is_refused_before_any_work(tmp_path, capsys,
                                                                     command):
    out = tmp_path / "out"
    out.write_bytes(PRECIOUS)
    for force in ([], ["--force"]):
        assert cli([*COMMANDS[command], "-o", str(out), *force]) == 2
        err = one_line(capsys, command)  # tradeoff used to run its sweep first
        assert f"{out} exists and is not a folder" in err
    assert out.read_bytes() == PRECIOUS and [p.name for p in tmp_path.iterdir()] == ["out"]
