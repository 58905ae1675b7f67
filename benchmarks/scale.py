"""Benchmark `dmdbench run` at scale: wall time, emulated bench time and peak memory.

    python benchmarks/scale.py --json [--cases exp2,scene-1609,file-1609,...] [--keep DIR]

Cases (each one `dmdbench run ... --pattern-time-us 45 -o RUN.h5` in a subprocess of its own,
so its peak RSS is its own, read from os.wait4's rusage):

- ``exp2``: ``dmdbench run --sequence exp2 --pattern-time-us 45``, the paper's second
  experiment (66 600 frames, 3 s of bench, 22 200 centroids);
- ``scene-N`` for N = 1609, 22200, 222000: exp2's scene with N frames, rendered;
- ``file-N``: the same N frames written to a sequence file first (``dmdbench author``, timed
  apart as author_s, in its own subprocess too) and read from it;
- files written by other tools (issue 26), the same N frames written with plain h5py (timed
  apart as write_s): ``h5py1-N`` one frame per gzip chunk (h5py's default level 4),
  ``h5py16-N`` 16 frames per gzip chunk, ``raw-N`` one frame per uncompressed chunk; and
  ``video-N``: the field's 768 × 768 mirrors averaged to 256 × 256 grey pixels, written as an
  H.264 video (imageio-ffmpeg, crf 10) and imported (``dmdbench import --binarize
  threshold:128``, timed apart as import_s).

``--scene circle`` takes a 10 px disk on a slow circle (radius 60 px, one turn in 3 s) instead
of exp2's turning bar (the file case of issue 26's "must show": ``--scene circle --cases
scene-66600,h5py1-66600``).

For each case: ``wall_s``, ``cpu_s`` (user + system of the subprocess: on a shared machine
the wall time also counts other people's work), ``bench_s`` (frames × 45 µs, the bench time
emulated), ``realtime_factor`` = bench_s / wall_s (>= 1: as fast as the bench itself),
``frames_per_s``, ``peak_rss_mb``, and the 1-minute load average before it ran.

What it timed is checked (``checks``; exit status 1 and a line on stderr for each failure):
every run file reads back complete with exactly the triples the schedule gives (N // 3 at
45 µs patterns on 45 µs frames, whole passes only), every centroid valid; a file case
(file, h5py1, h5py16, raw) gives the same intensities and centroids as its scene case, bit
for bit; a video case's tracking RMSE is within 0.5 px of its scene case's (its frames went
through a codec and a threshold). Each file case reports ``cpu_ratio_to_scene`` and
``wall_ratio_to_scene`` (its scene case measured in the same run). The targets (exp2
<= 3 s wall and >= real time, peak RSS < 1 GiB) are reported, not checked: they depend on the
machine and its load.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from dmdbench.controller.run_file import read_run  # noqa: E402

PATTERN_TIME_US = 45
FRAME_PERIOD_NS = 45_000
SIZES = (1609, 22200, 222000)
CASES = ("exp2", *(f"{kind}-{n}" for n in SIZES for kind in ("scene", "file")))
EXP2 = ROOT / "sequences" / "presets" / "exp2.toml"
CIRCLE = """# a 10 px disk on a slow circle (one turn in 3 s)
[sequence]
frames = 66600
frame_period_us = 45
encoding = "binary"

[[objects]]
shape = "disk"
radius_px = 10

