"""``m2oe`` command line: one sub-command per module, each adding its own parser.

A sub-command module defines ``add_parser(subparsers)`` which registers the parser and sets
``func`` to a callable taking the parsed ``argparse.Namespace`` and returning an exit code.
"""

from __future__ import annotations

import argparse
import importlib
import sys

# (module, ...) in the order ``m2oe --help`` lists them.
SUBCOMMAND_MODULES = (
    "m2oe.cli.compose",
    "m2oe.cli.backends",
    "m2oe.cli.train",
    "m2oe.cli.eval",
    "m2oe.cli.report",
    "m2oe.cli.play",
    "m2oe.cli.calibrate",
)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="m2oe", description=__doc__.splitlines()[0])
    subparsers = parser.add_subparsers(dest="command", required=True)
    for module_name in SUBCOMMAND_MODULES:
        importlib.import_module(module_name).add_parser(subparsers)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except ValueError as exc:  # bad user input: a clear message, no traceback
        print(f"m2oe {args.command}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
