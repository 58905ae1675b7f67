"""contracts.strict_toml, the one reader and checker of scene specs and bench configs: a file
that is not a regular file, too large or nested too deeply is refused by name, never waited
on, and numbers are checked before they are converted."""

from __future__ import annotations

import os
import threading

import pytest
from dmdbench.bench.config import ConfigError, load_config
from dmdbench.contracts import strict_toml
from dmdbench.contracts.limits import MAX_TOML_DEPTH
from dmdbench.contracts.strict_toml import Kind, Number, Numbers, Table, TomlError
from dmdbench.sequences import SceneError, load_scene

LOADERS = {"scene": (load_scene, SceneError, "<file>", "<toml>", "the scene file"),
           "config": (load_config, ConfigError, "file", "file", "the bench config")}


@pytest.fixture(params=sorted(LOADERS))
def loader(request):
    return LOADERS[request.param]


def test_a_fifo_is_refused_without_waiting_for_a_writer(tmp_path, loader):
    load, error, file_field, _, noun = loader
    fifo = tmp_path / "bench.toml"
    os.mkfifo(fifo)
    done = []
    thread = threading.Thread(target=lambda: done.append(_raised(load, fifo)), daemon=True)
    thread.start()
    thread.join(10)
    assert done, "the reader waited on the FIFO"
    err = done[0]
    assert isinstance(err, error) and (err.file, err.field) == (str(fifo), file_field)
    assert err.message == f"cannot read {noun}: not a regular file"


def test_a_directory_is_refused(tmp_path, loader):
    load, error, file_field, _, noun = loader
    folder = tmp_path / "bench.toml"
    folder.mkdir()
    err = _raised(load, folder)
    assert isinstance(err, error) and err.field == file_field
    assert err.message == f"cannot read {noun}: Is a directory"


def test_a_file_over_the_size_cap_is_refused(tmp_path, loader, monkeypatch):
    load, error, file_field, _, _ = loader
    monkeypatch.setattr(strict_toml, "MAX_TOML_BYTES", 1 << 20)
    path = tmp_path / "big.toml"
    path.write_text("# padding\n" * 200_000)
    err = _raised(load, path)
    assert isinstance(err, error) and err.field == file_field
    assert "larger than 1 MiB" in err.message


@pytest.mark.parametrize("nested", [
    "a = " + "[" * 5000 + "]" * 5000, "a = " + "[" * 3000 + "]" * 3000,
    "a = " + "[" * 300 + "]" * 300, "a = " + "[" * MAX_TOML_DEPTH + "]" * MAX_TOML_DEPTH,
    "a = " + "{b = " * 2000 + "1" + "}" * 2000, "a = " + "{b = " * 40 + "1" + "}" * 40,
    "[" + ".".join(["t"] * 3000) + "]\nx = 1",  # dotted keys: no recursion in the parser
    ".".join(["k"] * (MAX_TOML_DEPTH + 1)) + " = 1"])
def test_input_nested_too_deeply_is_an_error_naming_the_file(tmp_path, loader, nested):
    """issue 16: nesting is bounded (MAX_TOML_DEPTH), whether the parser recurses or not."""
    load, error, _, toml_field, _ = loader
    path = tmp_path / "deep.toml"
    path.write_text(nested + "\n")
    err = _raised(load, path)
    assert isinstance(err, error) and (err.file, err.field) == (str(path), toml_field)
    assert f"nested deeper than {MAX_TOML_DEPTH} levels" in err.message
    assert "\n" not in str(err)


def test_nesting_up_to_the_bound_parses():
    deepest = "a = " + "[" * (MAX_TOML_DEPTH - 1) + "]" * (MAX_TOML_DEPTH - 1)
    value = strict_toml.parse(deepest, "x.toml", Kind())["a"]
    for _ in range(MAX_TOML_DEPTH - 2):
        value = value[0]
    assert value == []


def test_windows_line_ends_read_as_the_same_text(tmp_path):
    path = tmp_path / "crlf.toml"
    path.write_bytes(b"[light]\r\nflux_pe_per_mirror_us = 0.05\r\n")
    assert load_config(path).light.flux_pe_per_mirror_us == 0.05


KIND = Kind(TomlError, "the file", "this")


@pytest.mark.parametrize("value, words", [
    (10**400, "got an integer of 1329 bits"),
    (float("nan"), "got nan"),
    (float("inf"), "got inf"),
    (True, "got True"),
    ("x" * 500, "got 'xxxxx"),
])
def test_numbers_are_checked_before_conversion(value, words):
    with pytest.raises(TomlError) as info:
        Number(ge=0, le=10).check(value, "f.toml", "a.b", KIND)
    assert words in info.value.message and len(info.value.message) < 160
    assert str(info.value).startswith("f.toml: a.b: must be a number >= 0 and <= 10")


def test_integers_beyond_int64_and_decimal_points_are_refused():
    rule = Number(ge=0, integer=True)
    for value, words in ((2**70, "got an integer of 71 bits"), (3.0, "(no decimal point)")):
        with pytest.raises(TomlError, match=words.replace("(", r"\(").replace(")", r"\)")):
            rule.check(value, "f.toml", "n", KIND)
    assert rule.check(7, "f.toml", "n", KIND) == 7


def test_a_table_names_unknown_keys_and_checks_its_values():
    t = Table({"x": [1, "a"], "y": 2}, "sec", "f.toml", KIND)
    with pytest.raises(TomlError, match=r"f\.toml: sec\.x\[1\]: must be a number, got 'a'"):
        t.get("x", Numbers(2))
    assert t.get("y", Number()) == 2.0 and t.get("z", Number(), 5) == 5.0
    with pytest.raises(TomlError, match=r"sec\.x: unknown key; allowed in \[sec\]: y, z"):
        t.finish(["y", "z"], where=" in [sec]")


def _raised(load, path):
    try:
        load(path)
    except Exception as exc:  # returned for the test to judge
        return exc
    return None
