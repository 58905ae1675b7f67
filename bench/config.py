"""BenchConfig: the physics of the bench, from a TOML file, parsed strictly.

Every quantity carries its unit in its name. A key left out takes the default, and the defaults
mirror the paper's bench (bench/configs/paper.toml, with its sources); ``ideal`` turns every
effect off. Optional quantities take the string ``"none"`` (no photon budget, no bandwidth
limit, no digitizer); a contrast ratio of ``inf`` means off mirrors are perfectly dark.

    [bench]        name, description (text)
    [light]        flux_pe_per_mirror_us, collection_efficiency, ambient_background_pe_per_us
    [pmt]          gain_e_per_pe, excess_noise_factor, dark_count_rate_hz, bandwidth_hz,
                   transimpedance_v_per_a
    [pmt_off]      a second detector on DMD 2's off-state path (absent: none): the [pmt] keys
                   and collection_efficiency (of the off path's own collection lens)
    [digitizer]    bits, input_range_v (± full scale), samples_per_slot
    [projector]    contrast_ratio (DMD 1)
    [pattern_dmd]  contrast_ratio, transition_ns (DMD 2)
    [clocks]       phase_ns, drift_ppm, trigger_jitter_ns_rms (DMD 2 relative to DMD 1)
    [optics]       scale, rotation_deg, offset_mirrors [row, col], blur_sigma_mirrors

Errors raise :class:`ConfigError` naming the file, the dotted field and what is allowed.
"""

from __future__ import annotations

import functools
import math
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path

from dmdbench.contracts.geometry import GRID_N
from dmdbench.contracts.limits import MAX_JITTER_SLOT_FRACTION
from dmdbench.contracts.strict_toml import (
    NONE,
    Kind,
    Number,
    Numbers,
    Table,
    TomlError,
    bounds_text,
    parse,
    read_text,
)

CONFIGS_DIR = Path(__file__).parent / "configs"
PAPER_DESCRIPTION = (
    "Zha et al. 2021: ViALUX STAR-07 + V7000 (DLP7000), Thorlabs PMM02, Spectrum M4i")


class ConfigError(TomlError):
    """A bench config that cannot be used: ``file``, dotted ``field`` and ``message``."""


CONFIG = Kind(ConfigError, "the bench config", "a bench config")
"""How contracts.strict_toml names a bench config's errors."""


@dataclass(frozen=True)
class LightConfig:
    """The LED → DMD 1 → DMD 2 → PMT light budget.

    ``flux_pe_per_mirror_us``: photoelectrons per µs from one fully lit mirror of both DMDs at
    the PMT with the reference collection (None: no photon budget, intensities stay in
    lit-mirror-ns); ``collection_efficiency`` scales it (1 = the reference collection);
    ``ambient_background_pe_per_us``: stray light reaching the PMT whatever the DMDs show.
    """

    flux_pe_per_mirror_us: float | None = 0.005
    collection_efficiency: float = 1.0
    ambient_background_pe_per_us: float = 0.2


@dataclass(frozen=True)
class PMTConfig:
    """Photomultiplier and its transimpedance amplifier (a DC-coupled module such as PMM02)."""

    gain_e_per_pe: float = 1.0e6
    excess_noise_factor: float = 1.2
    dark_count_rate_hz: float = 500.0
    bandwidth_hz: float | None = 20_000.0
    transimpedance_v_per_a: float = 1.0e5


@dataclass(frozen=True)
class PMTOffConfig:
    """A second detector behind DMD 2's off-state mirrors (Zha et al., Opt. Lett. 47(4) 870,
    2022): it sees the frame's light times (1 − pattern) on the field, through its own
    collection lens (``collection_efficiency``, in place of [light]'s) and its own PMT (the
    [pmt] keys); the stray light of [light] and the [digitizer] are shared."""

    gain_e_per_pe: float = 1.0e6
    excess_noise_factor: float = 1.2
    dark_count_rate_hz: float = 500.0
    bandwidth_hz: float | None = 20_000.0
    transimpedance_v_per_a: float = 1.0e5
    collection_efficiency: float = 1.0


