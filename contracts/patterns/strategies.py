"""Pattern strategies: which moments a pass measures, and how the controller rebuilds them.

A strategy is a pattern set plus its reconstruction, built as a PlaneEncoding (the planes DMD 2
stores, its display program and the (P, S) ``combine`` matrix), so the controller and the
emulated or real DMD run it unchanged. docs/strategies.md compares them and gives the figures.

Notes
-----
- ``moments1``: the paper's S1, S2, S3 (m00, m10, m01): the centroid. The default.
- ``moments2``: S1–S3 and three second-order patterns on centred coordinates
  u = (x − c)/h, v = (y − c)/h (c = (N + 1)/2, h = N/2, so u, v ∈ [−1, 1] on the field):

      S4 = u²,   S5 = v²,   S6 = ((u + v)/2)²

  (all in [0, 1], so each can be dithered to binary planes). Each is shown as two planes
  (dithered along the rows and along the columns, whose errors nearly cancel when averaged),
  placed symmetrically about S1 in the pass (``_moments2``): 9 slots per pass for the 6
  moments. The controller averages each pair and rebuilds the
  moments about c, in px²:  a20 = h²·M4,  a02 = h²·M5,  a11 = h²·(2·M6 − (M4 + M5)/2), and
  from them the
  central second moments (``controller.dsp.second_moments``): orientation and the equivalent
  ellipse's semi-axes. The slots see different frames, so a pass has an orientation only where
  its anisotropy exceeds what the dithering and the object's motion within the pass can put
  in (``controller.dsp.motion_anisotropy``, from this program's slot times).
  Centring the patterns keeps the quantity measured near the quantity wanted: a raw x²
  pattern would measure E[x²] ≈ x_c² (≈ 16 000 px² mid-field) to get a variance of a
  few hundred px², and its dithering error would be multiplied by that ratio.
- ``complementary``: each of S1–S3 followed by its complement 1 − S on the field; the
  controller uses the differences D_p = I(S_p) − I(1 − S_p):

      m00 = D1,   m10 = N·(D2 + D1)/2,   m01 = N·(D3 + D1)/2

  (since <f, S − (1 − S)> = 2<f, S> − <f, 1>). Every row of ``combine`` sums to zero, so a
  background b added to every slot cancels, and off-state leakage ε (off mirrors passing ε of
  the light) only scales every moment by (1 − ε), which the centroid's ratio removes. Twice the
  slots: half the rate.
- ``fourier`` (Zhang et al., Opt. Express 27(24) 35394, 2019): six single-period Fourier
  patterns on the field, with θ_x = 2π·(x − ½)/N and θ_y = 2π·(y − ½)/N (0 at the field's
  outer edge, 2π at the opposite one),

      P_{a,φ} = [1 + cos(θ_a + φ)]/2,   φ = 0, 2π/3, 4π/3,   a = x, y

  shown x0 x1 x2 y0 y1 y2 (Floyd–Steinberg, as S1–S3). For an object f, G_a = Σ f·e^{iθ_a}
  and I_φ = m00/2 + Re(e^{iφ}·G_a)/2, so

      C_a = (2I₀ − I₁ − I₂) + i·√3·(I₁ − I₂) = (3/2)·conj(G_a),    m00 = (Σ of the six)/3

  (I₁ − I₂ = −(√3/2)·Im G_a with this sign of φ), and a = ½ + N·(−arg C_a mod 2π)/(2π)
  (``controller.dsp.fourier_centroids``): the circular
  mean of the object's phase, its centroid for an object small against the field. The
  combine rows are (m00, Re C_x, Im C_x, Re C_y, Im C_y). The phase wraps at the field's
  edge, where no light can lie on both sides.

- ``dual`` (Zha et al., Opt. Lett. 47(4) 870, 2022): two detectors, one on DMD 2's on-state
  path and one on its off-state path, read every slot. Two patterns a position, S2 and S3
  (as ``moments1``'s): with the on reading A_j = <f, w_j> + b_j and the off reading
  B_j = g·<f, top_j − w_j> + b'_j (g the off detector's gain relative to the on one, top_j the
  plane's largest weight, 1 when binary), each slot gives its own S1:
  I1_j = (A_j − b_j + (B_j − b'_j)/g)/top_j, so x = N·A_2/I1_2 (the (on − off)/(on + off)
  moment: (A − B/g)/(A + B/g) = 2x/N − 1), y = N·A_3/I1_3, and S1 never comes from another
  slot (another frame). The controller measures the backgrounds b, b' (a dark run of the
  same timing: the strategy always calibrates it) and g before the run, from two runs with
  DMD 2's field all on and all off (controller.firmware.calibration: g = (mean B_off −
  mean B_on)/(mean A_on − mean A_off)); without that calibration, from the slots'
  differences B_2 − B_3 = −g·(A_2 − A_3), free of any background (``controller.dsp.DualGain``).
  The ``combine`` rows are over the pass's 2S readings, on then off: (on S2, on S3, off S2,
  off S3), with g = 1 (the DSP divides the off readings by g first). 11.1 kHz at 45 µs.

- ``fourier2``: S1 and three Fourier fringes w ∈ FOURIER2_WAVES (cycles across the field),
  each as (1 + cos θ_w)/2 and (1 + sin θ_w)/2, θ_w = 2π·w·(r − ½)/N (Floyd–Steinberg, as
  ``fourier``), shown c₁ s₁ c₂ S1 s₂ c₃ s₃: 7 slots. G_w = (2·I_cos − I_S1) + i·(2·I_sin −
  I_S1) = Σ f·e^{iθ_w}. The phases give the position (the waves span Z², so one position on
  the field); the moduli, which do not depend on where the object is, give the central
  second moments: −ln(|G_w|/m00) = u/2 + γ·u²/24, u = (2π/N)²·wᵀΣw
  (``controller.dsp.fourier2_moments``). Its orientation's precision does not grow with the
  distance from the field's centre, as ``moments2``'s does.

Each strategy is shown by the encoding ``dithered`` (Floyd–Steinberg, one binary plane per
pattern) or ``grey`` (exact integer weights; the emulator's ideal reference). ``moments1``
also takes the bit-plane encodings (contracts.patterns.bitplanes).

Encoding names: ``moments1`` keeps the plain names (``dithered``, ``grey``, ``bitplanes:k``);
the others are ``<strategy>+<encoding>``, e.g. ``moments2+dithered``.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np
from dmdbench.contracts import geometry as geo
from dmdbench.contracts.patterns.bitplanes import PlaneEncoding, encoding_for, parse_encoding
from dmdbench.contracts.patterns.moments import place_on_dmd, stucki_serpentine

STRATEGY_NAMES = ("moments1", "moments2", "complementary", "fourier", "dual", "fourier2")
ORIENTATION_STRATEGIES = ("moments2", "fourier2")
"""Strategies whose passes give the second moments: /orientation_deg, /axes_px,
/orientation_valid beside the centroid."""
TWO_CHANNEL_STRATEGIES = ("dual",)
"""Strategies that read a two-channel detector (contracts.ports.Detector.channels)."""
DEFAULT_STRATEGY = "moments1"
STRATEGY_ENCODINGS = ("dithered", "grey")  # what moments2 and complementary are shown by
CENTRE = (geo.GRID_N + 1) / 2  # c: u = (x − c)/h
HALF = geo.GRID_N / 2  # h


def as_encoding(patterns, encoding: str = "dithered") -> PlaneEncoding:
    """``patterns`` as a PlaneEncoding: a PlaneEncoding as it is, a PatternSet by the encoding
    called ``encoding`` (dithered, grey, bitplanes:k, bitplanes-equal:k, or a pattern
    strategy's ``<strategy>+<encoding>``: contracts.patterns.strategies)."""
    if isinstance(patterns, PlaneEncoding):
        return patterns
    if "+" in str(encoding):
        return plan_for(encoding)
    return encoding_for(encoding, patterns)


def check_strategy(name) -> str:
    """``name`` if it is a strategy, else a ValueError naming the choices."""
    text = str(name).strip()
    if text not in STRATEGY_NAMES:
        raise ValueError(f"pattern strategy {text!r} unknown; use one of "
                         f"{', '.join(STRATEGY_NAMES)} (--strategy)")
    return text


def split_encoding_name(name: str) -> tuple[str, str]:
    """(strategy, encoding) of an encoding name: ``dithered`` -> (moments1, dithered),
    ``moments2+grey`` -> (moments2, grey); raises naming the choices."""
    text = str(name).strip()
    strategy, plus, base = text.partition("+")
    if not plus:
        parse_encoding(text)
        return DEFAULT_STRATEGY, text
    check_strategy(strategy)
    if strategy == DEFAULT_STRATEGY:
        parse_encoding(base)
        return strategy, base
    if base not in STRATEGY_ENCODINGS:
        raise ValueError(f"pattern strategy {strategy} is shown by the encoding "
                         f"{' or '.join(STRATEGY_ENCODINGS)}, not {base!r}")
    return strategy, base


def pattern_name(name: str) -> str:
    """A sweep's or a script's pattern choice as an encoding name: a strategy alone
    (``moments2``: shown by dithered patterns) or an encoding name (``dithered``,
    ``bitplanes:4``, ``complementary+grey``); raises naming the choices."""
    text = str(name).strip()
    if text in STRATEGY_NAMES:
        return encoding_name(text)
    split_encoding_name(text)
    return text


def encoding_name(strategy: str, encoding: str = "dithered") -> str:
    """The encoding name of ``strategy`` shown by ``encoding`` (checked)."""
    strategy = check_strategy(strategy)
    name = encoding if strategy == DEFAULT_STRATEGY else f"{strategy}+{encoding}"
    split_encoding_name(name)
    return name


def strategy_encoding(strategy: str = DEFAULT_STRATEGY, encoding: str = "dithered"
                      ) -> PlaneEncoding:
    """The PlaneEncoding of ``strategy`` shown by ``encoding`` (see the module docstring)."""
    return plan_for(encoding_name(strategy, encoding))


def plan_for(name: str) -> PlaneEncoding:
    """The PlaneEncoding of an encoding name (``dithered``, ``moments2+grey``, ...)."""
    strategy, base = split_encoding_name(name)
    if strategy == "moments2":
        return _moments2(base)
    if strategy == "complementary":
        return _complementary(base)
    if strategy == "fourier":
        return _fourier(base)
    if strategy == "dual":
        return _dual(base)
    if strategy == "fourier2":
        return _fourier2(base)
    return encoding_for(base)


def dither_px2_of(name: str) -> float:
    """The second moments' dithering scale (controller.dsp.second_moments): h² for the binary
    second-order patterns of ``moments2+dithered`` (one mirror of dithering error moves a
    moment by h²/n px² for an object of n mirrors), ``fourier2_dither_px2()`` for
    ``fourier2+dithered`` (the same per mirror, before the fringes' visibility), 0 for the
    exact grey ones and the other strategies."""
    if str(name) == "moments2+dithered":
        return float(HALF**2)
    return fourier2_dither_px2() if str(name) == "fourier2+dithered" else 0.0


CENTROID_DITHERED = ("dithered", "moments2+dithered", "complementary+dithered",
                     "dual+dithered")
"""The encodings whose centroid comes from S1–S3's Floyd–Steinberg planes (the others: exact
grey weights, bit-plane sums, or the fringes of FRINGE_DITHERED, ``centroid_resolution_model``)."""


def centroid_dither_errors(name: str) -> np.ndarray | None:
    """(2, 768, 768) float32 b − w of S2 and S3 on the field (the shown bit minus the grey
    value, Floyd–Steinberg's error) for an encoding of CENTROID_DITHERED, whose x and y are
    N·I(S2)/I(S1) and N·I(S3)/I(S1) with those planes (complementary and dual too); None for
    the others (controller.plausibility, "The dithering's resolution")."""
    return _centroid_dither_errors() if str(name) in CENTROID_DITHERED else None


@functools.cache
def _centroid_dither_errors() -> np.ndarray:
    from dmdbench.contracts.patterns.moments import moment_patterns

    patterns = moment_patterns()
    errors = np.stack([patterns.binary[p][geo.FIELD].astype(np.float64)
                       - patterns.grey[p][geo.FIELD] for p in (1, 2)])
    return _frozen(errors.astype(np.float32))


FRINGE_DITHERED = ("fourier+dithered", "fourier2+dithered")
"""The encodings whose centroid comes from the phases of dithered fringes
(``centroid_resolution_model``)."""


@dataclass(frozen=True)
class ResolutionModel:
    """What controller.plausibility needs to give a fringe encoding's frames a dithering
    error (its module docstring, "The dithering's resolution"): ``errors`` (A, 768, 768)
    float32, reading errors on the field, each a combination of the planes' b − w, such that
    the dithering moves wave k's G_k = Σ f·e^{iθ_k} by δG_k = Σ_(a in groups[k]) <f, errors_a>
    (its real and imaginary parts); ``waves`` (K, 2) the waves w (cycles across the field,
    θ_k = 2π·w·(r − ½)/N); ``bounds`` (A,) the sum of |coefficients| of each error over the
    planes' b − w (|<f, errors_a>| <= bounds_a·½·Σ|g|, plausibility.edge_sum). The position
    is the phases' least squares weighted by |G_k|² (controller.dsp.fourier2_moments;
    ``fourier``'s one wave an axis, a = ½ + N·(−arg C_a)/(2π), is the same solve)."""

    errors: np.ndarray
    waves: np.ndarray
    groups: tuple
    bounds: np.ndarray


def centroid_resolution_model(name: str) -> ResolutionModel | None:
    """The ResolutionModel of a fringe encoding shown dithered (FRINGE_DITHERED); None for
    the exact grey ones and for CENTROID_DITHERED, whose x and y are ratios of S2 and S3 to
    S1 (``centroid_dither_errors``)."""
    text = str(name)
    if text not in FRINGE_DITHERED:
        return None
    return _fourier_model() if text == "fourier+dithered" else _fourier2_model()


def _plane_errors(plan: PlaneEncoding, grey: np.ndarray, planes) -> np.ndarray:
    """(len(planes), 768, 768) float64 b − w on the field of ``plan``'s binary planes."""
    return np.stack([np.asarray(plan.planes[p])[geo.FIELD].astype(np.float64) - g
                     for p, g in zip(planes, grey, strict=True)])


@functools.cache
def _fourier_model() -> ResolutionModel:
    # C = (2I0 − I1 − I2) + i·√3·(I1 − I2) = (3/2)·conj(G): δG's parts are 2/3 of δC's
    e = _plane_errors(_fourier("dithered"), fourier_patterns(), range(6))
    root3 = np.sqrt(3.0)
    errors, bounds = [], []
    for s in (0, 3):
        errors.append(2 / 3 * (2 * e[s] - e[s + 1] - e[s + 2]))
        errors.append(2 / 3 * root3 * (e[s + 1] - e[s + 2]))
        bounds.extend([2 / 3 * 4, 2 / 3 * 2 * root3])
    return ResolutionModel(_frozen(np.stack(errors).astype(np.float32)),
                           _frozen(np.array([[1, 0], [0, 1]])), ((0, 1), (2, 3)),
                           _frozen(np.array(bounds)))


@functools.cache
def _fourier2_model() -> ResolutionModel:
    # G_w = (2·I_cos − I_S1) + i·(2·I_sin − I_S1), S1 exact: δG_w = 2·<f, e_cos> + 2i·<f, e_sin>
    e = _plane_errors(_fourier2("dithered"), fourier2_patterns(), range(1, 7))
    return ResolutionModel(_frozen((2 * e).astype(np.float32)),
                           _frozen(np.asarray(FOURIER2_WAVES)), ((0, 1), (2, 3), (4, 5)),
                           _frozen(np.full(6, 2.0)))


def strategy_of(plan) -> str:
    """The strategy of a PlaneEncoding (by its name)."""
    return split_encoding_name(getattr(plan, "name", "dithered"))[0]


@functools.cache
def _moments2(base: str) -> PlaneEncoding:
    """S1–S3 of ``base`` and two planes of each of S4, S5, S6, shown in the symmetric order
    S4a S5a S6a S2 S1 S3 S6b S5b S4b: each pair's mean time, and S1's, is the pass's middle,
    so a steady motion or turn does not bias the central moments (they mix slots of
    different frames); the controller averages each pair."""
    first = encoding_for(base)
    if len(first.planes) != 3 or len(first.program) != 3:
        raise ValueError(f"moments2 is shown dithered or grey, not {base!r}")
    weights, alpha = second_order_patterns(base)
    planes = np.concatenate([np.asarray(first.planes, dtype=weights.dtype), weights])
    a = {p: 3 + 2 * p for p in range(3)}  # plane of S4a, S5a, S6a (b: the next one)
    order = [a[0], a[1], a[2], 1, 0, 2, a[2] + 1, a[1] + 1, a[0] + 1]
    layout = tuple(((plane, 1, 1),) for plane in order)
    combine = np.zeros((6, len(order)))
    for slot, plane in enumerate(order):
        row = plane if plane < 3 else 3 + (plane - 3) // 2
        combine[row, slot] = 1.0 if plane < 3 else 0.5
    # moment = h²/α · reading; uv = 2·((u + v)/2)² − (u² + v²)/2
    combine[5] = 2.0 * combine[5] - 0.5 * combine[3] - 0.5 * combine[4]
    return PlaneEncoding(f"moments2+{base}", _frozen(planes), layout,
                         np.concatenate([first.scale, HALF**2 / alpha]), first.bits,
                         combine_matrix=_frozen(combine))


@functools.cache
def second_order_patterns(base: str) -> tuple[np.ndarray, np.ndarray]:
    """The planes of S4, S5, S6 shown by ``base``, and α (3,): each plane's weight is
    α·u², α·v², α·((u + v)/2)² on the field.

    At mirror centres 6·(x − c) is an odd integer k_x (|k_x| < K = 6h = 3N), so u = k_x/K.
    Two planes per pattern, (6, 768, 1024). grey: exact integers k_x², k_y², ((k_x + k_y)/2)²
    (α = K²), each twice. dithered: two binary planes per pattern, serpentine Stucki error diffusion
    (contracts.patterns.moments.stucki_serpentine) of u², v², ((u + v)/2)² along the rows and
    along the columns (α = 1): the controller averages each pair, whose dithering errors are
    nearly independent (docs/strategies.md)."""
    x3, y3 = geo.moment_axes_thirds()
    kx = (2 * x3 - geo.SUPER * (geo.GRID_N + 1))[geo.FIELD[1]]
    ky = (2 * y3 - geo.SUPER * (geo.GRID_N + 1))[geo.FIELD[0]]
    big = geo.SUPER * geo.GRID_N  # K = 6h
    shape = (geo.FIELD_ROWS, geo.FIELD_COLS)
    su = np.broadcast_to(kx[None, :] ** 2, shape)
    sv = np.broadcast_to(ky[:, None] ** 2, shape)
    suv = ((ky[:, None] + kx[None, :]) // 2) ** 2  # k_x + k_y is even
    if base == "grey":  # the same plane twice, so grey has dithered's program and rate
        weights = np.stack([place_on_dmd(w.astype(np.int32)) for w in (su, su, sv, sv, suv, suv)])
        return _frozen(weights), np.full(3, float(big**2))
    planes = []
    for w in (su, sv, suv):
        grey = w / big**2
        planes.append(place_on_dmd(stucki_serpentine(grey), np.uint8))
        planes.append(place_on_dmd(stucki_serpentine(grey.T).T, np.uint8))
    return _frozen(np.stack(planes)), np.ones(3)


@functools.cache
def _complementary(base: str) -> PlaneEncoding:
    first = encoding_for(base)
    field = place_on_dmd(np.ones((geo.FIELD_ROWS, geo.FIELD_COLS), np.int64))
    planes, layout, full = [], [], []
    for p in range(3):
        shown = np.asarray(first.planes[p], dtype=np.int64)
        # the complement on the field in the plane's own units: top − w (binary: 1 − b;
        # grey: the largest weight, 3·x reaches 3N + 1 at the last mirror column)
        full.append(int(shown.max()))
        planes.extend([shown, field * full[-1] - shown])
        layout.append(((2 * p, 1, 1), (2 * p + 1, 1, -1)))
    dtype = np.uint8 if base == "dithered" else np.int32
    stack = _frozen(np.stack(planes).astype(dtype))
    plan = PlaneEncoding(f"complementary+{base}", stack, tuple(layout), first.scale.copy())
    # D_p = 2·M_p − top_p·M1 (S1's weight is 1 on the field): M_p = (D_p + top_p·D1)/2
    return _with_combine(plan, {p: {p: 0.5, 0: 0.5 * full[p]} for p in (1, 2)})


FOURIER_PHASES = (0.0, 2 * np.pi / 3, 4 * np.pi / 3)
FOURIER_GREY_LEVELS = 1 << 16
"""``fourier+grey``: the weights as integers W·P, W = 2^16 (rounded: 8e-6 of a mirror at
most, far below dithering's error), so the emulator's G stays integer."""


def fourier_phases() -> tuple[np.ndarray, np.ndarray]:
    """θ_x (cols,) and θ_y (rows,) at the field's mirror centres: 2π·(a − ½)/N, a the moment
    coordinate. x − ½ = k/6 with k = 2·(3x) − 3 odd in 1 .. 6N − 1, so θ = 2π·k/(6N) exactly
    in (0, 2π)."""
    x3, y3 = geo.moment_axes_thirds()
    kx = (2 * x3 - 3)[geo.FIELD[1]]
    ky = (2 * y3 - 3)[geo.FIELD[0]]
    full = 2 * geo.SUPER * geo.GRID_N
    return 2 * np.pi * kx / full, 2 * np.pi * ky / full


def fourier_patterns() -> np.ndarray:
    """(6, 768, 768) float64 grey P = [1 + cos(θ + φ)]/2 on the field, x0 x1 x2 y0 y1 y2."""
    theta_x, theta_y = fourier_phases()
    shape = (geo.FIELD_ROWS, geo.FIELD_COLS)
    out = [np.broadcast_to((1 + np.cos(t + phi)) / 2, shape)
           for t in (theta_x[None, :], theta_y[:, None]) for phi in FOURIER_PHASES]
    return np.stack(out)


@functools.cache
def _fourier(base: str) -> PlaneEncoding:
    """Zhang 2019's six patterns shown by ``base`` (dithered: Floyd–Steinberg, one binary
    plane each; grey: integer weights W·P) and its reconstruction (module docstring)."""
    from dmdbench.contracts.patterns.moments import floyd_steinberg

    grey = fourier_patterns()
    if base == "grey":
        planes = np.stack([place_on_dmd(np.rint(FOURIER_GREY_LEVELS * g).astype(np.int32))
                           for g in grey])
        per_unit = 1.0 / FOURIER_GREY_LEVELS
    else:
        planes = np.stack([place_on_dmd(floyd_steinberg(g), np.uint8) for g in grey])
        per_unit = 1.0
    root3 = np.sqrt(3.0)
    combine = np.zeros((5, 6))
    combine[0] = 1.0 / 3.0  # Σ over the three phases of P is 3/2, over all six 3
    for axis in (0, 1):
        s = 3 * axis
        combine[1 + 2 * axis, s:s + 3] = (2.0, -1.0, -1.0)
        combine[2 + 2 * axis, s:s + 3] = (0.0, root3, -root3)
    layout = tuple(((p, 1, 1),) for p in range(6))
    return PlaneEncoding(f"fourier+{base}", _frozen(planes), layout,
                         _frozen(np.full(5, per_unit)), combine_matrix=_frozen(combine))


FOURIER2_WAVES = ((2, 0), (2, 1), (1, 2))
"""``fourier2``: the fringes' wave vectors w (cycles across the field; k = w/N). Three
directions give the covariance; the lattice they span is all of Z² (b = φ₂ − φ₁, a = 2φ₁ − 2φ₂
+ φ₃), so the phases give one position on the field, where |w| = 2 alone would give two."""
FOURIER2_GAMMA = 1.0
"""``fourier2``: the fourth cumulant taken as κ4 = −γ·κ2² along every fringe: γ = 1 is exact
for a uniform ellipse (its projection on any direction is a semicircle law), the shape the
axes are reported as (controller.dsp.fourier2_moments)."""
FOURIER2_ORDER = (1, 2, 3, 0, 4, 5, 6)
"""``fourier2``'s program, planes by slot: c₁ s₁ c₂ S1 s₂ c₃ s₃ (planes: S1, then cos and sin
of each fringe). Each fringe's cos and sin slots are adjacent (the middle one about S1), since
a motion between them mixes their phases (controller.dsp.fourier2_motion)."""


def fourier2_patterns() -> np.ndarray:
    """(6, 768, 768) float64 grey (1 + cos θ_w)/2 and (1 + sin θ_w)/2 on the field for each
    w of FOURIER2_WAVES, θ_w = w_x·θ_x + w_y·θ_y (``fourier_phases``: 2π·w·(r − ½)/N)."""
    theta_x, theta_y = fourier_phases()
    out = []
    for wx, wy in FOURIER2_WAVES:
        theta = wx * theta_x[None, :] + wy * theta_y[:, None]
        out.extend([(1 + np.cos(theta)) / 2, (1 + np.sin(theta)) / 2])
    return np.stack(out)


def fourier2_wave_matrix() -> np.ndarray:
    """(3, 3) rows (w_x², w_y², 2·w_x·w_y): wᵀΣw = row · (σxx, σyy, σxy)."""
    w = np.asarray(FOURIER2_WAVES, dtype=np.float64)
    return np.column_stack([w[:, 0] ** 2, w[:, 1] ** 2, 2 * w[:, 0] * w[:, 1]])


def fourier2_dither_px2() -> float:
    """The scale of one mirror of dithering error in ``fourier2``'s covariance (px² times the
    object's mirrors n, at visibility 1): a mirror miscounted in a cos or sin plane moves
    Re G or Im G by 2, −ln|G/m00| by up to 2/|G|, wᵀΣw by N²/(2π²) times that, and σ by
    the largest row sum of |M⁻¹| (M: ``fourier2_wave_matrix``) times that again. The
    controller divides it by the pass's smallest fringe visibility |G|/m00."""
    inverse = np.abs(np.linalg.inv(fourier2_wave_matrix())).sum(axis=1).max()
    return float(2 * geo.GRID_N**2 / (2 * np.pi**2) * inverse)


@functools.cache
def _fourier2(base: str) -> PlaneEncoding:
    """S1 and the cos and sin planes of FOURIER2_WAVES shown by ``base`` (dithered:
    Floyd–Steinberg, one binary plane each, as ``fourier``; grey: integer weights W·P, S1 W
    on the field), in the order FOURIER2_ORDER. combine (7, 7): m00, then Re G_w = 2·I_cos −
    I_S1 and Im G_w = 2·I_sin − I_S1 for each w (G_w = Σ f·e^{iθ_w})."""
    from dmdbench.contracts.patterns.moments import floyd_steinberg

    grey = fourier2_patterns()
    ones = np.ones((geo.FIELD_ROWS, geo.FIELD_COLS))
    if base == "grey":
        planes = np.stack([place_on_dmd(np.rint(FOURIER_GREY_LEVELS * g).astype(np.int32))
                           for g in (ones, *grey)])
        per_unit = 1.0 / FOURIER_GREY_LEVELS
    elif base == "dithered":
        planes = np.stack([place_on_dmd(ones.astype(np.uint8))]
                          + [place_on_dmd(floyd_steinberg(g), np.uint8) for g in grey])
        per_unit = 1.0
    else:
        raise ValueError(f"fourier2 is shown dithered or grey, not {base!r}")
    combine = np.zeros((7, 7))
    slot = {plane: s for s, plane in enumerate(FOURIER2_ORDER)}
    combine[0, slot[0]] = 1.0
    for row in range(1, 7):  # row p reads plane p: 2·I_p − I_S1
        combine[row, slot[row]] = 2.0
        combine[row, slot[0]] = -1.0
    layout = tuple(((p, 1, 1),) for p in FOURIER2_ORDER)
    return PlaneEncoding(f"fourier2+{base}", _frozen(planes), layout,
                         _frozen(np.full(7, per_unit)), combine_matrix=_frozen(combine))


def readings_per_pass(plan) -> int:
    """The readings a pass of ``plan`` gives the DSP: one per slot, two (on, off) for a
    two-channel strategy (the length of its background and its ``combine`` rows)."""
    return int(np.asarray(plan.combine).shape[1])


@functools.cache
def _dual(base: str) -> PlaneEncoding:
    """Zha 2022's two patterns a position, S2 and S3 of ``base``, read by two detectors (the
    module docstring): combine (3, 4) over (on S2, on S3, off S2, off S3) with g = 1."""
    first = encoding_for(base)
    if len(first.planes) != 3 or len(first.program) != 3:
        raise ValueError(f"dual is shown dithered or grey, not {base!r}")
    planes = np.asarray(first.planes)[1:3].copy()
    top = planes.reshape(2, -1).max(axis=1).astype(np.float64)
    combine = np.zeros((3, 4))
    combine[0] = [0.5 / top[0], 0.5 / top[1], 0.5 / top[0], 0.5 / top[1]]  # S1, both slots
    combine[1, 0] = combine[2, 1] = 1.0
    layout = ((0, 1, 1),), ((1, 1, 1),)
    return PlaneEncoding(f"dual+{base}", _frozen(planes), layout, first.scale.copy(),
                         first.bits, combine_matrix=_frozen(combine))


def dual_tops(plan) -> np.ndarray:
    """(2,) top_j of the dual planes (1 when binary), from its combine's S1 row."""
    return 0.5 / np.asarray(plan.combine)[0, :2]


def _with_combine(plan: PlaneEncoding, rows: dict) -> PlaneEncoding:
    """``plan`` with moment p's reading = Σ_q rows[p][q] · (pattern q's own combine row)."""
    base = plan.combine
    out = base.copy()
    for p, terms in rows.items():
        out[p] = sum(w * base[q] for q, w in terms.items())
    return PlaneEncoding(plan.name, plan.planes, plan.layout, plan.scale, plan.bits,
                         combine_matrix=_frozen(out))


def _frozen(array: np.ndarray) -> np.ndarray:
    array.setflags(write=False)
    return array
