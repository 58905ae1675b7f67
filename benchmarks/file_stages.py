"""Where a plain h5py file's run spends its time (issue 26): the stages before the run itself.

    python benchmarks/file_stages.py --json [--frames 66600] [--repeat 3] [--keep DIR]

The file is benchmarks/scale.py's ``h5py1`` case (``--scene circle``: a disk on a slow circle,
one gzip chunk a frame, written with plain h5py). In one process, each stage ``--repeat``
times (medians of wall and CPU time, which counts every thread):

- ``inflate``: every chunk's stored bytes inflated by zlib-ng alone (the floor of any reading
  pass: h5py's ``read_direct_chunk`` reads them first, untimed);
- ``read``: ``load_sequence``, the one reading pass (inflate, lit words, sums and the crops'
  keys; shared with worker processes from 16 384 frames: their CPU is ``children_cpu_s``);
- ``distinct_crops``: ``sequences.measure.distinct_lit_crops``, the resolution check's crops
  (merged from the pass's keys, a crop cut once per distinct key);
- ``resolution``: ``controller.plausibility``'s measure of those crops (dithered S2 and S3).

``dmdbench run`` on the same file (imports, these stages, the run, the run file) is timed by
benchmarks/scale.py's ``h5py1-N`` case; the difference is the rest. The 1-minute load average
is reported: on a shared machine wall times count other people's work.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import sys
import tempfile
import time
from pathlib import Path

BENCHMARKS = Path(__file__).resolve().parent
sys.path.insert(0, str(BENCHMARKS))

import scale  # noqa: E402  (benchmarks/scale.py: the scene and the plain writer)


def _children_cpu() -> float:
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def _timed(call, repeat: int) -> tuple[dict, object]:
    """Medians of wall, CPU and worker processes' CPU seconds of ``call()`` over ``repeat``
    runs, and its last value."""
    walls, cpus, children, value = [], [], [], None
    for _ in range(repeat):
        w, c, k = time.perf_counter(), time.process_time(), _children_cpu()
        value = call()
        walls.append(time.perf_counter() - w)
        cpus.append(time.process_time() - c)
        children.append(_children_cpu() - k)
    return {"wall_s": round(statistics.median(walls), 3),
            "cpu_s": round(statistics.median(cpus), 3),
            "children_cpu_s": round(statistics.median(children), 3)}, value


def _inflate_all(path: Path):
    """Every chunk's stored bytes (read untimed) and a function inflating them all."""
    import h5py
    from zlib_ng import zlib_ng

    with h5py.File(path, "r") as f:
        ds = f["frames"]
        size = int(ds.chunks[0]) * ds.shape[1] * ds.shape[2]
        raw = [ds.id.read_direct_chunk((k, 0, 0))[1] for k in range(0, ds.shape[0],
                                                                     ds.chunks[0])]

    def inflate() -> None:
        for r in raw:  # each output dropped at once: 66 600 frames are 6.5 GB inflated
            zlib_ng.decompress(r, bufsize=size)

    return len(raw), inflate


def measure_stages(path: Path, repeat: int) -> dict:
    from dmdbench.contracts.patterns.strategies import centroid_dither_errors
    from dmdbench.controller import plausibility
    from dmdbench.sequences import measure
    from dmdbench.sequences.sequence_file import load_sequence

    chunks, inflate = _inflate_all(path)
    out = {"chunks": chunks}
    out["inflate"], _ = _timed(inflate, repeat)
    out["read"], seq = _timed(lambda: load_sequence(path), repeat)
    out["distinct_crops"], (index, crops) = _timed(
        lambda: measure.distinct_lit_crops(seq.frames, seq.packing, seq.bbox), repeat)
    prefix = plausibility.error_prefix(centroid_dither_errors("dithered"))
    out["resolution"], values = _timed(lambda: plausibility._crop_resolutions(
        crops, plausibility.PlacedErrors(prefix)), repeat)
    out["frames"], out["distinct"] = len(seq), len(crops)
    out["resolution_max_px"] = [round(float(v), 4) for v in values.max(axis=0)]
    return out


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--frames", type=int, default=66_600)
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--keep", type=Path, help="write the file here (kept), not in a temp")
    parser.add_argument("--json", action="store_true", help="print JSON (the default too)")
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        folder = args.keep or Path(tmp)
        folder.mkdir(parents=True, exist_ok=True)
        path = folder / f"circle-h5py1-{args.frames}.h5"
        if not path.exists():
            scale._write_plain(scale._scene_file(args.frames, folder, "circle"), path,
                               **scale.PLAIN["h5py1"])
        report = {"file": str(path), "load_1min": round(os.getloadavg()[0], 2),
                  **measure_stages(path, args.repeat)}
    print(json.dumps(report, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
