"""issue 16, parsers: HDF5 features that hide data, numbers parsed finite before any
conversion, nesting depth bounded. Each class is tried with several members, and through the
CLI a user gets one line, exit status 2, no traceback.

What it expects: HDF5 that hides data (virtual sources, links, external raw data, filters)
refused for every dataset the readers take, resolved where it can be; numeric options and scene
periods finite and bounded; TOML nesting bounded
"""

from __future__ import annotations

import dataclasses
import os
import shutil
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest
from dmdbench.controller.run_file import RunFileError, RunWriter, read_run
from dmdbench.sequences import load_sequence
from dmdbench.sequences.sequence_file import SequenceFileError, read_sequence, write_sequence

from dmdbench import sequences
from tests.paths import REPO_ROOT

ROOT = REPO_ROOT
# the presets where the package is (sequences/ in a checkout, dmdbench/sequences/ in the wheel's
# layout, where mutmut runs these tests)
STATIC_DISK = Path(sequences.__file__).parent / "presets" / "static-disk.toml"


def dmdbench(*args, cwd=None):
    """The CLI in a subprocess: (returncode, stdout, stderr)."""
    proc = subprocess.run([sys.executable, "-m", "dmdbench.cli", *map(str, args)],
                          capture_output=True, text=True, cwd=cwd or ROOT, timeout=300,
                          env={**os.environ, "PYTHONPATH": str(ROOT)})
    return proc.returncode, proc.stdout, proc.stderr


def one_line_error(rc, err, *words):
    assert rc == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err, err
    for w in words:
        assert w in lines[0], lines[0]
    return lines[0]


# -- HDF5 features that hide data ---------------------------------------------------------------


@pytest.fixture(scope="module")
def good_sequence(tmp_path_factory):
    seq = load_sequence("static-disk")
    small = dataclasses.replace(seq, frames=np.array(seq.frames[:4]),
                                truth_centroid_grid=np.array(seq.truth_centroid_grid[:4]),
                                bbox=np.array(seq.bbox[:4]), truth_second_moments=None)
    return write_sequence(tmp_path_factory.mktemp("seq") / "good.h5", small)


@pytest.fixture(scope="module")
def good_run(tmp_path_factory):
    path = tmp_path_factory.mktemp("run") / "good.h5"
    with RunWriter(path, config_toml="[run]\n", patterns_binary=np.zeros((3, 4, 8)),
                   patterns_scale=np.ones(3)) as w:
        w.append(schedule=np.zeros((6, 3), np.int64), intensities=np.ones(6),
                 saturated=np.zeros(6, bool), centroid=np.ones((2, 2)),
                 centroid_filtered=np.ones((2, 2)), valid=np.ones(2, bool),
                 truth=np.ones((2, 2)))
    return path


def _replace(name, make):
    """An edit of a file: dataset ``name`` replaced by ``make(f, attrs, data)``."""
    def edit(f, tmp):
        data, attrs = f[name][()], dict(f[name].attrs)
        del f[name]
        made = make(f, name, data, tmp)
        if isinstance(made, h5py.Dataset):
            for k, v in attrs.items():
                made.attrs[k] = v
    return edit


def _virtual(keep_source: bool, source_dataset: str = "data"):
    def make(f, name, data, tmp):
        src = tmp / "source.h5"
        with h5py.File(src, "w") as g:
            g.create_dataset("data", data=data)
        layout = h5py.VirtualLayout(shape=data.shape, dtype=data.dtype)
        layout[:] = h5py.VirtualSource(src.name, source_dataset, shape=data.shape)
        made = f.create_virtual_dataset(name, layout, fillvalue=0)
        if not keep_source:
            src.unlink()
        return made
    return make


def _external_raw(keep: bool):
    def make(f, name, data, tmp):
        raw = tmp / "raw.bin"
        raw.write_bytes(np.ascontiguousarray(data).tobytes())
        made = f.create_dataset(name, shape=data.shape, dtype=data.dtype,
                                external=[(str(raw), 0, data.nbytes)])
        if not keep:
            raw.write_bytes(b"")
        return made
    return make


