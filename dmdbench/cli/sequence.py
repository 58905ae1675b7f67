"""``dmdbench sequence repack IN -o OUT``: a sequence file rewritten in the layout that reads
fastest (sequences.sequence_file.repack_sequence)."""

from __future__ import annotations

from dmdbench.cli import arguments


def add_parser(sub) -> None:
    p = sub.add_parser("sequence", help="work on sequence files (repack)")
    verbs = p.add_subparsers(dest="verb", required=True)
    r = verbs.add_parser("repack", help="rewrite a sequence file (another tool's, any chunk "
                                        "layout) in the layout that reads fastest")
    r.add_argument("source", help="sequence file to read")
    arguments.add_output(r, "sequence file to write")
    arguments.add_force(r)
    r.set_defaults(func=repack)


def repack(args) -> int:
    from dmdbench import progress
    from dmdbench.contracts.files import claim_outputs
    from dmdbench.sequences.sequence_file import repack_sequence

    with claim_outputs([args.output], args.force), \
            progress.bar(None, "repack", "frame") as bar:
        out = repack_sequence(args.source, args.output, force=args.force, progress=bar.update)
    print(f"{out}: repacked from {args.source} (bands of rows, dark bands not stored)")
    return 0
