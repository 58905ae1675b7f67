"""Shared pieces of the hard-case tests (marker ``hard``): the moment patterns, sequences built
straight from frames, disk scenes at given positions, grey/dithered centroids and subprocess
helpers.

Helpers are handed out as session fixtures (``hc``, ``patterns``; tests/conftest.py imports
them), not imported by the tests.
"""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from types import SimpleNamespace

import numpy as np
import pytest
from dmdbench.bench.compute import InnerProducts
from dmdbench.contracts import geometry as geo
from dmdbench.contracts.patterns import moment_patterns
from dmdbench.controller.dsp import triple_centroids
from dmdbench.sequences import Sequence, measure, parse_scene, render

from tests.paths import REPO_ROOT

ROOT = REPO_ROOT


def sequence_of(frames: np.ndarray, packing: str = "uint8", period_ns: int = 45_000,
                source: str = "hard-case") -> Sequence:
    """A Sequence straight from frames, with its truth and bbox measured as the renderer does."""
    frames = np.ascontiguousarray(frames, dtype=np.uint8)
    bbox = measure.lit_bbox(frames, packing)
    truth = measure.truth_centroids(frames, packing, bbox)
    return Sequence(frames, packing, period_ns, truth, bbox, None, source)


def disk_scene(positions, radius_px: float, encoding: str = "uint8", supersample: int = 4,
               brightness: float = 1.0, shape: str | None = None) -> str:
    """Scene TOML with one frame per position: a polyline at waypoint k at frame k's mid time.

    ``shape`` replaces the disk's shape keys (e.g. 'shape = "rectangle"\\nwidth_px = 1\\n...')."""
    positions = [(float(x), float(y)) for x, y in positions]
    if len(positions) == 1:
        positions = positions * 2
        times = [22.5, 67.5]
        frames = 1
    else:
        times = [(k + 0.5) * 45 for k in range(len(positions))]
        frames = len(positions)
    pts = ", ".join(f"[{x!r}, {y!r}]" for x, y in positions)
    shape = shape or f'shape = "disk"\nradius_px = {radius_px!r}'
    return (f'[sequence]\nframes = {frames}\nencoding = "{encoding}"\n'
            f"supersample = {supersample}\n"
            f"[[objects]]\n{shape}\nbrightness = {brightness!r}\n"
            f'[objects.trajectory]\nkind = "polyline"\nwaypoints_px = [{pts}]\n'
            f"times_us = [{', '.join(f'{t!r}' for t in times)}]\n")


def render_text(text: str) -> Sequence:
    return render(parse_scene(text, "hard-case.toml"))


def inner(frames, packing, weights, backend="opencl") -> np.ndarray:
    return InnerProducts(weights, backend=backend)(frames, packing)


def centroids(frames, packing, encoding="grey", backend="opencl"):
    """(xy, valid) of every frame through the whole-frame inner products and the guarded DSP."""
    weights, scale = moment_patterns().weights(encoding)
    c = triple_centroids(inner(frames, packing, weights, backend).astype(np.float64), scale)
    return c.xy, c.valid


def rendering_bound_px(g1: float, radius_px: float, supersample: int,
                       brightness: float = 1.0) -> float:
    """Largest possible |rendered centroid − disk centre| (px, along x or y) of a uint8 disk.

    With R = 3·r the radius in mirrors, s = supersample, v_m the rendered value of mirror m
    (pixel / 255 / brightness) and c the centre, the error is Σ v_m (x_m − c) / Σ v_m, split as

      A  subsampling: in each row of subsamples the points inside the disk are an arithmetic
         progression (spacing 1/(3s) px) inside an interval symmetric about c, so their mean is
         within 1/(6s) px of c:                            |A| <= M / (6 s)
      B  each partly covered mirror's light sits at its centre, not at its covered subsamples':
         at most f(1 − f)/2 <= 1/8 mirror = 1/24 px per partial mirror:  |B| <= N_p / 24
      C  rounding to 1/255 of the brightness, only on partial mirrors (at most R + 1 mirrors
         from c):                                           |C| <= N_p (R + 1) / (3 · 510 · b)

    where N_p <= 8R + 4 (a circle crosses each of the <= 2R + 1 grid lines of either direction
    at most twice) and M = g1 / (255 b) the rendered mass in mirrors (plus N_p / 510 for A).
    """
    r_m = geo.SUPER * radius_px
    n_partial = 8 * np.ceil(r_m) + 4
    mass = g1 / (255.0 * brightness)
    a = (mass + n_partial / 510) / (6 * supersample)
    b = n_partial / 24
    c = n_partial * (r_m + 1) / (3 * 510 * brightness)
    return float((a + b + c) / mass) + 1e-9


def python_int_dot(frame: np.ndarray, weights: np.ndarray) -> int:
    """<frame, weights> with Python ints: no numpy integer arithmetic at all."""
    return sum(a * b for a, b in zip(frame.ravel().tolist(), weights.ravel().tolist(),
                                     strict=True) if a and b)


def run_python(code_or_args, *, timeout=120, **kw) -> subprocess.CompletedProcess:
    """``python -c code`` (a str) or ``python *args`` (a list) in the repository root."""
    args = ["-c", code_or_args] if isinstance(code_or_args, str) else list(code_or_args)
    return subprocess.run([sys.executable, *args], cwd=ROOT, env=child_env(), text=True,
                          capture_output=True, timeout=timeout, **kw)


CLI_WAITING = textwrap.dedent("""
    import sys, time
    import dmdbench.controller.run_file as run_file
    append = run_file.RunWriter.append

    def append_then_wait(self, **blocks):  # report the first flushed block, then give a signal
        append(self, **blocks)                # time (later ones: the median's tail on abort)
        if not getattr(self, "waited", False):
            self.waited = True
            print("flushed", len(blocks.get("valid", ())), file=sys.stderr, flush=True)
            time.sleep(60)

    run_file.RunWriter.append = append_then_wait
    from dmdbench.cli import main
    sys.exit(main(sys.argv[1:]))
""")
"""``python -c CLI_WAITING ARGS``: the CLI, whose run file reports its first block on stderr
("flushed <centroids>") and then waits 60 s for the test's signal."""


def child_env() -> dict:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT), env.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    return env


@pytest.fixture(scope="session")
def patterns():
    return moment_patterns()


@pytest.fixture(scope="session")
def hc():
    """The helpers above, as one namespace."""
    return SimpleNamespace(geo=geo, ROOT=ROOT, sequence_of=sequence_of, disk_scene=disk_scene,
                           render_text=render_text, inner=inner, centroids=centroids,
                           python_int_dot=python_int_dot, run_python=run_python,
                           rendering_bound_px=rendering_bound_px,
                           child_env=child_env, CLI_WAITING=CLI_WAITING)
