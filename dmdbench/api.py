"""The Python front door: the functions ``import dmdbench`` exports.

Each makes the same call the command line makes (the CLI is a thin shell over the same
workflows), so a notebook run and ``dmdbench run`` with the same words give the same bits.
Settings are held once, in :class:`RunSettings`; results are documented objects
(dmdbench.results: RunResult and Run; dmdbench.reports: Comparison, Tradeoff, SweepResult).
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from dmdbench.controller.settings import RunSettings

DEFAULT_PATTERN_TIME_US = 45.0
"""The paper's fast rate: 45-µs patterns, ~7400 centroids/s."""


def load_sequence(spec):
    """A sequence for DMD 1 to play.

    Parameters
    ----------
    spec : str, Path or Scene
        A preset name (``dmdbench presets`` lists them: ``"fig5"``, ``"linear-slow"``, ...),
        a scene ``.toml``, a sequence ``.h5`` (also one written by another tool), or a
        :class:`Scene` built in Python.

    Returns
    -------
    Sequence
        Frames (streamed chunk by chunk), their clock and the truth.

    Raises
    ------
    UnknownPresetError
        A name that is no preset and no file (a ValueError; the message lists the presets).
    FileNotFoundError
        A ``.toml`` or ``.h5`` path that does not exist.
    SceneError
        A scene TOML or Scene with a bad field (a ValueError naming the file and field).
    SequenceFileError
        A sequence file that is not one dmdbench can read (a ValueError naming the dataset).

    Examples
    --------
    >>> import dmdbench as db
    >>> seq = db.load_sequence("fig5")
    >>> len(seq), seq.frame_period_ns
    (1609, 45000)
    """
    from dmdbench.sequences.renderer import render
    from dmdbench.sequences.scene import Scene
    from dmdbench.sequences.sequence_file import load_sequence as load

    return render(spec) if isinstance(spec, Scene) else load(spec)


def write_sequence(path, sequence, *, force: bool = False) -> Path:
    """Write a sequence to an HDF5 sequence file (docs/DESIGN.md "Files"), atomically.

    Parameters
    ----------
    path : str or Path
        The file to write; an existing one only with ``force``.
    sequence : Sequence or Scene
        What to write (a Scene is rendered first).
    force : bool
        Replace an existing file.

    Returns
    -------
    Path
        The file written.

    Raises
    ------
    FileExistsError
        ``path`` exists and ``force`` is False.
    ValueError
        A sequence that cannot be stored (its frames' shape, packing or size).
    """
    from dmdbench.sequences.sequence_file import write_sequence as write

    return write(path, _sequence(sequence), force=force)


def run(sequence, pattern_time_us: float = DEFAULT_PATTERN_TIME_US, *,
        settings: RunSettings | None = None, hardware="emulated://", config="ideal",
        seed: int = 0, out=None, on_block: Callable | None = None):
    """One run of a sequence through the controller, as ``dmdbench run`` makes it.

    Parameters
    ----------
    sequence : Sequence, Scene or str
        What DMD 1 plays (anything :func:`load_sequence` takes).
    pattern_time_us : float
        How long DMD 2 shows each pattern, µs: 45 gives ~7400 centroids/s with the paper's
        S1-S3, 166 ~2000. A pattern is one binary plane (dithered, grey) or U planes of a
        bit-plane encoding (bitplanes:k: U = 2^k − 1), each shown for the plane time,
        ``pattern_time_us / U`` (the tick of DMD 2's clock: ``RunResult.plane_time_us``).
    settings : RunSettings, optional
        Strategy, encoding, filter, gate, corrections (None: the defaults).
    hardware : str or object
        ``"emulated://"`` (the in-process bench), serial or vendor URLs
        (``projector=URL,pattern_dmd=URL,detector=URL``), or an object from
        :func:`open_hardware`.
    config : str, Path or BenchConfig
        The emulated bench's physics: ``"ideal"`` (exact), ``"paper"``, ``"harsh"`` or a TOML
        file. Real instruments take ``"ideal"`` only (they are their own physics).
    seed : int
        Seed of the bench's noise; the same seed gives the same run.
    out : str or Path, optional
        Write the run file there as the run goes (never over an existing file); None
        writes nothing.
    on_block : callable, optional
        Called with a :class:`dmdbench.results.Block` for every block of centroids as the
        controller makes them (a live plot's update).

    Returns
    -------
    RunResult
        The streams, ``rmse_px`` / ``rmse_raw_px`` (TrackingError), ``to_xarray()``, ``plot()``.

    Raises
    ------
    ValueError
        A setting, pattern time, hardware spec or seed out of its bounds, or a config that
        cannot run at this pattern time: before any work or output.
    FileNotFoundError
        A bench config or sequence that does not exist.
    FileExistsError
        ``out`` exists.
    HardwareError
        An instrument refused a command or failed during the run (a RuntimeError naming the
        instrument and the command).

    Examples
    --------
    >>> import dmdbench as db
    >>> r = db.run(db.load_sequence("fig5"), pattern_time_us=45)
    >>> round(r.rmse_px.r, 3), int(r.valid.sum())
    (1.26, 536)
    """
    from dmdbench.workflows.run import RunOptions, plane_time_of, run_with_controller

    sequence = _sequence(sequence)
    settings = settings or RunSettings()
    return run_with_controller(
        sequence, plane_time_of(pattern_time_us, settings), out, settings=settings,
        hardware=hardware, config=_config(config, hardware), seed=_seed(seed),
        options=RunOptions(on_block=on_block))


