"""What the workflows of several runs give back: :class:`Comparison` (``workflows.compare``),
:class:`Tradeoff` (``workflows.tradeoff``) and :class:`SweepResult` (``workflows.sweep``), each
with ``to_dataframe()``, ``table()`` and a short repr (one run's result: dmdbench.results)."""

from __future__ import annotations

import numpy as np

from dmdbench.results import TrackingError, error_words, filter_words, read_run


class Comparison:
    """Several rates of one sequence (``dmdbench.workflows.compare``): one run each.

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
            row["filter"] = filter_words(r.filter)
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
                         f"{filter_words(r.filter)}")
        return "\n".join(lines)

    def plot(self, ax=None):
        """The trajectories of every rate against the truth, one panel and one colour per
        rate (the pictures ``dmdbench compare`` writes).

        Parameters
        ----------
        ax : sequence of matplotlib Axes, optional
            One per rate; a new Figure when None.

        Returns
        -------
        matplotlib.figure.Figure
        """
        from dmdbench.figures import run_track, trajectory_figure

        if self.sequence is not None:
            truth = self.sequence.truth_centroid_grid
        else:
            truth = np.asarray(self.runs[0].truth, dtype=np.float64) if self.runs \
                else np.zeros((0, 2))
            truth = truth[np.isfinite(truth).all(axis=1)]
        return trajectory_figure(truth, [run_track(r) for r in self.runs], ax=ax)

    def __repr__(self) -> str:
        rates = ", ".join(f"{r.pattern_time_us:g} µs {error_words(r.rmse_px)}" for r in self.runs)
        return f"<Comparison of {len(self.runs)} rates on {self.config}: {rates}>"


class Tradeoff:
    """A trade-off sweep's report (``dmdbench.workflows.tradeoff``): one point per plane time ×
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
        from dmdbench.workflows.tradeoff import format_report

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

        from dmdbench.workflows.sweep import flat

        return pd.DataFrame([flat(r) for r in self.rows])

    def table(self) -> str:
        from pathlib import Path

        from dmdbench.workflows.sweep import format_summary

        return format_summary(self.result, Path(self.out or "."))

    def __repr__(self) -> str:
        return f"<SweepResult: {len(self.rows)} points>"


def _cell(value) -> str:
    return "—" if value is None else f"{value:.3f}"
