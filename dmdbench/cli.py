"""``dmdbench``: the command line. Each sub-command lives in its own small function.

Errors a user can fix (bad TOML, bad files, existing outputs) print one line naming the file,
the field and the fix, and exit with status 2; ``--debug`` shows the traceback instead.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from dmdbench import DEFAULT_MEDIAN, median_length
from dmdbench.corrections import add_correction_arguments
from dmdbench.output_files import refuse_existing
from dmdbench.plan import add_config_arguments

EXIT_USAGE = 2


def _add_run(sub):
    p = sub.add_parser("run", help="one run of a sequence on the bench, written to a run file")
    p.add_argument("--sequence", default="fig5",
                   help="preset name, scene .toml or sequence .h5 (default fig5)")
    p.add_argument("--pattern-time-us", type=float, default=45.0,
                   help="DMD 2 pattern period in µs (45 → ~7400 Hz, 166 → ~2000 Hz)")
    p.add_argument("--pattern-phase-ns", type=int, default=0,
                   help="start of the first pattern slot in ns on the projector's time axis "
                        "(default 0: with frame 0)")
    p.add_argument("--encoding", choices=["dithered", "grey"], default="dithered",
                   help="binary dithered patterns (as on the DMD) or ideal grey ones")
    p.add_argument("--backend", choices=["opencl", "numpy"], default="opencl",
                   help="compute backend of the emulated bench (--hardware emulated://; "
                        "default opencl, both exact)")
    p.add_argument("--median", type=median_length, default=DEFAULT_MEDIAN,
                   help=f"median filter length over centroids (1: off; default "
                        f"{DEFAULT_MEDIAN})")
    p.add_argument("--hardware", default="emulated://",
                   help='instruments: "emulated://" (default), one serial URL, or '
                        '"projector=URL,pattern_dmd=URL,detector=URL"')
    p.add_argument("--sample-period-ns", type=int, default=0,
                   help="detector sampling (0: one integrated sample per pattern slot)")
    add_config_arguments(p)
    add_correction_arguments(p)
    p.add_argument("-o", "--output", required=True, help="run file to write (HDF5)")
    p.add_argument("--force", action="store_true", help="overwrite an existing output")
    p.set_defaults(func=cmd_run)


def cmd_run(args) -> int:
    """A run through the firmware controller on ``--hardware``; exit 1 on a FAULT (the run
    file keeps every block acquired before it, marked aborted with the cause).

    ``--config`` / ``--seed`` are the emulated bench's physics (refused on real instruments
    unless ``ideal``); ``--background`` and ``--deconvolve-tau-us`` the controller's
    corrections (dmdbench.corrections). ``--encoding grey`` (ideal undithered patterns,
    which no binary DMD can show) takes the direct emulated path instead, and only with the
    emulated bench and no corrections."""
    from bench.config import load_config
    from contracts.patterns.bitplanes import check_plane_time
    from contracts.ports import HardwareError
    from contracts.units import us_to_ns
    from controller.firmware import ControllerFault
    from dmdbench.run import emulated_spec, run_with_controller
    from sequences.sequence_file import load_sequence

    refuse_existing([args.output], args.force)
    check_plane_time(us_to_ns(args.pattern_time_us, "--pattern-time-us"))
    if args.encoding == "grey":
        _check_grey(args)
    config = load_config(args.config)
    seq = load_sequence(args.sequence)
    try:
        result = run_with_controller(
            seq, args.pattern_time_us, args.output, encoding=args.encoding,
            hardware=emulated_spec(args.hardware, args.backend),
            phase_ns=args.pattern_phase_ns, median=args.median, force=args.force,
            detector_sample_period_ns=args.sample_period_ns, config=config,
            seed=args.seed, background=args.background,
            background_passes=args.background_passes,
            detector_tau_ns=args.detector_tau_ns)
    except (ControllerFault, HardwareError) as exc:
        if args.debug:
            raise
        kept = (f"; {args.output} keeps every block before it, marked aborted"
                if Path(args.output).exists() else "")
        print(f"dmdbench run: {exc}{kept}", file=sys.stderr)
        return 1
    s = result.summary()
    print(f"{args.output}: {s['frames']} centroids ({s['valid_frames']} valid) at "
          f"{s['frame_rate_hz']:.0f} Hz; tracking RMSE r = {s['rmse_px']['r']:.3f} px, "
          f"window RMSE r = {s['rmse_window_px']['r']:.3f} px; {s['wall_s']:.2f} s")
    print(f"bench config {config.name}{_corrections_text(result.corrections)}")
    return 0


def _corrections_text(corrections: dict | None) -> str:
    """"; background measured (b = …), deconvolved (τ = … µs)" for the run's summary line."""
    if not corrections:
        return ""
    parts = []
    if corrections["background"] != "none":
        values = ", ".join(f"{b:.4g}" for b in corrections["background_values"])
        parts.append(f"background {corrections['background']} ({values})")
    if "detector_tau_ns" in corrections:
        parts.append(f"deconvolved (τ = {corrections['detector_tau_ns'] / 1000:.3f} µs, "
                     f"{corrections['deconvolution']})")
    return "; " + ", ".join(parts) if parts else "; no corrections"


