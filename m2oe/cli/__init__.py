"""``m2oe`` command line: one sub-command per module, each adding its own parser.

A sub-command module defines ``add_parser(subparsers)`` which registers the parser and sets
``func`` to a callable taking the parsed ``argparse.Namespace`` and returning an exit code.

Every error a user can cause ends the command with one line on stderr (``m2oe <command>: error:
…``, naming the option, the value and what is allowed) and exit status 2, never a traceback:
argparse's own errors, the up-front checks of :mod:`m2oe.cli.checks` (run before any sub-command
starts work), ``ValueError``/``LookupError``/``ImportError``/``OSError`` raised later, and an
allocation that fails although the up-front memory estimates (lower bounds) let it through.
``M2OE_DEBUG=1`` re-raises instead, for the traceback.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
from typing import NoReturn

from m2oe import __version__
from m2oe.cli import checks

# torch's OpenMP threads, waiting at the end of a parallel region, sleep instead of spinning: the
# simulator's threads and the other processes of a shared machine then get the cores between
# regions.  libgomp reads it once, when torch is loaded, which no sub-command has done yet.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

# (module, ...) in the order ``m2oe --help`` lists them.
SUBCOMMAND_MODULES = (
    "m2oe.cli.compose",
    "m2oe.cli.backends",
    "m2oe.cli.terrains",
    "m2oe.cli.train",
    "m2oe.cli.eval",
    "m2oe.cli.report",
    "m2oe.cli.play",
    "m2oe.cli.calibrate",
)
USER_ERRORS = (ValueError, LookupError, ImportError, OSError)  # bad input, or a file system that says no
EXIT_USAGE, EXIT_INTERRUPTED = 2, 130


class OneLineParser(argparse.ArgumentParser):
    """argparse, but an error is one line (the usage is one ``--help`` away) and exits with 2;
    ``subcommands`` maps each sub-command to its parser, which the checks read option names from."""

    subcommands: dict[str, argparse.ArgumentParser]

    def error(self, message: str) -> NoReturn:
        self.exit(EXIT_USAGE, f"{self.prog}: error: {message} (see `{self.prog} --help`)\n")


def build_parser(only: str | None = None) -> OneLineParser:
    """The parser of every sub-command, or of ``only`` (a sub-command's name): a command then
    imports its own module alone, not the others' (torch, USD), so ``m2oe backends`` starts at once."""
    parser = OneLineParser(prog="m2oe", description=__doc__.splitlines()[0])
    parser.add_argument("--version", action="version", version=f"m2oe {__version__}")
    subparsers = parser.add_subparsers(dest="command", required=True)  # sub-parsers inherit the class
    for module_name in SUBCOMMAND_MODULES:
        if only is None or module_name.rpartition(".")[2] == only:
            importlib.import_module(module_name).add_parser(subparsers)
    parser.subcommands = subparsers.choices
    return parser


def _one_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split()) or type(exc).__name__
    return text if isinstance(exc, ValueError) else f"{text} ({type(exc).__name__}; M2OE_DEBUG=1 shows the traceback)"


def _out_of_memory(exc: BaseException) -> bool:
    """Whether ``exc`` says an allocation failed (Python's, torch's CPU allocator's, CUDA's)."""
    text = str(exc).lower()
    return isinstance(exc, MemoryError) or "out of memory" in text or "can't allocate memory" in text


def parse(argv: list[str] | None = None) -> tuple[OneLineParser, argparse.Namespace]:
    """The parser and the parsed ``argv``; a bad command line exits with one line and status 2."""
    argv = sys.argv[1:] if argv is None else argv
    named = argv[0] if argv and argv[0] in {m.rpartition(".")[2] for m in SUBCOMMAND_MODULES} else None
    parser = build_parser(only=named)
    args, unknown = parser.parse_known_args(argv)
    if unknown:  # reported by the sub-command's parser, so that the line names the sub-command
        parser.subcommands[args.command].error(f"unrecognized arguments: {' '.join(unknown)}")
    return parser, args


def main(argv: list[str] | None = None) -> int:
    debug = os.environ.get("M2OE_DEBUG", "") not in ("", "0")
    try:
        parser, args = parse(argv)  # imports the sub-command's module: torch takes seconds
    except KeyboardInterrupt:
        if debug:
            raise
        print("m2oe: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    try:
        checks.validate(args, parser.subcommands[args.command])
    except USER_ERRORS as exc:
        if debug:
            raise
        print(f"m2oe {args.command}: error: {_one_line(exc)}", file=sys.stderr)
        return EXIT_USAGE
    return run_command(args)


def run_command(args: argparse.Namespace) -> int:
    """Run a parsed, checked sub-command; the errors a user can cause end it with one line."""
    debug = os.environ.get("M2OE_DEBUG", "") not in ("", "0")
    try:
        return int(args.func(args) or 0)
    except USER_ERRORS as exc:
        if debug:
            raise
        print(f"m2oe {args.command}: error: {_one_line(exc)}", file=sys.stderr)
        return EXIT_USAGE
    except (MemoryError, RuntimeError) as exc:  # an allocation the up-front estimates did not foresee
        if debug or not _out_of_memory(exc):
            raise
        print(f"m2oe {args.command}: error: out of memory: {_one_line(exc)[:300]}; use smaller sizes", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        if debug:
            raise
        print(f"m2oe {args.command}: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED


if __name__ == "__main__":
    sys.exit(main())
