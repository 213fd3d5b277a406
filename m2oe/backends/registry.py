"""Backend discovery through the entry-point group ``m2oe.backends``.

A backend is any installed distribution that declares, in its ``pyproject.toml``::

    [project.entry-points."m2oe.backends"]
    mysim = "my_package:MySimBackend"

where ``MySimBackend`` subclasses :class:`m2oe.backends.base.Backend`.  The built-in Newton backend
registers the same way, so nothing here knows any backend by name.

One misbehaving plugin must not take the others down:

* a name registered twice is reported; where one of the registrations is m2oe's own (its module
  lives in the ``m2oe`` package) it wins, otherwise the name is refused until one is uninstalled;
* anything a plugin's import raises, ``SystemExit`` included, becomes a :class:`BackendLoadError`
  naming the plugin (only ``KeyboardInterrupt`` goes through: that is the user's, not the plugin's);
* :func:`available` and :func:`backend_class` are lazy: listing imports nothing, and ``--backend
  NAME`` imports only ``NAME``;
* :func:`describe` (``m2oe backends``), which must import every plugin to ask for its version and
  devices, imports each in its own subprocess (:mod:`m2oe.backends.probe`) with a timeout, so a
  plugin that hangs, exits or crashes the interpreter on import is reported and the others listed.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from importlib import metadata
from typing import IO, Any

from m2oe.backends.base import Backend

ENTRY_POINT_GROUP = "m2oe.backends"
PROBE_TIMEOUT_S = 60.0  # a cold import of Newton + Warp takes a few seconds; a minute means it hangs
PROBE_MARKER = "M2OE_PROBE "  # prefixes the probe's answer line, whatever else the plugin prints


class BackendNotFoundError(LookupError):
    """No installed backend has the requested name."""


class BackendLoadError(ImportError):
    """A registered backend could not be imported or instantiated."""


@dataclass(frozen=True)
class Registrations:
    """The usable entry point of each name, the names refused as ambiguous (with why), and
    warnings about duplicates that were resolved in favour of the built-in backend."""

    entry_points: dict[str, metadata.EntryPoint]
    refused: dict[str, str]
    warnings: list[str]


def _is_builtin(ep: metadata.EntryPoint) -> bool:
    module = ep.value.partition(":")[0].strip()
    return module == "m2oe" or module.startswith("m2oe.")


def registrations() -> Registrations:
    """Every registered name, with duplicates resolved (built-in wins) or refused."""
    by_name: dict[str, dict[str, metadata.EntryPoint]] = {}
    for ep in metadata.entry_points(group=ENTRY_POINT_GROUP):
        by_name.setdefault(ep.name, {}).setdefault(ep.value, ep)  # one package seen twice is not a clash
    found: dict[str, metadata.EntryPoint] = {}
    refused: dict[str, str] = {}
    warnings: list[str] = []
    for name, eps in by_name.items():
        if len(eps) == 1:
            found[name] = next(iter(eps.values()))
            continue
        builtin = [ep for ep in eps.values() if _is_builtin(ep)]
        if builtin:
            found[name] = builtin[0]
            others = sorted(v for v in eps if v != builtin[0].value)
            warnings.append(
                f"backend name {name!r} is also registered by {others}; "
                f"the built-in {builtin[0].value!r} is used (uninstall or rename the other)"
            )
        else:
            refused[name] = f"backend name {name!r} is registered twice, by {sorted(eps)}; uninstall one of them"
    return Registrations(found, refused, warnings)


def available() -> list[str]:
    """Names of the installed backends, sorted.  Listing imports none of them."""
    regs = registrations()
    return sorted({*regs.entry_points, *regs.refused})


def load_entry_point(ep: metadata.EntryPoint) -> type[Backend]:
    """Import ``ep`` and return its Backend class; any failure of the plugin is a BackendLoadError."""
    try:
        cls = ep.load()
    except KeyboardInterrupt:
        raise
    except BaseException as exc:  # SystemExit too: a plugin's import must not end our process
        raise BackendLoadError(
            f"backend {ep.name!r} ({ep.value}) failed to import: {type(exc).__name__}: {exc}"
        ) from exc
    if not (isinstance(cls, type) and issubclass(cls, Backend)):
        raise BackendLoadError(f"backend {ep.name!r} points at {ep.value}, which is {cls!r}, not a Backend subclass")
    return cls


def backend_class(name: str) -> type[Backend]:
    """Import the backend registered as ``name`` (and no other) and return its class."""
    regs = registrations()
    if name in regs.refused:
        raise BackendLoadError(regs.refused[name])
    if name not in regs.entry_points:
        names = sorted({*regs.entry_points, *regs.refused})
        raise BackendNotFoundError(f"no backend named {name!r}; installed backends: {names or 'none'}")
    return load_entry_point(regs.entry_points[name])


def instantiate(name: str, cls: type[Backend], **options: Any) -> Backend:
    """``cls(**options)``, with a constructor's failure reported as the backend's."""
    try:
        return cls(**options)
    except TypeError as exc:
        raise BackendLoadError(f"backend {name!r} rejected options {sorted(options)}: {exc}") from exc
    except KeyboardInterrupt:
        raise
    except BaseException as exc:
        raise BackendLoadError(f"backend {name!r} failed to start: {type(exc).__name__}: {exc}") from exc


def load(name: str, **options: Any) -> Backend:
    """Instantiate the backend registered as ``name`` with ``options`` as constructor arguments."""
    return instantiate(name, backend_class(name), **options)


@dataclass(frozen=True)
class BackendInfo:
    """What ``m2oe backends`` prints for one backend: its version and devices, or why it failed."""

    name: str
    version: str = ""
    devices: tuple[str, ...] = ()
    error: str | None = None


@dataclass
class _Probe:
    """One backend loading in its own subprocess; its output goes to files, not pipes, so a chatty
    plugin cannot block on a full pipe while the others are waited for."""

    name: str
    proc: subprocess.Popen
    out: IO[str]
    err: IO[str]


def _start_probe(name: str, ep: metadata.EntryPoint) -> _Probe:
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(p for p in sys.path if p)}  # the same importable plugins
    out, err = tempfile.TemporaryFile("w+"), tempfile.TemporaryFile("w+")
    proc = subprocess.Popen(
        [sys.executable, "-m", "m2oe.backends.probe", ep.name, ep.value],
        stdin=subprocess.DEVNULL,
        stdout=out,
        stderr=err,
        text=True,
        env=env,
        start_new_session=True,  # a hung probe is killed with whatever it started
    )
    return _Probe(name, proc, out, err)


def _result(probe: _Probe, timeout: float) -> BackendInfo:
    name, proc = probe.name, probe.proc
    if proc.poll() is None:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
        return BackendInfo(name, error=f"did not finish loading within {timeout:g} s (its import hangs?); skipped")
    probe.out.seek(0)
    probe.err.seek(0)
    answers = [line[len(PROBE_MARKER) :] for line in probe.out.read().splitlines() if line.startswith(PROBE_MARKER)]
    if answers:
        answer = json.loads(answers[-1])
        if answer.get("error") is not None:
            return BackendInfo(name, error=answer["error"])
        return BackendInfo(name, str(answer["version"]), tuple(answer["devices"]))
    if proc.returncode < 0:
        why = f"crashed ({signal.Signals(-proc.returncode).name}) while loading"
    else:
        why = f"ended the process with status {proc.returncode} while loading"
    last = (probe.err.read().strip().splitlines() or [""])[-1]
    return BackendInfo(name, error=why + (f": {last}" if last else ""))


def describe(timeout: float = PROBE_TIMEOUT_S) -> list[BackendInfo]:
    """Load every installed backend, each in its own subprocess and all at once, giving up on any
    that takes longer than ``timeout`` seconds; one that fails is reported, the others still load."""
    regs = registrations()
    probes = [_start_probe(name, ep) for name, ep in regs.entry_points.items()]
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and any(p.proc.poll() is None for p in probes):
        time.sleep(0.05)
    infos = {name: BackendInfo(name, error=why) for name, why in regs.refused.items()}
    for probe in probes:
        with probe.out, probe.err:
            infos[probe.name] = _result(probe, timeout)
    return [infos[name] for name in sorted(infos)]
