"""Bad bench config TOML (bench/config.py) gets a ConfigError naming the file, the dotted field
and what is allowed; through the CLI (``plan``, ``run``, ``compare``, ``tradeoff``, ``serve``
with ``--config bad.toml``) exit status 2, one line, no traceback unless ``--debug``.

(tests/sequences/test_bad_input.py covers scene TOML, sequence files and run files.)
"""

from __future__ import annotations

import pytest
from dmdbench.bench.config import ConfigError, load_config, parse_config

from dmdbench.cli import main as cli

# not_under_mutants: the error messages through the CLI
pytestmark = [pytest.mark.hard, pytest.mark.not_under_mutants]

HUGE = "1" + "0" * 400  # an integer beyond any float

# (case, TOML text, dotted field, words of what is allowed)
CASES = [
    ("unknown key", "[light]\nflux = 1\n", "light.flux",
     "unknown key; allowed in [light]: flux_pe_per_mirror_us, collection_efficiency, "
     "ambient_background_pe_per_us"),
    ("unknown table", "[lights]\nflux = 1\n", "lights",
     "unknown table; allowed: bench, light, pmt, digitizer, projector, pattern_dmd, clocks, "
     "optics"),
    ("unknown bench key", '[bench]\nnmae = "x"\n', "bench.nmae",
     "unknown key; allowed in [bench]: name, description"),
    ("section not a table", "light = 3\n", "light", "must be a table ([light]), got 3"),
    ("name not a string", "[bench]\nname = 3\n", "bench.name", "must be a string, got 3"),
    ("string for a number", '[light]\nflux_pe_per_mirror_us = "a"\n',
     "light.flux_pe_per_mirror_us", "must be a number > 0 and <= 1e+09 or \"none\", got 'a'"),
    ("bool for a number", "[pmt]\ngain_e_per_pe = true\n", "pmt.gain_e_per_pe",
     "must be a number >= 1 and <= 1e+10, got True"),
    ("none where required", '[digitizer]\ninput_range_v = "none"\n', "digitizer.input_range_v",
     "must be a number > 0 and <= 1000, got 'none'"),
    ("float for an integer", "[digitizer]\nbits = 8.0\n", "digitizer.bits",
     "an integer >= 1 and <= 24 or \"none\" (no decimal point), got 8.0"),
    ("fractional ns", "[clocks]\nphase_ns = 1.5\n", "clocks.phase_ns", "(no decimal point)"),
    ("table for a number", "[optics]\nscale = {x = 1}\n", "optics.scale",
     "must be a number > 0.1 and <= 10, got {'x': 1}"),
    ("short pair", "[optics]\noffset_mirrors = [1]\n", "optics.offset_mirrors",
     "a list of two numbers [row, col] >= -1024 and <= 1024, got [1]"),
    ("zero bandwidth", "[pmt]\nbandwidth_hz = 0\n", "pmt.bandwidth_hz",
     "must be a number > 0 and <= 1e+12 or \"none\", got 0"),
    ("negative bandwidth", "[pmt]\nbandwidth_hz = -20000\n", "pmt.bandwidth_hz", "got -20000"),
    ("negative transition", "[pattern_dmd]\ntransition_ns = -1\n", "pattern_dmd.transition_ns",
     "must be an integer >= 0 and <= 1e+09, got -1"),
    ("zero samples", "[digitizer]\nsamples_per_slot = 0\n", "digitizer.samples_per_slot",
     "an integer >= 1 and <= 1e+07, got 0"),
    ("zero range", "[digitizer]\ninput_range_v = 0\n", "digitizer.input_range_v", "> 0"),
    ("zero flux", "[light]\nflux_pe_per_mirror_us = 0\n", "light.flux_pe_per_mirror_us",
     "> 0 and <= 1e+09"),
    ("NaN flux", "[light]\nflux_pe_per_mirror_us = nan\n", "light.flux_pe_per_mirror_us",
     "got nan"),
    ("NaN drift", "[clocks]\ndrift_ppm = nan\n", "clocks.drift_ppm",
     "must be a number >= -10000 and <= 10000, got nan"),
    ("NaN in a pair", "[optics]\noffset_mirrors = [1, nan]\n", "optics.offset_mirrors[1]",
     "got nan"),
    ("inf gain", "[pmt]\ngain_e_per_pe = inf\n", "pmt.gain_e_per_pe", "got inf"),
    ("-inf contrast", "[projector]\ncontrast_ratio = -inf\n", "projector.contrast_ratio",
     "must be a number or inf >= 1, got -inf"),
    ("contrast below 1", "[pattern_dmd]\ncontrast_ratio = 0.5\n", "pattern_dmd.contrast_ratio",
     "got 0.5"),
    ("efficiency > 1", "[light]\ncollection_efficiency = 1.5\n", "light.collection_efficiency",
     "must be a number > 0 and <= 1, got 1.5"),
    ("25 bits", "[digitizer]\nbits = 25\n", "digitizer.bits", "<= 24"),
    ("rotation", "[optics]\nrotation_deg = 200\n", "optics.rotation_deg", ">= -180 and <= 180"),
    ("tiny scale", "[optics]\nscale = 0.05\n", "optics.scale", "> 0.1"),
    ("huge integer", f"[digitizer]\nbits = {HUGE}\n", "digitizer.bits",
     "got an integer of 1329 bits"),
    ("huge contrast", f"[projector]\ncontrast_ratio = {HUGE}\n", "projector.contrast_ratio",
     "got an integer of 1329 bits"),
    ("huge negative phase", f"[clocks]\nphase_ns = -{HUGE}\n", "clocks.phase_ns",
     "got an integer of 1329 bits"),
    ("too many digits for TOML", "[digitizer]\nbits = 1" + "0" * 5000 + "\n", "file",
     "not valid TOML"),
    ("not TOML", "[light\n", "file", "not valid TOML"),
    ("background without photons", '[light]\nflux_pe_per_mirror_us = "none"\n',
     "light.flux_pe_per_mirror_us",
     'is "none" but light.ambient_background_pe_per_us is set: it works in photoelectrons'),
]