@dataclass(frozen=True)
class DigitizerConfig:
    """``bits`` (None: no digitizer, values stay photoelectrons), ``input_range_v`` (± full
    scale) and ``samples_per_slot`` (the slot value is the sum of that many samples)."""

    bits: int | None = 8
    input_range_v: float = 0.5
    samples_per_slot: int = 40


@dataclass(frozen=True)
class ProjectorConfig:
    """DMD 1: ``contrast_ratio`` = full-on / full-off light (inf: off mirrors dark)."""

    contrast_ratio: float = 2000.0


@dataclass(frozen=True)
class PatternDMDConfig:
    """DMD 2: ``contrast_ratio``, and ``transition_ns`` of dark time at each pattern switch."""

    contrast_ratio: float = 2000.0
    transition_ns: int = 4000


@dataclass(frozen=True)
class ClockConfig:
    """DMD 2's clock relative to DMD 1's: start offset, rate error and trigger jitter."""

    phase_ns: int = 0
    drift_ppm: float = 20.0
    trigger_jitter_ns_rms: float = 10.0


@dataclass(frozen=True)
class OpticsConfig:
    """DMD 1 → DMD 2 imaging: DMD 1 mirror (r, c) lands on DMD 2 at
    centre + scale · R(rotation) · ((r, c) − centre) + offset, blurred by a Gaussian PSF."""

    scale: float = 1.0
    rotation_deg: float = 0.0
    offset_mirrors: tuple[float, float] = (0.0, 0.0)
    blur_sigma_mirrors: float = 0.5

    @property
    def identity_mapping(self) -> bool:
        return (self.scale == 1.0 and self.rotation_deg == 0.0
                and tuple(self.offset_mirrors) == (0.0, 0.0))


@dataclass(frozen=True)
class BenchConfig:
    """Everything that shapes a run besides the scene and the pattern clock."""

    name: str = "paper"
    description: str = PAPER_DESCRIPTION
    light: LightConfig = field(default_factory=LightConfig)
    pmt: PMTConfig = field(default_factory=PMTConfig)
    digitizer: DigitizerConfig = field(default_factory=DigitizerConfig)
    projector: ProjectorConfig = field(default_factory=ProjectorConfig)
    pattern_dmd: PatternDMDConfig = field(default_factory=PatternDMDConfig)
    clocks: ClockConfig = field(default_factory=ClockConfig)
    optics: OpticsConfig = field(default_factory=OpticsConfig)
    source: str = field(default="<defaults>", compare=False)
    pmt_off: PMTOffConfig | None = None  # a second detector on the off-state path, or none

    def to_dict(self) -> dict:
        """Nested plain dict (None as "none"), the shape of the TOML file."""
        out = {"bench": {"name": self.name, "description": self.description}}
        for f in fields(self):
            if f.name in _SECTIONS and getattr(self, f.name) is not None:
                out[f.name] = {k: (NONE if v is None else list(v) if isinstance(v, tuple) else v)
                               for k, v in asdict(getattr(self, f.name)).items()}
        return out

    def to_toml(self) -> str:
        """TOML text that load_config reads back to an equal config."""
        lines = []
        for table, items in self.to_dict().items():
            lines.append(f"[{table}]")
            lines.extend(f"{key} = {_toml_value(value)}" for key, value in items.items())
            lines.append("")
        return "\n".join(lines)

    @property
    def is_ideal(self) -> bool:
        """The ``ideal`` preset's physics: geometry only, every effect off (the plain, exact
        bench)."""
        return self == ideal_config()

    def with_changes(self, **sections) -> BenchConfig:
        """A copy with some fields of some sections replaced: with_changes(light={...}); each
        new value checked by its field's rule, as a file's would be (ConfigError naming the
        config and the field: a derived flux of 1e300 is refused here, not in the Poisson
        draw)."""
        for name, values in sections.items():
            for key, value in values.items():
                rule = _RULES.get(f"{name}.{key}")
                if rule is not None and not (isinstance(rule, Number) and rule.optional
                                              and value is None):
                    rule.check(NONE if value is None else value, self.name, f"{name}.{key}",
                               CONFIG)
        changed = {name: replace(getattr(self, name) or _SECTIONS[name](), **values)
                   for name, values in sections.items()}
        return replace(self, **changed)


