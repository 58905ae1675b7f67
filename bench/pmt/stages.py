"""Detector stages: each one effect of the PMT chain, each a ``DetectorStage``.

Every stage maps per-slot values to per-slot values, float64. ``slot_ns`` is the (n, 3) int64
schedule ``[start_ns, end_ns, pattern_index]`` or an (n,) array of slot lengths in ns (then the
slots are taken as back to back); ``rng`` is a seeded ``numpy.random.Generator`` (stages that
are not random ignore it). Same seed → same values.

In order along the chain (bench.effects runs only those a config asks for):

    PhotonScaling      lit-mirror-ns → photoelectrons (mean)
    Background         + (ambient + dark) rate × slot time
    ShotNoise          Poisson
    GainNoise          PMT multiplication noise (excess noise factor F)
    FirstOrderLowPass  detector bandwidth: the previous slot leaks into the next
    Digitizer          volts → summed ADC codes, clipped (saturation flag)
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from dmdbench.contracts.timeline import slot_gaps_ns, slot_lengths_ns

ELEMENTARY_CHARGE_C = 1.602176634e-19


def _require_rng(rng, name: str) -> np.random.Generator:
    if not isinstance(rng, np.random.Generator):
        raise ValueError(f"{name} is random: pass a seeded numpy.random.Generator as rng, "
                         f"got {rng!r}")
    return rng


@dataclass
class PhotonScaling:
    """Mean photoelectrons of each slot from its light integral S[n] = Σ_k W[n,k]·G[k,p(n)]:

        λ[n] = η · Φ · S[n] / f_max        (Φ in pe per fully lit mirror per ns)

    S is in lit-mirror-ns (binary frames, f_max = 1) or grey-level-ns (uint8 frames,
    f_max = 255); η is the collection efficiency relative to the reference of Φ.
    """

    flux_pe_per_mirror_ns: float
    collection_efficiency: float = 1.0
    full_scale_level: float = 1.0
    name: str = "photon_scaling"

    def apply(self, values, slot_ns, rng=None) -> np.ndarray:
        factor = self.collection_efficiency * self.flux_pe_per_mirror_ns / self.full_scale_level
        return np.asarray(values, dtype=np.float64) * factor


@dataclass
class Background:
    """Light and counts that do not depend on what the DMDs show, over the whole slot:

        λ[n] += (B_ambient + R_dark) · T[n]      (rates in pe per ns, T[n] slot length in ns)

    Both are Poisson processes, so they go before ShotNoise; the dark counts are amplified by
    the PMT like photoelectrons.
    """

    ambient_pe_per_ns: float = 0.0
    dark_pe_per_ns: float = 0.0
    name: str = "background"

    def apply(self, values, slot_ns, rng=None) -> np.ndarray:
        rate = self.ambient_pe_per_ns + self.dark_pe_per_ns
        return np.asarray(values, dtype=np.float64) + rate * slot_lengths_ns(slot_ns)


@dataclass
class ShotNoise:
    """Poisson photon (shot) noise: N[n] ~ Poisson(λ[n]), λ = the mean photoelectrons of slot n.

    E[N] = Var[N] = λ. Negative or non-finite means are an error (the input must be
    photoelectrons).
    """

    name: str = "shot_noise"

    def apply(self, values, slot_ns, rng: np.random.Generator) -> np.ndarray:
        rng = _require_rng(rng, self.name)
        lam = np.asarray(values, dtype=np.float64)
        if np.any(lam < 0) or not np.all(np.isfinite(lam)):
            raise ValueError("shot_noise: mean photoelectrons must be finite and >= 0")
        return rng.poisson(lam).astype(np.float64)


@dataclass
class GainNoise:
    """PMT multiplication noise with excess noise factor F = 1 + Var(g)/E[g]² of the
    single-photoelectron gain g. Values are in photoelectron equivalents (anode charge / mean
    gain). With a gamma single-electron response, N photoelectrons give exactly

        Q/ḡ ~ Gamma(shape = N/(F − 1), scale = F − 1),   E = N,  Var = (F − 1)·N

    (in electrons: variance (F − 1)·N·ḡ²). N = 0 gives 0; F = 1 is noiseless.
    """

    excess_noise_factor: float
    name: str = "gain_noise"

    def apply(self, values, slot_ns, rng: np.random.Generator) -> np.ndarray:
        n = np.asarray(values, dtype=np.float64)
        excess = self.excess_noise_factor - 1.0
        if excess <= 0:
            return n.copy()
        rng = _require_rng(rng, self.name)
        if np.any(n < 0) or not np.all(np.isfinite(n)):
            raise ValueError("gain_noise: photoelectron counts must be finite and >= 0")
        out = np.zeros_like(n)
        lit = n > 0
        out[lit] = rng.gamma(n[lit] / excess, excess)
        return out


@dataclass
class FirstOrderLowPass:
    """A first-order detector response, τ = 1/(2π f_c), exact for input constant within a slot.

    Slot n (length T_n) carries the charge X_n, i.e. the rate u_n = X_n/T_n. With y_n the output
    rate at the slot's start and a_n = exp(−T_n/τ), solving τ·y' = u − y:

        Y_n     = ∫_slot y dt = u_n·T_n + (y_n − u_n)·τ·(1 − a_n)
        y_{n+1} = (u_n + (y_n − u_n)·a_n) · exp(−g_n/τ)       (g_n: dark gap before slot n+1)

    so the previous slot leaks into the next. Before slot 0 the detector is settled at u_0
    (y_0 = u_0). Σ_n Y_n + (what is left in the filter) = Σ_n X_n: charge is conserved.

    The exponents are taken as r = T·2π·f_c (never through τ, which overflows to inf below
    f_c ~ 1e-300 Hz) and τ·(1 − a) as T·(1 − e^(−r))/r with expm1: for τ ≫ T it tends to T
    (the output holds its rate, a frozen detector), where 1 − a rounds to 0 and would make a
    detector of 1e-300 Hz read like one without any bandwidth limit.
    """

    bandwidth_hz: float
    name: str = "detector_bandwidth"

    @property
    def tau_ns(self) -> float:
        return 1e9 / (2 * math.pi * self.bandwidth_hz)

    def _rate_per_ns(self) -> float:
        """1/τ in 1/ns, computed without forming τ (finite for every f_c > 0)."""
        return 2 * math.pi * self.bandwidth_hz * 1e-9

    def step_fraction(self, slot_ns) -> np.ndarray:
        """Of a step in the input rate at a slot's start, the fraction its own reading shows:
        (Y − u_prev·T)/((u − u_prev)·T) = 1 − (1 − e^(−r))/r, r = T/τ (1 for an ideal
        detector, r/2 → 0 for τ ≫ T; bench.config.check_run_timing bounds it)."""
        r = np.asarray(slot_ns, dtype=np.float64) * self._rate_per_ns()
        return np.where(r < 1e-8, r / 2, 1.0 - _held_fraction(r))

    def apply(self, values, slot_ns, rng=None) -> np.ndarray:
        x = np.asarray(values, dtype=np.float64)
        t = slot_lengths_ns(slot_ns).astype(np.float64)
        if len(x) == 0:
            return x.copy()
        rate = self._rate_per_ns()
        r = t * rate
        u, a = x / t, np.exp(-r)
        keep = np.exp(-slot_gaps_ns(slot_ns) * rate)
        leak = t * _held_fraction(r)  # τ·(1 − a), finite as τ → inf
        out = np.empty_like(x)
        y = u[0]
        for n in range(len(x)):  # a linear recurrence: sequential by nature, O(n)
            out[n] = u[n] * t[n] + (y - u[n]) * leak[n]
            y = (u[n] + (y - u[n]) * a[n]) * keep[n]
        return out


def _held_fraction(r: np.ndarray) -> np.ndarray:
    """(1 − e^(−r))/r, 1 at r = 0: the part of a slot over which a first-order detector still
    holds its rate from before the slot (τ·(1 − a)/T)."""
    r = np.asarray(r, dtype=np.float64)
    safe = np.where(r > 0, r, 1.0)
    return np.where(r > 0, -np.expm1(-safe) / safe, 1.0)


@dataclass
class Digitizer:
    """PMT anode charge → amplifier volts → summed ADC codes, clipped at the input range.

    Slot n with Y_n photoelectron equivalents over T_n ns gives the mean voltage

        v_n = (Y_n / T_n)·1e9 · ḡ · e · R          (ḡ: PMT gain, e: 1.602e-19 C, R: V/A)

    An ADC of b bits over ±V has LSB = V / 2^(b−1) and codes −2^(b−1) … 2^(b−1) − 1. The slot's
    value is the sum of its k samples; the emulator resolves the light per slot only, so the
    samples' within-slot fluctuations are taken as dither and the sum is quantised at once:

        code_n = clip(round(k·v_n / LSB), −k·2^(b−1), k·(2^(b−1) − 1))

    ``saturated`` flags the slots whose code was clipped: k·v_n/LSB rounds beyond the code
    range, i.e. (up to the rounding of ties) v_n > V − LSB·(1 − 1/(2k)) or
    v_n < −V − LSB/(2k); at exactly full scale, v = V, it is set. A clipped slot reads the top
    (bottom) code exactly, which an unclipped slot at v = V − LSB also reads: only the flag
    tells them apart. Codes never wrap: any v beyond the range, inf included, clips.
    """

    bits: int
    input_range_v: float
    samples_per_slot: int = 1
    gain_e_per_pe: float = 1.0
    transimpedance_v_per_a: float = 1.0
    name: str = "digitizer"

    @property
    def lsb_v(self) -> float:
        return self.input_range_v / 2 ** (self.bits - 1)

    def volts(self, values, slot_ns) -> np.ndarray:
        """Mean amplifier output voltage of each slot."""
        per_s = np.asarray(values, dtype=np.float64) / slot_lengths_ns(slot_ns) * 1e9
        return per_s * self.gain_e_per_pe * ELEMENTARY_CHARGE_C * self.transimpedance_v_per_a

    def mean_codes(self, values, slot_ns) -> np.ndarray:
        """The codes before rounding, k·v_n/LSB: the level the rounding scatters about
        (linear in ``values``: ``mean_codes(1, slots)`` is the code of one photoelectron)."""
        return self.samples_per_slot * self.volts(values, slot_ns) / self.lsb_v

    def _raw_codes(self, values, slot_ns) -> np.ndarray:
        return np.rint(self.mean_codes(values, slot_ns))

    def _limits(self) -> tuple[float, float]:
        k, half = self.samples_per_slot, 2 ** (self.bits - 1)
        return -k * half, k * (half - 1)

    def saturated(self, values, slot_ns) -> np.ndarray:
        """(n,) bool: the slots whose code was clipped at the ends of the input range."""
        lo, hi = self._limits()
        raw = self._raw_codes(values, slot_ns)
        return (raw > hi) | (raw < lo)

    def apply(self, values, slot_ns, rng=None) -> np.ndarray:
        lo, hi = self._limits()
        return np.clip(self._raw_codes(values, slot_ns), lo, hi)
