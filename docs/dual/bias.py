"""dual's mean centroid bias over many seeds (docs/strategies.md, dual; issue 27).

One run's mean error over its passes is as noisy as its passes are (fig5 under the paper's
light: ~0.9 px a seed's mean, 804 passes of ~26 px RMSE), so a bias of 0.1 px shows only in
the mean over hundreds of seeds. Each seed is what ``dmdbench compare --strategy dual`` runs:
the dark run, dual's gain calibration (controller.firmware.calibration) and the run, all with
that seed, without ``--background measure``.

    python docs/dual/bias.py --config docs/dual/paper-dual-stray.toml --seeds 400

prints the mean bias (x, y) with its standard error, the calibrated gains' mean and spread and
the standard error the calibration reported; ``--out`` writes one JSON line a seed.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
from dmdbench.bench.config import load_config
from dmdbench.controller.firmware import controller as firmware
from dmdbench.controller.settings import RunSettings
from dmdbench.sequences.sequence_file import load_sequence

from dmdbench.workflows.run import run_with_controller


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--config", default=str(Path(__file__).with_name(
        "paper-dual-stray.toml")))
    parser.add_argument("--sequence", default="fig5")
    parser.add_argument("--pattern-time-us", type=float, default=45.0)
    parser.add_argument("--seeds", type=int, default=100)
    parser.add_argument("--first-seed", type=int, default=0)
    parser.add_argument("--out", default=None, help="JSON lines, one a seed")
    args = parser.parse_args(argv)
    config, sequence = load_config(Path(args.config)), load_sequence(args.sequence)
    calibrations = []
    calibrate = firmware.Controller.calibrate_dual

    def kept(self, *a, **k):  # the calibration each seed's run made, to report it
        cal = calibrate(self, *a, **k)
        calibrations.append(cal)
        return cal

    firmware.Controller.calibrate_dual = kept
    out = open(args.out, "a") if args.out else None
    means, t0 = [], time.perf_counter()
    for seed in range(args.first_seed, args.first_seed + args.seeds):
        r = run_with_controller(sequence, args.pattern_time_us, None, config=config, seed=seed,
                                settings=RunSettings(strategy="dual"))
        xy, truth = np.asarray(r.centroid), np.asarray(r.truth)
        keep = np.asarray(r.valid, bool) & np.isfinite(truth).all(axis=1)
        means.append((xy[keep] - truth[keep]).mean(axis=0))
        if out:
            out.write(json.dumps({"seed": seed, "bias_px": means[-1].tolist(),
                                  "valid": int(keep.sum()), "passes": len(keep),
                                  **calibrations[-1].as_dict()}) + "\n")
            out.flush()
    m = np.array(means)
    g = np.array([c.gain for c in calibrations])
    se = m.std(axis=0, ddof=1) / np.sqrt(len(m)) if len(m) > 1 else np.full(2, np.nan)
    print(f"{config.name}, {args.sequence}, {args.pattern_time_us:g} µs, seeds "
          f"{args.first_seed}-{args.first_seed + len(m) - 1}: mean bias x {m[:, 0].mean():+.3f}"
          f" ± {se[0]:.3f} px, y {m[:, 1].mean():+.3f} ± {se[1]:.3f} px (a seed's spread "
          f"{m.std(axis=0, ddof=1)[0]:.2f}, {m.std(axis=0, ddof=1)[1]:.2f} px)")
    print(f"calibrated gain: mean {g.mean():.5f}, spread {g.std(ddof=1):.5f}, reported "
          f"standard error {np.mean([c.gain_std for c in calibrations]):.5f} "
          f"({calibrations[0].slots} slots a run); {time.perf_counter() - t0:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
