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
import importlib.abc
import importlib.util
import sys
from pathlib import Path

#: The packages the wheel installs inside ``dmdbench`` (pyproject.toml's package-dir). The
#: repository keeps them beside this folder, where the design card puts them (bench/,
#: controller/, sequences/, contracts/); one namespace means no installed top-level name is
#: also another distribution's (PyPI has contracts, bench, controller and sequences).
SUBPACKAGES = ("contracts", "sequences", "bench", "controller")
_BESIDE = Path(__file__).resolve().parent.parent


class _BesideFinder(importlib.abc.MetaPathFinder):
    """In a source checkout, ``dmdbench.bench`` is the folder bench/ beside dmdbench/ (the
    wheel has it inside); only the four names, nothing else of the checkout."""

    def find_spec(self, fullname, path=None, target=None):
        head, _, name = fullname.partition(".")
        if head != __name__ or name not in SUBPACKAGES:
            return None
        folder = _BESIDE / name
        return importlib.util.spec_from_file_location(
            fullname, folder / "__init__.py", submodule_search_locations=[str(folder)])


if (not (Path(__file__).parent / "bench").is_dir()
        and all((_BESIDE / name / "__init__.py").is_file() for name in SUBPACKAGES)
        and not any(isinstance(f, _BesideFinder) for f in sys.meta_path)):
    sys.meta_path.insert(0, _BesideFinder())

from dmdbench.contracts.limits import DEFAULT_MEDIAN  # noqa: E402

_EXPORTS = {
    "dmdbench.api": ("load_sequence", "write_sequence", "run", "compare", "tradeoff", "sweep",
                     "read_run", "open_hardware", "selftest", "plan"),
    "dmdbench.controller.settings": ("RunSettings",),
    "dmdbench.results": ("Run", "TrackingError", "Block"),
    "dmdbench.reports": ("Comparison", "Tradeoff", "SweepResult"),
    "dmdbench.workflows.run": ("RunResult",),
    "dmdbench.sequences.scene": ("Scene", "SceneObject", "SceneError"),
    "dmdbench.sequences.shapes": ("Disk", "Rectangle", "Ellipse", "Sprite"),
    "dmdbench.sequences.trajectory": ("Static", "Linear", "Circle", "Lissajous", "Polyline",
                                      "Spline", "RandomWalk", "Vibration", "SpinNoise"),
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
