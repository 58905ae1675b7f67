"""Unit conversions, each defined once: time is integer ns everywhere (DESIGN.md)."""

from __future__ import annotations

import math
import numbers

from dmdbench.contracts.limits import MAX_PERIOD_NS


def us_to_ns(value_us, what: str = "time", *, zero: bool = False) -> int:
    """µs → integer ns: a finite number > 0 (>= 0 with ``zero``: a delay), a whole number of
    ns, at most MAX_PERIOD_NS.

    ``what`` names the field in the error (e.g. ``"--pattern-time-us"``). The checks come
    before any conversion, so inf, nan or 1e300 give a ValueError, never an OverflowError."""
    # a real number, not an integer: outside check_int
    if isinstance(value_us, bool) or not isinstance(value_us, numbers.Real):
        raise ValueError(f"{what} = {value_us!r}: must be a number of µs")
    value = float(value_us)
    if zero and value == 0:
        return 0
    if not math.isfinite(value) or value <= 0:
        raise ValueError(f"{what} = {value_us} µs: must be a finite number "
                         f"{'>= 0' if zero else '> 0'}")
    if value * 1000 > MAX_PERIOD_NS:
        raise ValueError(f"{what} = {value_us} µs: must be at most {MAX_PERIOD_NS / 1e9:g} s")
    ns = round(value * 1000)
    if ns <= 0 or abs(ns - value * 1000) > 1e-6:
        raise ValueError(f"{what} = {value_us} µs: must be a whole number of ns")
    return int(ns)
