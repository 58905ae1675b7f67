"""``dmdbench``: the command line, one module per sub-command.

Each module of this package (``run``, ``compare``, ``tradeoff``, ...) has ``add_parser(sub)``,
which registers its options (the shared ones come from ``dmdbench.cli.arguments``, defined
once), and ``main(args)``, which only turns the options into the workflow's inputs (a bench
config is loaded once, here at the edge), calls the workflow and prints; it returns the exit
status. The workflows and the bench are imported inside ``main``, so that ``dmdbench --help``
stays quick.

Errors a user can fix (bad TOML, bad files, existing outputs) print one line naming the file,
the field and the fix, and exit with status 2; ``--debug`` shows the traceback instead.
"""

from __future__ import annotations

import argparse
import contextlib
import functools
import importlib
import sys
import warnings

EXIT_USAGE = 2
SUBCOMMANDS = ("compare", "run", "tradeoff", "sweep", "plan", "author", "importing", "sequence",
            "patterns", "presets", "serve", "console", "selftest")
"""The sub-commands, in the order ``dmdbench --help`` lists them; each is dmdbench.cli.<name>."""


class DefaultsHelpFormatter(argparse.HelpFormatter):
    """Every option's help ends with its default, taken from the option itself (defined
    once), unless the help already says it in words (a default of None means "not given"
    and must be described so); flags (store_true) default to off."""

    def _get_help_string(self, action) -> str:
        text = action.help or ""
        default = action.default
        if ("default" in text.lower() or not action.option_strings or action.required
                or default is None or default is argparse.SUPPRESS
                or isinstance(default, bool)):
            return text
        return f"{text} (default {shown_default(default)})".replace("%", "%%")


def shown_default(value) -> str:
    """A default as a user types it: numbers in %g, sequences space-separated."""
    if isinstance(value, list | tuple):
        return " ".join(shown_default(v) for v in value)
    if isinstance(value, float):
        return f"{value:g}"
    return str(value)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="dmdbench", formatter_class=DefaultsHelpFormatter,
        description="Emulated two-DMD single-pixel tracking bench (Zha et al. 2021).")
    parser.add_argument("--debug", action="store_true", help="show tracebacks on errors")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=functools.partial(
        argparse.ArgumentParser, formatter_class=DefaultsHelpFormatter))
    for name in SUBCOMMANDS:
        importlib.import_module(f"{__name__}.{name}").add_parser(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    with _prefetched(argv):
        return _parsed(argv)


def _parsed(argv: list[str]) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if getattr(args, "backend", None) != "numpy":  # optional: not every command has --backend
        return _main(args)
    from dmdbench.sequences import raster

    was = raster.use_device(False)  # the scene's truth and G on the host too: no OpenCL at all
    try:
        return _main(args)
    finally:
        raster.use_device(was)  # main called in-process (tests, scripts) leaves it as it was


def _prefetched(argv: list[str]):
    """A command given ``--sequence FILE``: a long sequence file's chunk index read by a
    worker while the parser and the command import the bench and check the options
    (dmdbench.sequences.scan_workers.prefetch: taken by the file's reading, or ended); started
    before anything else, from the option's last ``--sequence X`` or ``--sequence=X``."""
    spec = None
    for i, token in enumerate(argv):
        if token == "--sequence" and i + 1 < len(argv):
            spec = argv[i + 1]
        elif token.startswith("--sequence="):
            spec = token.partition("=")[2]
    if spec is None:
        return contextlib.nullcontext()
    from dmdbench.sequences.scan_workers import prefetch

    return prefetch(spec)


def _main(args) -> int:
    from dmdbench.cli.signals import Terminated, ending_as_ctrl_c

    if not args.debug:
        # PoCL's build log of a kernel compiled for the first time (a cold cache) is not for
        # the user; --debug shows it
        warnings.filterwarnings("ignore", message="Non-empty compiler output",
                                module="pyopencl")
    try:
        with ending_as_ctrl_c():
            return args.func(args)
    except Terminated as exc:
        print(f"dmdbench: {exc}", file=sys.stderr)
        return 128 + exc.signum
    except KeyboardInterrupt:
        print("dmdbench: interrupted", file=sys.stderr)
        return 130
    except (ValueError, FileExistsError, FileNotFoundError, KeyError, OSError) as exc:
        if args.debug:
            raise
        print(f"dmdbench {args.command}: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
