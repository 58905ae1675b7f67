"""Every ``--help`` shows each option's default, and ``dmdbench presets`` says what each
preset is (issue 25, item 6)."""

from __future__ import annotations

import argparse

import pytest

from dmdbench.cli import SUBCOMMANDS, build_parser, main


def _subparsers() -> dict[str, argparse.ArgumentParser]:
    """Each sub-command's parser, by the module of dmdbench.cli that adds it (``import`` is
    dmdbench.cli.importing: ``import`` is a Python keyword)."""
    action = next(a for a in build_parser()._actions
                  if isinstance(a, argparse._SubParsersAction))
    return {{"import": "importing"}.get(name, name): p for name, p in action.choices.items()}


def _options(parser):
    """The options whose default a user needs told: not --help, not flags (off by default),
    not the required ones."""
    for a in parser._actions:
        if (a.option_strings and not isinstance(a, argparse._HelpAction) and not a.required
                and not (a.nargs == 0 and isinstance(a.default, bool))):
            yield a


@pytest.mark.parametrize("command", SUBCOMMANDS)
def test_every_option_of_every_command_shows_its_default(command):
    parser = _subparsers()[command]
    formatter = parser._get_formatter()
    missing = [a.option_strings[-1] for a in _options(parser)
               if "default" not in formatter._expand_help(a).lower()]
    assert not missing, f"dmdbench {command} --help: no default shown for {missing}"


def test_the_default_shown_is_the_option_s_own(capsys):
    with pytest.raises(SystemExit):
        main(["run", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert "(default 45)" in text  # --pattern-time-us, from the option itself
    assert "(default 0: with frame 0)" in text  # said in words, not repeated
    with pytest.raises(SystemExit):
        main(["compare", "--help"])
    assert "default 45 166" in " ".join(capsys.readouterr().out.split())


def test_presets_prints_one_described_line_per_preset(capsys):
    from dmdbench.sequences.sequence_file import list_presets

    assert main(["presets"]) == 0
    lines = capsys.readouterr().out.splitlines()
    names = list_presets()
    assert [line.split()[0] for line in lines] == names
    for line in lines:
        assert len(line.split(None, 1)) == 2 and len(line.split(None, 1)[1]) > 20, line
    assert any("disk r = 10 px at rest" in line for line in lines)
    assert main(["presets", "--json"]) == 0
    assert capsys.readouterr().out.strip() == str(names).replace("'", '"')


def test_a_preset_without_a_description_says_its_leading_comment(tmp_path, monkeypatch):
    from dmdbench.sequences import sequence_file

    from dmdbench.cli import presets

    (tmp_path / "plain.toml").write_text("# plain — a disk and nothing else\n\n[sequence]\n"
                                         "frames = 3\n")
    monkeypatch.setattr(sequence_file, "PRESETS_DIR", tmp_path)
    assert presets.preset_descriptions() == {"plain": "a disk and nothing else"}