def compare(sequence="fig5", pattern_times_us=(45.0, 166.0), *,
            settings: RunSettings | None = None, hardware="emulated://", config="ideal",
            seed: int = 0, out=None):
    """The same sequence at several pattern times, as ``dmdbench compare`` makes it.

    Parameters
    ----------
    sequence : Sequence, Scene or str
        What DMD 1 plays (default the paper's ``"fig5"``).
    pattern_times_us : sequence of float
        The pattern times to compare (default 45 and 166 µs: ~7400 and ~2000 Hz), as
        ``pattern_time_us`` of :func:`run`.
    settings, hardware, config, seed
        As for :func:`run`; every rate gets the same.
    out : str or Path, optional
        A folder for the run files, summary.json and the pictures (never over existing
        files); None writes nothing.

    Returns
    -------
    Comparison
        ``runs`` (one RunResult per rate), ``table()``, ``to_dataframe()``, ``plot()``.

    Raises
    ------
    ValueError, FileNotFoundError, HardwareError
        As :func:`run`, for any of the pattern times, before the first run where the
        check needs no run.
    FileExistsError
        ``out`` holds the files a comparison writes.
    """
    from dmdbench.reports import Comparison

    sequence = _sequence(sequence)
    settings = settings or RunSettings()
    if out is not None:
        from dmdbench.workflows import compare as workflow

        workflow.compare(sequence, tuple(pattern_times_us), out, settings=settings,
                         hardware=hardware, config=_config(config, hardware), seed=_seed(seed))
        return Comparison.read(out, sequence)
    runs = [run(sequence, t, settings=settings, hardware=hardware, config=config, seed=seed)
            for t in pattern_times_us]
    return Comparison(sequence, runs, settings, _config_name(config), _seed(seed))


def tradeoff(sequence="fig5", *, plane_times_us=None, encodings=None, photons=None,
             settings: RunSettings | None = None, config="ideal", seeds=(0,)):
    """What accuracy costs in time: tracking RMSE over plane time × encoding × photon budget,
    as ``dmdbench tradeoff`` makes it.

    Parameters
    ----------
    sequence : Sequence, Scene or str
        What DMD 1 plays (default ``"fig5"``).
    plane_times_us, encodings, photons : sequences, optional
        The grid (None: the command's defaults). ``photons``: photoelectrons per 45-µs S1
        slot, None in the list for the ideal detector.
    settings : RunSettings, optional
        The controller's settings at every point (the strategy and encoding of the grid come
        from ``encodings``).
    config : str, Path or BenchConfig
        The bench config of every point.
    seeds : sequence of int
        Every point is run with each seed.

    Returns
    -------
    Tradeoff
        ``points``, ``best``, ``crossover``, ``table()``, ``to_dataframe()``, ``plot()``.

    Raises
    ------
    ValueError
        A grid value out of its bounds (a plane time, an encoding, a photon budget) or a grid
        of too many points, before any run.
    FileNotFoundError
        A bench config or sequence that does not exist.
    """
    from dmdbench.reports import Tradeoff
    from dmdbench.workflows import tradeoff as workflow

    settings = settings or RunSettings()
    axes = {k: tuple(v) for k, v in (("plane_times_us", plane_times_us),
                                      ("encodings", encodings), ("photons", photons))
            if v is not None}
    grid = workflow.Grid(**axes, gate_delays_us=(settings.gate_delay_us,),
                         strategies=(settings.strategy,), seeds=tuple(_seed(s) for s in seeds))
    report = workflow.sweep(_sequence(sequence), grid, settings,
                            config=_config(config, "emulated://"))
    return Tradeoff(report)


def sweep(spec, out, *, workers: int | None = None, resume: bool = False,
          force: bool = False):
    """A sweep spec's points on Dask, as ``dmdbench sweep`` runs it (docs/sweep.md).

    Parameters
    ----------
    spec : str or Path
        The sweep spec (TOML).
    out : str or Path
        The output folder (points.jsonl, results.h5, summary).
    workers : int, optional
        Local worker processes (None: one per core).
    resume, force : bool
        Go on with a folder's finished points; replace an earlier sweep's folder.

    Returns
    -------
    SweepResult
        ``rows``, ``summary``, ``table()``, ``to_dataframe()``.

    Raises
    ------
    SweepSpecError
        A spec that cannot be read or has a bad key (a ValueError naming the file and key).
    FileExistsError
        ``out`` holds an earlier sweep and neither ``resume`` nor ``force`` is given.
    """
    from dmdbench.reports import SweepResult
    from dmdbench.workflows import sweep as workflow

    loaded = workflow.load_spec(spec)
    configs = {name: _config(loaded.resolve(name), "emulated://") for name in loaded.configs}
    result = workflow.run_sweep(loaded, out, configs=configs,
                                cluster=workflow.Cluster(workers=workers), resume=resume,
                                force=force)
    return SweepResult(result, out)


