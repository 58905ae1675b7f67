"""The independent oracle the tests compare the one product path with (never a product path).

``direct_run`` computes a run straight from the bench physics (bench.emulator.EmulatedBench:
every whole pass on the nominal pattern clock, G and W exact) and the centroids with plain
numpy, x = a2·I2 / (a1·I1), without the controller's segmentation, clock tracking, triple
assembly or streaming DSP. ``run_with_controller`` on ``emulated://`` must equal it bit for
bit on the ideal bench and, with the same seed, under a bench config whose clocks do not drift.
"""

from __future__ import annotations

import time
from dataclasses import replace
from pathlib import Path

import numpy as np
from dmdbench.bench.emulator import Acquisition, EmulatedBench
from dmdbench.bench.pmt import IdealPMT
from dmdbench.bench.pmt.stages import ShotNoise
from dmdbench.contracts.limits import DEFAULT_MEDIAN
from dmdbench.contracts.patterns import moment_patterns
from dmdbench.contracts.patterns.bitplanes import PlaneEncoding
from dmdbench.contracts.patterns.strategies import as_encoding
from dmdbench.contracts.timeline import Clock, overlap_weights, time_average
from dmdbench.contracts.units import us_to_ns
from dmdbench.controller.dsp import median_filter, triple_centroids
from dmdbench.controller.run_file import RunWriter

from dmdbench.config_text import to_toml
from dmdbench.metrics import error_summary
from dmdbench.workflows.run import _bench_tables, _result, _sequence_table, _version
from dmdbench.workflows.tradeoff import flux_for

_BLOCK_TRIPLES = 4096


class Centroids:
    """Centroids of whole passes, computed in the plainest way (invalid: 0, valid False)."""

    def __init__(self, readings: np.ndarray, scale, saturated: np.ndarray | None = None):
        scale = np.asarray(scale, dtype=np.float64)
        m00 = scale[0] * readings[:, 0]
        self.valid = m00 > 0
        if saturated is not None:
            self.valid &= ~saturated
        with np.errstate(divide="ignore", invalid="ignore"):
            xy = np.stack([scale[1] * readings[:, 1], scale[2] * readings[:, 2]], axis=1) / \
                m00[:, None]
        self.xy = np.where(self.valid[:, None], xy, 0.0)


def direct_run(sequence, pattern_time_us: float, out: str | Path | None = None, *,
               patterns=None, encoding: str = "dithered", backend: str = "opencl",
               phase_ns: int = 0, median: int = DEFAULT_MEDIAN, force: bool = False,
               config=None, seed: int = 0):
    """Acquire every whole pass at ``pattern_time_us`` (the plane time) straight from the bench
    and (when ``out``) write the run file; returns a dmdbench.workflows.run.RunResult."""
    t0 = time.perf_counter()
    clock = Clock(us_to_ns(pattern_time_us, "pattern_time_us"), phase_ns)
    plan = as_encoding(patterns or moment_patterns(), encoding)
    bench = EmulatedBench(sequence, plan.planes, backend=backend, config=config,
                          program=plan.program)
    acq = bench.acquire(clock, np.random.default_rng(seed) if config is not None else None)
    s = len(plan.program)
    readings = acq.intensities.reshape(-1, s) @ plan.combine.T
    saturated = np.asarray(acq.saturated, dtype=bool)
    cents = Centroids(readings, plan.scale, saturated.reshape(-1, s).any(axis=1))
    filtered = median_filter(cents.xy, cents.valid, median)
    if out is not None:
        # the older [run] keys (pattern_period_ns for the plane time, no pattern_time_ns):
        # read_run reads them as the files of earlier versions
        tables = {"run": {"pattern_period_ns": clock.period_ns, "pattern_phase_ns": phase_ns,
                          "encoding": plan.name, "backend": backend, "median_filter": median},
                  "sequence": _sequence_table(sequence)}
        if config is not None:
            tables["run"].update(bench_config=bench.config.name, seed=seed)
            tables.update(_bench_tables(bench.config))
        attrs = {"pattern_encoding": plan.name, "compute_device": bench.device,
                 "projector_url": "oracle", "pattern_dmd_url": "oracle",
                 "detector_url": "oracle", "dmdbench_version": _version()}
        binary = plan.planes if plan.planes.max() <= 1 else moment_patterns().binary
        _write_run(out, attrs, to_toml(tables), binary, plan.scale, acq, cents, filtered,
                   force, s)
    pass_ns = clock.period_ns * sum(u for _, u in plan.program)
    plane_ns = clock.period_ns
    return _result(sequence, out, (plane_ns, plan.pattern_time_ns(plane_ns), pass_ns, t0),
                   {"schedule": acq.schedule, "intensities": acq.intensities,
                    "centroid": cents.xy, "centroid_filtered": filtered, "valid": cents.valid,
                    "truth": acq.truth, "saturated": saturated})