def _check_grey(args) -> None:
    """``--encoding grey`` needs the emulator's ideal DMD: a real one shows binary planes."""
    if not args.hardware.startswith("emulated://"):
        raise ValueError(f"--encoding grey needs --hardware emulated:// (a DMD shows binary "
                         f"patterns only), not {args.hardware!r}; use --encoding dithered")


def _add_selftest(sub):
    p = sub.add_parser("selftest", help="check the instruments: identity, timing, patterns, "
                                        "a known static scene")
    p.add_argument("--hardware", default="emulated://",
                   help='"emulated://" (default), one serial URL, or '
                        '"projector=URL,pattern_dmd=URL,detector=URL"')
    p.add_argument("--json", action="store_true", help="print the checks as JSON")
    p.set_defaults(func=cmd_selftest)


def cmd_selftest(args) -> int:
    """Exit 0 when every check passes, 1 otherwise."""
    from dmdbench.selftest import format_table, run_selftest

    checks = run_selftest(args.hardware)
    if args.json:
        print(json.dumps({"hardware": args.hardware, "passed": all(c.passed for c in checks),
                          "checks": [c.as_dict() for c in checks]}, indent=2))
    else:
        print(format_table(checks))
    return 0 if all(c.passed for c in checks) else 1


def _add_author(sub):
    p = sub.add_parser("author", help="render a scene spec (TOML) to a sequence file (HDF5)")
    p.add_argument("scene", help="scene .toml, or a preset name")
    p.add_argument("-o", "--output", required=True, help="sequence file to write")
    p.add_argument("--preview", help="also draw a montage of frames and the trajectory (PNG)")
    p.add_argument("--force", action="store_true", help="overwrite existing outputs")
    p.set_defaults(func=cmd_author)


def cmd_author(args) -> int:
    from sequences.preview import write_preview
    from sequences.sequence_file import load_sequence, write_sequence

    refuse_existing([args.output, args.preview], args.force)
    seq = load_sequence(args.scene)
    write_sequence(args.output, seq, force=args.force)
    msg = f"{args.output}: {len(seq)} {seq.packing} frames at {seq.frame_period_ns} ns"
    if args.preview:
        write_preview(seq, args.preview)
        msg += f"; preview {args.preview}"
    print(msg)
    return 0


def _add_patterns(sub):
    p = sub.add_parser("patterns", help="export the binary S1–S3 patterns (PNG, NPY, ALP bytes)")
    p.add_argument("-o", "--output", required=True, help="folder to write into")
    p.add_argument("--force", action="store_true", help="overwrite existing files")
    p.set_defaults(func=cmd_patterns)


