"""What a run gives back, in memory (:class:`RunResult`) or read from its file (:class:`Run`).

Both have one interface: the streams as properties (``t_s``, ``centroid``,
``centroid_filtered``, ``truth``, ``valid``, ``reason``; ``orientation_deg`` and ``axes_px``
for moments2), the error figures as :class:`TrackingError` values (``rmse_px`` on the filtered
centroids, ``rmse_raw_px`` on the raw ones), ``to_xarray()``, ``to_dataframe()``, ``plot()``
and a one-line repr. A figure that cannot be computed (fewer than two valid centroids) is
``None``, never NaN.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from dmdbench.contracts.patterns.strategies import ORIENTATION_STRATEGIES
from dmdbench.metrics import error_summary, orientation_errors


def filter_of(median: int, centroid_period_ns: int, asked_span_ns: int | None = None
              ) -> dict:
    """The filter of /centroid_filtered, named with its parameters: a running median of
    ``median`` centroids (1: none), the time it spans at this centroid period, and the span
    asked for when the filter was given as a time."""
    return {"name": "median" if median > 1 else "none", "centroids": int(median),
            "span_us": int(median) * centroid_period_ns / 1000,
            "asked_span_us": None if asked_span_ns is None else asked_span_ns / 1000}


def run_errors(sequence, schedule, centroid, centroid_filtered, valid, truth,
               second_order: dict | None = None) -> dict:
    """The error figures of a run against the sequence's truth (README, "Errors against the
    truth"): on the filtered centroids (``rmse_px``, ...) and the raw ones (``*_raw_px``), and
    moments2's orientation error. ``truth``: the window truth, NaN where unknown."""
    frames, period_ns = sequence.truth_centroid_grid, sequence.frame_period_ns
    errors = error_summary(centroid_filtered, valid, schedule, truth, frames, period_ns)
    raw = error_summary(centroid, valid, schedule, truth, frames, period_ns)
    errors.update({f"{k[:-3]}_raw_px" if k.endswith("_px") else f"{k}_raw": v
                   for k, v in raw.items()})
    if second_order:
        errors.update(orientation_errors(second_order))
    return errors

class TrackingError(NamedTuple):
    """An RMS error in moment-grid px: along x, along y and radial r = sqrt(dx² + dy²).

    Each is ``None`` where it cannot be computed (fewer than two valid centroids)."""

    x: float | None
    y: float | None
    r: float | None

    @classmethod
    def of(cls, figures: dict | None) -> TrackingError:
        """From a ``{"x", "y", "r"}`` dict of the metrics (NaN or missing → None)."""
        figures = figures or {}
        return cls(*(_figure(figures.get(k)) for k in ("x", "y", "r")))

    def __str__(self) -> str:
        if self.r is None:
            return "—"
        return f"r {self.r:.3f} px (x {self.x:.3f}, y {self.y:.3f})"


def _figure(value) -> float | None:
    return float(value) if value is not None and math.isfinite(value) else None


@dataclass(frozen=True)
class Block:
    """One block of centroids as the controller hands it on (``run(..., on_block=...)``).

    ``centroid_filtered`` lags the others by the median's half window: it holds the filtered
    centroids that became known with this block."""

    t_s: np.ndarray
    centroid: np.ndarray
    valid: np.ndarray
    reason: np.ndarray
    centroid_filtered: np.ndarray