@pytest.mark.parametrize("case, text, field, allowed", CASES, ids=[c[0] for c in CASES])
def test_errors_name_the_file_the_field_and_what_is_allowed(tmp_path, case, text, field,
                                                           allowed):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(ConfigError) as info:
        load_config(path)
    err = info.value
    assert (err.file, err.field) == (str(path), field)
    assert allowed in err.message, err.message
    assert str(err) == f"{path}: {field}: {err.message}" and "\n" not in str(err)


@pytest.mark.parametrize("content, words", [
    (b"[light]\n\xff\xfe = 1\n", "not UTF-8 text (byte 0xff at offset 8)"),
    (b"\x89HDF\r\n\x1a\n\x00\x00", "not UTF-8 text (byte 0x89 at offset 0)"),
    (None, "cannot read the bench config: Is a directory"),
])
def test_a_file_that_is_not_toml_text(tmp_path, content, words):
    path = tmp_path / "bad.toml"
    if content is None:
        path.mkdir()
    else:
        path.write_bytes(content)
    with pytest.raises(ConfigError) as info:
        load_config(path)
    assert (info.value.file, info.value.field) == (str(path), "file")
    assert words in info.value.message


def test_a_good_config_still_loads_and_round_trips(tmp_path):
    path = tmp_path / "good.toml"
    path.write_text("[light]\nflux_pe_per_mirror_us = 0.05\n[digitizer]\nbits = 12\n"
                    '[pmt]\nbandwidth_hz = "none"\n[projector]\ncontrast_ratio = inf\n')
    cfg = load_config(path)
    assert cfg.light.flux_pe_per_mirror_us == 0.05 and cfg.digitizer.bits == 12
    assert cfg.pmt.bandwidth_hz is None and cfg.projector.contrast_ratio == float("inf")
    assert parse_config(cfg.to_toml(), "again") == cfg


# -- the CLI -------------------------------------------------------------------------------------


