"""Scene specs: a TOML file that says what DMD 1 shows, parsed and validated strictly.

Units: positions and sizes in moment-grid pixels (``_px``; x = 1..256 left to right, y = 1..256
bottom to top; 1 px = 3 × 3 mirrors), times in µs (``_us``) with t = 0 at the start of frame 0,
angles in degrees counter-clockwise (y up). Frame k is drawn as the scene stands at its **mid
time** t_k = (k + 0.5)·frame_period. The full reference, with every key, is sequences/SCENES.md.

    [sequence]
    frames = 1609                 # required, integer >= 1
    frame_period_us = 45          # or frame_period_ns = 45000; default 45 µs; integer ns
    encoding = "binary"           # "binary" (default) | "uint8"
    supersample = 4               # subsamples per mirror along each axis, 1..16 (default 4)
    description = "..."           # optional text

    [[objects]]                   # at least one
    shape = "disk"                # disk | rectangle | ellipse | sprite
    radius_px = 5                 # disk; rectangle: width_px, height_px; ellipse: a_px, b_px;
                                  # sprite: file (.png/.npy, relative to the TOML),
                                  #         scale_px_per_pixel (default 1)
    brightness = 1.0              # 0..1; binary needs >= 0.5 (lit if coverage·brightness >= 0.5)
    rotation_deg = 0              # angle at t = 0
    spin_deg_per_ms = 0           # angular velocity
    name = "..."                  # optional
    [objects.trajectory]          # required; kind = static | linear | circle | lissajous |
    kind = "circle"               #   polyline | spline | random_walk (keys in SCENES.md)
    [objects.vibration]           # optional: amplitude_px, period_us, direction_deg, phase_deg
    [objects.spin_noise]          # optional: rate_rms_deg_per_ms, correlation_us, step_us, seed

Errors raise :class:`SceneError` naming the file, the dotted field and what is allowed.
"""

from __future__ import annotations

import math
import stat
from dataclasses import dataclass
from pathlib import Path
from typing import ClassVar

import numpy as np
from dmdbench.contracts.limits import (
    MAX_INPUT_BYTES,
    MAX_PERIOD_NS,
    MAX_SCENE_FRAMES,
    MAX_TRAJECTORY_STEPS,
)
from dmdbench.contracts.strict_toml import REQUIRED, Number, Table, parse, read_text
from dmdbench.sequences import shapes, trajectory
from dmdbench.sequences.fields import (
    ANY,
    MAX_SIZE_PX,
    PYTHON_SOURCE,
    SCENE,
    Choice,
    SceneError,
    Text,
    check_fields,
    from_table,
)
from dmdbench.sequences.shapes import Shape
from dmdbench.sequences.trajectory import SpinNoise, Trajectory, Vibration

DEFAULT_FRAME_PERIOD_US = 45
ENCODINGS = ("binary", "uint8")
SHAPE_NAMES = ("disk", "rectangle", "ellipse", "sprite")
TRAJECTORY_KINDS = ("static", "linear", "circle", "lissajous", "polyline", "spline", "random_walk")
SPLINE_BC = ("not-a-knot", "natural", "clamped", "periodic")
__all__ = ["MAX_SIZE_PX", "SceneError", "SCENE", "Scene", "SceneObject", "parse_scene",
           "load_scene"]


@dataclass(frozen=True, eq=False)
class SceneObject:
    """One object: a shape moving on a path, optionally vibrating and spinning."""

    shape: Shape
    trajectory: Trajectory
    brightness: float = 1.0
    rotation_deg: float = 0.0
    spin_deg_per_ms: float = 0.0
    vibration: Vibration | None = None
    name: str = ""
    spin_noise: SpinNoise | None = None

    RULES: ClassVar[dict] = {"brightness": Number(ge=0, le=1), "rotation_deg": ANY,
                             "spin_deg_per_ms": ANY, "name": Text()}

    def __post_init__(self):
        check_fields(self)
        _check_type(self, "shape", (shapes.Disk, shapes.Rectangle, shapes.Ellipse,
                                    shapes.Sprite))
        _check_type(self, "trajectory", TRAJECTORIES)
        _check_type(self, "vibration", (Vibration, type(None)))
        _check_type(self, "spin_noise", (SpinNoise, type(None)))

    def position_px(self, t_us):
        """Centre (x, y) in moment px at each time (µs)."""
        x, y = self.trajectory.at(t_us)
        if self.vibration is not None:
            dx, dy = self.vibration.offset(t_us)
            x, y = x + dx, y + dy
        return x, y

    def angle_rad(self, t_us):
        """Rotation angle (radians, counter-clockwise) at each time (µs)."""
        t_us = np.atleast_1d(np.asarray(t_us, dtype=np.float64))
        degrees = self.rotation_deg + self.spin_deg_per_ms * (t_us / 1000.0)
        if self.spin_noise is not None:
            degrees = degrees + self.spin_noise.angle_deg(t_us)
        return np.deg2rad(degrees)


