"""Bad input gets a clear error naming the file, the field and what is allowed: scene TOML,
sequence files and run files, directly and through the CLI (exit status 2, one line, no
traceback; ``--debug`` shows the traceback).
"""

from __future__ import annotations

import shutil

import h5py
import numpy as np
import pytest
from dmdbench.controller.run_file import RunFileError, RunWriter, read_run
from dmdbench.sequences import SceneError, load_scene, load_sequence, read_sequence, write_sequence
from dmdbench.sequences.sequence_file import SequenceFileError

from dmdbench.cli import main as cli

# not_under_mutants: the error messages through the CLI
pytestmark = [pytest.mark.hard, pytest.mark.not_under_mutants]

GOOD = """\
[sequence]
frames = 3
frame_period_us = 45
encoding = "uint8"

[[objects]]
shape = "disk"
radius_px = 5
brightness = 1.0

[objects.trajectory]
kind = "circle"
center_px = [128, 128]
radius_px = 20
period_us = 9000

[objects.vibration]
amplitude_px = 1
period_us = 900
"""

# (description, old text, new text, dotted field, words of what is allowed)
SCENE_CASES = [
    ("unknown key", "frames = 3\n", "frames = 3\nframez = 3\n", "sequence.framez",
     "unknown key; allowed here: description, encoding, frame_period_ns"),
    ("unknown object key", "brightness = 1.0\n", "brightness = 1.0\ncolour = 2\n",
     "objects[0].colour", "allowed here: brightness"),
    ("unknown path key", "period_us = 9000\n", "period_us = 9000\nspeed = 1\n",
     "objects[0].trajectory.speed", "allowed here: center_px, direction, kind"),
    ("unknown table", "[sequence]\n", "[extra]\nx = 1\n[sequence]\n", "extra",
     "allowed here: objects, sequence"),
    ("string for an integer", "frames = 3\n", 'frames = "3"\n', "sequence.frames",
     "must be an integer >= 1, got '3'"),
    ("float for an integer", "frames = 3\n", "frames = 3.5\n", "sequence.frames",
     "an integer >= 1"),
    ("bool for a number", "radius_px = 5\n", "radius_px = true\n", "objects[0].radius_px",
     "must be a number > 0"),
    ("number for a pair", "center_px = [128, 128]", "center_px = 128",
     "objects[0].trajectory.center_px", "a list of 2 numbers"),
    ("number for a table", '[objects.trajectory]\nkind = "circle"\ncenter_px = [128, 128]\n'
     "radius_px = 20\nperiod_us = 9000\n", "trajectory = 3\n", "objects[0].trajectory",
     "must be a table ([objects[0].trajectory]), got 3"),
    ("zero period", "frame_period_us = 45", "frame_period_us = 0", "sequence.frame_period_us",
     "must be a number > 0 and <= 1e+09, got 0"),
    # issue 16: bounded before any conversion (was a 300-digit frame_period_ns, no file named)
    ("huge period", "frame_period_us = 45", "frame_period_us = 1e300",
     "sequence.frame_period_us", "must be a number > 0 and <= 1e+09, got 1e+300"),
    ("huge period ns", "frame_period_us = 45", "frame_period_ns = 1000000000001",
     "sequence.frame_period_ns", "must be an integer >= 1 and <= 1e+12, got 1000000000001"),
    ("inf period", "frame_period_us = 45", "frame_period_us = inf",
     "sequence.frame_period_us", "got inf"),
    ("nan period", "frame_period_us = 45", "frame_period_us = nan",
     "sequence.frame_period_us", "got nan"),
    ("negative period", "frame_period_us = 45", "frame_period_us = -45",
     "sequence.frame_period_us", "> 0"),
    ("zero ns period", "frame_period_us = 45", "frame_period_ns = 0", "sequence.frame_period_ns",
     "an integer >= 1"),
    ("fractional ns", "frame_period_us = 45", "frame_period_us = 45.0001",
     "sequence.frame_period_us", "not an integer number of ns"),
    ("zero path period", "period_us = 9000", "period_us = 0", "objects[0].trajectory.period_us",
     "> 0"),
    ("negative vibration period", "period_us = 900\n", "period_us = -900\n",
     "objects[0].vibration.period_us", "> 0"),
    ("NaN period", "frame_period_us = 45", "frame_period_us = nan", "sequence.frame_period_us",
     "must be a finite number"),
    ("NaN position", "center_px = [128, 128]", "center_px = [nan, 128]",
     "objects[0].trajectory.center_px[0]", "finite"),
    ("inf radius", "radius_px = 5\n", "radius_px = inf\n", "objects[0].radius_px", "finite"),
    ("brightness > 1", "brightness = 1.0", "brightness = 1.5", "objects[0].brightness",
     ">= 0 and <= 1"),
    ("supersample 0", "encoding", "supersample = 0\nencoding", "sequence.supersample",
     ">= 1 and <= 16"),
    ("frames 0", "frames = 3", "frames = 0", "sequence.frames", "an integer >= 1"),
    ("too many frames", "frames = 3", "frames = 20000000", "sequence.frames", "at most 4000000"),
    ("huge radius", "radius_px = 5\n", "radius_px = 1e300\n", "objects[0].radius_px",
     "<= 10000"),
    ("unknown shape", '"disk"', '"star"', "objects[0].shape", '"disk", "rectangle"'),
    ("unknown kind", '"circle"', '"zigzag"', "objects[0].trajectory.kind", '"static", "linear"'),
    ("no objects", "[[objects]]", "[[objectz]]", "objects",
     "must be one or more [[objects]] tables"),
    ("not TOML", "frames = 3", "frames = = 3", "<toml>", "not valid TOML"),
]

