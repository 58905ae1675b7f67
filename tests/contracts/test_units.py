"""contracts.units.us_to_ns: the one µs → ns conversion; every refusal is a ValueError naming
the field, never an OverflowError or a silently rounded time."""

import math

import pytest
from dmdbench.contracts.limits import MAX_PERIOD_NS
from dmdbench.contracts.units import us_to_ns


@pytest.mark.parametrize("us, ns", [(45, 45_000), (45.0, 45_000), (166, 166_000),
                                    (0.001, 1), (44.5, 44_500), (1e9, MAX_PERIOD_NS)])
def test_whole_ns_convert_exactly(us, ns):
    assert us_to_ns(us) == ns and isinstance(us_to_ns(us), int)


@pytest.mark.parametrize("bad", [math.inf, -math.inf, math.nan, 1e300, 0, 0.0, -45, 1e-4,
                                 45.0001, 1e9 + 1, True, "45", None])
def test_everything_else_is_refused_with_the_field_named(bad):
    with pytest.raises(ValueError, match="--pattern-time-us"):
        us_to_ns(bad, "--pattern-time-us")
