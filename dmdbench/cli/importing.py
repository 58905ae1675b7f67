"""``dmdbench import SOURCE -o SEQ.h5``: a recording (TIFF stack, folder of frames, video) as a
sequence file (sequences.recordings)."""

from __future__ import annotations

import os

from dmdbench.cli import arguments


def add_parser(sub) -> None:
    p = sub.add_parser("import", help="import a recording (TIFF stack, folder of PNG/TIFF "
                                      "frames, video) as a sequence file",
                       description="Frames of a recording onto DMD 1, streamed chunk by "
                                   "chunk; the truth is measured from the frames as written.")
    p.add_argument("source", help="a (multi-page, OME-) TIFF, a folder of PNG/TIFF frames "
                                  "(name order) or a video")
    arguments.add_output(p, "sequence file to write (HDF5)")
    timing = p.add_argument_group("time")
    timing.add_argument("--frame-period-us", type=float, default=None,
                        help="DMD 1's frame period in µs, a whole number of ns (default: 45, "
                             "or 1/--source-fps)")
    timing.add_argument("--source-fps", type=float, default=None,
                        help="the recording's frame rate: its time is mapped onto DMD 1's "
                             "frames by --time-map (default: one source frame per DMD frame)")
    timing.add_argument("--time-map", choices=("hold", "drop", "blend"), default="hold",
                        help="with --source-fps: hold/drop show the source frame showing at "
                             "each DMD frame's mid time (held when slower, skipped when "
                             "faster); blend mixes the two around it (default hold)")
    levels = p.add_mutually_exclusive_group()
    levels.add_argument("--binarize", default="otsu",
                        help="threshold:T (lit where level >= T), otsu (default) or dither "
                             "(Floyd-Steinberg)")
    levels.add_argument("--grey", action="store_true", help="keep 8-bit levels (uint8 frames)")
    place = p.add_argument_group("placement on DMD 1")
    place.add_argument("--fit", choices=("field", "dmd"), default="field",
                       help="scale to fit the 768 x 768 moment field (default) or the whole "
                            "1024 x 768 DMD, keeping the aspect")
    place.add_argument("--scale", type=float, default=None,
                       help="mirrors per source pixel (instead of --fit; default: from --fit)")
    place.add_argument("--offset-px", type=_offset, default=(0.0, 0.0),
                       help="DX,DY shift in moment px (x right, y up)")
    place.add_argument("--invert", action="store_true", help="level v becomes 255 - v")
    p.add_argument("--frames", default=None, help="A:B, the source frames to take (Python "
                                                  "slice rules; default: all)")
    p.add_argument("--preview", help="also draw a montage of frames and the trajectory (PNG), "
                                     "as author --preview (default: none)")
    arguments.add_force(p)
    p.set_defaults(func=main)


def _offset(text: str) -> tuple[float, float]:
    import argparse

    try:
        dx, dy = (float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: give DX,DY in moment px") from None
    return dx, dy


def frame_period_ns(args) -> int:
    """--frame-period-us as whole ns, else 1/--source-fps (which must be whole ns), else 45 µs."""
    from dmdbench.contracts.units import us_to_ns

    if args.frame_period_us is not None:
        return us_to_ns(args.frame_period_us, "--frame-period-us")
    if args.source_fps is not None:
        if not args.source_fps > 0:
            raise ValueError(f"--source-fps {args.source_fps}: give a rate > 0 frames/s")
        return us_to_ns(1e6 / args.source_fps, f"1/--source-fps ({args.source_fps:g} frames/s)"
                        " as --frame-period-us")
    return 45_000


def main(args) -> int:
    from dmdbench import progress
    from dmdbench.contracts.files import claim_outputs
    from dmdbench.sequences.preview import write_preview
    from dmdbench.sequences.recordings import Placement, import_sequence
    from dmdbench.sequences.sequence_file import read_sequence

    period_ns = frame_period_ns(args)
    placement = Placement(args.fit, args.scale, args.offset_px, args.invert)
    with claim_outputs([args.output, args.preview], args.force):
        new_preview = bool(args.preview) and not os.path.lexists(args.preview)
        with progress.bar(None, "import", "frame") as bar:
            out = import_sequence(args.source, args.output, frame_period_ns=period_ns,
                                  source_fps=args.source_fps, time_map=args.time_map,
                                  binarize=args.binarize, grey=args.grey, placement=placement,
                                  frames=args.frames, force=args.force, progress=bar.update)
        if args.preview:
            try:
                write_preview(read_sequence(out), args.preview)
            except BaseException:  # a preview that fails leaves no sequence behind
                os.unlink(out)
                if new_preview and os.path.lexists(args.preview):
                    os.unlink(args.preview)
                raise
    count, packing, period_ns, lit = _written(out)
    print(f"{out}: {count} {packing} frames at {period_ns} ns from "
          f"{args.source}; {lit} lit in the moment field"
          + (f"; preview {args.preview}" if args.preview else ""))
    return 0


def _written(path) -> tuple[int, str, int, int]:
    """(frames, packing, frame period ns, frames lit in the moment field) of the file just
    written, from its attrs and truth (NaN exactly where a frame is dark in the field): the
    frames are not decoded again."""
    import h5py
    import numpy as np

    with h5py.File(path, "r") as f:
        truth = f["truth/centroid_grid"][()]
        return (int(f["frames"].shape[0]), str(f["frames"].attrs["packing"]),
                int(f.attrs["frame_period_ns"]), int(np.isfinite(truth).all(axis=1).sum()))
