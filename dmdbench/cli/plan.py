"""``dmdbench plan SCENE_OR_PRESET [--config BENCH] [--json] [--seed N]`` (workflows.plan)."""

from __future__ import annotations

import json

from dmdbench.cli import arguments


def add_parser(sub) -> None:
    p = sub.add_parser("plan", help="which effect stages a scene and bench config run")
    p.add_argument("scene", metavar="SCENE_OR_PRESET",
                   help="scene preset name, scene .toml or sequence .h5")
    arguments.add_config(p)
    arguments.add_json(p, 'print {"stages": [{"name", "reason"}], "skipped": [{"name", "why"}]}')
    p.set_defaults(func=main)


def main(args) -> int:
    from dmdbench.workflows.plan import format_plan, plan_report

    config = arguments.bench_config(args)
    report = plan_report(args.scene, config, args.seed)
    if args.json:
        print(json.dumps(report, indent=2, ensure_ascii=False))
    else:
        print(format_plan(report, args.scene, config))
    return 0