def scene_text(old, new):
    assert old in GOOD, old
    return GOOD.replace(old, new, 1)


@pytest.mark.parametrize("what, old, new, field, allowed", SCENE_CASES,
                         ids=[c[0] for c in SCENE_CASES])
def test_scene_errors_name_the_file_the_field_and_what_is_allowed(tmp_path, what, old, new,
                                                                 field, allowed):
    path = tmp_path / "bad.toml"
    path.write_text(scene_text(old, new))
    with pytest.raises(SceneError) as info:
        load_scene(path)
    err = info.value
    assert (err.file, err.field) == (str(path), field)
    assert allowed in err.message
    assert str(err) == f"{path}: {field}: {err.message}" and "\n" not in str(err)


def test_a_binary_scene_too_dim_to_light_a_mirror():
    from dmdbench.sequences import parse_scene

    text = scene_text('encoding = "uint8"', 'encoding = "binary"').replace(
        "brightness = 1.0", "brightness = 0.3")
    with pytest.raises(SceneError, match=r"x\.toml: objects\[0\]\.brightness: 0\.3 never lights"):
        parse_scene(text, "x.toml")


def test_a_missing_scene_file(tmp_path):
    with pytest.raises(SceneError, match=r"nope\.toml: <file>: cannot read the scene file"):
        load_scene(tmp_path / "nope.toml")


@pytest.mark.filterwarnings("ignore::RuntimeWarning", "ignore::scipy.linalg.LinAlgWarning")
@pytest.mark.parametrize("path_text, field", [
    ('kind = "circle"\ncenter_px = [128, 128]\nradius_px = 1e308\nperiod_us = 900',
     "objects[0].trajectory"),
    ('kind = "spline"\nwaypoints_px = [[1, 1], [200, 200], [3, 4]]\n'
     "times_us = [0, 1e-300, 2e-300]", "objects[0].trajectory"),
    ('kind = "static"\nposition_px = [100, 100]\n[objects.vibration]\namplitude_px = 1e308\n'
     "period_us = 900\ndirection_deg = 0\nphase_deg = 90", "objects[0].vibration"),
])
def test_a_path_that_overflows_is_refused_when_rendering(path_text, field):
    from dmdbench.sequences import parse_scene, render

    text = GOOD.split("[objects.trajectory]")[0] + "[objects.trajectory]\n" + path_text + "\n"
    scene = parse_scene(text, "over.toml")
    with pytest.raises(SceneError) as info:
        render(scene)
    assert (info.value.file, info.value.field) == ("over.toml", field)
    assert info.value.message.startswith("not finite at t = ")


def test_random_walk_bounds_are_optional():
    from dmdbench.sequences import parse_scene, render

    text = GOOD.split("[objects.trajectory]")[0] + (
        '[objects.trajectory]\nkind = "random_walk"\nstart_px = [128, 128]\n'
        "step_px_rms = 2\nseed = 5\n")
    seq = render(parse_scene(text))
    assert np.isfinite(seq.truth_centroid_grid).all()


