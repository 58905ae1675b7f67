"""``dmdbench selftest``: is the bench what the controller expects, and does it track?

Checks, one row each (name, PASS/FAIL, detail):

- identify <kind>: each device answers ``*IDN?``, is the right kind (its model up to the first
  '-' names it: projector, pattern_dmd, detector) and speaks this protocol version
  (contracts.protocol.spec.PROTOCOL_VERSION, 2; drivers of a vendor API,
  ``speaks_protocol = False``: alp://, spcm://, have no protocol version);
- timing read-back: every clock set reads back exactly as set (each value named, with its unit);
- pattern round trip: the CRC-32 the pattern DMD answers for the moment patterns equals the
  host's (``zlib.crc32`` of the packed bytes), on upload and on ``patterns_crc``;
- static scene run: the controller runs a short known scene (the first frames of the
  static-disk preset) to the end, with no broken slot;
- static scene centroid: the mean centroid is within ``tolerance_px`` of the scene's truth.

A check that raises fails with the exception as its detail; the following checks still run.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import asdict, dataclass

import numpy as np

from dmdbench.contracts.ports import pattern_crc
from dmdbench.contracts.protocol.client import identity_kind, protocol_version
from dmdbench.contracts.protocol.spec import KINDS, PROTOCOL_VERSION
from dmdbench.controller.firmware import Controller
from dmdbench.controller.settings import RunSettings

SCENE = "static-disk"
SCENE_FRAMES = 60
PATTERN_PERIOD_NS = 45_000
TOLERANCE_PX = 1.0


@dataclass(frozen=True)
class Check:
    name: str
    passed: bool
    detail: str

    def as_dict(self) -> dict:
        return asdict(self)


def run_selftest(hardware="emulated://", *, sequence=None, patterns=None,
                 tolerance_px: float = TOLERANCE_PX,
                 controller_options: dict | None = None) -> list[Check]:
    """Every check against ``hardware`` (a spec for ``controller.drivers.open_hardware`` or a
    hardware object); never raises for a failing device, only reports it."""
    from dmdbench.controller.drivers.vendor import MissingDriverLibrary

    try:
        hw, owned = _open(hardware)
    except MissingDriverLibrary:
        raise  # software missing on this host, not a failing device: the CLI says so, exit 2
    except Exception as exc:  # a bad spec, a missing port: the first (and only) row says so
        return [Check("open hardware", False, f"{type(exc).__name__}: {exc}")]
    try:
        from dmdbench.contracts.patterns import moment_patterns

        patterns = patterns or moment_patterns()
        checks = [_checked(f"identify {kind}", lambda k=kind: _identity(hw, k)) for kind in KINDS]
        checks.append(_checked("timing read-back", lambda: _timing(hw)))
        checks.append(_checked("pattern round trip", lambda: _patterns(hw, patterns)))
        checks.extend(_scene_checks(hw, sequence, patterns, tolerance_px,
                                    controller_options or {}))
        return checks
    finally:
        if owned and hasattr(hw, "close"):  # optional: a caller's own instruments may not close
            hw.close()


def format_table(checks: list[Check]) -> str:
    """A plain-text table: one row per check, and a last line with the verdict."""
    width = max(len(c.name) for c in checks)
    rows = [f"{'check':<{width}}  result  detail", f"{'-' * width}  ------  ------"]
    rows += [f"{c.name:<{width}}  {'PASS' if c.passed else 'FAIL':<6}  {c.detail}"
             for c in checks]
    failed = sum(not c.passed for c in checks)
    rows.append("all checks passed" if not failed else f"{failed} of {len(checks)} checks FAILED")
    return "\n".join(rows)


# -- the checks ---------------------------------------------------------------------------------


def _checked(name: str, check: Callable[[], tuple[bool, str]]) -> Check:
    try:
        passed, detail = check()
    except Exception as exc:  # the row reports it; the next check still runs
        passed, detail = False, f"{type(exc).__name__}: {exc}"
    return Check(name, bool(passed), detail)


def _identity(hw, kind: str) -> tuple[bool, str]:
    device = getattr(hw, kind)
    idn = device.identify()
    claimed, version = identity_kind(idn), protocol_version(idn)
    if claimed != kind:
        return False, f"{idn}: answers as {claimed!r}, expected a {kind} (swapped URLs?)"
    if getattr(device, "speaks_protocol", True) and version != PROTOCOL_VERSION:
        return False, f"{idn}: protocol {version}, expected {PROTOCOL_VERSION}"
    return True, f"*IDN? {idn}"


TIMING_FIELDS = {
    "projector": (("frame period", "ns"), ("phase", "ns"), ("loop", "")),
    "pattern_dmd": (("pattern period", "ns"), ("phase", "ns")),
    "detector": (("sample period", "ns"),),
}
"""The name and unit of each value a device's timing reads back, in its port's order."""


def _timing(hw) -> tuple[bool, str]:
    wanted = {"projector": (45_000, 0, False), "pattern_dmd": (PATTERN_PERIOD_NS, 1_000),
              "detector": (0,)}
    hw.projector.set_timing(*wanted["projector"])
    hw.pattern_dmd.set_timing(*wanted["pattern_dmd"])
    hw.detector.configure(gain=1.0, sample_period_ns=0)
    got = {"projector": tuple(hw.projector.timing()),
           "pattern_dmd": tuple(hw.pattern_dmd.timing()),
           "detector": (hw.detector.configuration().get("sample_period_ns"),)}
    bad = [f"{k}: set {labelled(k, wanted[k])}, read {labelled(k, got[k])}" for k in wanted
           if tuple(type(w)(g) for w, g in zip(wanted[k], got[k], strict=False)) != wanted[k]]
    return not bad, "; ".join(bad) or "; ".join(f"{k} {labelled(k, got[k])}" for k in got)


def labelled(kind: str, values) -> str:
    """A device's timing values with their names and units: "frame period 45000 ns, phase
    0 ns, loop off" (a value beyond the known fields keeps its position as its name)."""
    fields = TIMING_FIELDS[kind]
    parts = []
    for i, value in enumerate(values):
        name, unit = fields[i] if i < len(fields) else (f"value {i + 1}", "")
        if isinstance(value, bool):
            text = "on" if value else "off"
        else:
            text = f"{value} {unit}".rstrip()
        parts.append(f"{name} {text}")
    return ", ".join(parts)


