"""``dmdbench console [--pty | --port URL] [--hardware SPEC]``: the controller itself as an
instrument, until SIGINT or SIGTERM (dmdbench.console)."""

from __future__ import annotations

from dmdbench.cli import arguments
from dmdbench.cli.signals import until_signalled


def add_parser(sub) -> None:
    p = sub.add_parser("console", help="the controller itself as an instrument: its "
                                       "firmware-style console on a pty or a serial port")
    where = p.add_mutually_exclusive_group()
    where.add_argument("--pty", action="store_true", help="a new pseudo-terminal (default)")
    where.add_argument("--port", metavar="URL", help="a pyserial URL to serve on instead "
                                                     "(default: --pty)")
    arguments.add_hardware(p)
    p.set_defaults(func=main)


def main(args) -> int:
    """Serve ``controller.console`` (``*IDN?``, ``CONF:SEQ``, ``ARM``, ``INIT``,
    ``FETC:CENT?`` ...); prints ``console /dev/pts/N``."""
    from dmdbench.console import serve_console

    with until_signalled() as stop:
        return serve_console(args.hardware, args.port, stop=stop)
