"""DMD 2, the pattern DMD: shows a pattern set (contracts.patterns) on its own clock."""

from dmdbench.bench.pattern_dmd.dmd import (
    DEFAULT_PATTERN_PERIOD_NS,
    PatternDMDModel,
    pattern_schedule,
)
from dmdbench.bench.pattern_dmd.export import export_patterns

__all__ = [
    "DEFAULT_PATTERN_PERIOD_NS",
    "PatternDMDModel",
    "export_patterns",
    "pattern_schedule",
]
