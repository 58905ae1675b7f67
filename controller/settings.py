"""How the controller runs a sequence: one frozen, validated set of settings.

:class:`RunSettings` is what ``dmdbench.run``, ``compare``, ``tradeoff`` and the command line
build from their words, validated once, here. Every setting has one name, the same as the
command line's flag (``--median-us`` is ``median_us``), the Python keyword and the JSON key;
its default is defined once, below. The time of a pattern is not a setting: a comparison
or a trade-off runs one RunSettings at several pattern times.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Iterable
from dataclasses import asdict, dataclass, replace

from dmdbench.contracts.checks import check_int
from dmdbench.contracts.limits import DEFAULT_MEDIAN_SPAN_US, MAX_PERIOD_NS, check_median
from dmdbench.contracts.patterns.bitplanes import parse_encoding
from dmdbench.contracts.patterns.strategies import DEFAULT_STRATEGY, check_strategy, encoding_name
from dmdbench.contracts.units import us_to_ns

BACKGROUNDS = ("none", "measure")


@dataclass(frozen=True)
class RunSettings:
    """The controller's settings for a run, validated when made.

    Parameters
    ----------
    strategy : str
        The pattern strategy (contracts.patterns.strategies.STRATEGY_NAMES):
        ``"moments1"`` (the paper's S1-S3, default), ``"moments2"`` (also the second
        moments: orientation and axes), ``"complementary"`` (each pattern followed by its
        complement), ``"fourier"`` (phase-shift fringes), ``"dual"`` (two detectors: needs
        a bench with ``[pmt_off]``) or ``"fourier2"`` (fringes of three waves: the centroid,
        orientation and axes).
    encoding : str
        How DMD 2 shows the patterns: ``"dithered"`` (binary, default), ``"grey"`` (ideal,
        emulator only), ``"bitplanes:k"`` or ``"bitplanes-equal:k"`` (k = 1..8).
    median : int or None
        The median filter of ``centroid_filtered`` as a count of centroids (1: off).
    median_us : float or None
        The median filter as a span of time (µs; 0: off): the odd number of centroids nearest
        to it. With neither given, the span is ``DEFAULT_MEDIAN_SPAN_US`` (400 µs).
    gate_delay_us : float
        The detector integrates each slot from this delay after its trigger (0: all of it).
    pattern_phase_ns : int
        Start of the first pattern slot on the projector's time axis (ns).
    sample_period_ns : int
        Detector sampling period (0: one integrated sample per slot).
    background : None, "measure" or tuple of float
        Background subtracted before the centroid: none, measured by a dark run of the same
        timing, or one value per slot of a pass.
    background_passes : int or None
        Passes of the dark run (None: as long as the sequence).
    deconvolve_tau_us : None, "auto" or float
        Undo the detector's first-order response of this time constant (µs); ``"auto"``: from
        the emulated bench config's detector bandwidth.
    min_m00 : float or None
        The validity threshold on m00 (None: 0, or derived from the dark run).

    Examples
    --------
    >>> from dmdbench.controller.settings import RunSettings
    >>> RunSettings(median_us=0).median_filter()
    {'median_us': 0.0}
    >>> RunSettings(median=5).median_filter()
    {'median': 5}
    """

    strategy: str = DEFAULT_STRATEGY
    encoding: str = "dithered"
    median: int | None = None
    median_us: float | None = None
    gate_delay_us: float = 0.0
    pattern_phase_ns: int = 0
    sample_period_ns: int = 0
    background: str | tuple | None = None
    background_passes: int | None = None
    deconvolve_tau_us: str | float | None = None
    min_m00: float | None = None

    def __post_init__(self):
        check = object.__setattr__
        check(self, "strategy", check_strategy(self.strategy))
        parse_encoding(self.encoding)
        encoding_name(self.strategy, self.encoding)  # moments2, complementary: one plane each
        if self.median is not None and self.median_us is not None:
            raise ValueError("give median (a count) or median_us (a span), not both")
        if self.median is not None:
            check(self, "median", _whole("median", self.median, check_median))
        if self.median_us is not None:
            check(self, "median_us", us_to_ns(self.median_us, "median_us", zero=True) / 1000)
        us_to_ns(self.gate_delay_us, "gate_delay_us", zero=True)
        check(self, "pattern_phase_ns", _count("pattern_phase_ns", self.pattern_phase_ns))
        check(self, "sample_period_ns", _count("sample_period_ns", self.sample_period_ns))
        check(self, "background", _background(self.background))
        if self.background_passes is not None:
            check(self, "background_passes",
                  _count("background_passes", self.background_passes, least=1))
        check(self, "deconvolve_tau_us", _tau(self.deconvolve_tau_us))
        if self.min_m00 is not None:
            check(self, "min_m00", _finite("min_m00", self.min_m00, least=0.0))

    def replace(self, **changes) -> RunSettings:
        """A copy with ``changes``, validated again."""
        return replace(self, **changes)

    def median_filter(self) -> dict:
        """The filter as the controller takes it: ``{"median": n}`` or ``{"median_us": span}``
        (the default span when neither was given)."""
        if self.median is not None:
            return {"median": self.median}
        return {"median_us": DEFAULT_MEDIAN_SPAN_US if self.median_us is None
                else self.median_us}

    def deconvolve_tau_ns(self) -> str | float | None:
        """The deconvolution's time constant as the controller takes it (ns, "auto", None)."""
        tau = self.deconvolve_tau_us
        return tau if tau is None or tau == "auto" else tau * 1000.0

    def to_dict(self) -> dict:
        """The settings as plain values (JSON, xarray attrs, a run file's /config)."""
        out = asdict(self)
        if isinstance(out["background"], tuple):
            out["background"] = list(out["background"])
        return out


