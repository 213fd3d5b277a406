"""``python -m m2oe.backends.probe NAME MODULE:ATTR ANSWER.json``: load one backend and write its
version, devices and declared throughput as JSON to ``ANSWER.json`` (a file of its own, so that nothing the plugin prints
can corrupt or hide the answer).

Run by :func:`m2oe.backends.registry.describe` in a subprocess per backend, so that a plugin whose
import hangs, calls ``os._exit`` or crashes the interpreter costs only its own line of
``m2oe backends``, and by :func:`m2oe.backends.registry.fastest`, so that ``m2oe train`` reads
every declaration without importing any plugin into the training process.  The entry point comes on the command line rather than from the installed
metadata, so the parent decides which registration (after duplicate resolution) is probed.
"""

from __future__ import annotations

import json
import sys
from importlib import metadata

from m2oe.backends.registry import ENTRY_POINT_GROUP, instantiate, load_entry_point


def _plain(value: object) -> object:
    """A declared rate as JSON can carry it: a number as itself, anything else as its repr (the
    parent refuses it, naming it)."""
    return value if isinstance(value, (int, float)) and not isinstance(value, bool) else repr(value)[:80]


def probe(name: str, value: str) -> dict[str, object]:
    """``{"version", "devices", "throughput"}`` of the backend, or ``{"error"}`` saying why it did not load."""
    try:
        cls = load_entry_point(metadata.EntryPoint(name, value, ENTRY_POINT_GROUP))
        backend = instantiate(name, cls)
        declared = cls.throughput
        throughput = (
            {str(k): _plain(v) for k, v in declared.items()} if isinstance(declared, dict) else repr(declared)[:80]
        )
        return {
            "version": str(backend.version),
            "devices": [str(d) for d in backend.devices()],
            "throughput": throughput,
        }
    except KeyboardInterrupt:
        raise
    except BaseException as exc:  # the plugin's version or devices() may fail too, SystemExit included
        return {"error": str(exc) if isinstance(exc, ImportError) else f"backend {name!r}: {type(exc).__name__}: {exc}"}


if __name__ == "__main__":
    answer = probe(sys.argv[1], sys.argv[2])
    with open(sys.argv[3], "w") as f:
        json.dump(answer, f)
