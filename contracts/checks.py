"""The checks of a value's type every layer shares, defined once: an integer that is not a
bool (integer ns, counts), a flag."""

from __future__ import annotations

import numpy as np


def check_int(name: str, value, lo: int | None = None, hi: int | None = None, *,
              error: type[Exception] | None = None, message: str | None = None) -> int:
    """``value`` as an int within [lo, hi]; floats and bools are refused (integer ns only).

    Parameters
    ----------
    name : str
        The value's name in the error.
    value : object
        An int or a numpy integer (not a bool, not a numpy bool).
    lo, hi : int, optional
        The bounds, inclusive; None: no bound.
    error : exception class, optional
        What both failures raise; None: TypeError for a wrong type, ValueError for a value
        out of bounds.
    message : str, optional
        The whole message for either failure, formatted with ``value`` (e.g. ``"passes must
        be an integer >= 1, got {value!r}"``); None: ``name`` and the bounds.

    Returns
    -------
    int
        ``value`` as a Python int.

    Raises
    ------
    TypeError
        ``value`` is not an integer (or ``error``).
    ValueError
        ``value`` is outside [lo, hi] (or ``error``).
    """
    if isinstance(value, bool | np.bool_) or not isinstance(value, int | np.integer):
        raise (error or TypeError)(f"{name} must be an integer, got {value!r}" if message is None
                                   else message.format(value=value))
    n = int(value)
    if (lo is not None and n < lo) or (hi is not None and n > hi):
        raise (error or ValueError)(f"{name} must be in [{lo}, {hi}], got {n}" if message is None
                                    else message.format(value=value))
    return n


def check_bool(name: str, value) -> bool:
    if not isinstance(value, bool | np.bool_ | int) or value not in (0, 1):
        raise TypeError(f"{name} must be True or False, got {value!r}")
    return bool(value)