@dataclass(frozen=True, eq=False)
class Scene:
    """A validated scene: what to render, frame by frame."""

    frames: int
    frame_period_ns: int
    objects: tuple[SceneObject, ...]
    encoding: str = "binary"
    supersample: int = 4
    description: str = ""
    text: str | None = None
    source: str = PYTHON_SOURCE

    RULES: ClassVar[dict] = {"frames": Number(ge=1, integer=True),
                             "frame_period_ns": Number(ge=1, le=MAX_PERIOD_NS, integer=True),
                             "encoding": Choice(ENCODINGS),
                             "supersample": Number(ge=1, le=16, integer=True),
                             "description": Text()}

    def __post_init__(self):
        check_fields(self, self.source)
        if self.frames > MAX_SCENE_FRAMES:
            raise SceneError(self.source, "sequence.frames",
                             f"{self.frames} frames; at most {MAX_SCENE_FRAMES} (they are "
                             "rendered chunk by chunk: split a longer scene)")
        objects = self.objects
        if isinstance(objects, SceneObject) or not isinstance(objects, list | tuple) \
                or not objects or not all(isinstance(o, SceneObject) for o in objects):
            raise SceneError(self.source, "objects", "must be one or more SceneObject, got "
                                                     f"{objects!r}")
        object.__setattr__(self, "objects", tuple(objects))
        for i, obj in enumerate(self.objects):
            _check_brightness(obj, self.encoding, self.source, f"objects[{i}].brightness")
        _check_walk_steps(self.objects, self.frames * self.frame_period_ns / 1000.0,
                          self.source)

    def frame_times_us(self) -> np.ndarray:
        """Mid time of every frame, t_k = (k + 0.5)·frame_period, in µs (float64)."""
        return (np.arange(self.frames, dtype=np.float64) + 0.5) * (self.frame_period_ns / 1000.0)


TRAJECTORIES = (trajectory.Static, trajectory.Linear, trajectory.Circle, trajectory.Lissajous,
                trajectory.Polyline, trajectory.Spline, trajectory.RandomWalk)


def _check_type(obj, name: str, allowed: tuple) -> None:
    value = getattr(obj, name)
    if not isinstance(value, allowed):
        names = " | ".join(a.__name__ for a in allowed if a is not type(None))
        raise SceneError(PYTHON_SOURCE, f"{type(obj).__name__}.{name}",
                         f"must be a {names}, got {value!r}")


def _check_brightness(obj: SceneObject, encoding: str, source: str, field: str) -> None:
    """A binary sequence lights a mirror where coverage·brightness >= 0.5."""
    if encoding == "binary" and obj.brightness < 0.5:
        raise SceneError(source, field, f"{obj.brightness:g} never lights a mirror in a binary "
                                        "sequence (lit if coverage·brightness >= 0.5): use "
                                        '>= 0.5 or encoding = "uint8"')


def _frame_period_ns(t: Table) -> int:
    """frame_period_ns (integer) or frame_period_us (number giving an integer ns)."""
    has_us, has_ns = t.has("frame_period_us"), t.has("frame_period_ns")
    if has_us and has_ns:
        raise t.error("frame_period_us", "give frame_period_us or frame_period_ns, not both")
    if has_ns:  # bounded as every instrument's clock is (contracts.ports.check_timing)
        return t.integer("frame_period_ns", ge=1, le=MAX_PERIOD_NS)
    period_us = t.number("frame_period_us", DEFAULT_FRAME_PERIOD_US, gt=0,
                         le=MAX_PERIOD_NS / 1000)
    period_ns = round(period_us * 1000.0)
    if period_ns < 1 or abs(period_us * 1000.0 - period_ns) > 1e-9 * max(1.0, period_ns):
        raise t.error("frame_period_us", f"{period_us:g} µs is not an integer number of ns; "
                                         "use a multiple of 0.001 µs (or frame_period_ns)")
    return period_ns


