"""``m2oe backends``: list the installed simulation backends with their versions and devices."""

from __future__ import annotations

import argparse

from m2oe.backends.registry import describe


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("backends", help="list installed simulation backends")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Print one line per backend; exit 1 if any failed to load."""
    infos = describe()
    if not infos:
        print("no backends installed (entry-point group 'm2oe.backends' is empty)")
        return 1
    width = max(len(i.name) for i in infos)
    for info in infos:
        if info.error is None:
            print(f"{info.name:<{width}}  {info.version:<10}  {', '.join(info.devices)}")
        else:
            print(f"{info.name:<{width}}  FAILED: {info.error}")
    return 1 if any(i.error for i in infos) else 0
