"""issue 26: a run file's compute_device names what computed G. A sequence file read once keeps
its frames' lit words and G is their popcounts on the host (bench.g_methods.WORDS_DEVICE), not
the OpenCL device that computes it for a file too large to keep."""

from __future__ import annotations

import numpy as np
import pytest
from dmdbench.bench.g_methods import WORDS_DEVICE, row_runs_device
from dmdbench.controller.run_file import read_run
from dmdbench.controller.settings import RunSettings
from dmdbench.sequences import sequence_file
from dmdbench.sequences.renderer import render
from dmdbench.sequences.scene import parse_scene
from dmdbench.sequences.sequence_file import read_sequence, write_sequence

SCENE = """
[sequence]
frames = 240
frame_period_us = 45

[[objects]]
shape = "disk"
radius_px = 8

[objects.trajectory]
kind = "circle"
center_px = [128.5, 128.5]
radius_px = 30
period_us = 9000
"""


@pytest.fixture(scope="module")
def scene_file(tmp_path_factory):
    seq = render(parse_scene(SCENE, "circle.toml"))
    return seq, write_sequence(tmp_path_factory.mktemp("dev") / "circle.h5", seq)


def _device(seq, tmp_path) -> str:
    from dmdbench.workflows.run import run_with_controller

    out = tmp_path / "run.h5"
    run_with_controller(seq, 45, out, settings=RunSettings(median=1))
    return read_run(out).attrs["compute_device"]


def test_g_from_the_kept_words_is_named_so(scene_file, tmp_path):
    _, path = scene_file
    seq = read_sequence(path)
    assert seq.frames.word_sums is not None
    assert _device(seq, tmp_path) == WORDS_DEVICE


def test_a_file_too_large_to_keep_names_the_engine(scene_file, tmp_path, monkeypatch):
    _, path = scene_file
    monkeypatch.setattr(sequence_file, "KEEP_LIT_BYTES", 0)
    seq = read_sequence(path)
    assert seq.frames.word_sums is None  # nothing kept: the bench reads the frames
    device = _device(seq, tmp_path)
    assert device != WORDS_DEVICE and device


def test_a_rendered_scene_is_not_the_words(scene_file, tmp_path):
    seq, _ = scene_file
    assert _device(seq, tmp_path) != WORDS_DEVICE


def test_the_words_serve_zero_one_planes_only(scene_file):
    _, path = scene_file
    seq = read_sequence(path)
    planes = np.ones((3, 768, 1024), bool)
    assert row_runs_device(seq, planes, "opencl") == WORDS_DEVICE
    assert row_runs_device(seq, planes.astype(np.int32), "opencl") == WORDS_DEVICE
    assert row_runs_device(seq, planes.astype(np.int32) * 255, "opencl") is None  # grey
    assert row_runs_device(seq, planes[:, :10], "opencl") is None
