"""Benchmark G[k, p] = <frame k, pattern p> on full DMD frames: OpenCL vs numpy vs a memory copy.

    python benchmarks/inner_products.py --json [--frames 1609] [--repeat 5] [--grey-frames N]

Data: ``--frames`` random binary 768 x 1024 frames, packed ALP TOPDOWN (128 bytes a row), and
``--grey-frames`` (default: the same count) random 8-bit frames, against 3 random binary patterns.

Timed, each the median of ``--repeat`` rounds in this one process (a round runs opencl, numpy
and copy in turn; the fastest runs are reported too, as *_best):

- opencl: one ``InnerProducts(patterns)(frames, packing)`` call on host frames, everything
  included (host -> device transfer or zero-copy wrapping, kernels, result read-back); the
  kernel-only time comes from the profiling events. Program build and first-launch compilation
  are timed once, apart (build_s, warmup_s).
- numpy: the naive float64 path, per chunk of 32 frames: ``np.unpackbits(...).astype(float64)``
  (binary) or ``.astype(float64)`` (8-bit), then ``np.tensordot`` with the float64 patterns
  (converted once, not timed).
- copy: ``np.copyto`` of the same frame bytes into a preallocated array (memory bandwidth).

gbps = frame bytes / opencl time; copy_gbps = frame bytes / copy time; exact_match says the
OpenCL int64 result of every round equals the numpy float64 one (exact integers here). The
script exits with status 1, naming the case on stderr, when it does not. Quick check:
``--frames 20 --repeat 1``.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench.compute import InnerProducts  # noqa: E402
from contracts.geometry import DMD_COLS, DMD_ROWS, ROW_BYTES  # noqa: E402

NUMPY_CHUNK = 32
PAUSE_S = 0.5
"""Pause (untimed) after each round: OpenBLAS's threads spin for a while after a BLAS call and
on a 2-core machine would take a core from the next OpenCL run."""
N_PATTERNS = 3


def timed(fn):
    """(seconds, result) of one call of ``fn``."""
    t0 = time.perf_counter()
    result = fn()
    return time.perf_counter() - t0, result


def naive_numpy(frames: np.ndarray, packing: str, patterns_f64: np.ndarray) -> np.ndarray:
    """G in float64 the way a numpy user would write it, unpacking 32 frames at a time."""
    out = np.empty((len(frames), len(patterns_f64)))
    for k in range(0, len(frames), NUMPY_CHUNK):
        chunk = frames[k : k + NUMPY_CHUNK]
        if packing == "alp_binary_topdown":
            x = np.unpackbits(chunk, axis=-1).astype(np.float64)
        else:
            x = chunk.astype(np.float64)
        out[k : k + len(chunk)] = np.tensordot(x, patterns_f64, axes=([1, 2], [1, 2]))
    return out


def bench_case(engine, frames, packing: str, patterns_f64, repeat: int) -> dict:
    """All numbers of one frame packing: medians over ``repeat`` rounds of opencl, numpy, copy.

    The three run in turn within each round, so that a slow spell of a shared machine hits
    them alike rather than all the repeats of one; an untimed PAUSE_S ends each round.
    """
    n, nbytes = len(frames), frames.nbytes
    engine(frames[: min(n, 8)], packing)
    dst = np.empty_like(frames)
    runs = {"opencl": [], "kernel": [], "upload": [], "numpy": [], "copy": []}
    results = []
    for _ in range(repeat):
        wall, g_cl = timed(lambda: engine(frames, packing))
        results.append(g_cl)
        runs["opencl"].append(wall)
        runs["kernel"].append(engine.last_timings["kernel_s"])
        runs["upload"].append(engine.last_timings["upload_s"])
        seconds, g_np = timed(lambda: naive_numpy(frames, packing, patterns_f64))
        runs["numpy"].append(seconds)
        runs["copy"].append(timed(lambda: np.copyto(dst, frames))[0])
        time.sleep(PAUSE_S)
    med = {key: statistics.median(values) for key, values in runs.items()}
    integral = np.array_equal(g_np, np.round(g_np))
    exact = bool(integral and all(np.array_equal(g, g_np.astype(np.int64)) for g in results))
    gbps, copy_gbps = nbytes / med["opencl"] / 1e9, nbytes / med["copy"] / 1e9
    return {
        "frames": n,
        "frame_bytes": nbytes // n,
        "opencl_us_per_frame": med["opencl"] / n * 1e6,
        "numpy_us_per_frame": med["numpy"] / n * 1e6,
        "speedup_vs_numpy": med["numpy"] / med["opencl"],
        "gbps": gbps,
        "copy_gbps": copy_gbps,
        "fraction_of_copy": gbps / copy_gbps,
        "exact_match": exact,
        "opencl_kernel_us_per_frame": med["kernel"] / n * 1e6,
        "kernel_gbps": nbytes / med["kernel"] / 1e9,
        "upload_s": med["upload"],
        "copy_us_per_frame": med["copy"] / n * 1e6,
        "opencl_us_per_frame_best": min(runs["opencl"]) / n * 1e6,
        "numpy_us_per_frame_best": min(runs["numpy"]) / n * 1e6,
    }


def run(n_binary: int, n_grey: int, repeat: int, seed: int) -> dict:
    rng = np.random.default_rng(seed)
    patterns = rng.integers(0, 2, (N_PATTERNS, DMD_ROWS, DMD_COLS), dtype=np.uint8)
    patterns_f64 = patterns.astype(np.float64)
    t0 = time.perf_counter()
    engine = InnerProducts(patterns)
    build_s = time.perf_counter() - t0
    report = {
        "device": engine.device,
        "frames": n_binary,
        "grey_frames": n_grey,
        "patterns": N_PATTERNS,
        "repeat": repeat,
        "build_s": build_s,
        "zero_copy": engine.info["zero_copy"],
        "timed": {
            "opencl": "InnerProducts(patterns)(frames, packing): transfer or zero-copy wrap, "
            "kernels, read-back (kernel-only from profiling events)",
            "numpy": "per 32 frames: unpackbits/astype to float64 + np.tensordot with float64 "
            "patterns",
            "copy": "np.copyto of the frame bytes into a preallocated array",
        },
    }
    binary = rng.integers(0, 256, (n_binary, DMD_ROWS, ROW_BYTES), dtype=np.uint8)
    t0 = time.perf_counter()
    engine(binary[:1], "alp_binary_topdown")
    report["warmup_s"] = time.perf_counter() - t0
    report["binary"] = bench_case(engine, binary, "alp_binary_topdown", patterns_f64, repeat)
    del binary
    grey = rng.integers(0, 256, (n_grey, DMD_ROWS, DMD_COLS), dtype=np.uint8)
    report["uint8"] = bench_case(engine, grey, "uint8", patterns_f64, repeat)
    return report


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true", help="print the report as JSON")
    parser.add_argument("--frames", type=int, default=1609, help="binary frames (default 1609)")
    parser.add_argument(
        "--grey-frames", type=int, default=None, help="8-bit frames (default: --frames)"
    )
    parser.add_argument("--repeat", type=int, default=5, help="runs per median (default 5)")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    n_grey = args.frames if args.grey_frames is None else args.grey_frames
    if min(args.frames, n_grey, args.repeat) < 1:
        parser.error("--frames, --grey-frames and --repeat must be >= 1")
    report = run(args.frames, n_grey, args.repeat, args.seed)
    if args.json:
        print(json.dumps(report, indent=2))
    else:
        print(f"device: {report['device']}  (zero_copy={report['zero_copy']})")
        for case in ("binary", "uint8"):
            r = report[case]
            print(
                f"{case:7s} {r['frames']} frames: opencl {r['opencl_us_per_frame']:.1f} us/frame "
                f"(kernel {r['opencl_kernel_us_per_frame']:.1f}), numpy "
                f"{r['numpy_us_per_frame']:.1f} us/frame, x{r['speedup_vs_numpy']:.1f}, "
                f"{r['gbps']:.2f} GB/s = {r['fraction_of_copy']:.2f} of copy "
                f"({r['copy_gbps']:.2f} GB/s), exact={r['exact_match']}"
            )
    failed = [case for case in ("binary", "uint8") if not report[case]["exact_match"]]
    for case in failed:
        print(f"inner_products: FAILED: {case}: the OpenCL G differs from the numpy one",
              file=sys.stderr)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