[objects.trajectory]
kind = "circle"
center_px = [128.5, 128.5]
radius_px = 60
period_us = 3000000
"""
PLAIN = {"h5py1": dict(chunks=1, compression="gzip"), "h5py16": dict(chunks=16,
                                                                     compression="gzip"),
         "raw": dict(chunks=1, compression=None)}
"""Files as another tool writes them with h5py: frames per chunk and compression."""
FILE_KINDS = ("file", *PLAIN)
VIDEO_RMSE_TOLERANCE_PX = 0.5
RSS_LIMIT_MB = 1024.0
WALL_TARGET_S = 3.0


def _measured(argv: list[str]) -> dict:
    """Run ``argv`` in a subprocess: wall_s, cpu_s, peak_rss_mb (its own, from wait4)."""
    load = os.getloadavg()[0]
    with tempfile.TemporaryFile() as out, tempfile.TemporaryFile() as err:
        t0 = time.perf_counter()
        proc = subprocess.Popen(argv, cwd=ROOT, stdout=out, stderr=err)
        _, status, usage = os.wait4(proc.pid, 0)
        wall = time.perf_counter() - t0
        proc.returncode = os.waitstatus_to_exitcode(status)
        out.seek(0)
        err.seek(0)
        texts = out.read().decode(errors="replace"), err.read().decode(errors="replace")
    return {"wall_s": round(wall, 3), "cpu_s": round(usage.ru_utime + usage.ru_stime, 3),
            "peak_rss_mb": round(usage.ru_maxrss / 1024.0, 1), "load_1min": round(load, 2),
            "rc": proc.returncode, "stdout": texts[0], "stderr": texts[1]}


def _scene_file(frames: int, directory: Path, scene: str = "exp2") -> Path:
    """exp2's scene (or CIRCLE) with ``frames`` frames."""
    base = EXP2.read_text() if scene == "exp2" else CIRCLE
    text = re.sub(r"(?m)^frames = \d+$", f"frames = {frames}", base)
    path = directory / f"{scene}-{frames}.toml"
    path.write_text(text)
    return path


def _write_plain(scene_path: Path, out: Path, chunks: int, compression) -> None:
    """The scene's frames as a plain h5py user writes them (frames, packing, period, truth)."""
    import h5py
    from dmdbench.sequences.renderer import render

    seq = render(scene_path)
    with h5py.File(out, "w") as f:
        f.attrs["format"] = "dmdbench.sequence"
        f.attrs["format_version"] = 1
        f.attrs["frame_period_ns"] = seq.frame_period_ns
        ds = f.create_dataset("frames", shape=seq.frames.shape, dtype=np.uint8,
                              chunks=(chunks, *seq.frames.shape[1:]), compression=compression)
        ds.attrs["packing"] = seq.packing
        for k0, block in seq.frames.chunks():
            ds[k0:k0 + len(block)] = block
        f["truth/centroid_grid"] = seq.truth_centroid_grid


def _write_video(scene_path: Path, out: Path) -> None:
    """The scene's moment field as a 256 × 256 grey H.264 video (3 × 3 mirrors a pixel)."""
    import imageio
    from dmdbench.contracts import geometry
    from dmdbench.sequences.renderer import render

    seq = render(scene_path)
    rows, cols = geometry.FIELD
    with imageio.get_writer(out, format="FFMPEG", fps=1000, codec="libx264",
                            macro_block_size=1, output_params=["-crf", "10"]) as video:
        for _, block in seq.frames.chunks():
            lit = geometry.unpack_binary(block)[:, rows, cols].astype(np.float32)
            grey = lit.reshape(len(block), 256, 3, 256, 3).mean(axis=(2, 4)) * 255
            for frame in np.rint(grey).astype(np.uint8):
                video.append_data(frame)


