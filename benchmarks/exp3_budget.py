"""The third experiment's own photon budget, along its optical chain, and what the emulator then
finds for 45 vs 166 µs patterns across the chain's plausible range (docs/calibration.md,
"The third experiment's own light").

    python benchmarks/exp3_budget.py                 # the chain, and the check of the preset
    python benchmarks/exp3_budget.py --emulate --json   # + fig5 at the low/central/high flux

Light path of the third experiment (Zha et al. 2021): a STAR-07-class projector's LED lights
DMD 1, which is imaged straight onto DMD 2 by a projection lens; a collection lens gathers
DMD 2's on-state light onto the PMT. At the PMT, per fully lit mirror of both DMDs:

    Φ_chain = P_src · f_array / N_mirrors · η_DMD1 · T_proj · η_DMD2 · C_coll · QE · λ/(h·c)

That light is far more than a PMT takes. The operator lowers it (LED current, an ND filter)
until the brightest slot (S1: the object plus the off-state light) sits at a fraction u of
the digitizer's range at the PMT's lowest usable gain g_min (the most photons the detector
chain can digitize, so the least shot noise):

    Φ_det = u · V_fs / (R · e · g_min · A_S1 · 10^6)        (A_S1: lit-mirror equivalents in S1)

and the bench runs at Φ = min(Φ_chain, Φ_det). Every factor below carries its source or is
marked assumed with a plausible range; the low and high ends multiply the ranges' ends (the
widest the chain allows, not a confidence interval). Exit 1 when bench/configs/paper-exp3.toml
does not hold the central Φ and g_min (a number changed in one place and not the other).
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

H_PLANCK, C_LIGHT, E_CHARGE = 6.62607015e-34, 2.99792458e8, 1.602176634e-19
N_MIRRORS = 1024 * 768

# name: (central, low, high, source or "assumed: why")
CHAIN = {
    "source_power_w": (0.5, 0.1, 2.0, "assumed: optical power of a STAR-07-class high-power LED "
                       "light engine onto DMD 1 (ViALUX does not publish it; single-chip LED "
                       "engines deliver ~0.1-2 W)"),
    "array_fill": (0.5, 0.3, 0.8, "assumed: share of the source's power landing on the active "
                   "1024 x 768 array (overfill for uniformity, illumination optics)"),
    "eta_dmd1": (0.66, 0.55, 0.70, "TI DLP7000 data sheet (DLPS026), micromirror array optical "
                 "characteristics, typical: fill factor 92 %, window 97 %, mirror reflectivity "
                 "88 %, diffraction efficiency 86 % (product 0.68); range for angle and band"),
    "t_projection": (0.5, 0.3, 0.9, "assumed: projection lens DMD 1 -> DMD 2, transmission "
                     "times the share of DMD 1's diffracted light inside its aperture"),
    "eta_dmd2": (0.66, 0.55, 0.70, "as DMD 1 (DLP7000 in the V7000)"),
    "c_collection": (0.3, 0.1, 0.8, "assumed: collection lens DMD 2 -> PMT photocathode "
                     "(DMD 2's diffraction orders spread beyond a lens of modest NA)"),
    "qe": (0.15, 0.08, 0.25, "Thorlabs PMM02: multialkali (S20) photocathode; QE assumed "
           "typical of S20 at 450-630 nm"),
    "wavelength_nm": (525.0, 450.0, 630.0, "assumed: a green LED channel; 450-630 nm for any "
                      "channel (photons per joule ∝ λ: blue is the low end)"),
}
DETECTOR = {
    "fill_fraction": (0.5, 0.25, 0.9, "assumed: the operator sets S1 to half the digitizer's "
                      "range (0.25-0.9)"),
    "input_range_v": (0.5, 0.2, 2.5, "Spectrum M4i.22xx ranges ±200 mV ... ±2.5 V (data sheet); "
                      "±500 mV as in paper.toml"),
    "transimpedance_v_per_a": (1.0e5, 3.0e5, 3.0e4, "assumed, as paper.toml (PMM02 module "
                               "amplifier; not published)"),
    "gain_min_e_per_pe": (1.0e4, 1.0e5, 1.0e3, "assumed: the PMM02's gain at its lowest usable "
                          "control voltage (Thorlabs gives a 0-1.25 V control, no gain curve)"),
}
# fig5's S1 slot: the r = 5 px disk (707 mirrors) plus DMD 1's off-state light over the rest
# of the field (1/2000 of 589 824 − 707 mirrors, paper.toml's contrast): lit-mirror equivalents
A_S1 = 707 + (256 * 256 * 9 - 707) / 2000


def chain_flux(v: dict) -> float:
    """Φ_chain, pe per lit mirror per µs at the PMT."""
    photons = v["wavelength_nm"] * 1e-9 / (H_PLANCK * C_LIGHT)  # per joule
    watts = v["source_power_w"] * v["array_fill"] / N_MIRRORS
    eff = v["eta_dmd1"] * v["t_projection"] * v["eta_dmd2"] * v["c_collection"] * v["qe"]
    return watts * photons * eff * 1e-6


def detector_flux(v: dict) -> float:
    """Φ_det, pe per lit mirror per µs that put S1 at the chosen share of the range."""
    current = v["fill_fraction"] * v["input_range_v"] / v["transimpedance_v_per_a"]
    return current / (E_CHARGE * v["gain_min_e_per_pe"] * A_S1 * 1e6)


def budget() -> dict:
    """Central, low and high ends of the chain, the detector limit and the bench's Φ."""
    out = {}
    for end, i in (("central", 0), ("low", 1), ("high", 2)):
        chain = chain_flux({k: t[i] for k, t in CHAIN.items()})
        det = detector_flux({k: t[i] for k, t in DETECTOR.items()})
        out[end] = {"chain_flux_pe_per_mirror_us": chain, "detector_flux_pe_per_mirror_us": det,
                    "flux_pe_per_mirror_us": min(chain, det),
                    "gain_e_per_pe": DETECTOR["gain_min_e_per_pe"][i],
                    "limited_by": "detector" if det < chain else "source"}
    return out


