"""Orientation off the field's centre from Fourier moduli: the per-frame figures (issue 27).

For an object's light f, G(k) = Σ f·exp(i·2π·k·r); |G(k)| does not depend on where the object
is, and −ln(|G(k)|/m00) = u/2 + γ·u²/24 + ..., u = (2π)²·kᵀΣk (the fourth cumulant taken as
−γ·κ2² along k; γ = 1 exact for a uniform ellipse, 0: the second-order term alone). Three wave
vectors k = w/N give three kᵀΣk, a linear system for (σxx, σyy, σxy). Patterns: S1 and, per
wave, (1 + cos θ_w)/2 and (1 + sin θ_w)/2 dithered to binary (Floyd–Steinberg, or serpentine
Stucki): 7 slots; G_w = (2·I_cos − I_S1) + i·(2·I_sin − I_S1).

Per frame (all slots of a pass on one frame, so no motion and no frame-to-frame light change):
the orientation RMS (and mean) against the frame's truth on every ``--every``-th frame of the
held-out bar (tests/orientation_off_centre_bar.toml, 15 px right of the field's centre), the
same bar moved to other places, and the turning-bar preset near the centre; moments2's nine
planes on the same frames for comparison; the last rows are fourier2's own planes and
decoding (contracts.patterns.strategies, controller.dsp.fourier2_moments).

    python benchmarks/orientation_fourier.py [--every 9] [--methods fs,stucki,grey]

Its figures are in docs/strategies.md ("fourier2").
"""

from __future__ import annotations

import argparse
import re
import sys
import time
from pathlib import Path

import numpy as np
from dmdbench.contracts import geometry as geo
from dmdbench.contracts.patterns.moments import floyd_steinberg, stucki_serpentine
from dmdbench.contracts.patterns.strategies import (
    FOURIER2_GAMMA,
    FOURIER2_WAVES,
    fourier_phases,
    strategy_encoding,
)
from dmdbench.controller.dsp import fourier2_moments
from dmdbench.sequences.renderer import render
from dmdbench.sequences.scene import parse_scene
from dmdbench.sequences.sequence_file import PRESETS_DIR

ROOT = Path(__file__).resolve().parents[1]
HELD_OUT = ROOT / "tests" / "orientation_off_centre_bar.toml"
PLACEMENTS = {  # the bar's turning point (x, y), px
    "15 px right (held-out)": (143.5, 128.5),
    "15 px diagonal": (139.1, 139.1),
    "15 px up": (128.5, 143.5),
    "15 px left": (113.5, 128.5),
    "40 px off, both axes": (168.5, 168.5),
}
WAVE_SETS = {  # the wave vectors tried, cycles across the field
    "axes + diagonal, |w| = 1": ((1, 0), (0, 1), (1, 1)),
    "axes + diagonal, |w| = 2": ((2, 0), (0, 2), (2, 2)),
    "(2,1) (1,1) (1,2)": ((2, 1), (1, 1), (1, 2)),
    "(2,0) (1,2) (-1,2)": ((2, 0), (1, 2), (-1, 2)),
    "(2,0) (2,1) (1,2)": ((2, 0), (2, 1), (1, 2)),
}
N = geo.GRID_N


def wave_planes(waves, method: str) -> np.ndarray:
    """(7, 768, 768) float32: S1, then cos and sin of each wave, grey or dithered."""
    theta_x, theta_y = fourier_phases()
    out = [np.ones((geo.FIELD_ROWS, geo.FIELD_COLS))]
    for wx, wy in waves:
        theta = wx * theta_x[None, :] + wy * theta_y[:, None]
        for grey in ((1 + np.cos(theta)) / 2, (1 + np.sin(theta)) / 2):
            if method == "grey":
                out.append(grey)
            else:
                out.append((floyd_steinberg if method == "fs" else stucki_serpentine)(grey))
    return np.stack(out).astype(np.float32)


def covariance_of_waves(readings: np.ndarray, waves, gamma: float) -> np.ndarray:
    """(F, 3) var_x, var_y, cov from (F, 7) readings (S1, cos and sin per wave): this
    script's own solution, written apart from controller.dsp.fourier2_moments."""
    s1 = readings[:, 0]
    quad = []
    for j in range(3):
        re_, im_ = 2 * readings[:, 1 + 2 * j] - s1, 2 * readings[:, 2 + 2 * j] - s1
        q = -np.log(np.hypot(re_, im_) / s1)
        u = 2 * q if not gamma else (np.sqrt(0.25 + gamma * q / 6) - 0.5) * 12 / gamma
        quad.append(u * N**2 / (2 * np.pi) ** 2)
    rows = np.array([[wx * wx, wy * wy, 2 * wx * wy] for wx, wy in waves], dtype=np.float64)
    return np.linalg.solve(rows, np.array(quad)).T