# -- the CLI -------------------------------------------------------------------------------------


def test_cli_author_bad_toml_exits_2_with_one_line(hc, tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text(scene_text("frame_period_us = 45", "frame_period_us = -45"))
    out = tmp_path / "x.h5"
    proc = hc.run_python(["-m", "dmdbench.cli", "author", str(bad), "-o", str(out)])
    assert proc.returncode == 2 and proc.stdout == ""
    assert proc.stderr == (f"dmdbench author: error: {bad}: sequence.frame_period_us: must be a "
                           "number > 0 and <= 1e+09, got -45\n")
    assert not out.exists()
    debug = hc.run_python(["-m", "dmdbench.cli", "--debug", "author", str(bad), "-o",
                           str(out)])
    assert debug.returncode != 0 and debug.stderr.startswith("Traceback")
    last = debug.stderr.rstrip().splitlines()[-1]
    assert last.startswith("dmdbench.sequences.fields.SceneError: ")


def one_error_line(capsys, command) -> str:
    captured = capsys.readouterr()
    assert captured.out == "" and "Traceback" not in captured.err
    assert captured.err.count("\n") == 1 and captured.err.startswith(f"dmdbench {command}: ")
    return captured.err


def test_cli_author_bad_toml_in_process(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text(scene_text("radius_px = 5\n", "radius_px = 5\nradius = 3\n"))
    assert cli(["author", str(bad), "-o", str(tmp_path / "x.h5")]) == 2
    err = one_error_line(capsys, "author")
    assert str(bad) in err and "objects[0].radius" in err and "allowed here:" in err
    with pytest.raises(SceneError):
        cli(["--debug", "author", str(bad), "-o", str(tmp_path / "x.h5")])


# -- sequence files ------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def good_sequence(tmp_path_factory, hc):
    seq = hc.render_text(hc.disk_scene([(100, 100), (101, 100), (102, 101)], 5.0, "binary"))
    return write_sequence(tmp_path_factory.mktemp("seq") / "good.h5", seq)


def _redo(name, data, packing=None):
    def edit(f):
        del f[name]
        ds = f.create_dataset(name, data=data)
        if packing:
            ds.attrs["packing"] = packing
    return edit


SEQUENCE_CASES = {
    "missing frames": (lambda f: f.__delitem__("frames"), "/frames",
                       "required dataset is missing"),
    "uint16 frames": (_redo("frames", np.zeros((3, 768, 128), np.uint16), "alp_binary_topdown"),
                      "/frames", "frames must be uint8, got uint16"),
    "wrong shape": (_redo("frames", np.zeros((3, 768, 64), np.uint8), "alp_binary_topdown"),
                    "/frames", "must be (F >= 1, 768, 128)"),
    "no frames at all": (_redo("frames", np.zeros((0, 768, 128), np.uint8),
                               "alp_binary_topdown"), "/frames", "F >= 1"),
    "packing mismatch": (lambda f: f["frames"].attrs.__setitem__("packing", "uint8"), "/frames",
                         "(F >= 1, 768, 1024) for uint8"),
    "missing packing": (lambda f: f["frames"].attrs.__delitem__("packing"),
                        "/frames attr packing", "must be one of alp_binary_topdown, uint8"),
    "newer version": (lambda f: f.attrs.__setitem__("format_version", 2), "attr format_version",
                      "reads up to 1: upgrade dmdbench"),
    "text version": (lambda f: f.attrs.__setitem__("format_version", "1"),
                     "attr format_version", "must be an integer >= 1"),
    "missing period": (lambda f: f.attrs.__delitem__("frame_period_ns"), "attr frame_period_ns",
                       "integer number of ns in (0, 1,000,000,000,000]"),
    "float period": (lambda f: f.attrs.__setitem__("frame_period_ns", 45000.0),
                     "attr frame_period_ns", "integer number of ns in (0, 1,000,000,000,000]"),
    "another format": (lambda f: f.attrs.__setitem__("format", "dmdbench.run"), "attr format",
                       'must be "dmdbench.sequence"'),
    "bbox shape": (_redo("bbox", np.zeros((2, 4), np.int32)), "/bbox",
                   "must be a numeric (3, 4) dataset, got shape (2, 4)"),
    "bbox misses the light": (lambda f: f["bbox"].__setitem__(Ellipsis, 0), "/bbox",
                              "frame 0: [0, 0, 0, 0] does not hold its lit mirrors"),
    "truth dtype": (_redo("truth/centroid_grid", np.full((3, 2), b"a")), "/truth/centroid_grid",
                    "dtype |S1"),
    "truth inf": (lambda f: f["truth/centroid_grid"].__setitem__((1, 0), np.inf),
                  "/truth/centroid_grid", "frame 1: [inf, 100.0] must be within the moment"),
    # issue 16: truth that would make the RMSE nan or inf is refused, naming the frame
    "truth 1e308": (lambda f: f["truth/centroid_grid"].__setitem__((2, 1), 1e308),
                    "/truth/centroid_grid", "frame 2: [102.0, 1e+308] must be within"),
    # issue 26: a truth off the field is the file's own (an object leaving it); far off is not
    "truth far off the field": (lambda f: f["truth/centroid_grid"].__setitem__((0, 0), -3e6),
                                "/truth/centroid_grid", "frame 0: [-3000000.0, 100.0] must be "
                                "within"),
    "truth NaN on a lit frame": (
        lambda f: f["truth/centroid_grid"].__setitem__(1, [np.nan, np.nan]),
        "/truth/centroid_grid", "frame 1: [nan, nan] is NaN, but the frame has light"),
    "truth half NaN": (lambda f: f["truth/centroid_grid"].__setitem__((0, 1), np.nan),
                       "/truth/centroid_grid", "frame 0: [100.0, nan] must be within"),
}


def broken_copy(good, tmp_path, edit):
    """A copy of the HDF5 file ``good`` changed by ``edit(h5py.File)``."""
    path = tmp_path / "broken.h5"
    shutil.copy(good, path)
    with h5py.File(path, "r+") as f:
        edit(f)
    return path


@pytest.mark.parametrize("case", sorted(SEQUENCE_CASES))
def test_sequence_file_errors_name_the_file_and_the_field(good_sequence, tmp_path, case):
    edit, field, words = SEQUENCE_CASES[case]
    path = broken_copy(good_sequence, tmp_path, edit)
    for reader in (read_sequence, load_sequence):
        with pytest.raises(SequenceFileError) as info:
            reader(path)
        assert (info.value.path, info.value.field) == (str(path), field)
        assert words in info.value.message, info.value.message


@pytest.mark.parametrize("damage", ["half", "one byte short", "text", "empty", "directory"])
def test_truncated_or_non_hdf5_sequence_files(good_sequence, tmp_path, damage):
    path = tmp_path / "broken.h5"
    data = good_sequence.read_bytes()
    if damage == "directory":
        path.mkdir()
    else:
        path.write_bytes({"half": data[:len(data) // 2], "one byte short": data[:-1],
                          "text": b"frames = 3\n", "empty": b""}[damage])
    with pytest.raises(SequenceFileError) as info:
        read_sequence(path)
    assert info.value.path == str(path) and info.value.field == "file"
    words = "truncated" if damage in ("half", "one byte short") else "not an HDF5 file"
    assert words in info.value.message


def test_cli_run_with_a_broken_sequence_exits_2_and_writes_nothing(hc, good_sequence, tmp_path,
                                                                 capsys):
    broken = tmp_path / "broken.h5"
    broken.write_bytes(good_sequence.read_bytes()[:5000])
    out = tmp_path / "run.h5"
    proc = hc.run_python(["-m", "dmdbench.cli", "run", "--sequence", str(broken), "-o",
                          str(out)])
    assert proc.returncode == 2 and proc.stdout == ""
    assert proc.stderr.count("\n") == 1 and "Traceback" not in proc.stderr
    assert proc.stderr.startswith(f"dmdbench run: error: {broken}: file: ")
    assert "truncated" in proc.stderr and not out.exists()
    newer = tmp_path / "newer.h5"
    shutil.copy(good_sequence, newer)
    with h5py.File(newer, "r+") as f:
        f.attrs["format_version"] = 7
    assert cli(["run", "--sequence", str(newer), "-o", str(out)]) == 2
    err = one_error_line(capsys, "run")
    assert f"{newer}: attr format_version: file has version 7" in err and not out.exists()
    assert cli(["run", "--sequence", str(tmp_path / "missing.h5"), "-o", str(out)]) == 2
    assert "missing.h5: no such sequence file" in one_error_line(capsys, "run")


# -- run files -----------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def good_run(tmp_path_factory):
    path = tmp_path_factory.mktemp("run") / "good.h5"
    with RunWriter(path, config_toml="[run]\n", patterns_binary=np.zeros((3, 8, 16)),
                   patterns_scale=np.array([1.0, 256, 256])) as w:
        w.append(schedule=[[0, 45, 0], [45, 90, 1], [90, 135, 2]], intensities=[1.0, 2, 3],
                 centroid=[[1.0, 2.0]], centroid_filtered=[[1.0, 2.0]], valid=[True],
                 truth=[[1.0, 2.0]])
    return path


RUN_CASES = {
    "missing config": (lambda f: f.__delitem__("config"), "/config", "required dataset"),
    "missing schedule": (lambda f: f.__delitem__("schedule"), "/schedule", "required dataset"),
    "missing intensities": (lambda f: f.__delitem__("intensities"), "/intensities",
                            "required dataset"),
    "missing valid": (lambda f: f.__delitem__("valid"), "/valid", "required dataset"),
    "missing scale": (lambda f: f.__delitem__("patterns/scale"), "/patterns/scale",
                      "required dataset"),
    "float schedule": (_redo("schedule", np.zeros((3, 3))), "/schedule",
                       "must be int64, got float64"),
    "schedule shape": (_redo("schedule", np.zeros((3, 2), np.int64)), "/schedule",
                       "must be (n, 3) rows, got (3, 2)"),
    "text intensities": (_redo("intensities", np.array([b"a", b"b", b"c"])), "/intensities",
                         "must be float64"),
    "centroid shape": (_redo("centroid", np.zeros(2)), "/centroid", "must be (n, 2) rows"),
    "float valid": (_redo("valid", np.array([0.5])), "/valid", "must be bool"),
    "config number": (_redo("config", 5), "/config", "must be one string"),
    "scale length": (_redo("patterns/scale", np.ones(0)), "/patterns/scale", "P >= 1"),
    "planes shape": (_redo("patterns/binary", np.ones((2, 3), np.uint8)), "/patterns/binary",
                     "must be (Q >= 1, rows, cols)"),
    "ragged complete file": (_redo("valid", np.array([True, False])), "/centroid",
                             "lengths differ in a complete file"),
    "newer version": (lambda f: f.attrs.__setitem__("format_version", 2),
                      "attrs.format_version", "reads up to 1: upgrade it"),
    "missing version": (lambda f: f.attrs.__delitem__("format_version"),
                        "attrs.format_version", "expected an integer >= 1"),
    "missing status": (lambda f: f.attrs.__delitem__("status"), "attrs.status",
                       "expected one of running, complete, aborted"),
    "another format": (lambda f: f.attrs.__setitem__("format", "dmdbench.sequence"),
                       "attrs.format", "expected 'dmdbench.run'"),
}


@pytest.mark.parametrize("case", sorted(RUN_CASES))
def test_run_file_errors_name_the_file_and_the_field(good_run, tmp_path, case):
    edit, field, words = RUN_CASES[case]
    path = broken_copy(good_run, tmp_path, edit)
    with pytest.raises(RunFileError) as info:
        read_run(path)
    assert (info.value.path, info.value.field) == (str(path), field)
    assert str(info.value).startswith(f"{path}: {field}: ") and words in str(info.value)


@pytest.mark.parametrize("damage", ["half", "one byte short", "text", "missing"])
def test_truncated_or_non_hdf5_run_files(hc, good_run, tmp_path, damage):
    # read in a child with a timeout: an SWMR reader once retried a truncated file for ever
    path = tmp_path / "broken.h5"
    data = good_run.read_bytes()
    if damage != "missing":
        path.write_bytes({"half": data[:len(data) // 2], "one byte short": data[:-1],
                          "text": b"[run]\n"}[damage])
    code = ("import sys\nfrom dmdbench.controller.run_file import RunFileError, read_run\n"
            "try:\n    read_run(sys.argv[1])\nexcept RunFileError as e:\n"
            "    print(e.field, '|', e)\n")
    proc = hc.run_python(["-c", code, str(path)], timeout=60)
    field, message = proc.stdout.strip().split(" | ")
    assert field == "file" and message.startswith(f"{path}: file: ")
    words = {"half": "is truncated", "one byte short": "is truncated",
             "text": "is not an HDF5 file", "missing": "does not exist"}[damage]
    assert words in message, message
