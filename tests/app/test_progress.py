"""Progress bars (dmdbench.progress): on a terminal's stderr only, never on stdout, never in the
layers below dmdbench.

What it expects: a bar on a pseudo-terminal's stderr, none on a non-tty, `--json` stdout still
one JSON document, no tqdm below dmdbench
"""

from __future__ import annotations

import ast
import fcntl
import importlib
import io
import json
import os
import struct
import sys
import termios
import threading
import time
from contextlib import contextmanager
from pathlib import Path

import pytest

from dmdbench import progress
from dmdbench.cli import main
from dmdbench.workflows import tradeoff
from tests.paths import REPO_ROOT

ROOT = REPO_ROOT
BAR_MARKS = ("%|", "slot/s", "point/s", "step/s")
"""Text only a drawn tqdm bar writes (its meter), never the lines the commands print."""


@contextmanager
def terminal_stderr(monkeypatch):
    """sys.stderr on the slave side of a pseudo-terminal (isatty() is True) of 100 columns (a
    new pty has 0, where tqdm's dynamic width draws nothing); yields a function returning
    everything written to it so far, read from the master side by a thread."""
    master, slave = os.openpty()
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 24, 100, 0, 0))  # 100 columns
    stream = os.fdopen(slave, "w", buffering=1, encoding="utf-8")
    chunks: list[bytes] = []

    def drain():
        while True:
            try:
                data = os.read(master, 65536)
            except OSError:  # EIO once the slave side is closed
                return
            if not data:
                return
            chunks.append(data)

    reader = threading.Thread(target=drain, daemon=True)
    reader.start()
    monkeypatch.setattr(sys, "stderr", stream)
    monkeypatch.setattr(progress, "DELAY_S", 0.0)  # draw at once, the work here is short

    def written() -> str:
        """What the reader got, once it has had nothing new for 0.2 s (at most 5 s)."""
        stream.flush()
        seen, deadline = -1, time.monotonic() + 5
        while time.monotonic() < deadline and (seen != len(chunks) or not chunks):
            seen = len(chunks)
            time.sleep(0.2)
        return b"".join(chunks).decode("utf-8", "replace")

    try:
        assert stream.isatty()
        yield written
    finally:
        monkeypatch.setattr(sys, "stderr", sys.__stderr__)
        stream.close()
        reader.join(timeout=5)
        os.close(master)


def drawn(text: str) -> bool:
    return any(mark in text for mark in BAR_MARKS)


def test_bar_draws_on_a_terminal_only(monkeypatch):
    monkeypatch.setattr(progress, "DELAY_S", 0.0)
    plain = io.StringIO()
    with progress.bar(10, "work", "slot", file=plain) as b:
        b.update(4)
        b.update(6)
    assert plain.getvalue() == ""  # not a tty: tqdm's disable=None draws nothing
    forced = io.StringIO()
    with progress.bar(10, "work", "slot", file=forced, enabled=True) as b:
        b.update(10)
    assert "work" in forced.getvalue() and drawn(forced.getvalue())
    with terminal_stderr(monkeypatch) as written:
        with progress.bar(10, "work", "slot") as b:
            b.update(3)
        text = written()
    assert "work" in text and "0/10" in text


def test_bar_waits_for_slow_work(monkeypatch):
    """Work shorter than DELAY_S draws nothing, even on a terminal (forced here)."""
    quiet = io.StringIO()
    with progress.bar(10, "work", "slot", file=quiet, enabled=True) as b:
        b.update(10)
    assert progress.DELAY_S >= 1 and quiet.getvalue() == ""


def test_say_prints_with_or_without_a_bar(capsys):
    with progress.bar(2, "work") as b:
        progress.say("line one")
        b.update(1)
    progress.say("line two", file=sys.stdout)
    out, err = capsys.readouterr()
    assert err == "line one\n" and out == "line two\n"


def test_run_slots_counts_the_slots_of_a_run():
    class Seq:
        frame_period_ns = 45_000

        def __len__(self):
            return 1609

    assert progress.run_slots(Seq(), 45) == 1609
    assert progress.run_slots(Seq(), 166) == 1609 * 45_000 // 166_000
    assert progress.run_slots(Seq(), 1e9) == 1


def test_run_draws_a_bar_on_a_terminal_and_none_elsewhere(tmp_path, monkeypatch, capsys):
    argv = ["run", "--sequence", "static-disk", "--pattern-time-us", "45"]
    with terminal_stderr(monkeypatch) as written:
        assert main([*argv, "-o", str(tmp_path / "a.h5")]) == 0
        text = written()
    assert "run:" in text and drawn(text)
    out = capsys.readouterr().out
    assert "a.h5:" in out and not drawn(out)
    assert main([*argv, "-o", str(tmp_path / "b.h5")]) == 0  # stderr captured: not a tty
    captured = capsys.readouterr()
    assert not drawn(captured.err) and not drawn(captured.out)


def test_compare_json_stays_json_with_a_bar_on_stderr(tmp_path, monkeypatch, capsys):
    with terminal_stderr(monkeypatch) as written:
        assert main(["compare", "--sequence", "static-disk", "-o", str(tmp_path / "c"),
                     "--json"]) == 0
        text = written()
    assert "compare:" in text and drawn(text)
    report = json.loads(capsys.readouterr().out)
    assert [r["pattern_time_us"] for r in report["runs"]] == [45.0, 166.0]


def test_tradeoff_bar_counts_every_point(tmp_path, monkeypatch, capsys):
    times, encodings, photons = ("45", "90"), "dithered,bitplanes:2", ("ideal",)
    assert tradeoff.Grid((45.0, 90.0), ("dithered", "bitplanes:2"), (None,)).size() == 4
    assert tradeoff.Grid((45.0,), ("dithered", "bitplanes:2"), (None,),
                         strategies=("moments1", "moments2")).size() == 3  # moments2: 1 plane
    with terminal_stderr(monkeypatch) as written:
        assert main(["tradeoff", "--sequence", "static-disk", "--plane-times-us", *times,
                     "--encodings", encodings, "--photons", *photons,
                     "-o", str(tmp_path / "t"), "--json"]) == 0
        text = written()
    assert "tradeoff:" in text and "/4" in text and "[4/4]" in text
    assert len(json.loads(capsys.readouterr().out)["points"]) == 4


def test_author_draws_its_steps(tmp_path, monkeypatch, capsys):
    with terminal_stderr(monkeypatch) as written:
        assert main(["author", "static-disk", "-o", str(tmp_path / "s.h5")]) == 0
        text = written()
    assert "author:" in text and "/2" in text
    assert "s.h5:" in capsys.readouterr().out


@pytest.mark.parametrize("layer", ["contracts", "sequences", "bench", "controller"])
def test_the_layers_below_dmdbench_take_a_callback_not_a_bar(layer):
    """Only dmdbench (and the benchmarks) import tqdm; the layers below take a callback. The
    layer's files are found where it is imported from (the checkout's folder, or dmdbench/'s
    in the wheel's layout, where mutmut runs the tests)."""
    paths = sorted(Path(importlib.import_module(f"dmdbench.{layer}").__file__).parent
                   .rglob("*.py"))
    assert paths
    for path in paths:
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            names = ([a.name for a in node.names] if isinstance(node, ast.Import)
                     else [node.module or ""] if isinstance(node, ast.ImportFrom) else [])
            for name in names:
                assert name.split(".")[0] != "tqdm", f"{path}: imports {name}"