def _whole(name: str, value, rule=None) -> int:
    whole = check_int(name, value, error=ValueError,
                      message=name.replace("{", "{{").replace("}", "}}")
                      + " = {value!r}: must be a whole number")
    if rule is None:
        return whole
    try:
        return rule(value)
    except ValueError as exc:  # a LimitError stays one
        raise type(exc)(f"{name}: {exc}") from None


def _count(name: str, value, least: int = 0) -> int:
    value = _whole(name, value)
    if value < least:
        raise ValueError(f"{name} = {value}: must be >= {least}")
    return value


def _finite(name: str, value, least: float) -> float:
    # a real number, not an integer: outside check_int
    if isinstance(value, bool) or not isinstance(value, numbers.Real) \
            or not math.isfinite(value) or value < least:
        raise ValueError(f"{name} = {value!r}: must be a finite number >= {least:g}")
    return float(value)


def _background(value):
    """None ("none"), "measure", or one finite value per slot of a pass."""
    if value is None or value == "none":
        return None
    if value == "measure":
        return value
    if isinstance(value, str) or not isinstance(value, Iterable):
        raise ValueError(f"background = {value!r}: must be None, 'measure' or one number per "
                         "slot of a pass")
    values = tuple(_finite("background", v, least=-math.inf) for v in value)
    if not values:
        raise ValueError("background = (): give one number per slot of a pass, or None")
    return values


def _tau(value):
    """None, "auto", or a time constant > 0 in µs (a model parameter: any finite value)."""
    if value is None or value == "none":
        return None
    if value == "auto":
        return value
    # a real number, not an integer: outside check_int
    if isinstance(value, bool) or not isinstance(value, numbers.Real) \
            or not math.isfinite(value) or not 0 < value <= MAX_PERIOD_NS / 1000:
        raise ValueError(f"deconvolve_tau_us = {value!r}: must be 'auto', None or a time "
                         f"constant > 0 and <= {MAX_PERIOD_NS / 1e3:g} µs")
    return float(value)
