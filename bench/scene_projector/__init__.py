"""DMD 1, the scene projector: the device model the emulated projector holds."""

from bench.scene_projector.projector import DARK, FrameStore, SceneProjector, SequenceView

__all__ = ["DARK", "FrameStore", "SceneProjector", "SequenceView"]