def covariance_moments2(readings: np.ndarray) -> np.ndarray:
    """(F, 3) from moments2+dithered's 9 planes' readings in plane order (S1 S2 S3 S4a S4b
    S5a S5b S6a S6b), as controller.dsp.second_moments takes them (no motion here)."""
    h2, c = (N / 2) ** 2, (N + 1) / 2
    m00 = readings[:, 0]
    x, y = N * readings[:, 1] / m00, N * readings[:, 2] / m00
    m4, m5, m6 = (readings[:, 3:9:2] + readings[:, 4:9:2]).T / 2
    a20, a02 = h2 * m4 / m00, h2 * m5 / m00
    a11 = h2 * (2 * m6 - (m4 + m5) / 2) / m00
    return np.stack([a20 - (x - c) ** 2, a02 - (y - c) ** 2, a11 - (x - c) * (y - c)], axis=1)


def covariance_fourier2(readings: np.ndarray, plan) -> np.ndarray:
    """(F, 3) from fourier2's planes' readings in plane order, by the controller's decoding."""
    slots = readings[:, [p for p, _ in plan.program]]
    moments = slots @ plan.combine.T * plan.scale
    return fourier2_moments(moments, N, FOURIER2_WAVES, FOURIER2_GAMMA).covariance


def orientation(cov: np.ndarray) -> np.ndarray:
    return np.degrees(0.5 * np.arctan2(2 * cov[:, 2], cov[:, 0] - cov[:, 1]))


def angle_error(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return (a - b + 90.0) % 180.0 - 90.0


def field_frames(seq, every: int) -> np.ndarray:
    """(F', 768·768) float32 light of every ``every``-th frame on the field."""
    frames = np.asarray(seq.frames)[::every]
    if seq.packing == "alp_binary_topdown":
        frames = geo.unpack_binary(frames)
    return frames[:, geo.FIELD[0], geo.FIELD[1]].reshape(len(frames), -1).astype(np.float32)


def scene_at(xy):
    """The held-out scene with the bar's turning point moved to ``xy``."""
    text = HELD_OUT.read_text()
    text, n = re.subn(r"position_px = \[[^\]]*\]", f"position_px = [{xy[0]}, {xy[1]}]", text)
    if n != 1:
        raise ValueError(f"{HELD_OUT}: no one position_px to move")
    return parse_scene(text, source=f"bar at {xy}")


def _field_planes(plan) -> np.ndarray:
    return np.stack([np.asarray(p)[geo.FIELD] for p in plan.planes]).astype(np.float32)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--every", type=int, default=9, help="every k-th frame (default 9)")
    parser.add_argument("--methods", default="fs,grey",
                        help="dithering of the wave sets: fs, stucki, grey (default fs,grey)")
    args = parser.parse_args(argv)
    t0 = time.time()
    scenes = {name: scene_at(xy) for name, xy in PLACEMENTS.items()}
    scenes["turning-bar (near centre)"] = PRESETS_DIR / "turning-bar.toml"
    data = {}
    for name, scene in scenes.items():
        seq = render(scene, materialize=True)
        data[name] = (field_frames(seq, args.every),
                      orientation(seq.truth_second_moments[::args.every]))
    rows = {"moments2 (9 slots)": (_field_planes(strategy_encoding("moments2", "dithered")),
                                   covariance_moments2)}
    for method in args.methods.split(","):
        for label, waves in WAVE_SETS.items():
            planes = wave_planes(waves, method)
            for gamma in (0.0, 1.0):
                rows[f"{label}, {method}, γ = {gamma:g}"] = (
                    planes, lambda r, w=waves, g=gamma: covariance_of_waves(r, w, g))
    for base in ("dithered", "grey"):
        plan = strategy_encoding("fourier2", base)
        rows[f"fourier2+{base} (the strategy's planes)"] = (
            _field_planes(plan), lambda r, p=plan: covariance_fourier2(r, p))
    print(f"scenes and planes in {time.time() - t0:.1f} s", file=sys.stderr)
    names = list(data)
    print("| patterns | " + " | ".join(names) + " |")
    print("|---|" + "---|" * len(names))
    for label, (planes, covariance) in rows.items():
        flat = planes.reshape(len(planes), -1).T
        cells = []
        for name in names:
            frames, truth = data[name]
            err = angle_error(orientation(covariance((frames @ flat).astype(np.float64))),
                              truth)
            cells.append(f"{np.sqrt(np.mean(err**2)):.2f}° ({np.mean(err):+.2f})")
        print(f"| {label} | " + " | ".join(cells) + " |", flush=True)
    print(f"done in {time.time() - t0:.1f} s", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