def _write_run(out, attrs, config_toml, binary, scale, acq, cents, filtered, force, s):
    with RunWriter(out, config_toml=config_toml, patterns_binary=binary, patterns_scale=scale,
                   attrs=attrs, force=force) as writer:
        for i in range(0, len(cents.valid), _BLOCK_TRIPLES):
            j = min(i + _BLOCK_TRIPLES, len(cents.valid))
            writer.append(schedule=acq.schedule[s * i : s * j],
                          intensities=acq.intensities[s * i : s * j],
                          saturated=acq.saturated[s * i : s * j],
                          centroid=cents.xy[i:j], centroid_filtered=filtered[i:j],
                          valid=cents.valid[i:j], truth=acq.truth[i:j])


# -- the bit-plane physics, computed plane by plane (the oracle of tradeoff's encodings) --------

def plane_schedule(encoding: PlaneEncoding, plane_time_ns: int, t0_ns: int, t1_ns: int):
    """Every plane of every whole S1..SP pass inside [t0, t1), back to back from t0.

    Returns (slots, planes, owner): slots (n, 3) int64 [start_ns, end_ns, pattern_index] of the
    pattern slots, planes (m, 3) int64 [start_ns, end_ns, plane_index] of the planes shown, and
    owner (m,) int64, the slot each plane belongs to.
    """
    t = int(plane_time_ns)
    pattern_ns = encoding.pattern_time_ns(t)
    pass_ns = pattern_ns * encoding.pattern_count
    passes = max(0, (int(t1_ns) - int(t0_ns)) // pass_ns)
    n = passes * encoding.pattern_count
    start = int(t0_ns) + np.arange(n, dtype=np.int64) * pattern_ns
    slots = np.stack([start, start + pattern_ns, np.arange(n) % encoding.pattern_count], axis=1)
    offset, length, index, slot = one_pass(encoding, t)
    pass_start = int(t0_ns) + np.arange(passes, dtype=np.int64)[:, None] * pass_ns
    begin = (pass_start + offset[None, :]).ravel()
    planes = np.stack([begin, begin + np.tile(length, passes), np.tile(index, passes)], axis=1)
    owner = (np.arange(passes, dtype=np.int64)[:, None] * encoding.pattern_count
             + slot[None, :]).ravel()
    return slots.astype(np.int64), planes.astype(np.int64), owner


def gains_of(encoding: PlaneEncoding, plane_index: np.ndarray) -> np.ndarray:
    """Digital gain d of each shown plane (by plane index; each plane belongs to one pattern)."""
    gain = np.zeros(encoding.planes.shape[0], dtype=np.float64)
    for planes in encoding.layout:
        for index, _, d in planes:
            gain[index] = d
    return gain[np.asarray(plane_index, dtype=np.int64)]


def one_pass(encoding: PlaneEncoding, t: int):
    """Start offset (ns from the pass start), length (ns), plane index and pattern slot of every
    plane of one S1..SP pass, in display order."""
    rows = [(index, units * t, p) for p, planes in enumerate(encoding.layout)
            for index, units, _ in planes]
    index, length, slot = (np.array(c, dtype=np.int64) for c in zip(*rows, strict=True))
    offset = np.concatenate([[0], np.cumsum(length)[:-1]])
    return offset, length, index, slot


def detector_for(photons: float | None, inner: np.ndarray) -> IdealPMT:
    """The ideal PMT for ``photons=None``, else the flux-scaled PMT with shot noise."""
    if photons is None:
        return IdealPMT()

    return IdealPMT(flux_pe_per_mirror_ns=flux_for(photons, inner), stages=[ShotNoise()])


def acquire_encoded(sequence, encoding: PlaneEncoding, t_ns: int, inner: np.ndarray,
                    pmt: IdealPMT, rng: np.random.Generator | None = None) -> Acquisition:
    """Pattern-slot readings M_p = Σ_j d_j·I_j of every whole pass inside the sequence.

    Each plane is a slot of its own for the detector (its W row, its noise draw); the readings
    of a pattern's planes are then added with their digital gains.
    """
    frames = Clock(int(sequence.frame_period_ns), 0)
    n_frames = len(sequence)
    slots, planes, owner = plane_schedule(encoding, t_ns, 0, sequence.duration_ns)
    w = overlap_weights(planes[:, 0], planes[:, 1], frames, n_frames)
    values = pmt.intensities(w, inner, planes[:, 2], planes, rng)
    readings = np.bincount(owner, weights=values * gains_of(encoding, planes[:, 2]),
                           minlength=len(slots))
    windows = slots.reshape(-1, encoding.pattern_count, 3)
    w_pass = overlap_weights(windows[:, 0, 0], windows[:, -1, 1], frames, n_frames)
    truth = time_average(sequence.truth_centroid_grid, w_pass)
    return Acquisition(slots, readings, truth)


def evaluate(sequence, acq: Acquisition, encoding: PlaneEncoding, median: int) -> dict:
    """Centroids (median-filtered) and the error figures (a), (b), (c) of one acquisition; a
    triple with a saturated slot is invalid."""
    p = encoding.pattern_count
    cents = triple_centroids(acq.intensities.reshape(-1, p), encoding.scale)
    if np.any(acq.saturated):
        cents = replace(cents, valid=cents.valid & ~acq.saturated.reshape(-1, p).any(axis=1))
    filtered = median_filter(cents.xy, cents.valid, median)
    errors = error_summary(filtered, cents.valid, acq.schedule, acq.truth,
                           sequence.truth_centroid_grid, sequence.frame_period_ns)
    return {"centroids": int(len(cents.valid)), "valid_centroids": int(cents.valid.sum()),
            **errors, "xy": cents.xy, "filtered": filtered, "valid": cents.valid}


# -- dark references: what the bench reads with DMD 1 dark (the background a controller
# subtracts), computed straight from the bench for tests that check the controller's own -------

def dark_sequence(sequence):
    """A copy of ``sequence`` with every frame dark (one shared zero frame, read-only)."""
    from dmdbench.sequences import Sequence

    frames = np.broadcast_to(np.zeros_like(sequence.frames[0]), sequence.frames.shape)
    truth = np.full((len(sequence), 2), np.nan)
    bbox = np.zeros((len(sequence), 4), dtype=np.int32)
    return Sequence(frames, sequence.packing, int(sequence.frame_period_ns), truth, bbox,
                    None, f"dark({getattr(sequence, 'source', '')})")


def dark_background(sequence, weights, config, pattern_clock: Clock,
                    rng: np.random.Generator | None = None, backend: str = "numpy",
                    transform=None) -> np.ndarray:
    """(P,) mean slot value of each pattern with DMD 1 dark, same config and pattern clock.

    ``transform(values, schedule) -> values`` is what the controller does to the slot values
    before the centroid (e.g. FirstOrderLowPass(...).invert): the background must be measured
    the same way, since the dark run's slots leak into each other through the detector too."""
    from dmdbench.bench.emulator import EmulatedBench

    bench = EmulatedBench(dark_sequence(sequence), weights, backend=backend, config=config)
    acq = bench.acquire(pattern_clock, rng)
    values = acq.intensities if transform is None else transform(acq.intensities, acq.schedule)
    return np.asarray(values).reshape(-1, bench.pattern_count).mean(axis=0)


def grey_equivalent(enc) -> np.ndarray:
    """(P, 768, 1024) int64 Σ_j d·u·b_j: what each pattern of ``enc`` integrates, in
    t · mirrors."""
    out = np.zeros((enc.pattern_count, *enc.planes.shape[1:]), dtype=np.int64)
    for p, planes in enumerate(enc.layout):
        for index, units, gain in planes:
            out[p] += gain * units * enc.planes[index].astype(np.int64)
    return out
