"""Every command the documents show works as written (issue 25, item 1).

The shell commands of every fenced ``bash``, ``sh``, ``shell`` or ``console`` block of
README.md, docs/*.md and sequences/SCENES.md (a new page is picked up by the glob) are run,
block by block, each block in its own temporary folder that holds a link to every top-level
entry of the repository, so that ``python benchmarks/x.py`` or a path into ``sequences/``
resolves as from the repository root while what a command writes stays in the folder; the
virtual environment's ``bin`` is first on PATH. A command that exits non-zero fails its
block's test.

A document says how a block is checked with a marker, an HTML comment on the last non-blank
line before the fence (invisible when rendered)::

    <!-- doc-test: KIND [ARGUMENT] (why) -->

- ``run`` (no marker): each command runs as written and must exit 0. ``dmdbench serve``
  starts in the background; the ``--hardware`` value it prints replaces the
  ``projector=...`` spec of the block's later commands (ptys or TCP ports as it prints
  them), and it is stopped when the block ends.
- ``parse-only (why)`` and ``slow (why)``: for commands that need real instruments or take
  minutes. A ``dmdbench`` command is parsed by ``dmdbench.cli.build_parser()`` without
  running, and its sub-command's ``--help`` must work; any other program (``python
  script.py``, ``python -m module``, ``dask scheduler``) must answer ``--help`` with exit 0.
- ``synopsis (why)``: a usage line with ``[--option ARG]`` brackets: every option it names
  must be an option of that sub-command.
- ``skip (why)``: not run here (the README's install commands: CI runs them,
  ``.ci/run``). The reason is required.
- ``output-of COMMAND`` before a plain fenced block: the block is what COMMAND prints.
  COMMAND is run, and every line of the block must appear in its output, in order, each
  figure to the printed precision; only timings (a table's last ``s`` column, "0.13 s")
  may differ.
"""

from __future__ import annotations

import argparse
import os
import re
import shlex
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import pytest

from dmdbench import sequences
from tests.paths import REPO_ROOT

# not_under_mutants: the documents' shell blocks: subprocesses, minutes
pytestmark = pytest.mark.not_under_mutants

ROOT = REPO_ROOT
SHELLS = {"bash", "sh", "shell", "console"}
KINDS = {"run", "parse-only", "slow", "synopsis", "skip", "output-of"}
MARKER = re.compile(r"^\s*<!--\s*doc-test:\s*(?P<kind>[\w-]+)\s*(?P<arg>[^(]*?)\s*"
                    r"(?:\((?P<why>.*)\))?\s*-->\s*$")
FENCE = re.compile(r"^(?P<indent>\s*)```(?P<lang>[\w-]*)\s*$")
COMMAND_TIMEOUT_S = 120
SERVE_START_S = 30


def documents() -> list[Path]:
    """Every page whose commands are tests: the README, docs/*.md, the scene reference (found
    through its package: in mutmut's staged layout, which collects this file, it is not at
    sequences/)."""
    return [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md")),
            Path(sequences.__file__).parent / "SCENES.md"]


@dataclass
class Block:
    """One fenced block: where it is, its language, its marker and its commands."""

    path: Path
    line: int  # 1-based line of the opening fence
    lang: str
    kind: str = "run"
    arg: str = ""
    why: str = ""
    lines: list[str] = field(default_factory=list)

    @property
    def name(self) -> str:
        where = self.path.relative_to(ROOT) if self.path.is_relative_to(ROOT) else self.path.name
        return f"{where}:{self.line}"

    def commands(self) -> list[str]:
        """The block's shell commands: continuation lines joined; in a console block only
        the lines after a ``$`` prompt (the others are output)."""
        out, pending = [], ""
        for raw in self.lines:
            text = raw.strip()
            if self.lang == "console":
                if not text.startswith("$ ") and not pending:
                    continue
                text = text.removeprefix("$ ")
            if not text or (text.startswith("#") and not pending):
                continue
            if text.endswith("\\"):
                pending += text[:-1] + " "
                continue
            out.append(pending + text)
            pending = ""
        return out