def _patterns(hw, patterns) -> tuple[bool, str]:
    host = pattern_crc(patterns.binary)
    upload = int(hw.pattern_dmd.load_patterns(patterns.binary)) & 0xFFFFFFFF
    stored = int(hw.pattern_dmd.patterns_crc()) & 0xFFFFFFFF
    ok = upload == host == stored
    return ok, (f"CRC-32 0x{host:08x} of {patterns.count} patterns" if ok else
                f"host 0x{host:08x}, upload answered 0x{upload:08x}, stored 0x{stored:08x}")


def _scene_checks(hw, sequence, patterns, tolerance_px, options) -> list[Check]:
    result = {}

    def run():
        seq = sequence if sequence is not None else known_scene()
        controller = Controller(hw, **options)
        controller.configure(seq, patterns, PATTERN_PERIOD_NS, RunSettings(median=1))
        controller.arm()
        blocks = []
        report = controller.run(on_block=blocks.append)
        result.update(seq=seq, blocks=blocks, report=report)
        s = report.stats
        ok = (report.status == "complete" and report.centroids > 0 and s["broken_slots"] == 0
              and s["resyncs"] == 0)
        return ok, (f"{report.centroids} centroids, {s['broken_slots']} broken slots, "
                    f"{s['resyncs']} resyncs, state {controller.state.value}")

    def centroid():
        if not result:
            return False, "no run to measure (see the row above)"
        xy = np.concatenate([b.centroid for b in result["blocks"]])
        valid = np.concatenate([b.valid for b in result["blocks"]])
        truth = np.nanmean(np.asarray(result["seq"].truth_centroid_grid), axis=0)
        if not valid.any():
            return False, "no valid centroid (no light reached the detector?)"
        mean = xy[valid].mean(axis=0)
        err = float(np.hypot(*(mean - truth)))
        return err <= tolerance_px, (f"mean centroid x {mean[0]:.3f} px, y {mean[1]:.3f} px "
                                     f"vs truth x {truth[0]:.3f} px, y {truth[1]:.3f} px: "
                                     f"{err:.3f} px apart (limit {tolerance_px} px), "
                                     f"{int(valid.sum())} valid centroids")

    return [_checked("static scene run", run), _checked("static scene centroid", centroid)]


def known_scene(frames: int = SCENE_FRAMES):
    """The first ``frames`` frames of the static-disk preset (a disk at rest at (128.5, 128.5))."""
    from dmdbench.sequences.sequence_file import Sequence, load_sequence

    full = load_sequence(SCENE)
    bbox = None if full.bbox is None else full.bbox[:frames]
    return Sequence(full.frames[:frames], full.packing, full.frame_period_ns,
                    full.truth_centroid_grid[:frames], bbox, full.scene, f"{SCENE}[:{frames}]")


def _open(hardware):
    if not isinstance(hardware, str):
        return hardware, False
    from dmdbench.hardware import open_hardware

    return open_hardware(hardware), True
