"""``m2oe terrains``: list the installed terrain kinds with their parameters and defaults.

Names, entry points and distributions come from the installed metadata of the entry-point group
``m2oe.terrains``; each kind is imported (numpy only) to read its parameters.  A kind whose
plugin fails to import, or whose name two plugins register, is listed with why, in one line, and
the others are listed as usual.
"""

from __future__ import annotations

import argparse
import sys

from m2oe.terrains.registry import ENTRY_POINT_GROUP, kinds


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("terrains", help="list installed terrain kinds and their parameters")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """One line per kind; exit 1 if one could not be loaded or a name is registered twice."""
    found, warnings = kinds()
    for warning in warnings:
        print(f"m2oe terrains: warning: {warning}", file=sys.stderr)
    if not found:
        print(f"no terrain kinds installed (entry-point group {ENTRY_POINT_GROUP!r} is empty)")
        return 1
    width, dist_width = max(len(t.name) for t in found), max(len(t.distribution) for t in found)
    for t in found:
        if t.default is None:
            print(f"{t.name:<{width}}  LEFT OUT: {t.error}")
            continue
        params = ", ".join(f"{k}={v}" for k, v in t.default.parameters().items())
        print(
            f"{t.name:<{width}}  {t.distribution:<{dist_width}}  {t.default.summary}"
            + (f" ({params})" if params else "")
        )
    print("name one with --terrain KIND (train, eval, play, report), parameters as KIND:NAME=VALUE,…")
    return 1 if warnings or any(t.default is None for t in found) else 0
