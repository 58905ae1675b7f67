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
        """x and y against time: truth, raw and filtered centroids.

        Parameters
        ----------
        ax : matplotlib Axes, optional
            Where to draw; a new Figure (never pyplot state) when None.

        Returns
        -------
        matplotlib.figure.Figure
        """
        from dmdbench.figures import run_figure

        return run_figure(self, ax=ax)

    def _attrs(self) -> dict:
        """str / int / float attrs only, so that ``to_netcdf`` works."""
        attrs = {"strategy": self.strategy, "pattern_time_us": float(self.pattern_time_us),
                 "frame_rate_hz": float(self.frame_rate_hz),
                 "filter": _filter_words(self.filter)}
        attrs.update({k: v for k, v in self.attrs_extra.items() if isinstance(v, str | int | float)
                      and not isinstance(v, bool)})
        for name in ("rmse_px", "rmse_raw_px"):
            r = getattr(self, name).r
            if r is not None:
                attrs[f"{name}_r"] = r
        return attrs

    def __repr__(self) -> str:
        kind = type(self).__name__
        where = f" {self.path}" if getattr(self, "path", None) else ""
        return (f"<{kind}{where}: {self.strategy} at {self.pattern_time_us:g} µs "
                f"({self.frame_rate_hz:.0f} Hz), {int(np.count_nonzero(self.valid))}/"
                f"{len(self.valid)} valid, tracking RMSE {_r(self.rmse_raw_px)} raw, "
                f"{_r(self.rmse_px)} filtered ({_filter_words(self.filter)})>")


def _r(error: TrackingError) -> str:
    return "—" if error.r is None else f"r {error.r:.3f} px"


def _filter_words(f: dict | None) -> str:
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

    from controller.run_file import read_run as read_file
    from dmdbench.run import filter_of, run_errors
    from sequences.sequence_file import load_sequence

    f = read_file(path, load_patterns=False)
    config = tomllib.loads(f.config)
    run = config.get("run", {})
    period_ns = int(run["pattern_period_ns"])
    program = run.get("display_program") or [[p, 1] for p in range(3)]
    slots = len(program)
    streams = f.streams
    truth = np.where(streams.get("truth_valid", np.ones(len(f.valid), bool))[:, None],
                     streams["truth"], np.nan)
    second = _second_order(streams) if run.get("patterns") == "moments2" else None
    if sequence is None:
        sequence = load_sequence(config["sequence"]["source"])
    errors = run_errors(sequence, f.schedule, f.centroid, f.centroid_filtered, f.valid, truth,
                        second)
    pass_ns = period_ns * sum(int(u) for _, u in program)
    return Run(str(path), f.attrs, f.config, f.schedule, f.intensities, f.centroid,
               f.centroid_filtered, f.valid, truth,
               streams.get("reason", np.where(f.valid, 0, 1).astype(np.uint8)),
               _centroid_times(streams, slots), errors, run.get("patterns", "moments1"),
               period_ns / 1000, 1e9 / pass_ns,
               filter_of(int(run.get("median_filter", 1)), pass_ns, run.get("median_span_ns")),
               second, {"encoding": run.get("encoding", ""), "plane_time_us": period_ns / 1000,
                        **{k: run[k] for k in ("bench_config", "seed") if k in run},
                        "dmdbench_version": str(f.attrs.get("dmdbench_version", ""))})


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


