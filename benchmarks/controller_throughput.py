"""Benchmark the firmware controller on emulated hardware: centroids processed per second.

    python benchmarks/controller_throughput.py --json [--triples 120000] [--repeat 3]
                                               [--block-samples 4096] [--sample-period-ns 0]

The scene: the first 10 frames of the static-disk preset, each shown long enough that the run
holds ``--triples`` passes of 45 µs patterns (a long static sequence; the emulator computes it
once per run when both DMDs start, which is not firmware time and is reported apart as
emulator_s). The controller runs it on ``open_hardware("emulated://")`` exactly as
``dmdbench run`` does, writing a run file (SWMR, flushed and fsynced per block) in a temp dir.

Timed per run with the controller's own stage counters (time.perf_counter_ns):

- fetch: ``detector.fetch`` and the push into the sample ring (emulated: a copy);
- segmentation: markers → slots → S1-aligned triples (rings, resync bookkeeping);
- dsp: centroids, streaming median, truth windows;
- run_file: ``RunWriter.append`` per block (the on_block callback, none here);
- firmware = segmentation + dsp + run_file (what the controller adds to the acquisition).

Each rate is triples / stage seconds, the median over ``--repeat`` runs. Block latency is from
the start of a block's fetch to the end of its write, median and p99 over every block of every
run, in µs. ratio_to_7407_hz = firmware rate / 7407 (the 45 µs tracker's centroid rate); the
issue's target is >= 10.

What it timed is checked (``checks`` in the JSON; exit status 1 and a line on stderr naming
each failed check): every run holds exactly the whole passes the scene's duration gives
(duration // (3 × 45 µs)), 3 slots of samples per pass, no resync and no discarded triple;
its run file reads back complete with one row per pass, every centroid valid and equal to the
static disk's centroid computed directly (N·G2/G1 of the numpy inner products of its frame).
The speed target is reported (meets_target), not checked: it depends on the machine.
Quick check: ``--triples 2000 --repeat 1``.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from dmdbench.bench.compute import InnerProducts  # noqa: E402
from dmdbench.contracts.patterns import moment_patterns  # noqa: E402
from dmdbench.controller.firmware import Controller  # noqa: E402
from dmdbench.controller.run_file import RunWriter, read_run  # noqa: E402
from dmdbench.controller.settings import RunSettings
from dmdbench.sequences.sequence_file import Sequence  # noqa: E402

from dmdbench import progress  # noqa: E402
from dmdbench.hardware import open_hardware  # noqa: E402
from dmdbench.workflows.selftest import known_scene  # noqa: E402

PATTERN_PERIOD_NS = 45_000
TRACKER_HZ = 1e9 / (3 * PATTERN_PERIOD_NS)  # 7407 centroids/s
SCENE_FRAMES = 10


def long_static_sequence(triples: int) -> Sequence:
    """SCENE_FRAMES static-disk frames whose total duration holds ``triples`` whole passes."""
    base = known_scene(SCENE_FRAMES)
    duration_ns = (triples + 1) * 3 * PATTERN_PERIOD_NS
    period = -(-duration_ns // SCENE_FRAMES)
    return Sequence(base.frames, base.packing, int(period), base.truth_centroid_grid, base.bbox,
                    base.scene, f"static-disk[:{SCENE_FRAMES}] x {period} ns")


def one_run(sequence, patterns, out: Path, block_samples: int, sample_period_ns: int) -> dict:
    """One controller run with a run file; the controller's report as plain numbers."""
    hw = open_hardware("emulated://")
    controller = Controller(hw, block_samples=block_samples, sample_ring=4 * block_samples + 64,
                            slot_ring=4 * block_samples + 64)
    config = controller.configure(sequence, patterns, PATTERN_PERIOD_NS,
                                  RunSettings(median=5, sample_period_ns=sample_period_ns))
    controller.arm()
    _, scale = patterns.weights(config.encoding)
    t0 = time.perf_counter()
    with RunWriter(out, config_toml="[benchmark]\n", patterns_binary=patterns.binary,
                   patterns_scale=scale, force=True) as writer:
        report = controller.run(writer)
    wall = time.perf_counter() - t0
    stage_s = {k: v / 1e9 for k, v in report.stage_ns.items()}
    run = read_run(out, load_patterns=False)
    return {"triples": report.centroids, "blocks": report.blocks, "samples": report.samples,
            "resyncs": report.stats["resyncs"],
            "discarded_triples": report.stats["discarded_triples"], "status": run.status,
            "file_rows": len(run.valid), "file_slots": len(run.intensities),
            "file_valid": int(run.valid.sum()), "centroids": run.centroid,
            "wall_s": wall, "stage_s": stage_s, "latency_ns": list(report.block_latency_ns)}


