"""Scene texts the tests share (strict scene TOML, sequences/SCENES.md)."""

from __future__ import annotations


def static_disk(frames: int, radius_px: float, position_px, frame_period_us: float = 45) -> str:
    """One binary disk that never moves: the scene most firmware and sweep tests need."""
    x, y = position_px
    return (f'[sequence]\nframes = {frames}\nframe_period_us = {frame_period_us}\n'
            f'encoding = "binary"\n\n[[objects]]\nname = "disk"\nshape = "disk"\n'
            f'radius_px = {radius_px}\n\n[objects.trajectory]\nkind = "static"\n'
            f'position_px = [{x}, {y}]\n')