class Comparison:
    """Several rates of one sequence (``dmdbench.compare``): one run each.

    Attributes
    ----------
    runs : list of RunResult or Run
        One per pattern time, fastest first as given.
    """

    def __init__(self, sequence, runs: list, settings=None, config: str = "ideal",
                 seed: int = 0):
        self.sequence, self.runs, self.settings = sequence, list(runs), settings
        self.config, self.seed = config, int(seed)

    @classmethod
    def read(cls, out, sequence=None) -> Comparison:
        """The comparison a ``dmdbench compare`` folder holds (its summary.json's runs)."""
        import json
        from pathlib import Path

        summary = json.loads((Path(out) / "summary.json").read_text(encoding="utf-8"))
        runs = [read_run(r["run_file"], sequence) for r in summary["runs"]]
        first = summary["runs"][0] if summary["runs"] else {}
        return cls(sequence, runs, None, first.get("bench_config", "ideal"),
                   first.get("seed", 0))

    def to_dataframe(self):
        """One row per rate: pattern time, rate, centroids, valid, tracking RMSE raw and
        filtered (x, y, r), the filter."""
        import pandas as pd

        rows = []
        for r in self.runs:
            row = {"pattern_time_us": r.pattern_time_us, "frame_rate_hz": r.frame_rate_hz,
                   "centroids": len(r.valid), "valid": int(np.count_nonzero(r.valid))}
            for name in ("rmse_raw_px", "rmse_px"):
                row.update({f"{name}_{k}": v for k, v in getattr(r, name)._asdict().items()})
            row["filter"] = _filter_words(r.filter)
            rows.append(row)
        return pd.DataFrame(rows).set_index("pattern_time_us")

    def table(self) -> str:
        """The table ``dmdbench compare`` prints (a missing figure is —)."""
        lines = [f"{'pattern µs':>10} {'rate Hz':>8} {'valid/all':>10} {'raw r px':>9} "
                 f"{'filtered r px':>14}  filter"]
        for r in self.runs:
            lines.append(f"{r.pattern_time_us:>10g} {r.frame_rate_hz:>8.0f} "
                         f"{f'{int(np.count_nonzero(r.valid))}/{len(r.valid)}':>10} "
                         f"{_cell(r.rmse_raw_px.r):>9} {_cell(r.rmse_px.r):>14}  "
                         f"{_filter_words(r.filter)}")
        return "\n".join(lines)

    def plot(self, ax=None):
        """The trajectories of every rate against the truth (one colour per rate).

        Parameters
        ----------
        ax : matplotlib Axes, optional
            Where to draw; a new Figure when None.

        Returns
        -------
        matplotlib.figure.Figure
        """
        from dmdbench.figures import comparison_figure

        return comparison_figure(self, ax=ax)

    def __repr__(self) -> str:
        rates = ", ".join(f"{r.pattern_time_us:g} µs {_r(r.rmse_px)}" for r in self.runs)
        return f"<Comparison of {len(self.runs)} rates on {self.config}: {rates}>"


class Tradeoff:
    """A trade-off sweep's report (``dmdbench.tradeoff``): one point per plane time ×
    encoding × photon budget × gate × seed, the best point of each curve and the crossover.

    Attributes
    ----------
    report : dict
        What tradeoff.json holds.
    """

    def __init__(self, report: dict):
        self.report = report

    @property
    def points(self) -> list[dict]:
        return self.report["points"]

    @property
    def best(self):
        return self.report["best"]

    @property
    def crossover(self) -> list[dict]:
        return self.report["crossover"]

    def to_dataframe(self):
        """One row per point: its grid values, rate, tracking RMSE r (raw and filtered) and,
        where it gave none, the reason."""
        import pandas as pd

        rows = []
        for p in self.points:
            row = {k: p.get(k) for k in ("encoding", "strategy", "photons", "gate_delay_us",
                                        "plane_time_us", "pattern_time_us", "seed",
                                        "frame_rate_hz", "centroids", "reason")}
            row["rmse_px_r"] = TrackingError.of(p.get("rmse_px")).r
            row["rmse_raw_px_r"] = TrackingError.of(p.get("rmse_raw_px")).r
            rows.append(row)
        return pd.DataFrame(rows)

    def table(self) -> str:
        """The table ``dmdbench tradeoff`` prints."""
        from dmdbench.tradeoff import format_report

        return format_report(self.report, None)

    def plot(self, ax=None):
        """Tracking RMSE against frame rate, one curve per encoding and budget.

        Returns
        -------
        matplotlib.figure.Figure
        """
        from dmdbench.figures import tradeoff_figure

        return tradeoff_figure(self.report, ax=ax)

    def __repr__(self) -> str:
        return (f"<Tradeoff on {self.report.get('sequence')} ({self.report.get('bench_config')}):"
                f" {len(self.points)} points>")


class SweepResult:
    """A ``dmdbench sweep``'s rows and summary (docs/sweep.md)."""

    def __init__(self, result: dict, out=None):
        self.result, self.out = result, out

    @property
    def rows(self) -> list[dict]:
        return self.result["points"]

    @property
    def summary(self) -> list[dict]:
        return self.result.get("summary", [])

    def to_dataframe(self):
        """One row per point, its parameters and figures flattened."""
        import pandas as pd

        from dmdbench.sweep import flat

        return pd.DataFrame([flat(r) for r in self.rows])

    def table(self) -> str:
        from dmdbench.sweep import format_summary

        from pathlib import Path

        return format_summary(self.result, Path(self.out or "."))

    def __repr__(self) -> str:
        return f"<SweepResult: {len(self.rows)} points>"


def _cell(value) -> str:
    return "—" if value is None else f"{value:.3f}"