HIDING = {  # what hides the data → words of the one-line error
    "soft link to itself": (lambda f, name, data, tmp: f.__setitem__(name, h5py.SoftLink(
        "/" + name)), "soft link to /{name} that cannot be followed (it leads back to itself)"),
    "dangling soft link": (lambda f, name, data, tmp: f.__setitem__(name, h5py.SoftLink(
        "/nowhere")), "soft link to /nowhere, which does not exist"),
    "external link": (lambda f, name, data, tmp: f.__setitem__(name, h5py.ExternalLink(
        "other.h5", "/x")), "external link to other.h5:/x"),
    "virtual, source file missing": (_virtual(False), "source file source.h5 is missing"),
    "virtual, source dataset missing": (_virtual(True, "elsewhere"),
                                        "source file source.h5 has no dataset elsewhere"),
    "external raw data short": (_external_raw(False), "is shorter than its data"),
}


def _broken(good, tmp_path, name, case):
    path = tmp_path / "broken.h5"
    shutil.copy(good, path)
    make, words = HIDING[case]
    with h5py.File(path, "r+") as f:
        _replace(name, make)(f, tmp_path)
    return path, words.format(name=name)


@pytest.mark.parametrize("case", sorted(HIDING))
@pytest.mark.parametrize("name", ["frames", "truth/centroid_grid", "bbox"])
def test_sequence_datasets_that_hide_their_data_are_refused(good_sequence, tmp_path, name, case):
    path, words = _broken(good_sequence, tmp_path, name, case)
    with pytest.raises(SequenceFileError) as info:
        read_sequence(path)
    assert info.value.field == "/" + name and words in info.value.message, info.value


@pytest.mark.parametrize("case", sorted(HIDING))
@pytest.mark.parametrize("name", ["centroid", "valid", "schedule", "patterns/scale",
                                  "patterns/binary"])
def test_run_file_datasets_that_hide_their_data_are_refused(good_run, tmp_path, name, case):
    path, words = _broken(good_run, tmp_path, name, case)
    with pytest.raises(RunFileError) as info:
        read_run(path)
    assert info.value.field == "/" + name and words in str(info.value), info.value
    assert str(path) in str(info.value)  # the error names the file


def _soft_link_to_a_copy(f, name, data, tmp):
    f.create_dataset("moved", data=data).attrs["packing"] = "alp_binary_topdown"
    f[name] = h5py.SoftLink("/moved")


@pytest.mark.parametrize("make", [_virtual(True), _external_raw(True), _soft_link_to_a_copy],
                         ids=["virtual, sources there", "external raw data there",
                              "soft link to a dataset"])
def test_what_can_be_resolved_reads_the_same_frames(good_sequence, tmp_path, make):
    path = tmp_path / "resolved.h5"
    shutil.copy(good_sequence, path)
    with h5py.File(path, "r+") as f:
        _replace("frames", make)(f, tmp_path)
    assert np.array_equal(read_sequence(path).frames, read_sequence(good_sequence).frames)


def test_a_filter_this_hdf5_lacks_is_named(tmp_path):
    """lzf written here, then read by a process without it (HDF5 would say "can't open
    directory .../plugin", which the reader used to call damaged)."""
    seq = load_sequence("static-disk")
    path = tmp_path / "lzf.h5"
    write_sequence(path, dataclasses.replace(
        seq, frames=np.array(seq.frames[:2]), truth_centroid_grid=np.array(
            seq.truth_centroid_grid[:2]), bbox=np.array(seq.bbox[:2]), truth_second_moments=None))
    with h5py.File(path, "r+") as f:
        data, attrs = f["frames"][()], dict(f["frames"].attrs)
        del f["frames"]
        f.create_dataset("frames", data=data, chunks=(1, *data.shape[1:]), compression="lzf")
        f["frames"].attrs.update(attrs)
    code = ("import h5py, sys; h5py.h5z.unregister_filter(h5py.h5z.FILTER_LZF)\n"
            "sys.modules['hdf5plugin'] = None\n"  # nor the optional package that provides it
            "from dmdbench.cli import main; sys.exit(main(['run', '--sequence', sys.argv[1], "
            "'-o', sys.argv[2], '--backend', 'numpy']))")
    proc = subprocess.run([sys.executable, "-c", code, str(path), str(tmp_path / "r.h5")],
                          capture_output=True, text=True, cwd=ROOT, timeout=300)
    one_line_error(proc.returncode, proc.stderr, "/frames",
                   "is compressed with the HDF5 filter 'lzf' (id 32000)", "hdf5plugin")
    assert "damaged" not in proc.stderr and not (tmp_path / "r.h5").exists()


