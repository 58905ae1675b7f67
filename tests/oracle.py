"""The independent oracle the tests compare the one product path with (never a product path).

``direct_run`` computes a run straight from the bench physics (bench.emulator.EmulatedBench:
every whole pass on the nominal pattern clock, G and W exact) and the centroids with plain
numpy, x = a2·I2 / (a1·I1), without the controller's segmentation, clock tracking, triple
assembly or streaming DSP. ``run_with_controller`` on ``emulated://`` must equal it bit for
bit on the ideal bench and, with the same seed, under a bench config whose clocks do not drift.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from bench.emulator import EmulatedBench
from contracts.limits import DEFAULT_MEDIAN
from contracts.patterns import moment_patterns
from contracts.patterns.bitplanes import as_encoding
from contracts.timeline import Clock
from contracts.units import us_to_ns
from controller.dsp import median_filter
from controller.run_file import RunWriter
from dmdbench.config_text import to_toml
from dmdbench.run import _bench_tables, _result, _sequence_table, _version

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
    and (when ``out``) write the run file; returns a dmdbench.run.RunResult."""
    t0 = time.perf_counter()
    clock = Clock(us_to_ns(pattern_time_us, "pattern_time_us"), phase_ns)
    plan = as_encoding(patterns or moment_patterns(), encoding)
    bench = EmulatedBench(sequence, plan.planes, backend=backend, config=config,
                          program=plan.steps)
    acq = bench.acquire(clock, np.random.default_rng(seed) if config is not None else None)
    s = len(plan.steps)
    readings = acq.intensities.reshape(-1, s) @ plan.combine.T
    saturated = np.asarray(acq.saturated, dtype=bool)
    cents = Centroids(readings, plan.scale, saturated.reshape(-1, s).any(axis=1))
    filtered = median_filter(cents.xy, cents.valid, median)
    if out is not None:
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
    pass_ns = clock.period_ns * sum(u for _, u in plan.steps)
    return _result(sequence, out, pattern_time_us, pass_ns, t0, schedule=acq.schedule,
                   intensities=acq.intensities, centroid=cents.xy, filtered=filtered,
                   valid=cents.valid, truth=acq.truth, saturated=saturated)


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