def _waypoint_times_us(t: Table, points) -> tuple[float, ...]:
    """Times of the waypoints: given (times_us) or from a constant speed_px_per_ms."""
    has_times, has_speed = t.has("times_us"), t.has("speed_px_per_ms")
    if has_times == has_speed:
        raise t.error("times_us", "give exactly one of times_us (one per waypoint) or "
                                  "speed_px_per_ms")
    if has_times:
        times = t.vector("times_us", len(points))
        if any(b <= a for a, b in zip(times, times[1:], strict=False)):
            raise t.error("times_us", f"must be strictly increasing, got {list(times)}")
        return times
    speed = t.number("speed_px_per_ms", gt=0)
    seg_px = np.hypot(*np.diff(np.asarray(points, dtype=np.float64), axis=0).T)
    if np.any(seg_px == 0):
        raise t.error("waypoints_px", "consecutive waypoints must differ when "
                                      "speed_px_per_ms sets the times")
    return tuple(float(v) for v in np.concatenate([[0.0], np.cumsum(seg_px)]) / speed * 1000.0)


def _parse_spline(t: Table) -> trajectory.Spline:
    points = t.points("waypoints_px", 2)
    times = _waypoint_times_us(t, points)
    bc = t.choice("bc_type", SPLINE_BC, "not-a-knot")
    if bc == "periodic" and points[0] != points[-1]:
        raise t.error("waypoints_px", 'bc_type = "periodic" needs the last waypoint equal to '
                                      "the first")
    spline = trajectory.Spline(points, times, bc)
    try:
        spline.at(np.asarray(times[:1]))
    except ValueError as exc:
        raise t.error("bc_type", f"scipy CubicSpline refused these waypoints: {exc}") from None
    return spline


def _parse_random_walk(t: Table, frame_period_us: float) -> trajectory.RandomWalk:
    walk = from_table(t, trajectory.RandomWalk, step_us=frame_period_us)
    bounds = walk.bounds_px
    if bounds is not None and not (bounds[0] < bounds[1] and bounds[2] < bounds[3]):
        raise t.error("bounds_px", f"must be [x_min, x_max, y_min, y_max] with min < max, "
                                   f"got {list(bounds)}")
    return walk


def _parse_trajectory(t: Table, frame_period_us: float) -> Trajectory:
    """One [objects.trajectory] table, by kind."""
    kind = t.choice("kind", TRAJECTORY_KINDS)
    simple = {"static": trajectory.Static, "linear": trajectory.Linear,
              "circle": trajectory.Circle, "lissajous": trajectory.Lissajous}
    if kind in simple:
        traj = from_table(t, simple[kind])
    elif kind == "polyline":
        points = t.points("waypoints_px", 2)
        traj = trajectory.Polyline(points, _waypoint_times_us(t, points))
    elif kind == "spline":
        traj = _parse_spline(t)
    else:
        traj = _parse_random_walk(t, frame_period_us)
    t.finish()
    return traj


def _load_sprite_image(path: Path) -> np.ndarray:
    """A .npy (bool, uint8 0..255 or float 0..1) or .png (grey = mean RGB × alpha) image: a
    regular file of at most MAX_INPUT_BYTES (a FIFO or a device is refused, never read)."""
    st = path.stat()
    if not stat.S_ISREG(st.st_mode):
        raise ValueError("not a regular file")
    if st.st_size > MAX_INPUT_BYTES:
        raise ValueError(f"{st.st_size:,} bytes, more than the limit of {MAX_INPUT_BYTES:,}")
    if path.suffix.lower() == ".npy":  # mapped first: a shape the file does not hold is
        image = np.array(np.load(path, mmap_mode="r", allow_pickle=False))  # refused unread
        if image.dtype == np.uint8:
            image = image / 255.0
    elif path.suffix.lower() == ".png":
        from matplotlib.image import imread

        image = imread(path)
        if image.ndim == 3:
            grey = image[..., :3].mean(axis=-1)
            image = grey * image[..., 3] if image.shape[-1] == 4 else grey
    else:
        raise ValueError("must be a .png or .npy file")
    image = np.asarray(image, dtype=np.float64)
    if image.ndim != 2 or image.size == 0:
        raise ValueError(f"must hold a 2-D image, got shape {image.shape}")
    if not np.all(np.isfinite(image)) or image.min() < 0 or image.max() > 1:
        raise ValueError("values must be 0..1 (float), 0..255 (uint8) or bool")
    return image


