"""Scene texts the tests share (strict scene TOML, sequences/SCENES.md)."""

from __future__ import annotations

import numpy as np


def static_disk(frames: int, radius_px: float, position_px, frame_period_us: float = 45) -> str:
    """One binary disk that never moves: the scene most firmware and sweep tests need."""
    x, y = position_px
    return (f'[sequence]\nframes = {frames}\nframe_period_us = {frame_period_us}\n'
            f'encoding = "binary"\n\n[[objects]]\nname = "disk"\nshape = "disk"\n'
            f'radius_px = {radius_px}\n\n[objects.trajectory]\nkind = "static"\n'
            f'position_px = [{x}, {y}]\n')


def count_g_builds(mp) -> list:
    """Patch bench.g_methods' G builders (the engine over frames, the row runs of a rendered
    scene, and a rendered scene's sums on the OpenCL device, sequences.raster) on ``mp`` (a
    pytest MonkeyPatch) to record the patterns' shape (P, H, W) of each one built; returns
    that list."""
    from dmdbench.bench import g_methods
    from dmdbench.sequences import raster

    built = []
    engine, runs = g_methods.InnerProducts, g_methods.RunInnerProducts
    device = raster.WeightMaps

    # subclasses, not functions: the code under test also reads the classes' attributes
    # (RunInnerProducts.device names what computes G)
    class CountingDevice(device):
        def __init__(self, maps, *args, **kwargs):
            if not _is_truth(maps):  # the renderer's own maps are not a G
                built.append(tuple(np.shape(maps)))
            super().__init__(maps, *args, **kwargs)

    class CountingEngine(engine):
        def __init__(self, patterns, *args, **kwargs):
            built.append(tuple(patterns.shape))
            super().__init__(patterns, *args, **kwargs)

    class CountingRuns(runs):
        def __init__(self, patterns, *args, **kwargs):
            built.append(tuple(patterns.values.shape))
            super().__init__(patterns, *args, **kwargs)

    mp.setattr(g_methods, "InnerProducts", CountingEngine)
    mp.setattr(g_methods, "RunInnerProducts", CountingRuns)
    mp.setattr(raster, "WeightMaps", CountingDevice)
    return built


def _is_truth(maps) -> bool:
    from dmdbench.sequences.renderer import _truth_maps

    return np.array_equal(np.asarray(maps), _truth_maps())


def held_out_ellipse(frames: int = 800, vibration_period_us: float = 833) -> str:
    """A disk on an ellipse with a ~1.2 kHz vibration: a path no preset has, for checking the
    error figures and choosing the filter away from fig5 (45 µs frames)."""
    return (f'[sequence]\nframes = {frames}\nframe_period_us = 45\nencoding = "binary"\n\n'
            '[[objects]]\nname = "disk"\nshape = "disk"\nradius_px = 5\n\n'
            '[objects.trajectory]\nkind = "lissajous"\ncenter_px = [120.5, 135.5]\n'
            f'amplitude_px = [45, 30]\nperiod_us = [{frames * 45}, {frames * 45}]\n'
            'phase_deg = [90, 0]\n\n'
            f'[objects.vibration]\namplitude_px = 3\nperiod_us = {vibration_period_us}\n'
            'direction_deg = -30\n')


CONVEX_SHAPES = ['shape = "disk"\nradius_px = 5.3', 'shape = "disk"\nradius_px = 0.4',
                 'shape = "rectangle"\nwidth_px = 47\nheight_px = 17\nspin_deg_per_ms = 37',
                 'shape = "rectangle"\nwidth_px = 30\nheight_px = 0.6\nspin_deg_per_ms = 11',
                 'shape = "ellipse"\na_px = 12\nb_px = 3\nrotation_deg = 20\n'
                 'spin_deg_per_ms = -23',
                 'shape = "rectangle"\nwidth_px = 400\nheight_px = 9\nspin_deg_per_ms = 3']
"""Convex objects the renderer draws by row runs: round and long, sub-mirror thin, spinning."""
PATHS = ['kind = "circle"\ncenter_px = [128, 128]\nradius_px = 60\nperiod_us = 2000',
         # leaves the field and the DMD: clipped boxes, dark frames
         'kind = "linear"\nstart_px = [-5, 20]\nvelocity_px_per_ms = [300, 250]']


def convex_scene(shape: str, path: str, frames: int = 150, supersample: int = 4,
                 brightness: float = 1.0):
    """A parsed binary scene of one object ``shape`` on ``path`` (CONVEX_SHAPES, PATHS)."""
    from dmdbench.sequences import parse_scene

    return parse_scene(f"[sequence]\nframes = {frames}\nsupersample = {supersample}\n"
                       f"[[objects]]\n{shape}\nbrightness = {brightness}\n"
                       f"[objects.trajectory]\n{path}\n")
