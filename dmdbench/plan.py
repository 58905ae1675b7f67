"""``dmdbench plan SCENE_OR_PRESET [--config BENCH] [--json] [--seed N]``: which effect stages a
scene and a bench config call for, in order and with their reasons, and which are skipped.

Wire it into dmdbench/cli.py with ``add_plan_parser(sub)`` (it sets ``func``); other
sub-commands that acquire take the same bench choice with ``add_config_arguments(parser)``
(``--config``, default ``ideal``, and ``--seed``).
"""

from __future__ import annotations

import json

DEFAULT_CONFIG = "ideal"


def add_config_arguments(parser) -> None:
    """``--config NAME_OR_FILE`` (bench config preset or TOML; default ideal) and ``--seed N``."""
    from bench.config import list_configs

    parser.add_argument("--config", default=DEFAULT_CONFIG, metavar="NAME_OR_FILE",
                        help=f"bench config: a preset ({', '.join(list_configs())}) or a TOML "
                             f"file (default {DEFAULT_CONFIG}: geometry only, exact)")
    parser.add_argument("--seed", type=int, default=None,
                        help="seed of the random stages (noise, jitter) of the bench "
                             "config (default 0)")


def add_plan_parser(subparsers):
    """Register the ``plan`` sub-command."""
    p = subparsers.add_parser("plan", help="which effect stages a scene and bench config run")
    p.add_argument("scene", metavar="SCENE_OR_PRESET",
                   help="scene preset name, scene .toml or sequence .h5")
    add_config_arguments(p)
    p.add_argument("--json", action="store_true",
                   help='print {"stages": [{"name", "reason"}], "skipped": [{"name", "why"}]}')
    p.set_defaults(func=cmd_plan)
    return p


def _with_seed(plan, seed):
    """The plan's stages with the seed named in the random ones' reasons."""
    from bench.effects import RANDOM_STAGES

    if seed is None:
        note = "no --seed given: runs use seed 0"
    else:
        note = f"seed {seed}"
    return [(n, f"{r} [{note}]" if n in RANDOM_STAGES else r) for n, r in plan.stages]


def cmd_plan(args) -> int:
    from bench.config import load_config
    from bench.effects import plan

    p = plan(args.scene, load_config(args.config))
    stages = _with_seed(p, args.seed)
    if args.json:
        print(json.dumps({"stages": [{"name": n, "reason": r} for n, r in stages],
                          "skipped": [{"name": n, "why": w} for n, w in p.skipped]}, indent=2,
                         ensure_ascii=False))
        return 0
    width = max([len(n) for n, _ in stages + list(p.skipped)] or [0])
    print(f"plan for {args.scene} with bench config {p.config.name} ({p.config.source}):")
    print("runs:")
    for name, reason in stages:
        print(f"  {name:<{width}}  {reason}")
    print("skipped:")
    for name, why in p.skipped:
        print(f"  {name:<{width}}  {why}")
    return 0
