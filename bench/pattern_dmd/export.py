"""Export the binary patterns as PNG, NPY and ALP_DATA_BINARY_TOPDOWN bytes."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from contracts import geometry as geo
from contracts.patterns.moments import PatternSet


def export_patterns(patterns: PatternSet, out_dir: str | Path, *,
                    force: bool = False) -> list[Path]:
    """Write ``S1.png`` …, ``patterns.npy`` (P, 768, 1024) uint8 0/1 and ``patterns.alp.bin``
    (P × 768 × 128 bytes, ALP_DATA_BINARY_TOPDOWN, ready for AlpSeqPut). Returns the paths."""
    import matplotlib.image

    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise FileExistsError(f"{out} exists and is not a folder: give -o a folder")
    out.mkdir(parents=True, exist_ok=True)
    targets = [out / f"{name}.png" for name in patterns.names]
    targets += [out / "patterns.npy", out / "patterns.alp.bin"]
    existing = [str(p) for p in targets if p.exists()]
    if existing and not force:
        raise FileExistsError(f"{', '.join(existing)} exist; pass --force to overwrite")
    for pattern, path in zip(patterns.binary, targets, strict=False):
        _atomic(path, lambda fh, p=pattern: matplotlib.image.imsave(
            fh, p * np.uint8(255), cmap="gray", vmin=0, vmax=255, format="png"))
    _atomic(targets[-2], lambda fh: np.save(fh, patterns.binary))
    _atomic(targets[-1], lambda fh: fh.write(geo.pack_binary(patterns.binary).tobytes()))
    return targets


def _atomic(path: Path, write) -> None:
    tmp = path.with_name(path.name + ".part")
    with open(tmp, "wb") as fh:
        write(fh)
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)
