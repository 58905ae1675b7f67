"""What users launch: the sub-commands of ``dmdbench`` (dmdbench.cli) and their parts."""

from contracts.limits import DEFAULT_MEDIAN

__all__ = ["DEFAULT_MEDIAN", "median_length"]


def median_length(text: str) -> int:
    """argparse type of ``--median``: an odd or even window length >= 1 (1 turns it off)."""
    import argparse

    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a whole number >= 1, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1 (1 turns the filter off), got {value}")
    return value