def _prepare(kind: str, frames: int, directory: Path, scene: str) -> tuple[str, dict]:
    """The --sequence of a case and what making it cost (author_s, write_s or import_s)."""
    scene_path = _scene_file(frames, directory, scene)
    if kind == "scene":
        return str(scene_path), {}
    seq_file = directory / f"{scene}-{kind}-{frames}.h5"
    if kind == "file":
        made = _measured(_dmdbench("author", str(scene_path), "-o", str(seq_file), "--force"))
        return str(seq_file), {"author_s": made["wall_s"],
                               "author_peak_rss_mb": made["peak_rss_mb"], "rc": made["rc"],
                               "stderr": made["stderr"]}
    t0 = time.perf_counter()
    if kind in PLAIN:
        _write_plain(scene_path, seq_file, PLAIN[kind]["chunks"], PLAIN[kind]["compression"])
        return str(seq_file), {"write_s": round(time.perf_counter() - t0, 3)}
    video = directory / f"{scene}-{frames}.mp4"
    _write_video(scene_path, video)
    made = _measured(_dmdbench("import", str(video), "-o", str(seq_file), "--force",
                               "--binarize", "threshold:128"))
    return str(seq_file), {"write_s": round(time.perf_counter() - t0, 3),
                           "import_s": made["wall_s"], "import_cpu_s": made["cpu_s"],
                           "import_peak_rss_mb": made["peak_rss_mb"], "rc": made["rc"],
                           "stderr": made["stderr"]}


def _dmdbench(*args: str) -> list[str]:
    return [sys.executable, "-m", "dmdbench.cli", *args]


def _case(name: str, directory: Path, scene: str = "exp2") -> dict:
    """Run one case; its measurements, its frames and its run file."""
    kind, _, size = name.partition("-")
    frames = 66_600 if kind == "exp2" else int(size)
    result: dict = {"case": name, "frames": frames}
    if kind == "exp2":
        sequence = "exp2"
    else:
        sequence, made = _prepare(kind, frames, directory, scene)
        rc, stderr = made.pop("rc", 0), made.pop("stderr", "")
        result.update(made)
        if rc:
            result["error"] = stderr.strip().splitlines()[-1:]
            return result
    run = directory / f"run-{name}.h5"
    measured = _measured(_dmdbench("run", "--sequence", sequence, "--pattern-time-us",
                                   str(PATTERN_TIME_US), "-o", str(run), "--force"))
    bench_s = frames * FRAME_PERIOD_NS / 1e9
    result.update({k: measured[k] for k in ("wall_s", "cpu_s", "peak_rss_mb", "load_1min")},
                  bench_s=bench_s, realtime_factor=round(bench_s / measured["wall_s"], 3),
                  frames_per_s=round(frames / measured["wall_s"], 1), run_file=str(run))
    if measured["rc"]:
        result["error"] = measured["stderr"].strip().splitlines()[-1:]
    return result


def _scene_twin(name: str) -> str | None:
    kind, _, size = name.partition("-")
    return f"scene-{size}" if kind in (*FILE_KINDS, "video") else None


def _check(results: list[dict]) -> list[str]:
    """What the runs must hold (module docstring); the failures, each a line."""
    failures, streams = [], {}
    for r in results:
        if "error" in r:
            failures.append(f"{r['case']}: the command failed: {r['error']}")
            continue
        run = read_run(r["run_file"], load_patterns=False)
        want = r["frames"] // 3
        got = len(run.centroid)
        if run.status != "complete":
            failures.append(f"{r['case']}: run file {run.status}, not complete")
        if got != want or len(run.intensities) != 3 * want:
            failures.append(f"{r['case']}: {got} centroids and {len(run.intensities)} "
                            f"slots, the schedule gives {want} and {3 * want}")
        if not np.all(run.valid):
            failures.append(f"{r['case']}: {int((~run.valid).sum())} invalid centroids")
        r["centroids"] = got
        streams[r["case"]] = (run.intensities, run.centroid)
    by = {r["case"]: r for r in results if "error" not in r}
    for name, (intensities, centroid) in streams.items():
        twin_name = _scene_twin(name)
        twin = streams.get(twin_name) if twin_name else None
        if twin is None:
            continue
        by[name]["cpu_ratio_to_scene"] = round(by[name]["cpu_s"] / by[twin_name]["cpu_s"], 2)
        by[name]["wall_ratio_to_scene"] = round(by[name]["wall_s"] / by[twin_name]["wall_s"], 2)
        if name.startswith("video-"):
            got, want = _tracking_rmse(by[name]["run_file"]), _tracking_rmse(
                by[twin_name]["run_file"])
            by[name]["rmse_px"], by[twin_name]["rmse_px"] = round(got, 3), round(want, 3)
            if not abs(got - want) <= VIDEO_RMSE_TOLERANCE_PX:
                failures.append(f"{name}: tracking RMSE {got:.3f} px, the scene's {want:.3f}")
        elif not (np.array_equal(intensities, twin[0]) and np.array_equal(centroid, twin[1])):
            failures.append(f"{name}: intensities or centroids differ from the rendered scene's")
    return failures