def _parse_shape(t: Table, base_dir: Path) -> Shape:
    """The shape keys of one [[objects]] table."""
    kind = t.choice("shape", SHAPE_NAMES)
    convex = {"disk": shapes.Disk, "rectangle": shapes.Rectangle, "ellipse": shapes.Ellipse}
    if kind in convex:
        return from_table(t, convex[kind])
    file = t.string("file")
    scale = t.get("scale_px_per_pixel", shapes.Sprite.RULES["scale_px_per_pixel"], 1.0)
    path = (base_dir / file).resolve()
    try:
        image = _load_sprite_image(path)
    except (OSError, ValueError) as exc:
        raise t.error("file", f"cannot use sprite {path}: {exc}") from None
    return shapes.Sprite(image, scale, str(path))


def _parse_vibration(t: Table | None) -> Vibration | None:
    if t is None:
        return None
    vib = from_table(t, Vibration)
    t.finish()
    return vib


def _parse_spin_noise(t: Table | None, frame_period_us: float) -> SpinNoise | None:
    if t is None:
        return None
    noise = from_table(t, SpinNoise, step_us=frame_period_us, seed=0)
    t.finish()
    return noise


def _parse_object(t: Table, encoding: str, frame_period_us: float, base_dir: Path):
    """One [[objects]] table."""
    shape = _parse_shape(t, base_dir)
    rules = SceneObject.RULES
    obj = SceneObject(
        shape=shape,
        brightness=t.get("brightness", rules["brightness"], 1.0),
        rotation_deg=t.get("rotation_deg", rules["rotation_deg"], 0.0),
        spin_deg_per_ms=t.get("spin_deg_per_ms", rules["spin_deg_per_ms"], 0.0),
        name=t.get("name", rules["name"], ""),
        trajectory=_parse_trajectory(t.table("trajectory", True), frame_period_us),
        vibration=_parse_vibration(t.table("vibration", False)),
        spin_noise=_parse_spin_noise(t.table("spin_noise", False), frame_period_us),
    )
    _check_brightness(obj, encoding, t.file, t.field("brightness"))
    t.finish()
    return obj


def parse_scene(text: str, source: str = "<string>", base_dir=None) -> Scene:
    """Validate scene TOML ``text``; ``source`` names it in errors, ``base_dir`` (default the
    working directory) resolves sprite files."""
    root = Table(parse(text, source, SCENE), "", source, SCENE)
    seq = root.table("sequence", True)
    rules = Scene.RULES
    frames = seq.get("frames", rules["frames"])
    period_ns = _frame_period_ns(seq)
    encoding = seq.get("encoding", rules["encoding"], "binary")
    supersample = seq.get("supersample", rules["supersample"], 4)
    description = seq.get("description", rules["description"], "")
    seq.finish()
    items = root.raw("objects", REQUIRED, "an array of [[objects]] tables")
    if not isinstance(items, list) or not items or not all(isinstance(o, dict) for o in items):
        raise root.error("objects", "must be one or more [[objects]] tables")
    base = Path(base_dir) if base_dir is not None else Path.cwd()
    objects = tuple(_parse_object(Table(o, f"objects[{i}]", source, SCENE), encoding,
                                  period_ns / 1000.0, base) for i, o in enumerate(items))
    root.finish()
    return Scene(frames, period_ns, objects, encoding, supersample, description, text, source)


def _check_walk_steps(objects, duration_us: float, source: str) -> None:
    """A random walk's steps over the sequence (duration / step_us, each one drawn and kept)
    within contracts.limits.MAX_TRAJECTORY_STEPS, before any is drawn."""
    for i, obj in enumerate(objects):
        walk = obj.trajectory
        if isinstance(walk, trajectory.RandomWalk):
            steps = math.ceil(duration_us / walk.step_us) + 1
            if steps > MAX_TRAJECTORY_STEPS:
                raise SceneError(source, f"objects[{i}].trajectory.step_us",
                                 f"{walk.step_us:g} µs over the sequence's {duration_us:g} µs "
                                 f"is {steps:,} steps, more than the limit of "
                                 f"{MAX_TRAJECTORY_STEPS:,}; use a step of at least "
                                 f"{duration_us / (MAX_TRAJECTORY_STEPS - 1):.3g} µs")


def load_scene(path) -> Scene:
    """Read and validate a scene TOML file (sprites resolve relative to it)."""
    path = Path(path)
    return parse_scene(read_text(path, SCENE), str(path), path.parent)
