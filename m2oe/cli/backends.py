"""``m2oe backends``: list the installed simulation backends with their versions and devices.

Each backend is loaded in its own subprocess with a timeout (``--timeout``), so one plugin that
hangs or exits on import is reported on its line and the others are still listed; duplicate
registrations of a name are reported as warnings on stderr.
"""

from __future__ import annotations

import argparse
import math
import sys

from m2oe.backends.registry import PROBE_TIMEOUT_S, describe, registrations


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("backends", help="list installed simulation backends")
    parser.add_argument(
        "--timeout",
        type=float,
        default=PROBE_TIMEOUT_S,
        metavar="S",
        help=f"seconds to wait for the backends to load (default: {PROBE_TIMEOUT_S:g})",
    )
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Print one line per backend; exit 1 if any failed to load or a name is registered twice."""
    if not (math.isfinite(args.timeout) and args.timeout > 0):
        raise ValueError(f"--timeout {args.timeout!r}: expected a number of seconds > 0")
    warnings = registrations().warnings
    for warning in warnings:
        print(f"m2oe backends: warning: {warning}", file=sys.stderr)
    infos = describe(args.timeout)
    if not infos:
        print("no backends installed (entry-point group 'm2oe.backends' is empty)")
        return 1
    width = max(len(i.name) for i in infos)
    for info in infos:
        if info.error is None:
            print(f"{info.name:<{width}}  {info.version:<10}  {', '.join(info.devices)}")
        else:
            print(f"{info.name:<{width}}  FAILED: {info.error}")
    return 1 if warnings or any(i.error for i in infos) else 0