def check_preset(b: dict) -> list[str]:
    from dmdbench.bench.config import load_config

    cfg = load_config("paper-exp3")
    wanted = b["central"]
    errors = []
    if not math.isclose(cfg.light.flux_pe_per_mirror_us, round(wanted["flux_pe_per_mirror_us"],
                                                               3), rel_tol=1e-9):
        errors.append(f"paper-exp3.toml light.flux_pe_per_mirror_us = "
                      f"{cfg.light.flux_pe_per_mirror_us}, the chain gives "
                      f"{wanted['flux_pe_per_mirror_us']:.3f}")
    if cfg.pmt.gain_e_per_pe != wanted["gain_e_per_pe"]:
        errors.append(f"paper-exp3.toml pmt.gain_e_per_pe = {cfg.pmt.gain_e_per_pe}, the chain's "
                      f"g_min is {wanted['gain_e_per_pe']}")
    return errors


def emulate(b: dict, seeds: int) -> list[dict]:
    """fig5 at 45 and 166 µs at each end's Φ (gain g_min, transimpedance and digitizer range of
    that end), through the controller with the commands' default filter: measured background
    + deconvolution, measured background alone, and with a 10 µs gate."""
    from dmdbench.bench.config import load_config
    from dmdbench.contracts.limits import DEFAULT_MEDIAN_SPAN_US
    from dmdbench.controller.settings import RunSettings
    from dmdbench.sequences import load_sequence

    from dmdbench.workflows.run import run_with_controller

    seq, base = load_sequence("fig5"), load_config("paper-exp3")
    setups = {"bg + deconvolution": {"background": "measure", "deconvolve_tau_us": "auto"},
              "bg": {"background": "measure"},
              "bg + gate 10 µs": {"background": "measure", "gate_delay_us": 10.0}}
    rows = []
    for end in ("low", "central", "high"):
        i = ("central", "low", "high").index(end)
        cfg = base.with_changes(
            light={"flux_pe_per_mirror_us": b[end]["flux_pe_per_mirror_us"]},
            pmt={"gain_e_per_pe": b[end]["gain_e_per_pe"],
                 "transimpedance_v_per_a": DETECTOR["transimpedance_v_per_a"][i]},
            digitizer={"input_range_v": DETECTOR["input_range_v"][i]})
        for name, options in setups.items():
            row = {"end": end, "flux_pe_per_mirror_us": b[end]["flux_pe_per_mirror_us"],
                   "setup": name}
            for t in (45.0, 166.0):
                raw, filt = [], []
                for seed in range(seeds):
                    r = run_with_controller(  # the commands' default filter
                        seq, t,
                        settings=RunSettings(median_us=DEFAULT_MEDIAN_SPAN_US, **options),
                        hardware="emulated://?backend=numpy", config=cfg, seed=seed)

                    raw.append(r.errors["rmse_raw_px"]["r"])
                    filt.append(r.errors["rmse_px"]["r"])
                row[f"{t:g}"] = {"raw_mean": statistics.fmean(raw),
                                 "raw_std": statistics.stdev(raw) if seeds > 1 else 0.0,
                                 "filtered_mean": statistics.fmean(filt),
                                 "filtered_std": statistics.stdev(filt) if seeds > 1 else 0.0}
            rows.append(row)
            f, s = row["45"], row["166"]
            print(f"{end:8s} Φ {row['flux_pe_per_mirror_us']:9.4g} {name:20s} 45 µs raw "
                  f"{f['raw_mean']:.2f} ± {f['raw_std']:.2f}, filtered {f['filtered_mean']:.2f}"
                  f" | 166 µs raw {s['raw_mean']:.2f} ± {s['raw_std']:.2f}, filtered "
                  f"{s['filtered_mean']:.2f}", file=sys.stderr, flush=True)
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--emulate", action="store_true", help="also run fig5 at each end")
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    b = budget()
    report = {"budget": b, "chain": CHAIN, "detector": DETECTOR, "a_s1_mirrors": A_S1}
    errors = check_preset(b)
    if args.emulate:
        report["fig5"] = emulate(b, args.seeds)
    if args.json:
        print(json.dumps(report, indent=1))
    else:
        for end, v in b.items():
            print(f"{end:8s} chain {v['chain_flux_pe_per_mirror_us']:10.4g}  detector "
                  f"{v['detector_flux_pe_per_mirror_us']:10.4g}  -> Φ "
                  f"{v['flux_pe_per_mirror_us']:.4g} pe/mirror/µs ({v['limited_by']}-limited), "
                  f"gain {v['gain_e_per_pe']:g}")
    for e in errors:
        print(f"exp3_budget: {e}", file=sys.stderr)
    return 1 if errors else 0


if __name__ == "__main__":
    raise SystemExit(main())