def check_runs(runs: list[dict], sequence, patterns, sample_period_ns: int) -> list[str]:
    """What must hold of every run (module docstring); the failures, as sentences."""
    passes = sequence.duration_ns // (3 * PATTERN_PERIOD_NS)
    per_slot = 1 if sample_period_ns == 0 else PATTERN_PERIOD_NS // sample_period_ns
    g = InnerProducts(patterns.binary, backend="numpy")(sequence.frames[:1], sequence.packing)
    expected_xy = patterns.binary_scale[1:] * g[0, 1:] / (patterns.binary_scale[0] * g[0, 0])
    failures = []
    for i, r in enumerate(runs):
        def fail(what, got, want, i=i):
            failures.append(f"run {i}: {what} is {got}, expected {want}")

        if r["triples"] != passes:
            fail("triples", r["triples"], passes)
        if r["samples"] != 3 * passes * per_slot:
            fail("samples", r["samples"], 3 * passes * per_slot)
        if r["resyncs"] or r["discarded_triples"]:
            fail("resyncs, discarded triples", (r["resyncs"], r["discarded_triples"]), (0, 0))
        if r["status"] != "complete":
            fail("run-file status", r["status"], "complete")
        if (r["file_rows"], r["file_slots"], r["file_valid"]) != (passes, 3 * passes, passes):
            fail("run-file rows, slots, valid", (r["file_rows"], r["file_slots"],
                                                 r["file_valid"]), (passes, 3 * passes, passes))
        if len(r["centroids"]) and not np.allclose(r["centroids"], expected_xy, rtol=0,
                                                   atol=1e-9):
            worst = float(np.abs(r["centroids"] - expected_xy).max())
            fail("the largest centroid error (px)", worst, "< 1e-9")
    return failures


def summarise(runs: list[dict], args) -> dict:
    """Median rates over the runs, latency percentiles over every block."""
    triples = runs[0]["triples"]

    def rate(*stages):
        return statistics.median(triples / sum(r["stage_s"][s] for s in stages) for r in runs)

    firmware = rate("segment", "dsp", "write")
    latency = np.concatenate([r["latency_ns"] for r in runs]) / 1e3
    firmware_s = [sum(r["stage_s"][s] for s in ("fetch", "segment", "dsp", "write"))
                  for r in runs]
    return {
        "hardware": "emulated://", "pattern_period_ns": PATTERN_PERIOD_NS,
        "detector_sample_period_ns": args.sample_period_ns, "triples": triples,
        "samples": runs[0]["samples"], "blocks": runs[0]["blocks"],
        "block_samples": args.block_samples, "repeat": len(runs),
        "resyncs": runs[0]["resyncs"],
        "centroids_per_s": {"firmware": firmware, "segmentation": rate("segment"),
                            "dsp": rate("dsp"), "run_file": rate("write"),
                            "fetch": rate("fetch"),
                            "end_to_end": rate("fetch", "segment", "dsp", "write")},
        "block_latency_us": {"median": float(np.median(latency)),
                             "p99": float(np.percentile(latency, 99)),
                             "max": float(latency.max())},
        "ratio_to_7407_hz": firmware / TRACKER_HZ,
        "target_ratio": 10.0, "meets_target": firmware / TRACKER_HZ >= 10.0,
        "emulator_s": statistics.median(r["wall_s"] - f for r, f in zip(runs, firmware_s,
                                                                          strict=True)),
        "wall_s": statistics.median(r["wall_s"] for r in runs),
    }


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true", help="print JSON (default: a summary)")
    parser.add_argument("--triples", type=int, default=120_000)
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--block-samples", type=int, default=4096)
    parser.add_argument("--sample-period-ns", type=int, default=0,
                        help="detector sampling (0: one integrated sample per slot)")
    args = parser.parse_args(argv)
    sequence, patterns = long_static_sequence(args.triples), moment_patterns()
    with (tempfile.TemporaryDirectory(prefix="dmdbench-bench-") as tmp,
          progress.bar(args.repeat, "controller_throughput", "run") as bar):
        runs = []
        for i in range(args.repeat):
            runs.append(one_run(sequence, patterns, Path(tmp) / f"run{i}.h5", args.block_samples,
                                args.sample_period_ns))
            bar.update(1)
    result = summarise(runs, args)
    failures = check_runs(runs, sequence, patterns, args.sample_period_ns)
    result["checks"] = {"passed": not failures, "failures": failures}
    if args.json:
        print(json.dumps(result, indent=2))
    else:
        c = result["centroids_per_s"]
        print(f"{result['triples']} triples in {result['blocks']} blocks: firmware "
              f"{c['firmware']:.0f} centroids/s = {result['ratio_to_7407_hz']:.1f} x 7407 Hz "
              f"(segmentation {c['segmentation']:.0f}/s, dsp {c['dsp']:.0f}/s, run file "
              f"{c['run_file']:.0f}/s); block latency median "
              f"{result['block_latency_us']['median']:.0f} µs, p99 "
              f"{result['block_latency_us']['p99']:.0f} µs")
    for failure in failures:
        print(f"controller_throughput: FAILED: {failure}", file=sys.stderr)
    return 1 if failures else 0


if __name__ == "__main__":
    raise SystemExit(main())