def cmd_patterns(args) -> int:
    from bench.pattern_dmd import export_patterns
    from contracts.patterns import moment_patterns

    for path in export_patterns(moment_patterns(), args.output, force=args.force):
        print(path)
    return 0


def _add_presets(sub):
    p = sub.add_parser("presets", help="list the built-in scene presets")
    p.add_argument("--json", action="store_true", help="print the names as a JSON list")
    p.set_defaults(func=cmd_presets)


def cmd_presets(args) -> int:
    from sequences.sequence_file import list_presets

    names = list_presets()
    print(json.dumps(names) if args.json else "\n".join(names))
    return 0


def _add_compare(sub):
    from dmdbench import compare

    compare.add_parser(sub)


def _add_tradeoff(sub):
    from dmdbench import tradeoff

    tradeoff.add_parser(sub)


def _add_serve(sub):
    from bench.serve import add_serve_arguments, run_serve

    p = sub.add_parser("serve", help="expose the emulated instruments on serial links (pty or "
                                     "TCP) speaking the wire protocol, until interrupted")
    add_serve_arguments(p)
    p.set_defaults(func=run_serve)


def _add_console(sub):
    p = sub.add_parser("console", help="the controller itself as an instrument: its "
                                       "firmware-style console on a pty or a serial port")
    where = p.add_mutually_exclusive_group()
    where.add_argument("--pty", action="store_true", help="a new pseudo-terminal (default)")
    where.add_argument("--port", metavar="URL", help="a pyserial URL to serve on instead")
    p.add_argument("--hardware", default="emulated://",
                   help='the instruments the controller drives (default "emulated://")')
    p.set_defaults(func=cmd_console)


def cmd_console(args) -> int:
    """Serve ``controller.console`` (``*IDN?``, ``CONF:SEQ``, ``ARM``, ``INIT``,
    ``FETC:CENT?`` ...) until SIGINT/SIGTERM; prints ``console /dev/pts/N``."""
    import signal
    import threading

    from controller.console import ConsoleEndpoint, ControllerConsole
    from controller.console import serve as serve_port
    from controller.firmware import Controller
    from dmdbench.hardware import open_hardware

    stop = threading.Event()
    previous = {sig: signal.signal(sig, lambda *_: stop.set())
                for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        with open_hardware(args.hardware) as hardware:
            console = ControllerConsole(Controller(hardware))
            if args.port:
                import serial

                with serial.serial_for_url(args.port, timeout=0.1) as port:
                    print(f"console {args.port}", flush=True)
                    serve_port(port, console, stop)
                return 0
            from bench.serve.links import PtyLink

            link = PtyLink(ConsoleEndpoint(console))
            link.start()
            print(f"console {link.path}", flush=True)  # open it with pyserial, screen, ...
            stop.wait()
            link.stop()
        return 0
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


def _add_plan(sub):
    from dmdbench import plan

    plan.add_plan_parser(sub)


PARSERS = [_add_compare, _add_run, _add_tradeoff, _add_plan, _add_author, _add_patterns,
           _add_presets, _add_serve, _add_console, _add_selftest]


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="dmdbench",
        description="Emulated two-DMD single-pixel tracking bench (Zha et al. 2021).")
    parser.add_argument("--debug", action="store_true", help="show tracebacks on errors")
    sub = parser.add_subparsers(dest="command", required=True)
    for add in PARSERS:
        add(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except KeyboardInterrupt:
        print("dmdbench: interrupted", file=sys.stderr)
        return 130
    except (ValueError, FileExistsError, FileNotFoundError, KeyError, OSError) as exc:
        if args.debug:
            raise
        print(f"dmdbench {args.command}: error: {exc}", file=sys.stderr)
        return EXIT_USAGE


if __name__ == "__main__":
    sys.exit(main())
