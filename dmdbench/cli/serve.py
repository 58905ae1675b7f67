"""``dmdbench serve --pty | --tcp PORT``: the emulated instruments on serial links (bench.serve),
printing the ``--hardware`` value, until SIGINT or SIGTERM (exit status 0)."""

from __future__ import annotations

import sys

from dmdbench.cli import arguments
from dmdbench.cli.signals import until_signalled

MAX_BASE_PORT = 65533
"""The projector's port; the pattern DMD and the detector take the next two."""


def add_parser(sub) -> None:
    p = sub.add_parser("serve", help="expose the emulated instruments on serial links (pty or "
                                     "TCP) speaking the wire protocol, until interrupted")
    link = p.add_mutually_exclusive_group()
    link.add_argument("--pty", action="store_true",
                      help="one pseudo-terminal per instrument (the default)")
    link.add_argument("--tcp", type=int, metavar="PORT",
                      help="TCP ports PORT, PORT+1, PORT+2 on 127.0.0.1 (0: any free ports; "
                           "default: --pty)")
    arguments.add_backend(p)
    arguments.add_config(p)
    p.set_defaults(func=main)


def main(args) -> int:
    from dmdbench.bench.serve import serve_forever

    try:
        config = arguments.bench_config(args)
    except (ValueError, FileNotFoundError) as exc:
        print(f"dmdbench serve: --config: {exc}", file=sys.stderr)
        return 2
    kind, port = ("tcp", args.tcp) if args.tcp is not None else ("pty", None)
    if port is not None and not 0 <= port <= MAX_BASE_PORT:
        print(f"dmdbench serve: --tcp {port}: the port must be in [0, {MAX_BASE_PORT}]",
              file=sys.stderr)
        return 2
    with until_signalled() as stop:
        try:
            return serve_forever(kind, port, stop_event=stop, backend=args.backend,
                                 seed=arguments.seed(args), config=config)
        except OSError as exc:
            print(f"dmdbench serve: cannot open the {kind} links: {exc}; try another --tcp "
                  "PORT", file=sys.stderr)
            return 2
