"""Scenes for DMD 1: TOML specs, rendering into frames with their ground truth, sequence files.

    scene = load_scene("my.toml")          # validated Scene (SceneError on bad input)
    seq = render(scene)                    # Sequence: frames, frame_period_ns, truth, bbox
    write_sequence("my.h5", seq)           # HDF5 per docs/DESIGN.md ("Files"), atomic
    seq = load_sequence("fig5")            # a preset, a .toml or a sequence file
"""

import importlib

_WHERE = {
    "Scene": "scene",
    "SceneError": "scene",
    "SceneObject": "scene",
    "Sequence": "sequence_file",
    "SequenceFileError": "sequence_file",
    "UnknownPresetError": "sequence_file",
    "list_presets": "sequence_file",
    "load_scene": "scene",
    "load_sequence": "sequence_file",
    "parse_scene": "scene",
    "read_sequence": "sequence_file",
    "render": "renderer",
    "write_preview": "preview",
    "write_sequence": "sequence_file",
}
"""Each name of the package and its module: imported on first use, so that a process that
runs one module (a reading pass's worker: sequences.scan_workers) imports only that one's."""

__all__ = sorted(_WHERE)


def __getattr__(name: str):
    where = _WHERE.get(name)
    if where is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(f"{__name__}.{where}"), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_WHERE))
