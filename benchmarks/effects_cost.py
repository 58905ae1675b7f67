"""What each effect stage costs on fig5, against the ideal run, in one process.

    python benchmarks/effects_cost.py --json [--repeat 5] [--pattern-time-us 45]
                                      [--backend numpy|opencl] [--config harsh]

Each round builds a fresh copy of the fig5 sequence (so G is computed again, not cached) and:

- ideal: ``EmulatedBench(seq, binary patterns, config="ideal").acquire(clock)``, everything
  included (lit-row inner products, W, ΣW·G, truth) — the reference time;
- ideal_warm: the same acquire again with G cached (what every further pattern clock costs);
- effects: one acquire with ``--config`` (default harsh: every stage planned), each stage's
  ``apply`` timed by wrapping it (calls summed within the round), plus the whole acquire.

Reported per stage: the median over rounds of its wall time (s), its share of the ideal run
(``vs_ideal``), and its calls per round. ``inner_products`` with optics is the float path over
one more pattern (the all-on one of the contrast leakage), hence dearer than the ideal's.

What it timed is checked every round (``checks`` in the JSON; exit status 1 and a line on
stderr per failure): the ideal run, cold and warm, gives the same intensities bit for bit,
exact integers (lit-mirror-ns), one slot per tick of every whole pass (the schedule's slots
back to back, P = 3 per pass); the effects run called exactly the stages its plan lists (each
at least once, no other), its intensities are finite, one per slot of its schedule, whole
passes. Quick check: ``--repeat 1``.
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

from dmdbench.bench.effects.contrast import ContrastLeakage  # noqa: E402
from dmdbench.bench.effects.integration import (  # noqa: E402
    InnerProductStage,
    LitRows,
    TemporalIntegration,
)
from dmdbench.bench.effects.planner import STAGE_ORDER  # noqa: E402
from dmdbench.bench.effects.timing import ClockOffset, TransitionDarkTime, TriggerJitter  # noqa: E402
from dmdbench.bench.emulator import EmulatedBench  # noqa: E402
from dmdbench.bench.optics import AffineMapping, ProjectionBlur  # noqa: E402
from dmdbench.bench.pmt import stages as pmt  # noqa: E402
from dmdbench.contracts.patterns import moment_patterns  # noqa: E402
from dmdbench.contracts.timeline import Clock  # noqa: E402
from dmdbench.sequences import Sequence, load_sequence  # noqa: E402

from dmdbench import progress  # noqa: E402

STAGE_CLASSES = {
    "optics_blur": ProjectionBlur, "optics_mapping": AffineMapping, "lit_rows": LitRows,
    "inner_products": InnerProductStage, "contrast_leakage": ContrastLeakage,
    "clock_offset": ClockOffset, "trigger_jitter": TriggerJitter,
    "transition_dark_time": TransitionDarkTime, "temporal_integration": TemporalIntegration,
    "photon_scaling": pmt.PhotonScaling, "background": pmt.Background,
    "shot_noise": pmt.ShotNoise, "gain_noise": pmt.GainNoise,
    "detector_bandwidth": pmt.FirstOrderLowPass, "digitizer": pmt.Digitizer,
}


def fresh(seq) -> Sequence:
    """A new Sequence object over the same arrays: its own (empty) G cache."""
    return Sequence(seq.frames, seq.packing, seq.frame_period_ns, seq.truth_centroid_grid,
                    seq.bbox, seq.scene, seq.source)


def instrument(timings: dict) -> None:
    """Wrap every stage class's apply to add its wall time to ``timings[name]``."""
    for name, cls in STAGE_CLASSES.items():
        original = cls.apply

        def timed(self, *args, _original=original, _name=name, **kwargs):
            t0 = time.perf_counter()
            try:
                return _original(self, *args, **kwargs)
            finally:
                entry = timings.setdefault(_name, [0.0, 0])
                entry[0] += time.perf_counter() - t0
                entry[1] += 1

        cls.apply = timed