class TrackingStreams:
    """The interface :class:`RunResult` and :class:`Run` share (a mixin over their fields:
    ``centroid_time_ns``, ``centroid``, ``centroid_filtered``, ``valid``, ``truth``,
    ``reason``, ``errors``, ``second_order``, ``strategy``, ``pattern_time_us``,
    ``frame_rate_hz``, ``filter``, ``attrs_extra``)."""

    @property
    def t_s(self) -> np.ndarray:
        """Mid time of each centroid's window (s, on the projector's time axis)."""
        return np.asarray(self.centroid_time_ns, dtype=np.int64) * 1e-9

    @property
    def rmse_px(self) -> TrackingError:
        """Tracking error (a) of the filtered centroids against the truth."""
        return TrackingError.of(self.errors.get("rmse_px"))

    @property
    def rmse_raw_px(self) -> TrackingError:
        """Tracking error (a) of the raw centroids against the truth."""
        return TrackingError.of(self.errors.get("rmse_raw_px"))

    @property
    def orientation_deg(self) -> np.ndarray | None:
        """moments2: the long axis of each pass (degrees CCW from +x, NaN where undefined)."""
        return None if not self.second_order else self.second_order["orientation_deg"]

    @property
    def axes_px(self) -> np.ndarray | None:
        """moments2: the semi-axes (major, minor) of each pass's equivalent ellipse (px)."""
        return None if not self.second_order else self.second_order["axes_px"]

    def to_xarray(self):
        """The streams as an ``xarray.Dataset``: dimension ``centroid``, coordinate ``time``
        (s); variables x, y, x_filtered, y_filtered, x_true, y_true, valid, reason (and
        moments2's orientation); the settings and error figures as attrs."""
        import xarray as xr

        dim = "centroid"
        truth = np.asarray(self.truth, dtype=np.float64).reshape(-1, 2)
        data = {"x": self.centroid[:, 0], "y": self.centroid[:, 1],
                "x_filtered": self.centroid_filtered[:, 0],
                "y_filtered": self.centroid_filtered[:, 1],
                "x_true": truth[:, 0], "y_true": truth[:, 1],
                "valid": self.valid, "reason": self.reason}
        if self.second_order:
            data.update({"orientation_deg": self.orientation_deg,
                         "axis_major_px": self.axes_px[:, 0],
                         "axis_minor_px": self.axes_px[:, 1],
                         "truth_orientation_deg": self.second_order["truth_orientation_deg"],
                         "orientation_valid": self.second_order["orientation_valid"]})
        ds = xr.Dataset({k: (dim, np.asarray(v)) for k, v in data.items()},
                        coords={"time": (dim, self.t_s)}, attrs=self._attrs())
        ds["time"].attrs["units"] = "s"
        for name in ("x", "y", "x_filtered", "y_filtered", "x_true", "y_true"):
            ds[name].attrs["units"] = "px (moment grid)"
        return ds

    def to_dataframe(self):
        """The same as :meth:`to_xarray`, as a ``pandas.DataFrame`` indexed by time (s)."""
        return self.to_xarray().to_dataframe().reset_index().set_index("time")

    def plot(self, ax=None):
        """The reconstructed trajectory (raw centroids, filtered line) over the truth averaged
        over each centroid's window, in the moment plane.

        Parameters
        ----------
        ax : matplotlib Axes, optional
            Where to draw; a new Figure (never pyplot state) when None.

        Returns
        -------
        matplotlib.figure.Figure
        """
        from dmdbench.figures import run_track, trajectory_figure

        truth = np.asarray(self.truth, dtype=np.float64).reshape(-1, 2)
        return trajectory_figure(truth[np.isfinite(truth).all(axis=1)], [run_track(self)],
                                 ax=ax, title=f"{self.strategy} at {self.pattern_time_us:g} µs")

    def _attrs(self) -> dict:
        """str / int / float attrs only, so that ``to_netcdf`` works."""
        attrs = {"strategy": self.strategy, "pattern_time_us": float(self.pattern_time_us),
                 "frame_rate_hz": float(self.frame_rate_hz),
                 "filter": filter_words(self.filter)}
        attrs.update({k: v for k, v in self.attrs_extra.items() if isinstance(v, str | int | float)
                      and not isinstance(v, bool)})
        for name in ("rmse_px", "rmse_raw_px"):
            r = getattr(self, name).r
            if r is not None:
                attrs[f"{name}_r"] = r
        return attrs

    def __repr__(self) -> str:
        kind = type(self).__name__
        where = f" {self.path}" if isinstance(self, Run) and self.path else ""
        return (f"<{kind}{where}: {self.strategy} at {self.pattern_time_us:g} µs "
                f"({self.frame_rate_hz:.0f} Hz), {int(np.count_nonzero(self.valid))}/"
                f"{len(self.valid)} valid, tracking RMSE {error_words(self.rmse_raw_px)} raw, "
                f"{error_words(self.rmse_px)} filtered ({filter_words(self.filter)})>")


def error_words(error: TrackingError) -> str:
    return "—" if error.r is None else f"r {error.r:.3f} px"


def filter_words(f: dict | None) -> str:
    if not f or f.get("name") != "median":
        return "no filter"
    return f"median {f['centroids']} = {f['span_us']:g} µs"