_SECTIONS = {"light": LightConfig, "pmt": PMTConfig, "digitizer": DigitizerConfig,
             "projector": ProjectorConfig, "pattern_dmd": PatternDMDConfig,
             "clocks": ClockConfig, "optics": OpticsConfig, "pmt_off": PMTOffConfig}

# The rule of every field (contracts.strict_toml): a number within bounds, an integer, "none"
# for the optional ones, inf for a contrast ratio, a pair of numbers.
MAX_FLUX_PE_PER_MIRROR_US = 1e9
"""The brightest light a bench config (or a photon budget) may ask for."""
_RULES = {
    "light.flux_pe_per_mirror_us": Number(gt=0, le=MAX_FLUX_PE_PER_MIRROR_US, optional=True),
    "light.collection_efficiency": Number(gt=0, le=1),
    "light.ambient_background_pe_per_us": Number(ge=0, le=1e12),
    "pmt.gain_e_per_pe": Number(ge=1, le=1e10),
    "pmt.excess_noise_factor": Number(ge=1, le=10),
    "pmt.dark_count_rate_hz": Number(ge=0, le=1e12),
    "pmt.bandwidth_hz": Number(gt=0, le=1e12, optional=True),
    "pmt.transimpedance_v_per_a": Number(gt=0, le=1e12),
    "pmt_off.gain_e_per_pe": Number(ge=1, le=1e10),
    "pmt_off.excess_noise_factor": Number(ge=1, le=10),
    "pmt_off.dark_count_rate_hz": Number(ge=0, le=1e12),
    "pmt_off.bandwidth_hz": Number(gt=0, le=1e12, optional=True),
    "pmt_off.transimpedance_v_per_a": Number(gt=0, le=1e12),
    "pmt_off.collection_efficiency": Number(gt=0, le=1),
    "digitizer.bits": Number(ge=1, le=24, integer=True, optional=True),
    "digitizer.input_range_v": Number(gt=0, le=1e3),
    "digitizer.samples_per_slot": Number(ge=1, le=10**7, integer=True),
    "projector.contrast_ratio": Number(ge=1, inf=True),
    "pattern_dmd.contrast_ratio": Number(ge=1, inf=True),
    "pattern_dmd.transition_ns": Number(ge=0, le=10**9, integer=True),
    "clocks.phase_ns": Number(ge=-(10**12), le=10**12, integer=True),
    "clocks.drift_ppm": Number(ge=-1e4, le=1e4),
    "clocks.trigger_jitter_ns_rms": Number(ge=0, le=1e9),
    "optics.scale": Number(gt=0.1, le=10),
    "optics.rotation_deg": Number(ge=-180, le=180),
    "optics.offset_mirrors": Numbers(2, Number(ge=-1024, le=1024), what=bounds_text(
        "a list of two numbers [row, col]", ge=-1024, le=1024)),
    "optics.blur_sigma_mirrors": Number(ge=0, le=100),
}


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float) and math.isinf(v):
        return "inf"
    if isinstance(v, int | float):
        return repr(v)
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    escaped = str(v).replace("\\", "\\\\").replace('"', '\\"').replace("\n", "\\n")
    return f'"{escaped}"'


def _parse_section(root: Table, section: str) -> object:
    cls = _SECTIONS[section]
    table = root.table(section)
    table.finish([f.name for f in fields(cls)], where=f" in [{section}]")
    values = {key: table.get(key, _RULES[f"{section}.{key}"]) for key in table.data}
    return cls(**values)


