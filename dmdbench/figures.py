"""Pictures of runs, comparisons and sweeps: the only module of dmdbench/ that draws.

Every figure function takes plain data (arrays, ``Track``, the report dicts of
dmdbench.workflows.tradeoff and .sweep), draws into ``ax`` (one Axes, or a sequence of Axes
for a picture of several panels) or, with ``ax=None``, into a new ``matplotlib.figure.Figure``, and
returns the Figure. Nothing here imports pyplot or sets the backend: a notebook shows the
Figure it gets back, and ``save_png`` writes it as the CLI's PNG.

One colour per rate: ``rate_colors`` is the one mapping from a pattern (or plane) time to its
colour, and every picture of one command is drawn with the same mapping.

Moment-grid coordinates are drawn as they are defined (x = 1..N left to right, y = 1..N bottom
to top), so matplotlib's default axes already have y up. Rows of a report without an error
figure (a point that failed, with its ``reason``) are left out of every picture.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from matplotlib import ticker
from matplotlib.figure import Figure
from matplotlib.lines import Line2D

from dmdbench.contracts.files import atomic_path

_DPI = 130
_TRUTH = {"color": "black", "lw": 1.0, "label": "truth"}
# matplotlib's tab10 and its light half of tab20, spelled out so that a colour does not
# depend on the session's rcParams (its prop_cycle)
_TAB10 = ("#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2",
          "#7f7f7f", "#bcbd22", "#17becf")
_TAB10_LIGHT = ("#aec7e8", "#ffbb78", "#98df8a", "#ff9896", "#c5b0d5", "#c49c94", "#f7b6d2",
                "#c7c7c7", "#dbdb8d", "#9edae5")
# Encodings and sweep curves are not rates: another palette (Dark2), so that a colour never
# means a rate in one picture and an encoding in the next.
_DARK2 = ("#1b9e77", "#d95f02", "#7570b3", "#e7298a", "#66a61e", "#e6ab02", "#a6761d",
          "#666666")
# The times the defaults use (compare's 45 and 166 µs, tradeoff's plane times) keep their own
# colour in every picture, whatever is drawn beside them (tests/app/test_figures.py checks that
# this covers the defaults).
_STANDARD_TIMES_US = (45.0, 166.0, 44.0, 60.0, 90.0, 135.0, 250.0, 400.0, 650.0, 1000.0)
_STYLES = ("o-", "s--", "^:", "d-.", "v-")
_NO_FIGURE = "—"


def rate_colors(times_us) -> dict[float, str]:
    """The one rate → colour mapping of every picture.

    Parameters
    ----------
    times_us : iterable of float
        The pattern (or plane) times of one picture, or of all the pictures of one command.

    Returns
    -------
    dict
        ``{time_us: colour}``. A time the defaults use (45 and 166 µs; the plane times
        44–1000 µs of ``dmdbench tradeoff``) has the same colour in every picture; any other
        time takes a colour that no time of this call holds, in increasing order of time, so
        that the times given together never share one (up to 20).
    """
    times = sorted({float(t) for t in times_us})
    out = {t: _TAB10[_STANDARD_TIMES_US.index(t)] for t in times if t in _STANDARD_TIMES_US}
    free = [c for c in _TAB10 + _TAB10_LIGHT if c not in out.values()]
    for i, t in enumerate(t for t in times if t not in out):
        out[t] = free[i % len(free)]
    return out


@dataclass(frozen=True)
class Track:
    """One reconstructed trajectory: centroid times (ms), raw and median-filtered (x, y).

    ``pattern_time_us`` is the key of the rate's colour (``rate_colors``); ``has_filter``
    False: ``filtered`` is the raw stream again, and only the raw one is drawn, labelled
    "raw (no filter)"."""

    label: str
    t_ms: np.ndarray
    raw: np.ndarray
    filtered: np.ndarray
    valid: np.ndarray
    raw_note: str = ""  # appended to the legend's "raw": e.g. ", RMSE 1.23 px"
    filtered_note: str = ""  # appended to "filtered": " (median 3 = 405 µs), RMSE 1.26 px"
    pattern_time_us: float | None = None
    has_filter: bool = True

    @property
    def short_label(self) -> str:
        """"45 µs" (the label without its rate when there is no pattern time)."""
        return self.label if self.pattern_time_us is None else f"{self.pattern_time_us:g} µs"

    def stream_labels(self) -> tuple[str, str | None]:
        """The legend's names of (raw, filtered); filtered None when there is no filter."""
        if not self.has_filter:
            return f"raw (no filter){self.raw_note}", None
        return f"raw{self.raw_note}", f"filtered{self.filtered_note}"