@dataclass(repr=False)
class Run(TrackingStreams):
    """A run file read back (``dmdbench.read_run``): the streams and the same error figures
    as the :class:`RunResult` that wrote it."""

    path: str
    attrs: dict  # the file's root attributes (status, versions, device URLs, ...)
    config: str  # /config: the TOML of everything that shaped the run
    schedule: np.ndarray
    intensities: np.ndarray
    centroid: np.ndarray
    centroid_filtered: np.ndarray
    valid: np.ndarray
    truth: np.ndarray  # NaN where the window saw no light in the field (/truth_valid False)
    reason: np.ndarray
    centroid_time_ns: np.ndarray
    errors: dict
    strategy: str
    pattern_time_us: float
    frame_rate_hz: float
    filter: dict
    second_order: dict | None
    attrs_extra: dict
    plane_time_us: float | None = None  # DMD 2's tick (pattern_time_us: U of them)

    @property
    def status(self) -> str:
        """running | complete | aborted (a dead writer's file reads as aborted)."""
        return self.attrs["status"]


def read_run(path, sequence=None) -> Run:
    """Read a run file (any dmdbench version) and compute its error figures.

    Parameters
    ----------
    path : str or Path
        The run file (HDF5, docs/DESIGN.md "Files").
    sequence : Sequence, optional
        The sequence it ran; None: the one its /config names (a preset, a scene or a file),
        loaded again for its per-frame truth.

    Returns
    -------
    Run
        The streams and error figures; ``Run.rmse_px`` equals the RunResult's that wrote it.
    """
    import tomllib

    from dmdbench.controller.run_file import read_run as read_file
    from dmdbench.sequences.sequence_file import load_sequence

    f = read_file(path, load_patterns=False)
    config = tomllib.loads(f.config)
    run = config.get("run", {})
    period_ns = int(run["plane_time_ns"] if "plane_time_ns" in run  # older files:
                    else run["pattern_period_ns"])  # the plane time was pattern_period_ns
    pattern_ns = int(run.get("pattern_time_ns") or _pattern_time_ns(run, period_ns))
    strategy = run.get("strategy", run.get("patterns", "moments1"))  # older files: "patterns"
    program = run.get("display_program") or [[p, 1] for p in range(3)]
    slots = len(program)
    streams = f.streams
    truth = np.where(streams.get("truth_valid", np.ones(len(f.valid), bool))[:, None],
                     streams["truth"], np.nan)
    second = _second_order(streams) if strategy in ORIENTATION_STRATEGIES else None
    if sequence is None:
        sequence = load_sequence(config["sequence"]["source"])
    errors = run_errors(sequence, f.schedule, f.centroid, f.centroid_filtered, f.valid, truth,
                        second)
    pass_ns = period_ns * sum(int(u) for _, u in program)
    return Run(str(path), f.attrs, f.config, f.schedule, f.intensities, f.centroid,
               f.centroid_filtered, f.valid, truth,
               streams.get("reason", np.where(f.valid, 0, 1).astype(np.uint8)),
               _centroid_times(streams, slots), errors, strategy,
               pattern_ns / 1000, 1e9 / pass_ns,
               filter_of(int(run.get("median_filter", 1)), pass_ns, run.get("median_span_ns")),
               second, {"encoding": run.get("encoding", ""), "plane_time_us": period_ns / 1000,
                        **{k: run[k] for k in ("bench_config", "seed") if k in run},
                        "dmdbench_version": str(f.attrs.get("dmdbench_version", ""))},
               period_ns / 1000)


def _pattern_time_ns(run: dict, plane_ns: int) -> int:
    """A pattern's time in a file that does not record it (older files): U plane times, U of
    its encoding (1 for dithered and grey)."""
    from dmdbench.contracts.patterns.strategies import plan_for

    try:
        return plan_for(run.get("encoding") or "dithered").pattern_time_ns(plane_ns)
    except ValueError:  # an encoding this version does not know: one plane a pattern
        return plane_ns


def _centroid_times(streams: dict, slots: int) -> np.ndarray:
    """/centroid_time_ns, or for files written before it, the same from /schedule."""
    m = len(streams["valid"])
    if len(streams.get("centroid_time_ns", ())) == m:
        return streams["centroid_time_ns"]
    windows = np.asarray(streams["schedule"], dtype=np.int64)[: m * slots].reshape(m, slots, 3)
    return (windows[:, 0, 0] + windows[:, -1, 1]) // 2


def _second_order(streams: dict) -> dict:
    return {k: streams[k] for k in ("orientation_deg", "axes_px", "orientation_valid",
                                    "truth_orientation_deg")}

