"""Which effect stages a scene and a bench config call for, in order and with their reasons, and
which are skipped (bench.effects' planner), as ``dmdbench plan`` shows them."""

from __future__ import annotations


def plan_report(scene, config, seed: int | None = None) -> dict:
    """``{"stages": [{"name", "reason"}], "skipped": [{"name", "why"}]}`` for ``scene`` (a
    preset name, scene .toml or sequence .h5) under the BenchConfig ``config``; the random
    stages' reasons name the seed (None: not given, runs use 0)."""
    from dmdbench.bench.effects import RANDOM_STAGES, plan

    report = plan(scene, config).to_dict()
    note = "no --seed given: runs use seed 0" if seed is None else f"seed {seed}"
    for stage in report["stages"]:
        if stage["name"] in RANDOM_STAGES:
            stage["reason"] += f" [{note}]"
    return report


def format_plan(report: dict, scene, config) -> str:
    """The plan as text: a header, then the stages that run and those skipped, aligned; a
    heading with nothing under it says so ("skipped: none, every stage runs")."""
    rows = report["stages"] + report["skipped"]
    width = max([len(r["name"]) for r in rows] or [0])
    lines = [f"plan for {scene} with bench config {config.name} ({config.source}):"]
    lines.append("runs:" if report["stages"] else "runs: none")
    lines += [f"  {s['name']:<{width}}  {s['reason']}" for s in report["stages"]]
    lines.append("skipped:" if report["skipped"] else "skipped: none, every stage runs")
    lines += [f"  {s['name']:<{width}}  {s['why']}" for s in report["skipped"]]
    return "\n".join(lines)