def _parse_meta(root: Table) -> dict:
    table = root.table("bench")
    if table is None:
        return {}
    table.finish(["name", "description"], where=" in [bench]")
    return {key: table.string(key) for key in table.data}


def _check_consistency(file, cfg: BenchConfig) -> None:
    """Effects that need photoelectrons need a photon budget."""
    if cfg.light.flux_pe_per_mirror_us is not None:
        return
    needs = [("light.ambient_background_pe_per_us", cfg.light.ambient_background_pe_per_us > 0),
             ("pmt.dark_count_rate_hz", cfg.pmt.dark_count_rate_hz > 0),
             ("pmt.excess_noise_factor", cfg.pmt.excess_noise_factor > 1),
             ("digitizer.bits", cfg.digitizer.bits is not None)]
    if cfg.pmt_off is not None:
        needs += [("pmt_off.dark_count_rate_hz", cfg.pmt_off.dark_count_rate_hz > 0),
                  ("pmt_off.excess_noise_factor", cfg.pmt_off.excess_noise_factor > 1)]
    for name, active in needs:
        if active:
            raise ConfigError(file, "light.flux_pe_per_mirror_us",
                              f'is "none" but {name} is set: it works in photoelectrons, so '
                              "give a photon budget (a number > 0) or turn it off")


def parse_config(text: str, source: str = "<string>") -> BenchConfig:
    """A BenchConfig from TOML text; ``source`` names the file in errors."""
    root = Table(parse(text, source, CONFIG), "", source, CONFIG)
    root.finish(["bench", *_SECTIONS], noun="table", where="")
    meta = _parse_meta(root)
    sections = {name: _parse_section(root, name) for name in _SECTIONS if name in root.data}
    cfg = BenchConfig(name=meta.get("name", Path(source).stem), source=source,
                      description=meta.get("description", ""), **sections)
    _check_consistency(source, cfg)
    return cfg


def check_run_timing(cfg: BenchConfig, pattern_period_ns: int, program=((0, 1),)) -> None:
    """ConfigError naming the field when ``cfg`` cannot run at this timing (DMD 2's tick
    ``pattern_period_ns``, display ``program`` of (plane, ticks)): a transition that
    leaves its shortest slot no light, or a trigger jitter beyond MAX_JITTER_SLOT_FRACTION of
    that slot's light time (slot edges would cross), or a detector bandwidth whose time
    constant makes consecutive slots indistinguishable (``_check_bandwidth``). Checked before
    a run starts, so a config that cannot work is refused before any output is created."""
    slot_ns = min((int(u) for _, u in program), default=1) * int(pattern_period_ns)
    drifted = int(slot_ns * (1.0 + min(cfg.clocks.drift_ppm, 0.0) * 1e-6))  # a fast clock
    transition = cfg.pattern_dmd.transition_ns
    at = f"the run's shortest slot ({slot_ns} ns at a pattern period of {pattern_period_ns} ns)"
    if transition >= drifted:
        raise ConfigError(cfg.source, "pattern_dmd.transition_ns",
                          f"{transition} ns is not shorter than {at}: no light would remain; "
                          "use a shorter transition or a longer pattern time")
    jitter, light_ns = cfg.clocks.trigger_jitter_ns_rms, slot_ns - transition
    if jitter > MAX_JITTER_SLOT_FRACTION * light_ns:
        raise ConfigError(cfg.source, "clocks.trigger_jitter_ns_rms",
                          f"{jitter:g} ns is more than {MAX_JITTER_SLOT_FRACTION:g} of the "
                          f"light time of {at}, less the {transition} ns transition: slot edges "
                          f"would cross; use at most {MAX_JITTER_SLOT_FRACTION * light_ns:g} ns "
                          "or a longer pattern time")
    _check_bandwidth(cfg, slot_ns, at)


