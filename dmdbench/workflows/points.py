"""One seeding rule for every point of a grid (``tradeoff``, ``sweep``, ``fidelity``).

A point is named by its parameters, a flat dict of plain values (the sequence, the bench
config, the encoding or strategy, the plane time, the photon budget, the gate delay, the seed,
...). Its identity ``point_key`` is the SHA-256 of those parameters as canonical JSON (sorted
keys, no spaces; never Python's ``hash()``, which changes between processes), and its noise
comes from ``numpy.random.default_rng(point_seed(params))``, ``point_seed`` being the first 63
bits of that digest. So a point gives the same numbers whatever the number of workers, the
scheduler, the order or the machine, and no two points of a grid share their draws. Each row
records its ``point_seed``: ``dmdbench run --config C --seed <point_seed>`` (no photon budget)
reproduces the row's run.

A single run is not a point of a grid: ``dmdbench run --seed S``, ``dmdbench.run(seed=S)`` and
each rate of ``compare`` draw from ``default_rng(S)`` itself.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Mapping

import numpy as np

from dmdbench.output_files import json_safe


def point_key(params: Mapping) -> str:
    """The SHA-256 (hex) of a point's parameters as canonical JSON: its identity in a
    sweep's journal and on the scheduler, the same on every machine and in every process."""
    text = json.dumps(json_safe(dict(params)), sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()


def point_seed(params: Mapping) -> int:
    """The point's seed: the first 63 bits of ``point_key`` (numpy seeds its SeedSequence with
    it), so noise depends on the point's parameters only."""
    return int(point_key(params)[:16], 16) >> 1


def point_rng(params: Mapping) -> np.random.Generator:
    """The point's Generator: ``numpy.random.default_rng(point_seed(params))``."""
    return np.random.default_rng(point_seed(params))
