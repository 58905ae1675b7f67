"""dmdbench: an emulated two-DMD single-pixel tracking bench and its controller.

The names a user types, from a notebook or a script::

    import dmdbench as db
    r = db.run(db.load_sequence("fig5"), pattern_time_us=45)
    r.rmse_px, r.to_xarray(), r.plot()

Functions: load_sequence, write_sequence, run, compare, tradeoff, sweep, read_run,
open_hardware, selftest, plan. Settings: RunSettings. Results: RunResult, Run, Comparison,
Tradeoff, SweepResult, TrackingError, Block. Scenes: Scene, SceneObject and the shapes
(Disk, Rectangle, Ellipse, Sprite), paths (Static, Linear, Circle, Lissajous, Polyline,
Spline, RandomWalk), Vibration and SpinNoise, named as the keys of a scene TOML
(sequences/SCENES.md); SceneError. The command line (``dmdbench``) is a thin shell over the
same calls. Names are imported on first use, so ``dmdbench --help`` stays quick.
"""

from __future__ import annotations

import importlib

from contracts.limits import DEFAULT_MEDIAN

_EXPORTS = {
    "dmdbench.api": ("load_sequence", "write_sequence", "run", "compare", "tradeoff", "sweep",
                     "read_run", "open_hardware", "selftest", "plan"),
    "controller.settings": ("RunSettings",),
    "dmdbench.results": ("Run", "TrackingError", "Block"),
    "dmdbench.reports": ("Comparison", "Tradeoff", "SweepResult"),
    "dmdbench.workflows.run": ("RunResult",),
    "sequences.scene": ("Scene", "SceneObject", "SceneError"),
    "sequences.shapes": ("Disk", "Rectangle", "Ellipse", "Sprite"),
    "sequences.trajectory": ("Static", "Linear", "Circle", "Lissajous", "Polyline", "Spline",
                             "RandomWalk", "Vibration", "SpinNoise"),
}
_WHERE = {name: module for module, names in _EXPORTS.items() for name in names}

__all__ = ["DEFAULT_MEDIAN", "__version__", *_WHERE]


def __getattr__(name: str):
    if name == "__version__":
        from importlib.metadata import PackageNotFoundError, version

        try:
            return version("dmdbench")
        except PackageNotFoundError:
            return "unknown"
    if name not in _WHERE:
        raise AttributeError(f"module 'dmdbench' has no attribute {name!r}")
    value = getattr(importlib.import_module(_WHERE[name]), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(__all__)
