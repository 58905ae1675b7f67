"""Benchmark G[k, p] = <frame k, pattern p> on full DMD frames: OpenCL vs numpy vs a memory copy.

    python benchmarks/inner_products.py --json [--quick] [--frames 1609] [--grey-frames 400]
                                        [--naive-frames 96] [--repeat 5]

Data: ``--frames`` random binary 768 x 1024 frames, packed ALP TOPDOWN (128 bytes a row), and
``--grey-frames`` random 8-bit frames, against 3 random binary patterns.

Timed, each the median of ``--repeat`` rounds in this one process. A round runs every
contender once in turn (opencl, each numpy variant, the naive numpy, the copy), so that a slow
spell of the shared machine hits them alike; an untimed PAUSE_S ends each round.

- opencl: one ``InnerProducts(patterns)(frames, packing)`` call on host frames, everything
  included (zero-copy wrapping or transfer, kernels, result read-back); the kernel-only time
  comes from the profiling events. Program build and first-launch compilation are timed once,
  apart (build_s, warmup_s).
- numpy_best: the fastest of the exact numpy variants a competent user would write (each
  timed and reported under ``numpy_variants_us_per_frame``):
  binary: ``np.bitwise_count`` of uint64 views of the packed frames ANDed with the packed
  pattern planes, summed: over the whole array at once (``bitwise_count``), in chunks of 4
  frames into preallocated buffers (``bitwise_count_chunked``), in chunks of 2 frames with all
  patterns broadcast and uint32 sums (``bitwise_count_u32``, exact: 64 bits a word), and the
  latter over one thread per core (``bitwise_count_threads``; numpy releases the GIL);
  uint8: the frames ANDed with 0/0xFF pattern masks and summed in uint32 (exact: 255 * H * W
  < 2^32), in chunks of 2 frames (``masked_sum``) and over one thread per core
  (``masked_sum_threads``).
- numpy (naive): float64 per chunk of 32 frames, ``np.unpackbits(...).astype(float64)``
  (binary) or ``.astype(float64)`` (8-bit), then ``np.tensordot`` with float64 patterns; on the
  first ``--naive-frames`` frames only (it is ~500x slower), reported per frame.
- copy: ``np.copyto`` of the same frame bytes into a preallocated, already written array.

gbps = frame bytes / opencl time; fraction_of_copy = copy time / opencl time (the same bytes);
speedup_vs_numpy_best and speedup_vs_numpy (naive) are time ratios of medians.

Exactness (``exact_match``): every OpenCL and numpy-variant result of every round equals the
plain ``bitwise_count`` (binary) or ``masked_sum`` (uint8) result, which equals the naive float64
one on its frames; and ``hard_cases_exact``: all-ones frames (0xFF, 255) at full size against the
patterns and against all-ones planes give the closed-form sums (the patterns' set bits, 255 x
those, H * W). The script exits with status 1, naming the case on stderr, when any is wrong.
``--quick`` (200 binary, 40 grey, 32 naive frames, 3 rounds) takes a few seconds.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from dmdbench.bench.compute import InnerProducts  # noqa: E402
from dmdbench.contracts.geometry import DMD_COLS, DMD_ROWS, ROW_BYTES  # noqa: E402

from dmdbench import progress  # noqa: E402

NUMPY_CHUNK = 32
PAUSE_S = 0.5
"""Pause (untimed) after each round: OpenBLAS's threads spin for a while after a BLAS call and
on a 2-core machine would take a core from the next OpenCL run."""
N_PATTERNS = 3
THREADS = os.cpu_count() or 1
QUICK = {"frames": 200, "grey_frames": 40, "naive_frames": 32, "repeat": 3}


def timed(fn):
    """(seconds, result) of one call of ``fn``."""
    t0 = time.perf_counter()
    result = fn()
    return time.perf_counter() - t0, result


def naive_numpy(frames: np.ndarray, packing: str, patterns_f64: np.ndarray) -> np.ndarray:
    """G in float64 the way a numpy user would first write it, 32 frames at a time."""
    out = np.empty((len(frames), len(patterns_f64)))
    for k in range(0, len(frames), NUMPY_CHUNK):
        chunk = frames[k : k + NUMPY_CHUNK]
        if packing == "alp_binary_topdown":
            x = np.unpackbits(chunk, axis=-1).astype(np.float64)
        else:
            x = chunk.astype(np.float64)
        out[k : k + len(chunk)] = np.tensordot(x, patterns_f64, axes=([1, 2], [1, 2]))
    return out


# -- the strong numpy variants: binary frames (uint64 words) -------------------------------------


def words(a: np.ndarray) -> np.ndarray:
    """(n, H, 128) packed bytes as (n, H * 16) uint64 words (a view)."""
    return a.reshape(len(a), -1).view(np.uint64)


def bitwise_count(fw: np.ndarray, pw: np.ndarray) -> np.ndarray:
    """One line per pattern over the whole array."""
    return np.stack([np.bitwise_count(fw & p).sum(axis=1, dtype=np.int64) for p in pw], axis=1)


def bitwise_count_chunked(fw: np.ndarray, pw: np.ndarray, chunk: int = 4) -> np.ndarray:
    """Chunks of frames small enough for the cache, into buffers made once."""
    out = np.empty((len(fw), len(pw)), dtype=np.int64)
    tmp = np.empty((chunk, fw.shape[1]), dtype=np.uint64)
    counts = np.empty((chunk, fw.shape[1]), dtype=np.uint8)
    for k in range(0, len(fw), chunk):
        c = fw[k : k + chunk]
        n = len(c)
        for p, plane in enumerate(pw):
            np.bitwise_and(c, plane, out=tmp[:n])
            np.bitwise_count(tmp[:n], out=counts[:n])
            out[k : k + n, p] = counts[:n].sum(axis=1, dtype=np.int64)
    return out


def bitwise_count_u32(fw: np.ndarray, pw: np.ndarray, out=None, lo: int = 0, hi=None,
                      chunk: int = 2) -> np.ndarray:
    """All patterns at once by broadcasting, uint32 sums (exact: at most 64 bits a word)."""
    assert 64 * fw.shape[1] < 2**32
    hi = len(fw) if hi is None else hi
    out = np.empty((len(fw), len(pw)), dtype=np.int64) if out is None else out
    tmp = np.empty((chunk, len(pw), fw.shape[1]), dtype=np.uint64)
    counts = np.empty(tmp.shape, dtype=np.uint8)
    for k in range(lo, hi, chunk):
        c = fw[k : min(k + chunk, hi)]
        n = len(c)
        np.bitwise_and(c[:, None], pw, out=tmp[:n])
        np.bitwise_count(tmp[:n], out=counts[:n])
        out[k : k + n] = np.add.reduce(counts[:n], axis=2, dtype=np.uint32)
    return out


# -- uint8 frames --------------------------------------------------------------------------------


def masked_sum(frames: np.ndarray, masks: np.ndarray, out=None, lo: int = 0, hi=None,
               chunk: int = 2) -> np.ndarray:
    """frames AND 0/0xFF masks, uint32 sums (exact: 255 * H * W < 2^32)."""
    flat, m = frames.reshape(len(frames), -1), masks.reshape(len(masks), -1)
    assert 255 * flat.shape[1] < 2**32
    hi = len(frames) if hi is None else hi
    out = np.empty((len(frames), len(masks)), dtype=np.int64) if out is None else out
    tmp = np.empty((chunk, len(m), flat.shape[1]), dtype=np.uint8)
    for k in range(lo, hi, chunk):
        c = flat[k : min(k + chunk, hi)]
        n = len(c)
        np.bitwise_and(c[:, None], m, out=tmp[:n])
        out[k : k + n] = np.add.reduce(tmp[:n], axis=2, dtype=np.uint32)
    return out


def threaded(fn, n_frames: int, n_pat: int, pool: ThreadPoolExecutor) -> np.ndarray:
    """``fn(out=..., lo=..., hi=...)`` over 4 slices per thread (numpy releases the GIL)."""
    out = np.empty((n_frames, n_pat), dtype=np.int64)
    edges = np.linspace(0, n_frames, 4 * THREADS + 1).astype(int)
    list(pool.map(lambda i: fn(out=out, lo=edges[i], hi=edges[i + 1]), range(len(edges) - 1)))
    return out


def variants(packing: str, frames: np.ndarray, patterns: np.ndarray, pool) -> dict:
    """name -> a call giving the exact int64 G (F, P): the strong numpy contenders."""
    if packing == "alp_binary_topdown":
        fw, pw = words(frames), words(np.packbits(patterns, axis=-1))
        return {
            "bitwise_count": lambda: bitwise_count(fw, pw),
            "bitwise_count_chunked": lambda: bitwise_count_chunked(fw, pw),
            "bitwise_count_u32": lambda: bitwise_count_u32(fw, pw),
            "bitwise_count_threads": lambda: threaded(
                lambda **kw: bitwise_count_u32(fw, pw, **kw), len(fw), len(pw), pool),
        }
    masks = (patterns * np.uint8(255)).astype(np.uint8)
    return {
        "masked_sum": lambda: masked_sum(frames, masks),
        "masked_sum_threads": lambda: threaded(
            lambda **kw: masked_sum(frames, masks, **kw), len(frames), len(masks), pool),
    }


def bench_case(engine, frames, packing: str, patterns, repeat: int, naive_frames: int,
               pool, advance) -> dict:
    """All numbers of one frame packing: medians over ``repeat`` interleaved rounds."""
    n, nbytes = len(frames), frames.nbytes
    patterns_f64 = patterns.astype(np.float64)
    contenders = variants(packing, frames, patterns, pool)
    reference_name = next(iter(contenders))
    reference = contenders[reference_name]()
    naive_part = frames[: min(n, naive_frames)]
    naive = naive_numpy(naive_part, packing, patterns_f64)
    ok = np.array_equal(naive, reference[: len(naive_part)].astype(np.float64))
    engine(frames[: min(n, 8)], packing)
    dst = np.empty_like(frames)
    np.copyto(dst, frames)  # its pages are written once before any timing
    runs = {key: [] for key in ("opencl", "kernel", "upload", "naive", "copy", *contenders)}
    for _ in range(repeat):
        wall, g = timed(lambda: engine(frames, packing))
        ok &= bool(np.array_equal(g, reference))
        runs["opencl"].append(wall)
        runs["kernel"].append(engine.last_timings["kernel_s"])
        runs["upload"].append(engine.last_timings["upload_s"])
        for name, fn in contenders.items():
            seconds, g = timed(fn)
            ok &= bool(np.array_equal(g, reference))
            runs[name].append(seconds)
        runs["naive"].append(timed(lambda: naive_numpy(naive_part, packing, patterns_f64))[0])
        runs["copy"].append(timed(lambda: np.copyto(dst, frames))[0])
        advance(1)
        time.sleep(PAUSE_S)
    med = {key: statistics.median(values) for key, values in runs.items()}
    per_frame = {name: med[name] / n * 1e6 for name in contenders}
    best = min(per_frame, key=per_frame.get)
    opencl_us, naive_us = med["opencl"] / n * 1e6, med["naive"] / len(naive_part) * 1e6
    gbps, copy_gbps = nbytes / med["opencl"] / 1e9, nbytes / med["copy"] / 1e9
    return {
        "frames": n,
        "frame_bytes": nbytes // n,
        "opencl_us_per_frame": opencl_us,
        "numpy_best_us_per_frame": per_frame[best],
        "numpy_best": best,
        "speedup_vs_numpy_best": per_frame[best] / opencl_us,
        "numpy_us_per_frame": naive_us,
        "numpy_frames": len(naive_part),
        "speedup_vs_numpy": naive_us / opencl_us,
        "gbps": gbps,
        "copy_gbps": copy_gbps,
        "fraction_of_copy": med["copy"] / med["opencl"],
        "exact_match": ok,
        "numpy_variants_us_per_frame": per_frame,
        "opencl_kernel_us_per_frame": med["kernel"] / n * 1e6,
        "kernel_gbps": nbytes / med["kernel"] / 1e9,
        "upload_s": med["upload"],
        "copy_us_per_frame": med["copy"] / n * 1e6,
        "opencl_us_per_frame_best": min(runs["opencl"]) / n * 1e6,
        "numpy_best_us_per_frame_best": min(runs[best]) / n * 1e6,
    }


def hard_cases(engine, patterns: np.ndarray) -> bool:
    """All-ones full-size frames against the patterns and all-ones planes: closed forms."""
    lit = patterns.reshape(len(patterns), -1).sum(axis=1, dtype=np.int64)
    packed = np.full((3, DMD_ROWS, ROW_BYTES), 0xFF, dtype=np.uint8)
    grey = np.full((2, DMD_ROWS, DMD_COLS), 255, dtype=np.uint8)
    ones = InnerProducts(np.ones((2, DMD_ROWS, DMD_COLS), dtype=np.uint8))
    return bool(np.array_equal(engine(packed, "alp_binary_topdown"), np.tile(lit, (3, 1)))
                and np.array_equal(engine(grey, "uint8"), np.tile(255 * lit, (2, 1)))
                and (ones(packed, "alp_binary_topdown") == DMD_ROWS * DMD_COLS).all()
                and (ones(grey, "uint8") == 255 * DMD_ROWS * DMD_COLS).all())


def run(n_binary: int, n_grey: int, repeat: int, seed: int, naive_frames: int) -> dict:
    rng = np.random.default_rng(seed)
    patterns = rng.integers(0, 2, (N_PATTERNS, DMD_ROWS, DMD_COLS), dtype=np.uint8)
    t0 = time.perf_counter()
    engine = InnerProducts(patterns)
    build_s = time.perf_counter() - t0
    report = {
        "device": engine.device,
        "frames": n_binary,
        "grey_frames": n_grey,
        "patterns": N_PATTERNS,
        "repeat": repeat,
        "threads": THREADS,
        "build_s": build_s,
        "zero_copy": engine.info["zero_copy"],
        "timed": {
            "opencl": "InnerProducts(patterns)(frames, packing): transfer or zero-copy wrap, "
            "kernels, read-back (kernel-only from profiling events)",
            "numpy_best": "the fastest exact numpy variant (numpy_variants_us_per_frame): "
            "bitwise_count of uint64 words AND packed planes (binary), frames AND 0/0xFF "
            "masks (uint8); whole-array, chunked, uint32 sums, one thread per core",
            "numpy": "naive, per 32 frames: unpackbits/astype to float64 + np.tensordot with "
            "float64 patterns, on the first numpy_frames frames",
            "copy": "np.copyto of the frame bytes into a preallocated array",
        },
    }
    binary = rng.integers(0, 256, (n_binary, DMD_ROWS, ROW_BYTES), dtype=np.uint8)
    t0 = time.perf_counter()
    engine(binary[:1], "alp_binary_topdown")
    report["warmup_s"] = time.perf_counter() - t0
    report["hard_cases_exact"] = hard_cases(engine, patterns)
    with ThreadPoolExecutor(THREADS) as pool, progress.bar(2 * repeat, "inner_products",
                                                           "round") as bar:
        report["binary"] = bench_case(engine, binary, "alp_binary_topdown", patterns, repeat,
                                      naive_frames, pool, bar.update)
        del binary
        grey = rng.integers(0, 256, (n_grey, DMD_ROWS, DMD_COLS), dtype=np.uint8)
        report["uint8"] = bench_case(engine, grey, "uint8", patterns, repeat, naive_frames,
                                     pool, bar.update)
    return report


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true", help="print the report as JSON")
    parser.add_argument("--quick", action="store_true",
                        help="a few seconds: " + ", ".join(f"{k} {v}" for k, v in QUICK.items()))
    parser.add_argument("--frames", type=int, default=1609, help="binary frames (default 1609)")
    parser.add_argument("--grey-frames", type=int, default=400, help="8-bit frames (default 400)")
    parser.add_argument("--naive-frames", type=int, default=96,
                        help="frames the naive float64 numpy runs on (default 96)")
    parser.add_argument("--repeat", type=int, default=5, help="rounds per median (default 5)")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    if args.quick:
        for key, value in QUICK.items():
            setattr(args, key, value)
    if min(args.frames, args.grey_frames, args.repeat, args.naive_frames) < 1:
        parser.error("--frames, --grey-frames, --naive-frames and --repeat must be >= 1")
    report = run(args.frames, args.grey_frames, args.repeat, args.seed, args.naive_frames)
    if args.json:
        print(json.dumps(report, indent=2))
    else:
        print(f"device: {report['device']}  (zero_copy={report['zero_copy']})")
        for case in ("binary", "uint8"):
            r = report[case]
            print(
                f"{case:7s} {r['frames']} frames: opencl {r['opencl_us_per_frame']:.1f} us/frame "
                f"(kernel {r['opencl_kernel_us_per_frame']:.1f}) = {r['fraction_of_copy']:.2f} "
                f"of copy ({r['copy_us_per_frame']:.1f}); numpy best {r['numpy_best']} "
                f"{r['numpy_best_us_per_frame']:.1f} us/frame: x{r['speedup_vs_numpy_best']:.1f}; "
                f"naive {r['numpy_us_per_frame']:.0f}: x{r['speedup_vs_numpy']:.0f}; "
                f"exact={r['exact_match']}"
            )
        print(f"hard cases (all-ones full frames) exact={report['hard_cases_exact']}")
    failed = [case for case in ("binary", "uint8") if not report[case]["exact_match"]]
    failed += [] if report["hard_cases_exact"] else ["hard_cases"]
    for case in failed:
        print(f"inner_products: FAILED: {case}: an OpenCL or numpy G differs from the reference",
              file=sys.stderr)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
