"""``dmdbench author SCENE -o FILE [--preview PNG]``: render a scene to a sequence file."""

from __future__ import annotations

import os

from dmdbench.cli import arguments


def add_parser(sub) -> None:
    p = sub.add_parser("author", help="render a scene spec (TOML) to a sequence file (HDF5)")
    p.add_argument("scene", help="scene .toml, or a preset name")
    arguments.add_output(p, "sequence file to write")
    p.add_argument("--preview", help="also draw a montage of frames and the trajectory (PNG; "
                                     "default: none)")
    arguments.add_force(p)
    p.set_defaults(func=main)


def main(args) -> int:
    from dmdbench import progress
    from dmdbench.contracts.files import claim_outputs
    from dmdbench.sequences.preview import write_preview
    from dmdbench.sequences.sequence_file import load_sequence, write_sequence

    # both outputs claimed (and their folders proven writable) before either is written
    with claim_outputs([args.output, args.preview], args.force), \
            progress.bar(3 if args.preview else 2, "author", "step") as bar:
        bar.set_postfix_str("render")
        seq = load_sequence(args.scene)
        bar.update(1)
        new_preview = bool(args.preview) and not os.path.lexists(args.preview)
        if args.preview:  # drawn first: a preview that fails leaves no sequence behind
            bar.set_postfix_str("preview")
            write_preview(seq, args.preview)
            bar.update(1)
        bar.set_postfix_str(f"write {len(seq)} frames")
        try:
            write_sequence(args.output, seq, force=args.force)
        except BaseException:
            if new_preview:  # nor a sequence that fails a preview
                os.unlink(args.preview)
            raise
        bar.update(1)
    msg = f"{args.output}: {len(seq)} {seq.packing} frames at {seq.frame_period_ns} ns"
    print(msg + (f"; preview {args.preview}" if args.preview else ""))
    return 0
