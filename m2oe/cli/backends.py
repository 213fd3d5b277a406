"""``m2oe backends``: list the installed simulation backends; ``--check`` loads each.

The listing reads the installed metadata only (name, the distribution that provides the backend
and its version, the entry point), so it answers at once: importing Newton and Warp alone takes
5–12 s.  ``--check`` loads every backend, each in its own subprocess with a timeout
(``--timeout``), and prints the version and devices each reports, or why it failed: one plugin
that hangs, exits, crashes or floods its output on import costs only its own line.  Duplicate
registrations of a name are reported as warnings on stderr.
"""

from __future__ import annotations

import argparse
import math
import sys

from m2oe.backends.registry import PROBE_TIMEOUT_S, describe, installed, registrations


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("backends", help="list installed simulation backends (--check: load each)")
    parser.add_argument(
        "--check",
        action="store_true",
        help="load every backend (in its own subprocess) and print its version and devices, or why it failed",
    )
    parser.add_argument(
        "--timeout",
        type=float,
        default=PROBE_TIMEOUT_S,
        metavar="S",
        help=f"with --check: seconds each backend may take to load (default: {PROBE_TIMEOUT_S:g})",
    )
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Print one line per backend; exit 1 if a name is registered twice or (``--check``) a backend
    failed to load."""
    if not (math.isfinite(args.timeout) and args.timeout > 0):
        raise ValueError(f"--timeout {args.timeout!r}: expected a number of seconds > 0")
    warnings = registrations().warnings
    for warning in warnings:
        print(f"m2oe backends: warning: {warning}", file=sys.stderr)
    if args.check:
        return _print_checked(args.timeout, bool(warnings))
    found = installed()
    if not found:
        print("no backends installed (entry-point group 'm2oe.backends' is empty)")
        return 1
    width = max(len(b.name) for b in found)
    for b in found:
        provided = f"{b.distribution} {b.version}"
        what = f"REFUSED: {b.refused}" if b.refused else f"{provided:<20}  {b.entry_point}"
        print(f"{b.name:<{width}}  {what}")
    return 1 if warnings or any(b.refused for b in found) else 0


def _print_checked(timeout: float, warned: bool) -> int:
    infos = describe(timeout)
    if not infos:
        print("no backends installed (entry-point group 'm2oe.backends' is empty)")
        return 1
    width = max(len(i.name) for i in infos)
    for info in infos:
        if info.error is None:
            print(f"{info.name:<{width}}  {info.version:<10}  {', '.join(info.devices)}")
        else:
            print(f"{info.name:<{width}}  FAILED: {info.error}")
    return 1 if warned or any(i.error for i in infos) else 0