def run_track(result) -> Track:
    """The figures' view of one run.

    Parameters
    ----------
    result : dmdbench.workflows.run.RunResult
        Or anything with its ``schedule``, ``valid``, ``centroid``, ``filtered`` (or
        ``centroid_filtered``), ``filter``, ``errors``, ``pattern_time_us`` and
        ``frame_rate_hz``.

    Returns
    -------
    Track
        Centroid mid times (ms), raw and filtered (x, y), validity, and legend notes naming
        the filter ("median 3 = 405 µs") and both tracking errors (a).
    """
    from dmdbench.metrics import window_mid_ns

    valid = np.asarray(result.valid, dtype=bool)
    t_ms = window_mid_ns(result.schedule, len(result.schedule) // max(len(valid), 1)) / 1e6
    # optional: a RunResult or Run has centroid_filtered, a caller's own result may give filtered
    filtered = getattr(result, "centroid_filtered", None)
    filtered = result.filtered if filtered is None else filtered
    f = result.filter or {}
    has_filter = f.get("name") == "median"
    what = f" (median {f['centroids']} = {f['span_us']:g} µs)" if has_filter else ""
    errors = result.errors or {}
    return Track(f"{result.pattern_time_us:g} µs patterns, {result.frame_rate_hz:.0f} Hz",
                 np.asarray(t_ms, dtype=np.float64), np.asarray(result.centroid),
                 np.asarray(filtered), valid, _rmse_note(errors.get("rmse_raw_px")),
                 what + _rmse_note(errors.get("rmse_px")), float(result.pattern_time_us),
                 has_filter)


def _rmse_note(rmse: dict | None) -> str:
    """", RMSE 1.23 px", or the reason there is none (never a printed nan)."""
    r = None if not rmse else rmse.get("r")
    if not _finite(r):
        reason = (rmse or {}).get("reason") or "under 2 valid centroids"
        return f", RMSE {_NO_FIGURE} ({reason})"
    return f", RMSE {r:.2f} px"


def _finite(value) -> bool:
    return value is not None and math.isfinite(value)


def _floats(values) -> np.ndarray:
    """float64 with None as NaN (a report's missing figure)."""
    return np.array([np.nan if v is None else v for v in values], dtype=np.float64)


def _given_axes(ax, n: int, what: str) -> list:
    """The caller's Axes as a flat list of ``n`` (one Axes, a list, or an array of them)."""
    axes = list(np.asarray(ax, dtype=object).ravel())
    if len(axes) != n:
        raise ValueError(f"{what}: ax must be {n} Axes for this data, got {len(axes)}")
    return axes


def _root_figure(ax) -> Figure:
    """The Figure an Axes is drawn in (the top one when it sits in a SubFigure)."""
    try:
        return ax.get_figure(root=True)
    except TypeError:  # matplotlib < 3.10: ax.figure is the root
        return ax.figure


def _one_axes(ax, what: str, width_in: float, height_in: float):
    """(Figure, Axes) of a one-panel picture: the caller's Axes and the Figure it is in, or a
    new Figure of that size."""
    if ax is None:
        fig = _new_figure(width_in, height_in)
        return fig, fig.subplots()
    ax = _given_axes(ax, 1, what)[0]
    return _root_figure(ax), ax


def _new_figure(width_in: float, height_in: float) -> Figure:
    return Figure(figsize=(width_in, height_in), layout="constrained")


def _track_colors(tracks, colors: dict | None) -> list[str]:
    """Each track's colour: its pattern time's in ``colors`` (None: rate_colors of these
    tracks); a track without a pattern time takes the palette by position."""
    if colors is None:
        colors = rate_colors(t.pattern_time_us for t in tracks if t.pattern_time_us is not None)
    return [colors.get(t.pattern_time_us, _TAB10[i % 10]) if t.pattern_time_us is not None
            else _TAB10[i % 10] for i, t in enumerate(tracks)]


def save_png(fig: Figure, path) -> Path:
    """Write ``fig`` as a PNG, replacing ``path`` atomically (contracts.files).

    Parameters
    ----------
    fig : matplotlib.figure.Figure
        What a figure function returned.
    path : str or pathlib.Path
        The PNG to write; its folder is made.

    Returns
    -------
    pathlib.Path
        ``path``.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(path, force=True) as tmp:
        fig.savefig(tmp, dpi=_DPI, bbox_inches="tight", format="png")
    return path


# --- one run, several rates: the trajectory, the error and x, y against time ---------------


def trajectory_figure(truth_xy, tracks, ax=None, *, title: str = "",
                      colors: dict | None = None) -> Figure:
    """The true trajectory and each reconstruction in the moment plane, one panel per rate.

    Parameters
    ----------
    truth_xy : (F, 2) array
        The true centroid of every projector frame (moment-grid px).
    tracks : list of Track
        One per rate (``run_track``): raw centroids as dots, filtered as a line, in the
        rate's colour; a run without a filter shows its raw centroids joined by a line.
    ax : Axes or sequence of Axes, optional
        One Axes per track to draw into; None: a new Figure.
    title : str
        The new Figure's title.
    colors : dict, optional
        ``rate_colors`` of every picture of the command (None: of these tracks).

    Returns
    -------
    matplotlib.figure.Figure
    """
    n = max(len(tracks), 1)
    if ax is None:
        fig = _new_figure(5.6 * n, 6.6)
        axes = list(fig.subplots(1, n, squeeze=False)[0])
        fig.suptitle(title or "true trajectory and reconstructions", fontsize=11)
    else:
        axes = _given_axes(ax, n, "trajectory_figure")
        fig = _root_figure(axes[0])
    truth = np.asarray(truth_xy, dtype=np.float64).reshape(-1, 2)
    for a, track, color in zip(axes, tracks, _track_colors(tracks, colors), strict=False):
        a.plot(truth[:, 0], truth[:, 1], **_TRUTH, zorder=3)
        _plane_streams(a, track, color)
        a.set_title(track.label, fontsize=10)
    if not tracks:
        axes[0].plot(truth[:, 0], truth[:, 1], **_TRUTH)
        axes[0].set_title("no run to draw", fontsize=10)
    for a in axes:
        a.set_aspect("equal", adjustable="datalim")
        a.set_xlabel("x (moment-grid px)")
        a.set_ylabel("y (moment-grid px, up)")
        a.grid(alpha=0.3)
        a.legend(loc="upper center", bbox_to_anchor=(0.5, -0.11), fontsize=8)
    return fig


def _plane_streams(ax, track: Track, color: str) -> None:
    raw_label, filtered_label = track.stream_labels()
    raw, filt = track.raw[track.valid], track.filtered[track.valid]
    ax.plot(raw[:, 0], raw[:, 1], "." if filtered_label else ".-", ms=3, lw=0.6,
            alpha=0.5 if filtered_label else 0.8, color=color, label=raw_label, zorder=2)
    if filtered_label:
        ax.plot(filt[:, 0], filt[:, 1], "-", lw=0.9, color=color, label=filtered_label,
                zorder=4)


def radial_error_px(track: Track, truth_t_ms, truth_xy, stream: str = "filtered"):
    """Each valid centroid's distance from the truth at its window's mid time.

    This is the mid-time error (b) of dmdbench.metrics, centroid by centroid: the truth is
    interpolated linearly between the frames' mid times ``truth_t_ms``.

    Parameters
    ----------
    track : Track
    truth_t_ms : (F,) array
        Mid time of every projector frame (ms).
    truth_xy : (F, 2) array
        The true centroid of every frame (moment-grid px).
    stream : {"filtered", "raw"}

    Returns
    -------
    (t_ms, error_px) : two (m_valid,) arrays
    """
    t = np.asarray(track.t_ms, dtype=np.float64)[track.valid]
    xy = np.asarray(track.filtered if stream == "filtered" else track.raw)[track.valid]
    truth = np.asarray(truth_xy, dtype=np.float64).reshape(-1, 2)
    at_mid = np.stack([np.interp(t, truth_t_ms, truth[:, j]) for j in range(2)], axis=1)
    return t, np.hypot(*(np.asarray(xy, dtype=np.float64) - at_mid).T)


def error_window_ms(truth_t_ms, truth_xy, tracks, zoom_ms: float = 6.0) -> tuple[float, float]:
    """The ``zoom_ms`` window of the run where the error is largest: the one with the highest
    sum over the tracks of their RMS radial error (filtered, ``radial_error_px``) inside it.

    Returns
    -------
    (start_ms, end_ms) : tuple of float
        The whole run when it is shorter than ``zoom_ms`` or no track has an error.
    """
    t_all = np.asarray(truth_t_ms, dtype=np.float64)
    t0, t1 = float(t_all[0]), float(t_all[-1])
    if t1 - t0 <= zoom_ms:
        return t0, t1
    starts = np.linspace(t0, t1 - zoom_ms, 193)
    score = np.zeros(len(starts))
    for track in tracks:
        t, err = radial_error_px(track, t_all, truth_xy)
        ok = np.isfinite(err)
        t, sq = t[ok], np.concatenate([[0.0], np.cumsum(err[ok] ** 2)])
        lo, hi = np.searchsorted(t, starts), np.searchsorted(t, starts + zoom_ms)
        count = hi - lo
        score += np.sqrt(np.divide(sq[hi] - sq[lo], count, out=np.zeros(len(starts)),
                                   where=count > 0))
    if not score.any():
        return t0, t1
    start = float(starts[int(np.argmax(score))])
    return start, start + zoom_ms


def error_figure(truth_t_ms, truth_xy, tracks, ax=None, *, window_ms=None,
                 colors: dict | None = None, title: str = "") -> Figure:
    """Radial error against time, raw (dots) and filtered (line), one colour per rate.

    Parameters
    ----------
    truth_t_ms : (F,) array
        Mid time of every projector frame (ms).
    truth_xy : (F, 2) array
        The true centroid of every frame (moment-grid px).
    tracks : list of Track
    ax : Axes, optional
        None: a new Figure.
    window_ms : (start, end), optional
        A span to shade (the zoom of ``xy_figure``).
    colors : dict, optional
        ``rate_colors`` of the command's pictures (None: of these tracks).
    title : str

    Returns
    -------
    matplotlib.figure.Figure
    """
    fig, ax = _one_axes(ax, "error_figure", 11, 3.4)
    for track, color in zip(tracks, _track_colors(tracks, colors), strict=True):
        raw_label, filtered_label = track.stream_labels()
        t, raw = radial_error_px(track, truth_t_ms, truth_xy, "raw")
        ax.plot(t, raw, "." if filtered_label else ".-", ms=2.5, lw=0.6,
                alpha=0.35 if filtered_label else 0.8, color=color, zorder=2,
                label=f"{track.short_label}: {raw_label.split(',')[0]}")
        if filtered_label:
            _, filt = radial_error_px(track, truth_t_ms, truth_xy, "filtered")
            ax.plot(t, filt, "-", lw=0.9, color=color, zorder=3,
                    label=f"{track.short_label}: {filtered_label.split(',')[0]}")
    if window_ms is not None:
        ax.axvspan(*window_ms, color="0.88", zorder=0, label="zoomed below")
    ax.set_ylim(bottom=0)
    ax.set_xlabel("time (ms)")
    ax.set_ylabel("radial error (px)")
    ax.set_title(title or "radial error against time: |centroid − truth at its window's "
                 "mid time|", fontsize=10)
    ax.grid(alpha=0.3)
    if tracks:
        ax.legend(fontsize=7, ncol=min(3, 2 * len(tracks) + 1), loc="upper right")
    return fig


def xy_figure(truth_t_ms, truth_xy, tracks, ax=None, *, window_ms=6.0,
              error_panel: bool = True, colors: dict | None = None,
              title: str = "") -> Figure:
    """x and y against time where the error shows: the radial error over the whole run on
    top (``error_figure``), then per rate x and y in the window where the error is largest.

    Parameters
    ----------
    truth_t_ms : (F,) array
        Mid time of every projector frame (ms).
    truth_xy : (F, 2) array
        The true centroid of every frame (moment-grid px).
    tracks : list of Track
    ax : sequence of Axes, optional
        ``2 × len(tracks)`` Axes (x, y of each rate), preceded by one for the error panel
        when ``error_panel``; None: a new Figure.
    window_ms : (start, end) or float
        The zoom, or its length (ms), placed where the error is largest
        (``error_window_ms``; default 6 ms).
    error_panel : bool
        Draw the error against time first.
    colors : dict, optional
        ``rate_colors`` of the command's pictures (None: of these tracks).
    title : str
        The new Figure's title.

    Returns
    -------
    matplotlib.figure.Figure
    """
    window = (error_window_ms(truth_t_ms, truth_xy, tracks, float(window_ms))
              if np.isscalar(window_ms) else window_ms)
    n = len(tracks)
    if ax is None:
        fig, err_ax, rows = _xy_layout(n, error_panel)
        fig.suptitle(title or "radial error against time; x and y where it is largest",
                     fontsize=11)
    else:
        axes = _given_axes(ax, 2 * n + int(error_panel), "xy_figure")
        fig = _root_figure(axes[0])
        err_ax = axes[0] if error_panel else None
        rows = [axes[int(error_panel) + 2 * i: int(error_panel) + 2 * i + 2] for i in range(n)]
    colours = _track_colors(tracks, colors)
    if err_ax is not None:
        error_figure(truth_t_ms, truth_xy, tracks, err_ax, window_ms=window,
                     colors=dict(zip([t.pattern_time_us for t in tracks], colours,
                                     strict=True)))
    for (ax_x, ax_y), track, color in zip(rows, tracks, colours, strict=True):
        for j, a in enumerate((ax_x, ax_y)):
            _zoomed_coordinate(a, truth_t_ms, truth_xy, track, j, window, color)
        ax_x.legend(fontsize=7, loc="best")
    return fig


def _xy_layout(n: int, error_panel: bool):
    """A new Figure: the error panel across the top (optional), then n rows of (x, y)."""
    fig = _new_figure(11, 2.7 * max(n, 1) + (3.0 if error_panel else 0) + 0.5)
    ratios = ([1.15] if error_panel else []) + [1.0] * max(n, 1)
    grid = fig.add_gridspec(len(ratios), 2, height_ratios=ratios)
    err_ax = fig.add_subplot(grid[0, :]) if error_panel else None
    first = int(error_panel)
    rows = [(fig.add_subplot(grid[first + i, 0]), fig.add_subplot(grid[first + i, 1]))
            for i in range(n)]
    return fig, err_ax, rows


def _zoomed_coordinate(ax, truth_t_ms, truth_xy, track: Track, j: int, window, color) -> None:
    lo, hi = window
    margin = 0.02 * (hi - lo)
    t_truth = np.asarray(truth_t_ms, dtype=np.float64)
    inside = (t_truth >= lo - margin) & (t_truth <= hi + margin)
    ax.plot(t_truth[inside], np.asarray(truth_xy)[inside, j], **_TRUTH, zorder=4)
    keep = track.valid & (track.t_ms >= lo - margin) & (track.t_ms <= hi + margin)
    raw_label, filtered_label = track.stream_labels()
    ax.plot(track.t_ms[keep], track.raw[keep, j], "." if filtered_label else ".-", ms=4,
            lw=0.8, alpha=0.6 if filtered_label else 0.9, color=color, label=raw_label,
            zorder=2)
    if filtered_label:
        ax.plot(track.t_ms[keep], track.filtered[keep, j], "-", lw=1.3, color=color,
                label=filtered_label, zorder=3)
    name = "xy"[j]
    ax.set_xlim(lo, hi)
    ax.set_title(f"{track.label}: {name}, {lo:.1f}–{hi:.1f} ms", fontsize=10)
    ax.set_xlabel("time (ms)")
    ax.set_ylabel(f"{name} (moment-grid px)")
    ax.grid(alpha=0.3)


def fig5_trajectory(truth_xy, tracks, path, title: str = "") -> Path:
    """``trajectory_figure`` written to ``path`` (PNG)."""
    return save_png(trajectory_figure(truth_xy, tracks, title=title), path)


def fig5_xy(truth_t_ms, truth_xy, tracks, path, title: str = "", zoom_ms: float = 6.0) -> Path:
    """``xy_figure`` written to ``path`` (PNG)."""
    return save_png(xy_figure(truth_t_ms, truth_xy, tracks, window_ms=zoom_ms, title=title),
                    path)


def orientation_figure(truth_t_ms, truth_deg, runs, ax=None, *, title: str = "",
                       colors: dict | None = None) -> Figure:
    """The long axis's angle (degrees CCW from +x, in (−90, 90]) against time.

    Parameters
    ----------
    truth_t_ms : (F,) array
        Mid time of every projector frame (ms).
    truth_deg : (F,) array or None
        The true angle of every frame (None: none drawn).
    runs : list of tuple
        ``(label, t_ms, angle_deg, pattern_time_us)`` per run, NaN where the orientation is
        undefined (drawn as gaps); ``pattern_time_us`` picks the rate's colour (None: by
        position).
    ax : Axes, optional
        None: a new Figure.
    title : str
    colors : dict, optional
        ``rate_colors`` of the command's pictures (None: of these runs).

    Returns
    -------
    matplotlib.figure.Figure
    """
    fig, ax = _one_axes(ax, "orientation_figure", 9, 4.2)
    if colors is None:
        colors = rate_colors(run[3] for run in runs if run[3] is not None)
    if truth_deg is not None:
        ax.plot(truth_t_ms, truth_deg, **_TRUTH, zorder=3)
    for i, (label, t_ms, angle, time_us) in enumerate(runs):
        ax.plot(t_ms, angle, ".", ms=3.5, color=colors.get(time_us, _TAB10[i % 10]),
                label=label, zorder=2)
    ax.set_xlabel("time (ms)")
    ax.set_ylabel("orientation (deg, CCW from +x)")
    ax.set_title(title or "orientation against time", fontsize=10)
    ax.grid(alpha=0.3)
    if runs or truth_deg is not None:
        ax.legend(fontsize=8)
    return fig


# --- tradeoff: RMSE against rate, and the crossover ------------------------------------------


def _has_figure(point: dict) -> bool:
    """A point that gave a radial tracking RMSE and a rate (failed rows have neither)."""
    r = (point.get("rmse_px") or {}).get("r")
    rate = point.get("frame_rate_hz")
    return _finite(r) and r > 0 and _finite(rate) and rate > 0


def _bench_text(report: dict) -> str:
    """Which bench a tradeoff ran: "ideal bench + shot noise", "paper bench"."""
    cfg = report.get("bench_config") or "ideal"
    budgets = [p.get("photons") for p in report.get("points", [])]
    noisy = any(b is not None for b in budgets)
    if cfg == "ideal":
        return "ideal bench + shot noise at each budget" if noisy else "ideal bench, noiseless"
    return f"{cfg} bench"


def _log_axes(ax, x: bool = True, y: bool = True) -> None:
    """Log scale with plain numbers (1, 2, 5 per decade) on the axes asked."""
    for on, axis, scale in ((x, ax.xaxis, ax.set_xscale), (y, ax.yaxis, ax.set_yscale)):
        if not on:
            continue
        scale("log")
        axis.set_major_locator(ticker.LogLocator(base=10, subs=(1.0, 2.0, 5.0)))
        axis.set_major_formatter(ticker.FuncFormatter(lambda v, _: f"{v:g}"))
        axis.set_minor_formatter(ticker.NullFormatter())


def _say(ax, text: str) -> None:
    """A panel with nothing to plot says why, instead of being empty."""
    ax.text(0.5, 0.5, text, ha="center", va="center", transform=ax.transAxes, fontsize=9,
            wrap=True)
    ax.set_xticks([])
    ax.set_yticks([])


def tradeoff_figure(report: dict, ax=None) -> Figure:
    """Radial tracking RMSE against centroid rate, one curve per (encoding, photon budget).

    Colour = encoding, line and marker = budget; each curve's best point starred and labelled
    with its plane time (the table's column), and the pattern time beside it where it
    differs; log-log axes. Rows without an error figure are left out.

    Parameters
    ----------
    report : dict
        ``dmdbench.workflows.tradeoff.sweep``'s report (``points``, ``best``, ...).
    ax : Axes, optional
        None: a new Figure.

    Returns
    -------
    matplotlib.figure.Figure
    """
    fig, ax = _one_axes(ax, "tradeoff_figure", 10, 5.8)
    curves = _curves([p for p in report.get("points", []) if _has_figure(p)])
    seq, ref = report.get("sequence", ""), report.get("photon_reference_us", 45)
    ax.set_title(f"{seq} ({_bench_text(report)}): tracking RMSE r against centroid rate\n"
                 f"★ best plane time per curve; photon budget = pe from the object per "
                 f"{ref:g}-µs S1 slot", fontsize=10)
    if not curves:
        _say(ax, "no point gave an error figure: every row of the table has a reason instead")
        return fig
    _tradeoff_curves(ax, report, curves)
    _log_axes(ax)
    ax.set_xlabel("centroid rate (Hz): one centroid per pass of the patterns")
    ax.set_ylabel("tracking RMSE r (moment-grid px)")
    ax.grid(alpha=0.3, which="both")
    ax.legend(loc="center left", bbox_to_anchor=(1.01, 0.5), fontsize=8)
    return fig


def _tradeoff_curves(ax, report: dict, curves: dict) -> None:
    encodings = list(dict.fromkeys(enc for enc, _ in curves))
    budgets = list(dict.fromkeys(b for _, b in curves))
    best = {(b["encoding"], b["photons"]): b for b in report.get("best", {}).get("curves", [])}
    labelled: set = set()
    for (enc, budget), rows in curves.items():
        color = _DARK2[encodings.index(enc) % len(_DARK2)]
        rate = np.array([r["frame_rate_hz"] for r in rows])
        rmse = np.array([r["rmse_px"]["r"] for r in rows])
        ax.plot(rate, rmse, _STYLES[budgets.index(budget) % len(_STYLES)], ms=4, lw=1.2,
                color=color, label=f"{enc}, {_budget(budget, report.get('bench_config'))}")
        b = best.get((enc, budget))
        if b and _has_figure(b):
            _star(ax, b, color, labelled)


def plane_time_label(point: dict) -> str:
    """A point's time as the table names it: "plane 400 µs", and the pattern time beside it
    where a pattern is several planes ("plane 650 µs (pattern 1950 µs)")."""
    plane, pattern = point["plane_time_us"], point.get("pattern_time_us")
    if pattern is None or pattern == plane:
        return f"plane {plane:g} µs"
    return f"plane {plane:g} µs (pattern {pattern:g} µs)"


def _star(ax, best: dict, color: str, labelled: set) -> None:
    """A star on a curve's best point, with its plane time (once per position)."""
    x, y = best["frame_rate_hz"], best["rmse_px"]["r"]
    ax.plot(x, y, "*", ms=14, color=color, mec="black", mew=0.6, zorder=5)
    key = (round(np.log10(x), 1), round(np.log10(y), 1))  # one label per ~25 % cell
    if key not in labelled:
        labelled.add(key)
        ax.annotate(plane_time_label(best), (x, y), textcoords="offset points",
                    xytext=(6, -12), fontsize=7, color=color)


def _curves(points: list[dict]) -> dict:
    out: dict[tuple, list[dict]] = {}
    for p in points:
        out.setdefault((p["encoding"], p["photons"]), []).append(p)
    return {k: sorted(v, key=lambda r: r["frame_rate_hz"]) for k, v in out.items()}


def _budget(photons, bench_config: str | None = "ideal") -> str:
    """The legend's budget: with a bench config, None is the config's own flux."""
    bench_config = bench_config or "ideal"
    if photons is None:
        return "ideal detector" if bench_config == "ideal" else f"{bench_config}'s flux"
    return f"{photons:.0e} pe" + ("" if bench_config == "ideal" else f", {bench_config}")


def _budgets_of(column: dict) -> list[dict]:
    """A crossover column's photon budgets (the config's own flux, None, left out), in order."""
    return sorted((b for b in column["budgets"] if b["photons"] is not None),
                  key=lambda b: b["photons"])


def crossover_panels(report: dict) -> tuple[int, int]:
    """(rows, columns) of Axes ``crossover_figure`` draws for this report: a column per
    (encoding, gate delay) with a photon budget; 2 rows (RMSE, fastest / slowest) when a
    column has two budgets or more, else 1 (RMSE against plane time)."""
    cols = [c for c in report.get("crossover", []) if _budgets_of(c)]
    if not cols:
        return 1, 1
    return (2 if any(len(_budgets_of(c)) > 1 for c in cols) else 1), len(cols)


def crossover_figure(report: dict, ax=None) -> Figure:
    """Which plane time wins at each photon budget, and where the fastest stops paying.

    One column per (encoding, gate delay) of ``report["crossover"]``
    (workflows.tradeoff.crossover). With two budgets or more: on top the radial tracking RMSE
    against the photon budget for each plane time (colour = ``rate_colors``), mean over
    seeds with a ±1 std band (filtered: solid, raw: dashed); below, the fastest over the
    slowest plane time's RMSE with the standard error of that ratio of seed means, 1 marked
    (below 1 the fastest tracks better). With one budget there is no crossover to find: each
    column shows the RMSE against plane time at that budget, and says that a crossover needs
    two budgets or more.

    Parameters
    ----------
    report : dict
        ``dmdbench.workflows.tradeoff.sweep``'s report (``crossover``, ``points``, ...).
    ax : sequence of Axes, optional
        ``rows × columns`` Axes of ``crossover_panels(report)``, row by row; None: a new
        Figure.

    Returns
    -------
    matplotlib.figure.Figure
    """
    rows, ncols = crossover_panels(report)
    cols = [c for c in report.get("crossover", []) if _budgets_of(c)]
    own = ax is None
    if own and rows == 1:  # one budget: the columns wrap, two to a row
        wide = min(ncols, 2)
        fig = _new_figure(6.2 * wide, 4.8 * -(-ncols // wide) + 0.3)
        grid = fig.subplots(-(-ncols // wide), wide, squeeze=False).ravel()
        for spare in grid[ncols:]:
            spare.remove()
        axes = np.array(list(grid[:ncols]), dtype=object).reshape(1, ncols)
    elif own:
        fig = _new_figure(4.8 * ncols + 1.6, 8.8)
        axes = fig.subplots(rows, ncols, squeeze=False, sharex="col")
    else:
        flat = _given_axes(ax, rows * ncols, "crossover_figure")
        fig = _root_figure(flat[0])
        axes = np.array(flat, dtype=object).reshape(rows, ncols)
    seq = report.get("sequence", "")
    if not cols:
        _say(axes[0, 0], "no photon budget to compare: crossover.png needs --photons with "
                         "two budgets or more (e.g. --photons 1000 10000)")
        return fig
    if rows == 1:
        for j, c in enumerate(cols):
            _one_budget_panel(axes[0, j], report, c)
        if own:
            fig.suptitle(f"{seq} ({_bench_text(report)}): RMSE against plane time at one "
                         "photon budget\nwhere the fastest stops paying needs two budgets or "
                         "more (e.g. --photons 1000 10000)", fontsize=10)
        return fig
    for j, c in enumerate(cols):
        _budget_panels(axes[0, j], axes[1, j], report, c)
    times = sorted({t for c in cols for b in _budgets_of(c) for t in b["plane_times_us"]})
    handles = _crossover_legend(times)
    if own:
        fig.legend(handles=handles, loc="outside right center", fontsize=8)
        fig.suptitle(f"{seq} ({_bench_text(report)}): which plane time wins, and where the "
                     "fastest stops paying", fontsize=11)
    else:
        axes[0, 0].legend(handles=handles, fontsize=7)
    return fig


def _crossover_legend(times) -> list:
    """One entry per plane time (its rate colour) and one per stream (line style): fits
    beside the panels however many plane times there are."""
    colors = rate_colors(times)
    handles = [Line2D([], [], color=colors[t], lw=2.5, label=f"plane {t:g} µs") for t in times]
    return handles + [Line2D([], [], color="black", marker="o", ms=3.5, label="filtered"),
                      Line2D([], [], color="black", ls="--", marker="s", ms=3.5,
                             alpha=0.6, label="raw")]


def _column_title(report: dict, c: dict, n_seeds: int, extra: str = "") -> str:
    seeds = f"{n_seeds} seed{'s' if n_seeds > 1 else ''}"
    return (f"{c['encoding']}, gate {c['gate_delay_us']:g} µs{extra}\n"
            f"{_bench_text(report)}, {seeds}")


def _budget_panels(top, bottom, report: dict, c: dict) -> None:
    budgets = _budgets_of(c)
    photons = np.array([b["photons"] for b in budgets], dtype=float)
    times = budgets[0]["plane_times_us"]
    colors = rate_colors(times)
    drawn = False
    for i, t in enumerate(times):
        for kind, style in (("filtered", "o-"), ("raw", "s--")):
            mean = _floats(b[kind]["rmse_r_mean"][i] for b in budgets)
            std = np.nan_to_num(_floats(b[kind]["rmse_r_std"][i] for b in budgets))
            mean[~(mean > 0)] = np.nan  # no figure (or none a log axis can show)
            drawn |= bool(np.isfinite(mean).any())
            top.plot(photons, mean, style, ms=3.5, lw=1.2 if kind == "filtered" else 0.8,
                     color=colors[t], alpha=1.0 if kind == "filtered" else 0.6)
            top.fill_between(photons, mean - std, mean + std, color=colors[t], alpha=0.12)
    _crossover_ratio(bottom, budgets, photons, times, c["crossings"])
    xs = _own_flux(top, bottom, report, photons)
    top.set_title(_column_title(report, c, budgets[0]["seeds"],
                                _gate_text(report, c, times[0])), fontsize=9)
    top.set_ylabel("tracking RMSE r (moment-grid px)")
    ref = report.get("photon_reference_us", 45)
    bottom.set_xlabel(f"photon budget: pe from the object per {ref:g}-µs S1 slot")
    for a in (top, bottom):
        _log_axes(a, y=False)
        a.set_xlim(xs.min() / 1.6, xs.max() * 1.6)
        a.grid(alpha=0.3, which="both")
    if drawn:
        _log_axes(top, x=False)
    else:
        _say(top, "no plane time gave an error figure at these budgets")


def _own_flux(top, bottom, report: dict, photons: np.ndarray) -> np.ndarray:
    """The bench config's own flux marked (a vertical line); the budgets to span."""
    own = report.get("config_photons")
    if not own:
        return photons
    for a in (top, bottom):
        a.axvline(own, color="0.3", lw=1.4, alpha=0.7)
    top.annotate(f"{report.get('bench_config')}'s own flux", (own, 1),
                 xycoords=("data", "axes fraction"), textcoords="offset points",
                 xytext=(3, -12), fontsize=7, color="0.3")
    return np.append(photons, own)


def _one_budget_panel(ax, report: dict, c: dict) -> None:
    """What one photon budget shows: RMSE against plane time, each plane time's marker in
    its rate colour, the winner starred, and fastest / slowest written under the axis."""
    b = _budgets_of(c)[0]
    times = np.array(b["plane_times_us"], dtype=float)
    colors = rate_colors(times)
    shown = np.zeros(len(times), bool)
    for kind, style, line, z in (("raw", "s", "0.55", 2), ("filtered", "o", "black", 4)):
        mean = _floats(b[kind]["rmse_r_mean"])
        std = np.nan_to_num(_floats(b[kind]["rmse_r_std"]))
        ok = mean > 0
        shown |= ok
        ax.plot(times[ok], mean[ok], "-" if kind == "filtered" else "--", lw=1.0, color=line,
                label=kind, zorder=z)
        if b["seeds"] > 1:
            ax.errorbar(times[ok], mean[ok], yerr=std[ok], fmt="none", ecolor=line, lw=0.8,
                        capsize=2, zorder=z)
        ax.scatter(times[ok], mean[ok], s=26 if kind == "filtered" else 20, marker=style,
                   zorder=z + 1, edgecolors=line, c=[colors[t] for t in times[ok]])
    win = b["filtered"].get("winner_plane_time_us")
    if win is not None:
        i = int(np.flatnonzero(times == win)[0])
        ax.plot(win, b["filtered"]["rmse_r_mean"][i], "*", ms=15, color=colors[win],
                mec="black", mew=0.6, zorder=6, label=f"best filtered: plane {win:g} µs")
    ax.set_title(_column_title(report, c, b["seeds"], f", {b['photons']:.0e} pe"), fontsize=9)
    if not shown.any():
        _say(ax, "no plane time gave an error figure at this budget")
        return
    _log_axes(ax)
    ax.set_xlim(times[shown].min() / 1.3, times[shown].max() * 1.3)
    ax.set_xlabel("plane time (µs)\n" + _one_budget_note(b, times[shown]))
    ax.set_ylabel("tracking RMSE r (moment-grid px)")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=7, loc="best")


def _one_budget_note(budget: dict, shown_us: np.ndarray) -> str:
    """What one budget says about the fastest against the slowest plane time."""
    ratio = budget["filtered"].get("fast_over_slow")
    times = budget["plane_times_us"]
    if _finite(ratio):
        said = f"fastest / slowest ({times[0]:g} / {times[-1]:g} µs), filtered: × {ratio:.2f}"
    elif len(shown_us) < 2:
        said = f"one plane time only ({shown_us[0]:g} µs) gave an error figure"
    else:
        said = (f"fastest / slowest: {_NO_FIGURE} ({times[0]:g} or {times[-1]:g} µs gave no "
                "error figure)")
    return said


def _gate_text(report: dict, curve: dict, plane_time_us: float) -> str:
    """", at 45 µs: 85 % of the light kept, leakage 6.4 %" (nothing without a gate)."""
    for p in report.get("points", []):
        g = p.get("gate")
        if (g and p["plane_time_us"] == plane_time_us and p["encoding"] == curve["encoding"]
                and p.get("gate_delay_us", 0.0) == curve["gate_delay_us"]
                and (curve["gate_delay_us"] or g["leakage"])):
            return (f"; at {plane_time_us:g} µs: {g['light_kept']:.0%} of the light kept, "
                    f"leakage {g['leakage']:.1%}")
    return ""


def _crossover_ratio(ax, budgets, photons, times, crossings) -> None:
    drawn = False
    for k, (kind, style, color) in enumerate((("filtered", "o-", "#d62728"),
                                              ("raw", "s--", "0.4"))):
        ratio = _floats(b[kind].get("fast_over_slow") for b in budgets)
        mf = _floats(b[kind]["rmse_r_mean"][0] for b in budgets)
        ms = _floats(b[kind]["rmse_r_mean"][-1] for b in budgets)
        sf = _floats(b[kind]["rmse_r_std"][0] for b in budgets)
        ss = _floats(b[kind]["rmse_r_std"][-1] for b in budgets)
        n = np.array([b["seeds"] for b in budgets], dtype=float)
        with np.errstate(invalid="ignore", divide="ignore"):
            err = ratio * np.sqrt((sf / mf) ** 2 + (ss / ms) ** 2) / np.sqrt(n)
        drawn |= bool(np.isfinite(ratio).any())
        ax.errorbar(photons, ratio, yerr=err, fmt=style, ms=4, lw=1.1, color=color, capsize=3,
                    label=f"{times[0]:g} µs / {times[-1]:g} µs, {kind}")
        for w in crossings.get(kind, []):
            ax.axvline(w, color=color, lw=0.8, ls=":")
            ax.annotate(f"{w:.3g} pe", (w, 1.0), textcoords="offset points",
                        xytext=(3, 6 + 11 * k), fontsize=7, color=color)
    ax.axhline(1.0, color="black", lw=0.8)
    ax.set_ylabel("RMSE fastest / slowest (< 1: fastest wins)")
    if drawn:
        ax.legend(fontsize=7)
    else:
        why = (f"one plane time only ({times[0]:g} µs)" if len(set(times)) < 2 else
               f"{times[0]:g} µs or {times[-1]:g} µs gave no error figure at any budget")
        ax.text(0.5, 0.6, f"no fastest / slowest ratio: {why}", ha="center", va="center",
                transform=ax.transAxes, fontsize=8)


# --- sweep ------------------------------------------------------------------------------------


def sweep_panels(summary: list[dict]) -> dict[tuple, dict[tuple, list[dict]]]:
    """{(scene, bench config): {(encoding, photons, median): groups}} of the groups with a
    figure (a group whose every point failed is left out)."""
    panels: dict[tuple, dict[tuple, list[dict]]] = {}
    for g in summary:
        if not (_finite(g.get("rmse_r_mean")) and _finite(g.get("frame_rate_hz"))):
            continue
        curves = panels.setdefault((g["sequence"], g["config"]), {})
        curves.setdefault((g["encoding"], g["photons"], g["median"]), []).append(g)
    return panels


def sweep_figure(summary: list[dict], ax=None) -> Figure:
    """A sweep's summary: radial tracking RMSE against centroid rate.

    One panel per (scene, bench config), one curve per (encoding, photons, median), the mean
    over seeds with a ±1 std band.

    Parameters
    ----------
    summary : list of dict
        ``dmdbench.workflows.sweep.summarize``'s groups.
    ax : sequence of Axes, optional
        One per panel (``len(sweep_panels(summary))``, at least 1); None: a new Figure.

    Returns
    -------
    matplotlib.figure.Figure
    """
    panels = sweep_panels(summary)
    keys = list(panels) or [("", "")]
    if ax is None:
        fig = _new_figure(8, 3.6 * len(keys))
        axes = list(fig.subplots(len(keys), 1, squeeze=False)[:, 0])
    else:
        axes = _given_axes(ax, len(keys), "sweep_figure")
        fig = _root_figure(axes[0])
    for a, key in zip(axes, keys, strict=True):
        if key not in panels:
            _say(a, "no point of the sweep gave an error figure")
            continue
        for j, ((encoding, photons, median), rows) in enumerate(panels[key].items()):
            rows = sorted(rows, key=lambda g: g["frame_rate_hz"])
            rate = np.array([g["frame_rate_hz"] for g in rows])
            mean = np.array([g["rmse_r_mean"] for g in rows])
            std = np.array([g["rmse_r_std"] or 0.0 for g in rows])
            budget = "own flux" if photons is None else f"{photons:.0e} pe"
            color = _DARK2[j % len(_DARK2)]
            a.plot(rate, mean, "o-", ms=3, color=color,
                   label=f"{encoding}, {budget}, "
                         + (f"median {median}" if median else "the run's default filter"))
            a.fill_between(rate, mean - std, mean + std, color=color, alpha=0.25)
        a.set_title(f"{key[0]} on {key[1]}: mean over seeds ± 1 std", fontsize=10)
        a.set_xlabel("centroid rate (Hz)")
        a.set_ylabel("tracking RMSE r (px)")
        a.grid(alpha=0.3)
        a.legend(fontsize=7)
    return fig


# --- the methods on one bench (dmdbench compare --strategy a,b,c) --------------------------


def methods_figure(rows, ax=None, *, title: str = "") -> Figure:
    """Tracking RMSE r against centroid rate, one mark per method (and pattern time).

    A dot: the raw centroids; a ring: the filtered ones, joined by a thin line (a dot in its
    ring where the run had no filter). Colour =
    the strategy (the Dark2 palette: a method is not a rate); each mark labelled with its
    strategy and pattern time; log-log axes. Rows without an error figure are left out.

    Parameters
    ----------
    rows : list of dict
        ``dmdbench.workflows.compare.compare_methods``' ``methods`` rows (``strategy``,
        ``pattern_time_us``, ``centroid_rate_hz``, ``rmse_raw_px``, ``rmse_px``).
    ax : Axes, optional
        None: a new Figure.

    Returns
    -------
    matplotlib.figure.Figure
    """
    fig, ax = _one_axes(ax, "methods_figure", 7.5, 5.2)
    ax.set_title(title, fontsize=10)
    shown = [r for r in rows if _finite(r.get("centroid_rate_hz"))
             and (_finite(r.get("rmse_raw_px")) or _finite(r.get("rmse_px")))]
    if not shown:
        _say(ax, "no method gave an error figure: the table says why")
        return fig
    names = list(dict.fromkeys(r["strategy"] for r in shown))
    color = {n: _DARK2[i % len(_DARK2)] for i, n in enumerate(names)}
    for r in shown:
        c, rate = color[r["strategy"]], r["centroid_rate_hz"]
        raw, filt = r.get("rmse_raw_px"), r.get("rmse_px")
        if _finite(raw) and _finite(filt):
            ax.plot([rate, rate], [raw, filt], color=c, lw=0.8, alpha=0.6)
        if _finite(filt):  # a ring around the raw dot where the filter changed nothing
            ax.plot(rate, filt, "o", mfc="none", mec=c, mew=1.6, ms=11)
        if _finite(raw):
            ax.plot(rate, raw, "o", color=c, ms=6)
        ax.annotate(f"{r['strategy']} {r['pattern_time_us']:g} µs", (rate, raw if _finite(raw)
                    else filt), textcoords="offset points", xytext=(7, 4), fontsize=8, color=c)
    _log_axes(ax)
    ax.set_xlabel("centroid rate (Hz): one centroid per pass of the strategy's patterns")
    ax.set_ylabel("tracking RMSE r (moment-grid px)")
    ax.grid(alpha=0.3, which="both")
    handles = [Line2D([], [], marker="o", ls="", color=color[n], label=n) for n in names]
    handles += [Line2D([], [], marker="o", ls="", color="grey", ms=6, label="raw centroids"),
                Line2D([], [], marker="o", ls="", mfc="none", mec="grey", ms=11, mew=1.6,
                       label="median-filtered")]
    ax.legend(handles=handles, fontsize=8, loc="best")
    return fig
