"""Export the binary patterns as PNG, NPY and ALP_DATA_BINARY_TOPDOWN bytes."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from dmdbench.contracts import geometry as geo
from dmdbench.contracts.files import (
    atomic_path,
    claim_outputs,
    refuse_existing,
    refuse_non_folder,
    write_bytes,
)
from dmdbench.contracts.patterns.moments import PatternSet


def export_patterns(patterns: PatternSet, out_dir: str | Path, *,
                    force: bool = False) -> list[Path]:
    """Write ``S1.png`` …, ``patterns.npy`` (P, 768, 1024) uint8 0/1 and ``patterns.alp.bin``
    (P × 768 × 128 bytes, ALP_DATA_BINARY_TOPDOWN, ready for AlpSeqPut). Returns the paths."""
    import matplotlib.image

    out = Path(out_dir)
    refuse_non_folder(out)
    targets = [out / f"{name}.png" for name in patterns.names]
    targets += [out / "patterns.npy", out / "patterns.alp.bin"]
    refuse_existing(targets, force)
    with claim_outputs(targets, force):
        for pattern, path in zip(patterns.binary, targets, strict=False):
            with atomic_path(path, force) as tmp:
                matplotlib.image.imsave(tmp, pattern * np.uint8(255), cmap="gray", vmin=0,
                                        vmax=255, format="png")
        with atomic_path(targets[-2], force) as tmp, open(tmp, "xb") as fh:
            np.save(fh, patterns.binary)
        write_bytes(targets[-1], geo.pack_binary(patterns.binary).tobytes(), force)
    return targets