def read_run(path, sequence=None):
    """A run file read back, with the same interface as the RunResult that wrote it.

    Parameters
    ----------
    path : str or Path
        The run file.
    sequence : Sequence, optional
        The sequence it ran (None: the one its /config names, loaded again for the truth).

    Returns
    -------
    Run
        The run's streams and figures, as the RunResult that wrote it gives them.

    Raises
    ------
    RunFileError
        No file, or one that is not a dmdbench run file of a version this dmdbench reads (a
        ValueError naming the file and the dataset or attribute).

    Examples
    --------
    >>> import dmdbench as db, tempfile, pathlib
    >>> path = pathlib.Path(tempfile.mkdtemp()) / "run.h5"
    >>> r = db.run("fig5", out=path)
    >>> db.read_run(path).rmse_px == r.rmse_px
    True
    """
    from dmdbench.results import read_run as read

    return read(path, sequence)


def open_hardware(spec: str = "emulated://", *, config="ideal", seed: int = 0):
    """The three instruments a spec names, opened (the one switch point).

    Parameters
    ----------
    spec : str
        ``"emulated://"``, one URL for all three instruments, or
        ``projector=URL,pattern_dmd=URL,detector=URL`` (serial, ``socket://``, ``alp://N``,
        ``spcm://...``; README "Hardware").
    config : str, Path or BenchConfig
        The emulated bench's physics (emulated instruments only).
    seed : int
        Seed of the emulated bench's noise.

    Returns
    -------
    Hardware
        ``projector``, ``pattern_dmd``, ``detector`` ports; ``close()`` when done.

    Raises
    ------
    ValueError
        A spec of an unknown scheme or a bad field (the message lists what is allowed).
    HardwareError
        An instrument that does not answer or identifies as another one.
    """
    from dmdbench.hardware import open_hardware as open_spec

    return open_spec(spec, config=_config(config, spec), seed=_seed(seed))


def selftest(hardware: str = "emulated://"):
    """The swap-in check of ``dmdbench selftest``: identity, timing read-back, pattern CRC and
    a known static scene.

    Parameters
    ----------
    hardware : str
        The instruments, as ``spec`` of :func:`open_hardware`. A spec that cannot be opened
        is no exception: its check fails, with the reason in ``detail``.

    Returns
    -------
    list of Check
        Each with ``name``, ``passed`` and ``detail``.
    """
    from dmdbench.workflows.selftest import run_selftest

    return run_selftest(hardware)


def plan(sequence, config="ideal") -> dict:
    """Which effect stages a scene and bench config run, and why the others do not.

    Parameters
    ----------
    sequence : Sequence, Scene or str
        What DMD 1 plays (anything :func:`load_sequence` takes).
    config : str, Path or BenchConfig
        The bench config (default ``"ideal"``, which runs none).

    Returns
    -------
    dict
        ``{"stages": [{"name", "reason"}], "skipped": [{"name", "why"}]}``.

    Raises
    ------
    UnknownPresetError, FileNotFoundError
        A sequence or bench config name that is no preset and no file.
    ConfigError
        A bench config TOML with a bad key (a ValueError naming the file and key).
    """
    from dmdbench.workflows.plan import plan_report

    return plan_report(sequence, _config(config, "emulated://"))


def _sequence(sequence):
    """``sequence`` as it is when it is one (sequences.protocol.SequenceLike), else loaded."""
    from dmdbench.sequences.protocol import SequenceLike

    return sequence if isinstance(sequence, SequenceLike) else load_sequence(sequence)


def _seed(seed) -> int:
    """A seed as the CLI's ``--seed`` takes it: an integer >= 0 (not a bool, not a float)."""
    from dmdbench.contracts.checks import check_int

    return check_int("seed", seed, 0, error=ValueError,
                     message="seed must be an integer >= 0, got {value!r}")


def _config(config, hardware):
    """A BenchConfig for emulated hardware (None for real instruments given "ideal")."""
    from dmdbench.bench.config import load_config

    if config is None:
        return None
    if (config == "ideal" and isinstance(hardware, str)
            and not hardware.startswith("emulated://") and "emulated://" not in hardware):
        return None
    return load_config(config)


def _config_name(config) -> str:
    """A BenchConfig's name, or the preset name or path it was given as."""
    from dmdbench.bench.config import BenchConfig

    return (config.name if isinstance(config, BenchConfig) else None) or str(config)