def collect(path: Path) -> list[Block]:
    """The shell blocks of ``path`` and the plain blocks marked ``output-of``, with their
    markers; a marker of an unknown kind, a skip without its reason or a marker that no
    block follows raises ValueError naming the line."""
    blocks, marker, current = [], None, None
    for number, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1):
        fence = FENCE.match(line)
        if current is not None:
            if fence and not fence["lang"]:
                blocks.append(current)
                current = None
            else:
                current.lines.append(line)
            continue
        if fence:
            kind, arg, why = marker or ("run", "", "")
            marker = None
            if fence["lang"] in SHELLS or kind == "output-of":
                current = Block(path, number, fence["lang"], kind, arg, why)
            else:
                current = Block(path, number, fence["lang"], "ignored")
            continue
        found = MARKER.match(line)
        if found:
            marker = _checked_marker(path, number, found)
        elif line.strip() and marker is not None:
            raise ValueError(f"{path}:{number}: a doc-test marker must be the last line before "
                             "its block's fence")
    if marker is not None:
        raise ValueError(f"{path}: a doc-test marker at the end with no block after it")
    return [b for b in blocks if b.kind != "ignored"]


def _checked_marker(path: Path, number: int, found: re.Match) -> tuple[str, str, str]:
    kind, arg, why = found["kind"], (found["arg"] or "").strip(), (found["why"] or "").strip()
    if kind not in KINDS:
        raise ValueError(f"{path}:{number}: doc-test kind {kind!r}: use one of "
                         f"{', '.join(sorted(KINDS))}")
    if kind in ("skip", "parse-only", "slow", "synopsis") and not why:
        raise ValueError(f"{path}:{number}: doc-test {kind} needs its reason in parentheses")
    if kind == "output-of" and not arg:
        raise ValueError(f"{path}:{number}: doc-test output-of needs the command")
    return kind, arg, why


# -- running ---------------------------------------------------------------------------------


def workspace(tmp: Path) -> Path:
    """A folder with a link to every top-level entry of the repository (not .git or the
    virtual environment): relative paths resolve as from the root, outputs stay here."""
    for entry in ROOT.iterdir():
        if entry.name not in (".git", ".venv") and not (tmp / entry.name).exists():
            (tmp / entry.name).symlink_to(entry)
    return tmp


def environment() -> dict:
    env = dict(os.environ)
    env["PATH"] = f"{Path(sys.executable).parent}{os.pathsep}{env.get('PATH', '')}"
    env.setdefault("POCL_CACHE_DIR", str(ROOT / ".pocl-cache"))
    return env


def sh(command: str, cwd: Path, timeout_s: float = COMMAND_TIMEOUT_S
       ) -> subprocess.CompletedProcess:
    return subprocess.run(["bash", "-c", command], cwd=cwd, env=environment(), text=True,
                          capture_output=True, timeout=timeout_s)


HARDWARE_SPEC = re.compile(r"projector=\S*?(?:,\.\.\.|,pattern_dmd=\S+?,detector=\S+)(?=\s|$)")


def run_block(block: Block, cwd: Path) -> list[str]:
    """Run the block as its marker says; the failures, each with the command and its output
    (an empty list: every command worked)."""
    if block.kind == "skip":
        return []
    if block.kind == "output-of":
        return check_output(block, cwd)
    check = {"run": None, "parse-only": parse_only, "slow": parse_only,
             "synopsis": synopsis}[block.kind]
    failures, servers, hardware = [], [], None
    try:
        for command in block.commands():
            if check is not None:
                failures += check(command, cwd)
                continue
            if hardware:
                command = HARDWARE_SPEC.sub(hardware, command)
            if command.split()[:2] == ["dmdbench", "serve"]:
                server, hardware = start_server(command, cwd)
                servers.append(server)
                continue
            done = sh(command, cwd)
            if done.returncode:
                failures.append(f"{block.name}: `{command}` exited {done.returncode}:\n"
                                f"{done.stdout[-2000:]}{done.stderr[-2000:]}")
                break  # the later commands of a block build on the earlier ones
    finally:
        for server in servers:
            stop_server(server)
    return failures


