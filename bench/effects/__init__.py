"""The effects a scene and a bench config call for — and only those.

    from dmdbench.bench.effects import plan
    p = plan("fig5", "harsh")          # sequence / scene / preset, BenchConfig / preset / path
    for name, reason in p.stages: ...  # what runs, in order
    for name, why in p.skipped: ...    # what does not, and why

bench.emulator.EmulatedBench(..., config=cfg) executes exactly ``p.stages``.
"""

from dmdbench.bench.effects.facts import RowGroup, SceneFacts, scene_facts
from dmdbench.bench.effects.planner import RANDOM_STAGES, STAGE_ORDER, EffectPlan, plan

__all__ = ["RANDOM_STAGES", "STAGE_ORDER", "EffectPlan", "RowGroup", "SceneFacts", "plan",
           "scene_facts"]
