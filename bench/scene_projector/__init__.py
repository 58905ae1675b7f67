"""DMD 1, the scene projector: the device model the emulated projector holds."""

from dmdbench.bench.scene_projector.projector import FrameStore, SceneProjector, SequenceView

__all__ = ["FrameStore", "SceneProjector", "SequenceView"]
