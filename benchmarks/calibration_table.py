"""Reproduce docs/calibration.md's fig5 table: every row, seeds 0–4, through the controller.

    python benchmarks/calibration_table.py [--json] [--rows paper-none,paper-both] [--seeds 0-4]

Each row runs ``dmdbench.workflows.compare.run_rates`` (what ``dmdbench compare`` runs) on the fig5
sequence at 45 µs and 166 µs with the row's bench config and controller corrections, once per
seed, and takes the tracking RMSE r ("rmse_px" r, after the commands' default filter, a 400 µs
span: 3 centroids at 45 µs, none at 166 µs) of each rate:
mean ± sample standard deviation over the seeds. The Φ × k rows use
``load_config("paper").with_changes(light={"flux_pe_per_mirror_us": 0.005 * k},
pmt={"gain_e_per_pe": 1e6 / k})`` written to a TOML file, as the page says.

Checks (exit status 1, a line on stderr per failure): every row's mean lies within the
page's stated spread (its ± value; the `ideal` row, without noise, within 0.01 px, the rounding)
of the page's mean; the valid counts of footnote ² (`harsh` at 166 µs: 115–134 of 145 valid
without corrections, 122–130 with both; at 45 µs all 536 passes, every invalid one
outside the moment field); the paper
rows' seeds 0–4 equal the page's per-seed values (to its 0.01 px rounding); and the claims the
README and the page draw from the table: on `ideal` the 7.4 kHz run tracks better, on `paper`
with or without the corrections the 2 kHz run does ("the answer turns around"), and at Φ × 100
the 7.4 kHz run is better again. With other seeds than 0–4 each seed's r must lie within 3
spreads of the page's mean instead of the mean within one.
Takes about a minute (the inner products of fig5 are computed once and shared by every row).
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from dmdbench.bench.config import load_config  # noqa: E402
from dmdbench.controller.plausibility import OUTSIDE_FIELD  # noqa: E402
from dmdbench.controller.settings import RunSettings  # noqa: E402
from dmdbench.sequences import load_sequence  # noqa: E402

from dmdbench import progress  # noqa: E402
from dmdbench.workflows.compare import run_rates  # noqa: E402

BOTH = {"background": "measure", "deconvolve_tau_us": "auto"}  # RunSettings keywords
PAGE_MEDIAN = None  # the page's table is of the commands' default filter (a 400 µs span:
# README, "The filter, chosen by time"), as `dmdbench compare` prints it
# key: (label as on the page, config, corrections, (45 µs mean, spread), (166 µs mean, spread))
ROWS = {
    "ideal": ("ideal, —", "ideal", None, (1.26, None), (2.84, None)),
    "paper-none": ("paper, none", "paper", None, (50.50, 1.09), (24.80, 0.49)),
    "paper-background": ("paper, measured background", "paper", {"background": "measure"},
                         (45.06, 1.12), (18.48, 1.21)),
    "paper-both": ("paper, measured background + deconvolution", "paper", BOTH,
                   (22.12, 0.83), (15.52, 0.53)),
    "paper-x40": ("paper, Φ × 40 (0.2), background + deconvolution", 40, BOTH,
                  (3.71, 0.07), (3.65, 0.04)),
    "paper-x60": ("paper, Φ × 60 (0.3), background + deconvolution", 60, BOTH,
                  (3.15, 0.10), (3.36, 0.05)),
    "paper-x100": ("paper, Φ × 100 (0.5), background + deconvolution", 100, BOTH,
                   (2.50, 0.04), (3.18, 0.07)),
    "harsh-none": ("harsh, none", "harsh", None, (103.38, 0.39), (55.35, 1.03)),
    "harsh-both": ("harsh, measured background + deconvolution", "harsh", BOTH,
                   (29.73, 0.55), (18.94, 1.45)),
}
# "Per seed (paper, r px at 45 / 166 µs)" on the same page: seeds 0, 1, 2, 3, 4
PER_SEED = {
    "paper-none": ((52.28, 24.86), (49.39, 24.64), (50.19, 24.51), (50.00, 25.61),
                   (50.63, 24.36)),
    "paper-background": ((46.77, 17.46), (44.36, 17.99), (43.82, 20.31), (45.29, 19.10),
                         (45.05, 17.55)),
    "paper-both": ((22.06, 15.67), (23.09, 15.33), (22.47, 16.01), (22.19, 15.90),
                   (20.82, 14.69)),
}
ROUNDING_PX = 0.01
TIMES_US = (45.0, 166.0)


def config_for(spec, tmp: Path):
    """A preset, loaded; a flux factor k as the page's TOML file, loaded from it."""
    if isinstance(spec, str):
        return load_config(spec)
    cfg = load_config("paper").with_changes(light={"flux_pe_per_mirror_us": 0.005 * spec},
                                            pmt={"gain_e_per_pe": 1e6 / spec})
    path = tmp / f"paper-flux-x{spec}.toml"
    path.write_text(cfg.to_toml())
    return load_config(path)


def run_row(key: str, seeds, sequence, tmp: Path) -> dict:
    _, spec, corrections, _, _ = ROWS[key]
    config = config_for(spec, tmp)
    seeds = [0] if key == "ideal" else list(seeds)
    r = {t: [] for t in TIMES_US}
    valid = {t: [] for t in TIMES_US}
    for seed in seeds:
        settings = RunSettings(median=PAGE_MEDIAN, **(corrections or {}))
        for result in run_rates(sequence, TIMES_US, config=config, seed=seed,
                                settings=settings):
            r[result.pattern_time_us].append(float(result.errors["rmse_px"]["r"]))
            valid[result.pattern_time_us].append((
                int(result.valid.sum()), int(len(result.valid)),
                int((result.reason == OUTSIDE_FIELD).sum())))
    out = {"seeds": seeds}
    for t in TIMES_US:
        out[f"{t:g}us"] = {"r_px": r[t], "mean": statistics.fmean(r[t]),
                           "std": statistics.stdev(r[t]) if len(r[t]) > 1 else 0.0,
                           "valid": valid[t]}
    return out


