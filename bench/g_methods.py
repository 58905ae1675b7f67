"""G[k, p] = <frame k, pattern p>: the named methods that compute it, and its cache.

``METHODS`` names each way the bench computes G; ``validate_method`` checks a name and, for
``"auto"``, picks the first exact method of ``AUTO_ORDER`` that can compute G for the
sequence, the weights and the backend (astropy's LombScargle ``METHODS`` and
``validate_method`` are the model):

    raster     the renderer's sums on the OpenCL device from the object's pose, frames never
               drawn (sequences.raster; a rendered scene, integer weights, backend opencl)
    row_runs   the frames' row runs on the host (bench.compute.runs; a rendered scene,
               integer weights)
    words      a file's lit words, popcount on the host (sequences.measure.word_sums; a file
               decoded once, 0/1 planes)
    engine     the backend's engine over each chunk's lit rows (bench.compute, the bbox's row
               groups: bench.effects.facts.row_facts); always possible
    float32    the engine in compensated float32 over whole frames (a device without fp64:
               not exact, never picked by ``auto``)

The exact methods give the same integers. G is cached on the sequence object itself
(``g_cache``), keyed by the weights' digest, the backend and the method, so every bench
built on one sequence shares it and it goes with the sequence. The effect pipeline's G' (the
effective patterns, bench.effects.pipeline) is kept in the same cache under its own keys.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from dmdbench.bench.compute import InnerProducts
from dmdbench.bench.compute.inputs import prepare_patterns
from dmdbench.bench.compute.runs import RunInnerProducts
from dmdbench.bench.effects.facts import row_facts
from dmdbench.bench.effects.integration import InnerProductStage
from dmdbench.contracts.limits import STREAM_CHUNK_FRAMES
from dmdbench.sequences.frames import ChunkedFrames
from dmdbench.sequences.measure import zero_one_planes
from dmdbench.sequences.protocol import SequenceLike

RASTER_DEVICE = "OpenCL (row spans from the pose)"
WORDS_DEVICE = "numpy (a file's lit words, popcount)"


@dataclass(frozen=True)
class GMethod:
    """One way to compute G: ``why_not(sequence, weights, backend)`` is None when it can, or
    the reason it cannot; ``compute(...)`` gives (G (F, P), the device that computed it)."""

    name: str
    exact: bool
    why_not: Callable[[SequenceLike, np.ndarray, str], str | None]
    compute: Callable[[SequenceLike, np.ndarray, str], tuple[np.ndarray, str]]


def _chunked(sequence: SequenceLike) -> ChunkedFrames | None:
    frames = sequence.frames
    return frames if isinstance(frames, ChunkedFrames) else None


def _integer(weights) -> bool:
    w = np.asarray(weights)
    return w.dtype == bool or np.issubdtype(w.dtype, np.integer)


def _no_row_runs(sequence, weights, backend) -> str | None:
    frames = _chunked(sequence)
    if frames is None or frames.row_runs is None:
        return "the frames' row runs are not known (only a rendered scene of one shape has them)"
    if not _integer(weights):
        return "row runs are exact for binary or integer weights only"
    return None


def _no_raster(sequence, weights, backend) -> str | None:
    why = _no_row_runs(sequence, weights, backend)
    if why is not None:
        return why
    if backend != "opencl":
        return f"the raster runs on the OpenCL device, not backend {backend!r}"
    if _chunked(sequence).lit_sums is None:
        return "the renderer cannot raster this scene on the device"
    return None


def _no_words(sequence, weights, backend) -> str | None:
    frames = _chunked(sequence)
    if frames is None or frames.word_sums is None:
        return "no lit words are kept (only a sequence file decoded once keeps them)"
    if not zero_one_planes(weights):
        return "lit words sum 0/1 planes (P, 768, 1024) only"
    return None


def _always(sequence, weights, backend) -> str | None:
    return None


def _raster(sequence, weights, backend) -> tuple[np.ndarray, str]:
    return _chunked(sequence).lit_sums(np.asarray(weights, dtype=np.int64)), RASTER_DEVICE


def _words(sequence, weights, backend) -> tuple[np.ndarray, str]:
    return _chunked(sequence).word_sums(weights), WORDS_DEVICE


def _row_runs(sequence, weights, backend) -> tuple[np.ndarray, str]:
    row_runs, runs = _chunked(sequence).row_runs, RunInnerProducts(prepare_patterns(weights))
    n = len(sequence.frames)
    parts = [runs(row_runs(k0, min(k0 + STREAM_CHUNK_FRAMES, n)))
             for k0 in range(0, n, STREAM_CHUNK_FRAMES)]
    return np.concatenate(parts), runs.device


def _engine(sequence, weights, backend) -> tuple[np.ndarray, str]:
    engine = InnerProducts(weights, backend=backend)
    groups, _ = row_facts(sequence, len(sequence))
    return (InnerProductStage(engine).apply(sequence.frames, sequence.packing, groups),
            engine.device)


def _float32(sequence, weights, backend) -> tuple[np.ndarray, str]:
    engine = InnerProducts(np.asarray(weights).astype(np.float32), backend=backend,
                           **({"fp64": False} if backend == "opencl" else {}))
    return InnerProductStage(engine).apply(sequence.frames, sequence.packing), engine.device


METHODS: dict[str, GMethod] = {m.name: m for m in (
    GMethod("raster", True, _no_raster, _raster),
    GMethod("row_runs", True, _no_row_runs, _row_runs),
    GMethod("words", True, _no_words, _words),
    GMethod("engine", True, _always, _engine),
    GMethod("float32", False, _always, _float32),
)}
"""Every method by name, in the order ``auto`` tries the exact ones."""

AUTO_ORDER = tuple(name for name, m in METHODS.items() if m.exact)
"""The exact methods, fastest first: ``auto`` takes the first that can compute G."""


def check_method_name(method: str) -> str:
    """``method`` when it is ``"auto"`` or a name in METHODS; ValueError naming the choices."""
    if method != "auto" and method not in METHODS:
        raise ValueError(f"G method {method!r} is not one of: auto, {', '.join(METHODS)}")
    return method


def validate_method(method: str, sequence: SequenceLike, weights, backend: str) -> str:
    """The method that computes G: ``method`` itself, or for ``"auto"`` the first of
    AUTO_ORDER that can. ValueError for an unknown name, or for a method that cannot compute
    G here (naming why)."""
    check_method_name(method)
    if method == "auto":
        return next(name for name in AUTO_ORDER
                    if METHODS[name].why_not(sequence, weights, backend) is None)
    why = METHODS[method].why_not(sequence, weights, backend)
    if why is not None:
        raise ValueError(f"G method {method!r} cannot compute G here: {why}")
    return method


def row_runs_device(sequence: SequenceLike, weights, backend: str) -> str | None:
    """The device of the method ``auto`` picks when it is not the engine over the frames
    (RASTER_DEVICE, "numpy (row runs)", WORDS_DEVICE); None for the engine (the backend's
    device). The run file's compute_device is this (bench.instruments.world)."""
    name = validate_method("auto", sequence, weights, backend)
    return {"raster": RASTER_DEVICE, "row_runs": RunInnerProducts.device,
            "words": WORDS_DEVICE}.get(name)


def g_cache(sequence: SequenceLike) -> dict:
    """The G cache kept on ``sequence`` itself (an attribute ``_g_cache``, made on first use):
    it lives and goes with the sequence, and a copy (dataclasses.replace) starts empty."""
    return vars(sequence).setdefault("_g_cache", {})