MIN_STEP_FRACTION = 1 / (GRID_N + 0.5)
"""The least fraction of a change of its light a slot's reading must show (the detector's step
response over one slot, bench.pmt.stages.FirstOrderLowPass.step_fraction): one moment-grid unit.
A pass's S2 and S3 slots read the S1 light through the detector's memory plus that fraction of
their own, so the centroid x = N·I2/I1 moves by the fraction × x across the field: below one
unit in N + 0.5, no two positions of the field give readings a grid pixel apart (the same unit
as controller.plausibility's light-change allowance). Consecutive slots are then
indistinguishable: no deconvolution of noisy readings gets the centroid back."""


def _check_bandwidth(cfg: BenchConfig, slot_ns: int, at: str) -> None:
    """ConfigError on pmt.bandwidth_hz when its time constant is so long against the run's
    shortest slot that the slot's reading shows less than MIN_STEP_FRACTION of a change of its
    light (1e-300 Hz included: the fraction is computed without forming τ)."""
    from dmdbench.bench.pmt.stages import FirstOrderLowPass

    bandwidth = cfg.pmt.bandwidth_hz
    if bandwidth is None:
        return
    detector = FirstOrderLowPass(bandwidth)
    fraction = float(detector.step_fraction(slot_ns))
    if fraction >= MIN_STEP_FRACTION:
        return
    r_min = _slot_over_tau_for(MIN_STEP_FRACTION)
    least_hz = r_min / (2 * math.pi * slot_ns * 1e-9)
    least_slot_us = r_min * detector.tau_ns / 1000
    raise ConfigError(cfg.source, "pmt.bandwidth_hz",
                      f"detector bandwidth {bandwidth:g} Hz (τ = {detector.tau_ns / 1000:.3g} µs) "
                      f"shows {fraction:.3g} of a change of the light within {at}, less than "
                      f"one moment-grid unit (1/{GRID_N + 0.5:g}): consecutive slots are "
                      f"indistinguishable; use a bandwidth of at least {least_hz:.4g} Hz or "
                      f"a pattern time of at least {least_slot_us:.4g} µs")


def _slot_over_tau_for(fraction: float) -> float:
    """r = T/τ whose step fraction 1 − (1 − e^(−r))/r equals ``fraction`` (it rises from 0
    at r = 0 towards 1): bisection, to within a part in 1e12."""
    lo, hi = 0.0, 1.0
    while 1 - (-math.expm1(-hi)) / hi < fraction:
        hi *= 2
    while hi - lo > 1e-12 * hi:
        mid = (lo + hi) / 2
        lo, hi = (mid, hi) if 1 - (-math.expm1(-mid)) / mid < fraction else (lo, mid)
    return hi


def list_configs() -> list[str]:
    """Names of the preset configs in bench/configs/."""
    return sorted(p.stem for p in CONFIGS_DIR.glob("*.toml"))


@functools.cache
def ideal_config() -> BenchConfig:
    """The ``ideal`` preset, read once per process (a BenchConfig is immutable)."""
    return load_config("ideal")


def given_config(config, what: str = "config") -> BenchConfig | None:
    """``config`` itself when it is a BenchConfig or None. A preset name or a TOML path is a
    TypeError: it is loaded once, where it enters (the command line, a script), with
    ``load_config``, and the object is passed down."""
    if config is None or isinstance(config, BenchConfig):
        return config
    raise TypeError(f"{what} must be a BenchConfig (or None), not {config!r}: load a preset "
                    "name or a TOML file once with bench.config.load_config and pass the "
                    "object")


def load_config(name_or_path) -> BenchConfig:
    """A preset name (ideal, paper, harsh), a BenchConfig (returned as is) or a TOML path."""
    if isinstance(name_or_path, BenchConfig):
        return name_or_path
    text = str(name_or_path)
    path = CONFIGS_DIR / f"{text}.toml" if text in list_configs() else Path(text)
    if not path.exists():
        raise FileNotFoundError(f"{text}: no such bench config; presets: "
                                f"{', '.join(list_configs())}, or give a .toml file")
    source = text if path.parent == CONFIGS_DIR else str(path)
    return parse_config(read_text(path, CONFIG, source), source)
