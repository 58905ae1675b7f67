"""A sequence file as another tool writes it with plain h5py: the three root attributes,
/frames with the options given (chunks, compression, filters) and its packing, nothing else
(no /bbox, no /truth: dmdbench measures them)."""

from __future__ import annotations

import h5py
import numpy as np


def write_plain(path, frames, packing: str, frame_period_ns: int, **dataset_options):
    """``frames`` (F, 768, W) uint8 written to ``path`` as plain h5py writes them; ``path``."""
    with h5py.File(path, "w") as f:
        f.attrs["format"], f.attrs["format_version"] = "dmdbench.sequence", 1
        f.attrs["frame_period_ns"] = frame_period_ns
        ds = f.create_dataset("frames", data=np.asarray(frames), **dataset_options)
        ds.attrs["packing"] = packing
    return path