def _tracking_rmse(run_file: str) -> float:
    """(a) of a run file's raw centroids against its own /truth windows' frames: the mean
    radial error of the valid centroids against the window truth (what the run printed is
    not kept; this is the window figure, enough to compare two runs of one motion)."""
    run = read_run(run_file, load_patterns=False)
    ok = run.valid & run.truth_valid
    d = run.centroid[ok] - run.truth[ok]
    return float(np.sqrt(np.mean(np.sum(d * d, axis=1))))


def _targets(results: list[dict]) -> dict:
    by = {r["case"]: r for r in results if "error" not in r}
    out = {}
    if "exp2" in by:
        e = by["exp2"]
        out["exp2_wall_le_3_s"] = e["wall_s"] <= WALL_TARGET_S
        out["exp2_at_least_real_time"] = e["realtime_factor"] >= 1.0
        out["exp2_peak_rss_lt_1_gib"] = e["peak_rss_mb"] < RSS_LIMIT_MB
    if "file-66600" in by:
        out["file_3_s_peak_rss_lt_1_gib"] = by["file-66600"]["peak_rss_mb"] < RSS_LIMIT_MB
    for name in ("scene-222000", "file-222000"):
        if name in by:
            out[f"{name}_completed"] = True
    return out


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true", help="print JSON (default: a table)")
    parser.add_argument("--cases", default=",".join(CASES),
                        help=f"comma-separated, of {', '.join(CASES)} (also file-66600, "
                             "scene-N, h5py1-N, h5py16-N, raw-N, video-N for any N)")
    parser.add_argument("--keep", type=Path, help="keep the sequence and run files here")
    parser.add_argument("--scene", choices=("exp2", "circle"), default="exp2",
                        help="the motion of the scene and file cases (default exp2's bar)")
    args = parser.parse_args(argv)
    cases = [c.strip() for c in args.cases.split(",") if c.strip()]
    with tempfile.TemporaryDirectory() as tmp:
        directory = args.keep or Path(tmp)
        directory.mkdir(parents=True, exist_ok=True)
        results = []
        for name in cases:
            results.append(_case(name, directory, args.scene))
            print(f"{name}: {results[-1].get('wall_s')} s", file=sys.stderr)
        failures = _check(results)
    for r in results:
        r.pop("run_file", None)
    report = {"pattern_time_us": PATTERN_TIME_US, "cpu_count": os.cpu_count(),
              "cases": results, "targets": _targets(results), "checks": failures or "ok"}
    if args.json:
        print(json.dumps(report, indent=2))
    else:
        print(f"{'case':>14} {'frames':>7} {'wall s':>7} {'cpu s':>7} {'bench s':>8} "
              f"{'x real':>7} {'frames/s':>9} {'RSS MB':>7}")
        for r in results:
            if "error" in r:
                print(f"{r['case']:>14} failed: {r['error']}")
                continue
            print(f"{r['case']:>14} {r['frames']:>7} {r['wall_s']:>7.2f} {r['cpu_s']:>7.2f} "
                  f"{r['bench_s']:>8.3f} {r['realtime_factor']:>7.3f} "
                  f"{r['frames_per_s']:>9.0f} {r['peak_rss_mb']:>7.0f}")
    for failure in failures:
        print(f"scale.py: {failure}", file=sys.stderr)
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