def check_row(key: str, row: dict) -> list[str]:
    label, _, _, *documented = ROWS[key]
    failures = []
    all_seeds = row["seeds"] == list(range(5)) or key == "ideal"
    for t, (mean, spread) in zip(TIMES_US, documented, strict=True):
        cell = row[f"{t:g}us"]
        tol = ROUNDING_PX if spread is None else spread
        if all_seeds and abs(cell["mean"] - mean) > tol:
            failures.append(f"{label} at {t:g} µs: r = {cell['mean']:.2f} px, the page says "
                            f"{mean:.2f} ± {tol:.2f}")
        if not all_seeds:  # another seed set: each seed within 3 spreads of the page's mean
            for seed, r in zip(row["seeds"], cell["r_px"], strict=True):
                if abs(r - mean) > 3 * tol:
                    failures.append(f"{label} at {t:g} µs, seed {seed}: r = {r:.2f} px, more "
                                    f"than 3 × {tol:.2f} from the page's {mean:.2f}")
        for seed, r in zip(row["seeds"], cell["r_px"], strict=True):
            if key in PER_SEED and seed < 5:
                want = PER_SEED[key][seed][TIMES_US.index(t)]
                if abs(r - want) > ROUNDING_PX:
                    failures.append(f"{label} at {t:g} µs, seed {seed}: r = {r:.2f} px, the "
                                    f"page's per-seed value is {want:.2f}")
    if key.startswith("harsh"):
        lo, hi = (115, 134) if key == "harsh-none" else (122, 130)
        for valid, total, _ in row["166us"]["valid"]:
            if not (total == 145 and lo <= valid <= hi):
                failures.append(f"{label} at 166 µs: {valid} of {total} valid, the page says "
                                f"{lo}–{hi} of 145")
        for valid, total, outside in row["45us"]["valid"]:
            if valid + outside != total or total != 536:
                failures.append(f"{label} at 45 µs: {valid} of {total} valid, {outside} "
                                "outside the field; the page says all 536 passes kept, every "
                                "invalid one a noisy centroid outside the moment field")
    return failures


def check_claims(rows: dict) -> list[str]:
    def faster_wins(key):
        return rows[key]["45us"]["mean"] < rows[key]["166us"]["mean"]

    claims = [("ideal", True, "on ideal the 7.4 kHz run tracks better"),
              ("paper-none", False, "on paper the 2 kHz run tracks better (no corrections)"),
              ("paper-background", False, "on paper the 2 kHz run tracks better (background)"),
              ("paper-both", False, "on paper the 2 kHz run tracks better (both corrections)"),
              ("paper-x100", True, "at Φ × 100 the 7.4 kHz run tracks better again")]
    return [f"claim does not hold: {text}" for key, want, text in claims
            if key in rows and faster_wins(key) != want]


def print_table(rows: dict) -> None:
    print(f"{'row':<52} {'45 µs (7.4 kHz)':>16} {'166 µs (2 kHz)':>16}   page")
    for key, row in rows.items():
        label, *_, d45, d166 = ROWS[key]
        cells = []
        for t in TIMES_US:
            c = row[f"{t:g}us"]
            cells.append(f"{c['mean']:.2f}" + (f" ± {c['std']:.2f}" if len(c["r_px"]) > 1
                                                 else ""))
        page = " / ".join(f"{m:.2f}" + (f" ± {s:.2f}" if s is not None else "")
                          for m, s in (d45, d166))
        print(f"{label:<52} {cells[0]:>16} {cells[1]:>16}   {page}")


def parse_seeds(text: str) -> list[int]:
    if "-" in text:
        a, b = text.split("-", 1)
        return list(range(int(a), int(b) + 1))
    return [int(s) for s in text.split(",")]


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true", help="print the rows as JSON")
    parser.add_argument("--rows", default=",".join(ROWS),
                        help=f"comma-separated rows (default all: {', '.join(ROWS)})")
    parser.add_argument("--seeds", default="0-4", help="seeds, e.g. 0-4 or 0,2 (default 0-4)")
    args = parser.parse_args(argv)
    keys = [k.strip() for k in args.rows.split(",") if k.strip()]
    unknown = [k for k in keys if k not in ROWS]
    if unknown:
        parser.error(f"unknown rows {unknown}; rows: {', '.join(ROWS)}")
    seeds = parse_seeds(args.seeds)
    sequence = load_sequence("fig5")
    with tempfile.TemporaryDirectory(prefix="dmdbench-calibration-") as tmp:
        with progress.bar(len(keys), "calibration_table", "row") as bar:
            rows = {}
            for k in keys:
                rows[k] = run_row(k, seeds, sequence, Path(tmp))
                bar.update(1)
    failures = [f for k in keys for f in check_row(k, rows[k])] + check_claims(rows)
    if args.json:
        print(json.dumps({"rows": rows, "checks": {"passed": not failures,
                                                   "failures": failures}}, indent=2))
    else:
        print_table(rows)
    for failure in failures:
        print(f"calibration_table: FAILED: {failure}", file=sys.stderr)
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
