"""Scenes for DMD 1: TOML specs, rendering into frames with their ground truth, sequence files.

    scene = load_scene("my.toml")          # validated Scene (SceneError on bad input)
    seq = render(scene)                    # Sequence: frames, frame_period_ns, truth, bbox
    write_sequence("my.h5", seq)           # HDF5 per docs/DESIGN.md ("Files"), atomic
    seq = load_sequence("fig5")            # a preset, a .toml or a sequence file
"""

from dmdbench.sequences.preview import write_preview
from dmdbench.sequences.renderer import render
from dmdbench.sequences.scene import Scene, SceneError, SceneObject, load_scene, parse_scene
from dmdbench.sequences.sequence_file import (
    Sequence,
    SequenceFileError,
    UnknownPresetError,
    list_presets,
    load_sequence,
    read_sequence,
    write_sequence,
)

__all__ = [
    "Scene",
    "SceneError",
    "SceneObject",
    "Sequence",
    "SequenceFileError",
    "UnknownPresetError",
    "list_presets",
    "load_scene",
    "load_sequence",
    "parse_scene",
    "read_sequence",
    "render",
    "write_preview",
    "write_sequence",
]
