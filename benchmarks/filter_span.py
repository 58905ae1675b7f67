"""Which median filter suits both pattern times: the tracking error (a) of 45 µs and 166 µs
runs, raw and filtered over several spans of time, on a noise-free and on noisy benches, on
fig5 and on a held-out sequence (tests/scenes.held_out_ellipse). Every figure comes through
the controller (``run_with_controller`` with ``median_us``), seeds 0..S-1 on the noisy benches.

    python benchmarks/filter_span.py --json            # run from the repository root

Exits 1 when a run's raw figure disagrees with its unfiltered one (span 0), which would mean
the filter is not what the run file says it is.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

SPANS_US = (0.0, 405.0, 675.0, 1000.0, 1500.0)
TIMES_US = (45.0, 166.0)


def benches():
    """(label, BenchConfig, corrections, noisy) of the benches measured."""
    from dmdbench.bench.config import load_config

    paper = load_config("paper")
    bright = paper.with_changes(light={"flux_pe_per_mirror_us": 0.3},
                                pmt={"gain_e_per_pe": 1e6 / 60})
    both = {"background": "measure", "deconvolve_tau_us": "auto"}  # RunSettings keywords
    return [("ideal", load_config("ideal"), {}, False),
            ("paper Φ×60, bg + deconv", bright, both, True),
            ("paper, bg + deconv", paper, both, True)]


def sequences_measured(frames: int):
    from dmdbench.sequences import load_sequence, parse_scene, render

    from tests.scenes import held_out_ellipse

    return [("fig5", load_sequence("fig5")),
            ("held-out ellipse", render(parse_scene(held_out_ellipse(frames))))]


def measure(seeds: int, frames: int) -> list[dict]:
    from dmdbench.controller.settings import RunSettings

    from dmdbench.workflows.run import run_with_controller

    rows = []
    for seq_name, seq in sequences_measured(frames):
        for label, cfg, corr, noisy in benches():
            for t in TIMES_US:
                for span in SPANS_US:
                    values, raws = [], []
                    for seed in range(seeds if noisy else 1):
                        r = run_with_controller(
                            seq, t, settings=RunSettings(median_us=span, **corr), config=cfg,
                            seed=seed)
                        values.append(r.errors["rmse_px"]["r"])
                        raws.append(r.errors["rmse_raw_px"]["r"])
                        if span == 0 and values[-1] != raws[-1]:
                            raise SystemExit(f"{seq_name} {label} {t} µs: span 0 filtered "
                                             f"{values[-1]} != raw {raws[-1]}")
                    rows.append({"sequence": seq_name, "bench": label, "pattern_time_us": t,
                                 "span_us": span, "centroids": r.filter["centroids"],
                                 "rmse_r_mean": statistics.fmean(values),
                                 "rmse_r_std": statistics.stdev(values) if len(values) > 1
                                 else 0.0, "seeds": len(values)})
                    print(f"{seq_name:17s} {label:26s} {t:5g} µs span {span:6g} µs "
                          f"({r.filter['centroids']} c): {rows[-1]['rmse_r_mean']:.3f} ± "
                          f"{rows[-1]['rmse_r_std']:.3f}", file=sys.stderr, flush=True)
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--frames", type=int, default=800, help="frames of the held-out sequence")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    rows = measure(args.seeds, args.frames)
    print(json.dumps(rows, indent=1) if args.json else "\n".join(map(str, rows)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