def one_round(seq, weights, clock, config, backend, seed) -> dict:
    """Wall times (s) of the ideal run (cold, warm) and of the effects run, by stage."""
    timings: dict = {}
    instrument(timings)
    t0 = time.perf_counter()
    bench = EmulatedBench(fresh(seq), weights, backend=backend, config="ideal")
    cold = bench.acquire(clock)
    ideal = time.perf_counter() - t0
    t0 = time.perf_counter()
    warm = bench.acquire(clock)
    ideal_warm = time.perf_counter() - t0
    timings.clear()
    t0 = time.perf_counter()
    effects = EmulatedBench(fresh(seq), weights, backend=backend, config=config)
    noisy = effects.acquire(clock, np.random.default_rng(seed))
    total = time.perf_counter() - t0
    return {"ideal": ideal, "ideal_warm": ideal_warm, "effects": total,
            "stages": {k: tuple(v) for k, v in timings.items()},
            "planned": list(effects.plan.names),
            "failures": check_round(cold, warm, noisy, effects.plan.names, timings, clock)}


def check_round(cold, warm, noisy, planned, timings, clock) -> list[str]:
    """What must hold of one round (module docstring); the failures, as sentences."""
    failures = []
    if not np.array_equal(cold.intensities, warm.intensities):
        failures.append("the warm ideal run differs from the cold one")
    if not np.array_equal(cold.intensities, np.rint(cold.intensities)):
        failures.append("the ideal intensities are not exact integers")
    s = cold.schedule
    if len(s) % 3 or not np.array_equal(s[:, 1] - s[:, 0], np.full(len(s), clock.period_ns)) \
            or not np.array_equal(s[1:, 0], s[:-1, 1]) \
            or not np.array_equal(s[:, 2], np.arange(len(s)) % 3):
        failures.append("the ideal schedule is not whole passes of back-to-back slots")
    called = {name for name, (_, calls) in timings.items() if calls > 0}
    if called != set(planned):
        failures.append(f"stages called {sorted(called)} != planned {sorted(planned)}")
    if len(noisy.intensities) != len(noisy.schedule) or len(noisy.schedule) % 3 \
            or not np.isfinite(noisy.intensities).all():
        failures.append("the effects run's intensities are not finite, one per slot, in whole "
                        "passes")
    return failures


def summarise(rounds: list[dict], args) -> dict:
    ideal = statistics.median(r["ideal"] for r in rounds)
    stages = {}
    for name in STAGE_ORDER:
        times = [r["stages"][name][0] for r in rounds if name in r["stages"]]
        if times:
            wall = statistics.median(times)
            stages[name] = {"wall_s": wall, "vs_ideal": wall / ideal,
                            "calls": rounds[0]["stages"][name][1]}
    effects = statistics.median(r["effects"] for r in rounds)
    return {"sequence": "fig5", "config": args.config, "backend": args.backend,
            "pattern_time_us": args.pattern_time_us, "repeat": args.repeat,
            "ideal_wall_s": ideal,
            "ideal_warm_wall_s": statistics.median(r["ideal_warm"] for r in rounds),
            "effects_wall_s": effects, "effects_vs_ideal": effects / ideal,
            "planned": rounds[0]["planned"], "stages": stages}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true", help="print the result as JSON")
    parser.add_argument("--repeat", type=int, default=5)
    parser.add_argument("--pattern-time-us", type=int, default=45)
    parser.add_argument("--backend", choices=["numpy", "opencl"], default="numpy")
    parser.add_argument("--config", default="harsh", help="bench config preset or TOML")
    args = parser.parse_args(argv)
    seq = load_sequence("fig5")
    weights = moment_patterns().binary
    clock = Clock(args.pattern_time_us * 1000)
    rounds = []
    with progress.bar(args.repeat, "effects_cost", "round") as bar:
        for seed in range(args.repeat):
            rounds.append(one_round(seq, weights, clock, args.config, args.backend, seed))
            bar.update(1)
    result = summarise(rounds, args)
    failures = [f"round {i}: {f}" for i, r in enumerate(rounds) for f in r["failures"]]
    result["checks"] = {"passed": not failures, "failures": failures}
    if args.json:
        print(json.dumps(result, indent=2))
    else:
        print(f"fig5, {args.config}, {args.backend}: ideal {result['ideal_wall_s']:.3f} s "
              f"(warm {result['ideal_warm_wall_s']:.4f} s), effects "
              f"{result['effects_wall_s']:.3f} s ({result['effects_vs_ideal']:.2f}x)")
        for name, s in result["stages"].items():
            print(f"  {name:<22} {s['wall_s']:9.4f} s  {s['vs_ideal']:7.3f}x ideal")
    for failure in failures:
        print(f"effects_cost: FAILED: {failure}", file=sys.stderr)
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
