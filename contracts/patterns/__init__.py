"""The pattern math: the geometric-moment patterns S1–S3 (grey and dithered) and bit-planes."""

from dmdbench.contracts.patterns.moments import PATTERN_NAMES, PatternSet, moment_patterns

__all__ = ["PATTERN_NAMES", "PatternSet", "moment_patterns"]