def test_the_cli_refuses_a_virtual_sequence_with_a_missing_source(good_sequence, tmp_path):
    path, words = _broken(good_sequence, tmp_path, "frames", "virtual, source file missing")
    rc, out, err = dmdbench("run", "--sequence", path, "-o", tmp_path / "r.h5", "--backend",
                            "numpy")
    one_line_error(rc, err, str(path), "/frames", words, "dark frames")
    assert not (tmp_path / "r.h5").exists()


# -- numbers finite before any conversion ------------------------------------------------------


NOT_FINITE = ["inf", "nan", "1e300", "-inf", "1e309", "0", "-45"]
OPTIONS = [("run", "--pattern-time-us"), ("compare", "--pattern-time-us"),
           ("tradeoff", "--plane-times-us"), ("run", "--deconvolve-tau-us")]


@pytest.mark.parametrize("value", NOT_FINITE)
@pytest.mark.parametrize("command, option", OPTIONS)
def test_numeric_options_are_finite_and_bounded_before_use(tmp_path, capsys, command, option,
                                                           value):
    from dmdbench.cli import main

    with pytest.raises(SystemExit) as done:
        main([command, f"{option}={value}", "-o", str(tmp_path / "out")])
    err = capsys.readouterr().err
    assert done.value.code == 2 and "Traceback" not in err
    last = err.strip().splitlines()[-1]
    assert option in last and repr(value) in last and "<= 1e+09" in last, last
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("value", ["-1", "1.5", "1e3", "x"])
def test_the_seed_is_a_non_negative_integer(tmp_path, capsys, value):
    from dmdbench.cli import main

    with pytest.raises(SystemExit) as done:
        main(["run", f"--seed={value}", "-o", str(tmp_path / "out")])
    last = capsys.readouterr().err.strip().splitlines()[-1]
    assert done.value.code == 2 and "--seed" in last and "integer >= 0" in last, last


@pytest.mark.parametrize("line, field", [
    ("frame_period_us = 1e300", "sequence.frame_period_us"),
    ("frame_period_us = inf", "sequence.frame_period_us"),
    ("frame_period_ns = 100000000000000000000", "sequence.frame_period_ns")])
def test_a_scene_period_beyond_any_clock_is_one_line(tmp_path, line, field):
    scene = STATIC_DISK.read_text()
    path = tmp_path / "huge.toml"
    path.write_text(scene.replace("frame_period_us = 45", line))
    rc, out, err = dmdbench("run", "--sequence", path, "-o", tmp_path / "r.h5")
    one_line_error(rc, err, str(path), field)


def test_a_scene_and_a_bench_config_nested_3000_deep_are_one_line(tmp_path):
    deep = "x = " + "[" * 3000 + "]" * 3000 + "\n"
    scene = tmp_path / "deep-scene.toml"
    scene.write_text(STATIC_DISK.read_text() + deep)
    config = tmp_path / "deep-config.toml"
    config.write_text(deep)
    for args, path in ((("run", "--sequence", scene), scene),
                       (("run", "--config", config), config)):
        rc, out, err = dmdbench(*args, "-o", tmp_path / "r.h5")
        one_line_error(rc, err, str(path), "nested deeper than 32 levels")


@pytest.mark.parametrize("section, key, value", [
    ("light", "flux_pe_per_mirror_us", 1e300), ("pmt", "gain_e_per_pe", 0.5),
    ("digitizer", "bits", 99), ("clocks", "trigger_jitter_ns_rms", float("inf")),
    ("optics", "offset_mirrors", [float("nan"), 0.0])])
def test_a_config_changed_in_code_is_checked_as_a_file_is(section, key, value):
    """Every config field is checked where it is set, also by code (a photon budget turned
    into a flux), so nothing out of bounds reaches the physics (numpy's "lam value too
    large" was the message)."""
    from dmdbench.bench.config import ConfigError, load_config

    with pytest.raises(ConfigError) as info:
        load_config("paper").with_changes(**{section: {key: value}})
    assert info.value.field.startswith(f"{section}.{key}") and info.value.file == "paper"


@pytest.mark.parametrize("config", ["ideal", "paper"])
def test_a_photon_budget_beyond_any_bench_is_one_line(tmp_path, config):
    rc, out, err = dmdbench("tradeoff", "--sequence", "static-disk", "--photons", "1e300",
                            "--plane-times-us", "45", "--encodings", "dithered",
                            "--config", config, "-o", tmp_path / "t")
    one_line_error(rc, err, "1e+09")
    assert "lam value" not in err and not (tmp_path / "t").exists()