def start_server(command: str, cwd: Path) -> tuple[subprocess.Popen, str]:
    """``dmdbench serve`` in the background; (process, the --hardware value it printed)."""
    command = command.split("#", 1)[0].strip()
    server = subprocess.Popen(shlex.split(command), cwd=cwd, env=environment(), text=True,
                              stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    deadline = time.monotonic() + SERVE_START_S
    seen = []
    while time.monotonic() < deadline:
        line = server.stdout.readline()
        if not line:
            break
        seen.append(line)
        if line.startswith("--hardware "):
            return server, line.split(None, 1)[1].strip()
    stop_server(server)
    raise AssertionError(f"`{command}` printed no --hardware line: {''.join(seen)}")


def stop_server(server: subprocess.Popen) -> None:
    if server.poll() is None:
        server.send_signal(signal.SIGINT)
        try:
            server.wait(10)
        except subprocess.TimeoutExpired:
            server.kill()
            server.wait()
    server.stdout.close()


def pieces(command: str) -> list[list[str]]:
    """The simple commands of a shell line (split at && || ; | & written apart, as the
    documents write them), comments dropped."""
    out, words = [], []
    for token in shlex.split(command, comments=True):
        if token in ("&&", "||", ";", "|", "&"):
            out.append(words)
            words = []
        else:
            words.append(token)
    return [w for w in [*out, words] if w]


def parse_only(command: str, cwd: Path) -> list[str]:
    """A dmdbench command parsed without running (and its sub-command's --help); any other
    program asked for --help."""
    failures = []
    for words in pieces(command):
        if words[0] == "dmdbench":
            failures += _parses(words, command)
            continue
        probe = _program(words) + ["--help"]
        done = sh(shlex.join(probe), cwd, 60)
        if done.returncode:
            failures.append(f"`{command}`: `{shlex.join(probe)}` exited {done.returncode}: "
                            f"{done.stderr[-1000:]}")
    return failures


def _program(words: list[str]) -> list[str]:
    """The program a command runs: ``python X.py``, ``python -m mod`` or a program with its
    sub-command words (``dask scheduler``, ``ruff check``)."""
    if Path(words[0]).name.startswith("python") and len(words) > 1:
        return words[:3] if words[1] == "-m" else words[:2]
    head = [words[0]]
    for w in words[1:]:
        if not re.fullmatch(r"[a-z][a-z-]*", w):
            break
        head.append(w)
    return head


def _parses(words: list[str], command: str) -> list[str]:
    from dmdbench.cli import build_parser

    try:
        build_parser().parse_args(words[1:])
    except SystemExit as exc:
        return [f"`{command}`: dmdbench's parser refuses it (exit {exc.code})"]
    try:
        build_parser().parse_args([words[1], "--help"])
    except SystemExit as exc:
        if exc.code:
            return [f"`{command}`: `dmdbench {words[1]} --help` exited {exc.code}"]
    return []


def synopsis(command: str, cwd: Path) -> list[str]:
    """Every option a usage line names is an option of its sub-command."""
    from dmdbench.cli import build_parser

    words = command.replace("[", " ").replace("]", " ").replace("|", " ").split()
    if words[0] != "dmdbench":
        return [] if not words[0].startswith("[") else [f"`{command}`: not a dmdbench usage"]
    sub = next(a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction))
    parser = sub.choices.get(words[1])
    if parser is None:
        return [f"`{command}`: no sub-command {words[1]!r}"]
    known = {s for a in parser._actions for s in a.option_strings}
    return [f"`{command}`: dmdbench {words[1]} has no option {w}" for w in words
            if w.startswith("-") and w not in known]


TIMING = re.compile(r"\d+(?:\.\d+)? s\b")


def comparable(lines: list[str]) -> list[str]:
    """The lines with their timings masked: "0.13 s" anywhere, and a table row's last
    column when the table's unit row ends in "s" (wall seconds)."""
    out, wall = [], False
    for line in lines:
        text = TIMING.sub("<t> s", line.rstrip())
        words = text.split()
        if words and words[-1] == "s" and len(words) > 2:
            wall = True  # a unit row whose last column is seconds
        elif wall and words and re.fullmatch(r"\d+(?:\.\d+)?", words[-1]) and \
                re.fullmatch(r"\d+(?:\.\d+)?", words[0]):
            text = text[:text.rstrip().rfind(" ")] + " <t>"
        else:
            wall = wall and bool(words) and words[0][:1].isdigit()
        out.append(text)
    return out


def check_output(block: Block, cwd: Path) -> list[str]:
    """COMMAND's output holds every line of the block, in order (timings aside)."""
    done = sh(block.arg, cwd)
    if done.returncode:
        return [f"{block.name}: `{block.arg}` exited {done.returncode}: {done.stderr[-2000:]}"]
    printed = iter(comparable(done.stdout.splitlines()))
    for expected in comparable([line for line in block.lines if line.strip()]):
        if not any(expected == line for line in printed):
            return [f"{block.name}: `{block.arg}` did not print, in order:\n{expected}\n"
                    f"it printed:\n{done.stdout}"]
    return []


# -- the documents' blocks --------------------------------------------------------------------


def all_blocks() -> list[Block]:
    return [b for path in documents() for b in collect(path)]


BLOCKS = all_blocks()


@pytest.mark.parametrize("block", BLOCKS, ids=[b.name for b in BLOCKS])
def test_documented_commands_work_as_written(block, tmp_path):
    failures = run_block(block, workspace(tmp_path))
    assert not failures, "\n\n".join(failures)


