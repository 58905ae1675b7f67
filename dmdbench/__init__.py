"""What users launch: the sub-commands of ``dmdbench`` (dmdbench.cli, one module each) and the
workflows they call (run, compare, tradeoff, fidelity, plan, selftest, console)."""

from contracts.limits import DEFAULT_MEDIAN

__all__ = ["DEFAULT_MEDIAN"]