@pytest.fixture
def bad(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text("[pmt]\nbandwidth_hz = -20000\n")
    return path


EXPECTED = 'pmt.bandwidth_hz: must be a number > 0 and <= 1e+12 or "none", got -20000'


def test_cli_plan_and_run_exit_2_with_one_line(hc, tmp_path, bad):
    out = tmp_path / "run.h5"
    for argv in (["plan", "static-disk", "--config", str(bad)],
                 ["run", "--sequence", "static-disk", "--config", str(bad), "-o", str(out)]):
        proc = hc.run_python(["-m", "dmdbench.cli", *argv])
        assert proc.returncode == 2 and proc.stdout == ""
        assert proc.stderr == f"dmdbench {argv[0]}: error: {bad}: {EXPECTED}\n"
        assert not out.exists()
    debug = hc.run_python(["-m", "dmdbench.cli", "--debug", "plan", "static-disk",
                           "--config", str(bad)])
    assert debug.returncode == 1 and debug.stderr.startswith("Traceback")
    last = debug.stderr.rstrip().splitlines()[-1]
    assert last == f"dmdbench.bench.config.ConfigError: {bad}: {EXPECTED}"


@pytest.mark.parametrize("command", ["plan", "run", "compare", "tradeoff", "serve"])
def test_every_command_with_a_config_refuses_it_in_one_line(tmp_path, capsys, bad, command):
    out = tmp_path / "out"
    argv = {"plan": ["plan", "static-disk"],
            "run": ["run", "--sequence", "static-disk", "-o", str(out)],
            "compare": ["compare", "--sequence", "static-disk", "-o", str(out)],
            "tradeoff": ["tradeoff", "--sequence", "static-disk", "-o", str(out)],
            "serve": ["serve", "--pty"]}[command]
    assert cli([*argv, "--config", str(bad)]) == 2
    captured = capsys.readouterr()
    assert captured.out == "" and "Traceback" not in captured.err
    assert captured.err.count("\n") == 1 and f"{bad}: {EXPECTED}" in captured.err
    assert captured.err.startswith(f"dmdbench {command}: ")
    assert not out.exists()  # nothing written before the config was read
    if command != "serve":
        with pytest.raises(ConfigError):
            cli(["--debug", *argv, "--config", str(bad)])


def test_cli_names_a_missing_config_and_the_presets(capsys, tmp_path):
    assert cli(["plan", "static-disk", "--config", str(tmp_path / "nope.toml")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "nope.toml: no such bench config; presets: harsh, ideal, " \
        "paper, paper-exp3, or give a .toml file" in err


# -- scene TOML that is not text, or holds integers beyond a float (bugs found with these) --------


@pytest.mark.parametrize("old, new, field, words", [
    ("radius_px = 10\n", f"radius_px = {HUGE}\n", "objects[0].radius_px",
     "got an integer of 1329 bits"),
    ("frames = 3", f"frames = {HUGE}", "sequence.frames", "got an integer of 1329 bits"),
    ("frames = 3", "frames = 1" + "0" * 5000, "<toml>", "not valid TOML"),
])
def test_scene_integers_beyond_a_float_are_refused_by_name(tmp_path, old, new, field, words):
    from dmdbench.sequences import SceneError, load_scene

    text = ('[sequence]\nframes = 3\n[[objects]]\nshape = "disk"\nradius_px = 10\n'
            '[objects.trajectory]\nkind = "static"\nposition_px = [128, 128]\n')
    path = tmp_path / "scene.toml"
    path.write_text(text.replace(old, new))
    with pytest.raises(SceneError) as info:
        load_scene(path)
    assert (info.value.file, info.value.field) == (str(path), field)
    assert words in info.value.message


def test_a_scene_that_is_not_utf8_is_refused_by_name(tmp_path, capsys):
    path = tmp_path / "scene.toml"
    path.write_bytes(b"[sequence]\nframes = 3 # \xe9\n")
    assert cli(["author", str(path), "-o", str(tmp_path / "s.h5")]) == 2
    err = capsys.readouterr().err
    assert err == (f"dmdbench author: error: {path}: <file>: not UTF-8 text (byte 0xe9 at "
                   "offset 24): a scene is a TOML file\n")


@pytest.mark.parametrize("command", ["run", "compare", "tradeoff"])
@pytest.mark.parametrize("bad", ["0", "-3", "five"])
def test_a_median_length_below_one_is_a_usage_error(tmp_path, capsys, command, bad):
    from dmdbench.cli import main

    argv = [command, "--median", bad, "-o", str(tmp_path / "out")]
    with pytest.raises(SystemExit) as exit_info:
        main(argv)
    assert exit_info.value.code == 2
    err = capsys.readouterr().err
    assert "--median" in err and ">= 1" in err
    assert not (tmp_path / "out").exists()