def test_the_documents_show_commands_and_the_compare_table():
    """The collector finds what the README shows (not an empty, vacuous list): the install
    commands marked skip, the pty example run, the compare table checked."""
    readme = [b for b in BLOCKS if b.path.name == "README.md"]
    kinds = [b.kind for b in readme]
    assert kinds[:2] == ["skip", "skip"] and "output-of" in kinds
    serve = next(b for b in readme if any("dmdbench serve" in c for c in b.commands()))
    assert serve.kind == "run" and len(serve.commands()) == 3
    table = next(b for b in readme if b.kind == "output-of")
    assert table.arg.startswith("dmdbench compare") and len(table.lines) >= 4


# -- the runner itself: a documented command that fails is a failing test ---------------------


def _page(tmp_path: Path, text: str) -> list[Block]:
    page = tmp_path / "page.md"
    page.write_text(text, encoding="utf-8")
    return collect(page)


def test_a_failing_documented_command_fails(tmp_path):
    (ok, bad, parsed, wrong) = _page(tmp_path, """# A page
```bash
echo one > made.txt
test -s made.txt
```

```sh
true
false   # this one fails
echo never
```

<!-- doc-test: parse-only (needs real instruments) -->
```bash
dmdbench selftest --hardware projector=alp://0,pattern_dmd=alp://0,detector=spcm:///dev/x
```

<!-- doc-test: slow (minutes) -->
```bash
dmdbench run --no-such-option 3 -o x.h5
python -m no_such_module_here --json
```
""")
    (tmp_path / "w").mkdir()
    cwd = workspace(tmp_path / "w")
    assert run_block(ok, cwd) == []
    failures = run_block(bad, cwd)
    assert len(failures) == 1 and "`false   # this one fails` exited 1" in failures[0]
    assert run_block(parsed, cwd) == []  # parsed, never run: no instrument needed
    failures = run_block(wrong, cwd)
    assert len(failures) == 2 and "parser refuses" in failures[0]
    assert "no_such_module_here --help" in failures[1]


def test_console_blocks_continuations_and_markers(tmp_path):
    blocks = _page(tmp_path, """
<!-- doc-test: skip (CI runs it) -->
```bash
pip install .
```
```console
$ echo a \\
    b
a b
$ echo c
c
```
```python
print("not a shell block")
```
<!-- doc-test: synopsis (a usage line) -->
```bash
dmdbench tradeoff [--photons PE ...] [--no-such-flag] [--json]
```
""")
    assert [b.kind for b in blocks] == ["skip", "run", "synopsis"]
    assert blocks[1].commands() == ["echo a  b", "echo c"]
    assert run_block(blocks[0], tmp_path) == []
    assert run_block(blocks[1], tmp_path) == []
    (failure,) = run_block(blocks[2], tmp_path)
    assert "has no option --no-such-flag" in failure


@pytest.mark.parametrize("text, words", [
    ("<!-- doc-test: skip -->\n```bash\nls\n```\n", "needs its reason"),
    ("<!-- doc-test: maybe (why) -->\n```bash\nls\n```\n", "use one of"),
    ("<!-- doc-test: slow (why) -->\ntext in between\n```bash\nls\n```\n", "last line"),
])
def test_a_bad_marker_is_refused_naming_the_line(tmp_path, text, words):
    with pytest.raises(ValueError, match=words):
        _page(tmp_path, text)


def test_an_output_block_must_match_the_printed_figures(tmp_path):
    good, bad = _page(tmp_path, """
<!-- doc-test: output-of printf 'rate  r\\n Hz  px   s\\n 7407  1.260  0.06\\ncost 0.13 s\\n' -->
```
rate  r
 Hz  px   s
 7407  1.260  0.99
cost 2.50 s
```
<!-- doc-test: output-of printf ' Hz  px   s\\n 7407  1.261  0.06\\n' -->
```
 Hz  px   s
 7407  1.260  0.06
```
""")
    assert run_block(good, tmp_path) == []  # only the timings differ
    (failure,) = run_block(bad, tmp_path)
    assert "did not print" in failure and "1.260" in failure


def test_the_hardware_spec_of_a_served_block_is_substituted():
    served = "projector=/dev/pts/9,pattern_dmd=/dev/pts/10,detector=/dev/pts/11"
    for written in ("projector=/dev/pts/5,pattern_dmd=/dev/pts/6,detector=/dev/pts/7",
                    "projector=/dev/pts/5,...",
                    "projector=socket://127.0.0.1:5000,pattern_dmd=socket://127.0.0.1:5001,"
                    "detector=socket://127.0.0.1:5002"):
        line = f"dmdbench run --hardware {written} -o run.h5"
        assert HARDWARE_SPEC.sub(served, line) == f"dmdbench run --hardware {served} -o run.h5"
