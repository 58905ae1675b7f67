"""Dark references: what the bench reads with DMD 1 dark, the background a controller subtracts.

With DMD 1 showing nothing (every mirror off), each slot still collects the ambient light, the
dark counts and DMD 1's off-state leakage through pattern p, c₁·f_max·Σ p̃ (bench.effects.
contrast). Its mean per pattern, B_p, is the ``background`` of controller.dsp.triple_centroids:

    x = a₂·(I₂ − B₂) / (a₁·(I₁ − B₁))

removes the bias of all three exactly (in the mean), leaving DMD 2's leakage (a (1 − c₂) gain
and a c₂·N offset) and the noise.
"""

from __future__ import annotations

import numpy as np

from contracts.timeline import Clock


def dark_sequence(sequence):
    """A copy of ``sequence`` with every frame dark (one shared zero frame, read-only)."""
    from sequences import Sequence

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
    from bench.emulator import EmulatedBench

    bench = EmulatedBench(dark_sequence(sequence), weights, backend=backend, config=config)
    acq = bench.acquire(pattern_clock, rng)
    values = acq.intensities if transform is None else transform(acq.intensities, acq.schedule)
    return np.asarray(values).reshape(-1, bench.pattern_count).mean(axis=0)
