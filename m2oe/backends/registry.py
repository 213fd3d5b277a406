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
* :func:`installed` (``m2oe backends``) reads names, distributions and versions from the installed
  metadata alone: no backend, and not torch, is imported (importing Newton and Warp takes 5–12 s);
* :func:`describe` (``m2oe backends --check``), which must import every plugin to ask for its
  version and devices, imports each in its own subprocess (:mod:`m2oe.backends.probe`), as many at
  once as there are CPU cores, each with its own timeout, and reads each answer from a file of its
  own, so a plugin that hangs, exits, crashes the interpreter or prints anything at all on import
  costs only its own line;
* :func:`fastest` (``m2oe train`` without ``--backend``) reads every backend's declared throughput
  through the same probes, so the training process imports no plugin just to compare them.
"""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path
from typing import IO, TYPE_CHECKING, Any

from m2oe.plugins import Registrations, load_plugin
from m2oe.plugins import registrations as group_registrations

if TYPE_CHECKING:  # imported where a backend is loaded: it imports torch, which listing does not need
    from m2oe.backends.base import Backend

ENTRY_POINT_GROUP = "m2oe.backends"
PROBE_TIMEOUT_S = 60.0  # a cold import of Newton + Warp takes a few seconds; a minute means it hangs
MESSAGE_CHARS = 300  # the most of a failed probe's last stderr line that is shown


class BackendNotFoundError(LookupError):
    """No installed backend has the requested name."""


class BackendLoadError(ImportError):
    """A registered backend could not be imported or instantiated."""


def registrations() -> Registrations:
    """Every backend name registered in ``m2oe.backends``, duplicates resolved (built-in wins) or refused."""
    return group_registrations(ENTRY_POINT_GROUP, "backend")


def available() -> list[str]:
    """Names of the installed backends, sorted.  Listing imports none of them."""
    regs = registrations()
    return sorted({*regs.entry_points, *regs.refused})


@dataclass(frozen=True)
class InstalledBackend:
    """A registered backend as its installed metadata describes it, nothing imported: its entry
    point, the distribution that provides it and that distribution's version; ``refused`` says why
    the name cannot be used (registered twice)."""

    name: str
    entry_point: str
    distribution: str = "?"
    version: str = "?"
    refused: str | None = None


def installed() -> list[InstalledBackend]:
    """Every registered backend name from the installed metadata alone, sorted: fast (no backend,
    and not torch, is imported), so ``m2oe backends`` answers at once."""
    regs = registrations()
    found = []
    for name, ep in regs.entry_points.items():
        dist = ep.dist
        found.append(InstalledBackend(name, ep.value, dist.name if dist else "?", dist.version if dist else "?"))
    found += [InstalledBackend(name, "", refused=why) for name, why in regs.refused.items()]
    return sorted(found, key=lambda b: b.name)


def load_entry_point(ep: metadata.EntryPoint) -> type[Backend]:
    """Import ``ep`` and return its Backend class; any failure of the plugin is a BackendLoadError."""
    from m2oe.backends.base import Backend

    return load_plugin(ep, Backend, "backend", BackendLoadError, subclass=True)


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


def fastest(device: str, timeout: float = PROBE_TIMEOUT_S) -> tuple[str, dict[str, float], list[str]]:
    """The installed backend that declares the highest ``throughput`` on ``device``'s type (ties
    broken by name): ``(name, {name: declared worlds/s}, notes)``.  Every declaration is read by
    :func:`describe`, each backend in a subprocess of its own, so no plugin is imported into this
    process; one that cannot be probed (its import fails, hangs past ``timeout``, crashes the
    interpreter) or declares anything but a finite number > 0 of worlds/s is left out and named in
    ``notes``.  Raises BackendNotFoundError when no backend declares the device type."""
    kind = device.split(":")[0]
    rates: dict[str, float] = {}
    notes: list[str] = []
    for info in describe(timeout):
        declared = info.throughput
        if info.error is not None:
            notes.append(f"left out {info.name!r}: {info.error}")
        elif not isinstance(declared, dict):
            notes.append(
                f"left out {info.name!r}: its throughput is {declared}; expected a dict of worlds/s by device type"
            )
        elif kind in declared:
            rate = declared[kind]
            if isinstance(rate, (int, float)) and math.isfinite(rate) and rate > 0:
                rates[info.name] = float(rate)
            else:
                notes.append(
                    f"left out {info.name!r}: it declares {rate} worlds/s on {kind!r}; expected a finite number > 0"
                )
    if not rates:
        raise BackendNotFoundError(
            f"no installed backend declares a throughput on {kind!r}; installed: {available()}; name one with --backend"
        )
    return max(sorted(rates), key=lambda n: rates[n]), rates, notes


@dataclass(frozen=True)
class BackendInfo:
    """What ``m2oe backends`` prints for one backend: its version and devices, or why it failed;
    and the throughput it declares, which :func:`fastest` reads."""

    name: str
    version: str = ""
    devices: tuple[str, ...] = ()
    error: str | None = None
    throughput: dict[str, Any] | str | None = None  # as declared; a str is the repr of a non-dict


@dataclass
class _Probe:
    """One backend loading in its own subprocess.  Its answer comes in a file of its own; the
    plugin's stdout and stderr go to files too, not pipes, so a chatty plugin can neither block on
    a full pipe nor corrupt or hide the answer."""

    name: str
    proc: subprocess.Popen
    started: float
    answer: Path
    err: IO[bytes]


def _start_probe(name: str, ep: metadata.EntryPoint, answer: Path) -> _Probe:
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(p for p in sys.path if p)}  # the same importable plugins
    err = tempfile.TemporaryFile()
    proc = subprocess.Popen(
        [sys.executable, "-m", "m2oe.backends.probe", ep.name, ep.value, str(answer)],
        stdin=subprocess.DEVNULL,
        stdout=subprocess.DEVNULL,
        stderr=err,
        env=env,
        start_new_session=True,  # a hung probe is killed with whatever it started
    )
    return _Probe(name, proc, time.monotonic(), answer, err)


def _last_line(f: IO[bytes]) -> str:
    """The last non-empty line of what ``f`` holds, from its last 4 kB only, shortened for one line."""
    f.seek(0, os.SEEK_END)
    f.seek(max(0, f.tell() - 4096))
    lines = f.read().decode(errors="replace").strip().splitlines()
    last = " ".join(lines[-1].split()) if lines else ""
    return last if len(last) <= MESSAGE_CHARS else last[: MESSAGE_CHARS - 3] + "..."


def _answer(probe: _Probe) -> BackendInfo | None:
    """The probe's answer as a BackendInfo, or None if it wrote none that is well formed."""
    try:
        answer = json.loads(probe.answer.read_text())
    except (OSError, UnicodeDecodeError, ValueError):
        return None
    if not isinstance(answer, dict):
        return None
    if isinstance(answer.get("error"), str):
        return BackendInfo(probe.name, error=answer["error"][:MESSAGE_CHARS])
    version, devices = answer.get("version"), answer.get("devices")
    if isinstance(version, str) and isinstance(devices, list) and all(isinstance(d, str) for d in devices):
        return BackendInfo(probe.name, version[:MESSAGE_CHARS], tuple(devices), throughput=answer.get("throughput"))
    return None


def _result(probe: _Probe, timeout: float) -> BackendInfo:
    name, proc = probe.name, probe.proc
    if proc.poll() is None:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
        return BackendInfo(name, error=f"did not finish loading within {timeout:g} s (its import hangs?); skipped")
    answer = _answer(probe)
    if answer is not None:
        return answer
    if proc.returncode < 0:
        why = f"crashed ({signal.Signals(-proc.returncode).name}) while loading"
    elif proc.returncode == 0:
        why = "ended the process before it answered (or its answer was malformed)"
    else:
        why = f"ended the process with status {proc.returncode} while loading"
    last = _last_line(probe.err)
    return BackendInfo(name, error=why + (f": {last}" if last else ""))


def describe(timeout: float = PROBE_TIMEOUT_S, parallel: int | None = None) -> list[BackendInfo]:
    """Load every installed backend, each in its own subprocess, at most ``parallel`` at once (the
    CPU cores: more only slows each down, until all time out), giving up on any that takes longer
    than ``timeout`` seconds from its own start; one that fails is reported, the others still load."""
    regs = registrations()
    waiting = list(enumerate(regs.entry_points.items()))
    parallel = max(1, parallel or os.cpu_count() or 1)
    infos = {name: BackendInfo(name, error=why) for name, why in regs.refused.items()}
    running: list[_Probe] = []
    with tempfile.TemporaryDirectory(prefix="m2oe-probe-") as folder:
        while waiting or running:
            while waiting and len(running) < parallel:
                i, (name, ep) = waiting.pop(0)
                running.append(_start_probe(name, ep, Path(folder) / f"{i}.json"))
            time.sleep(0.02)
            for probe in [p for p in running if p.proc.poll() is not None or time.monotonic() - p.started > timeout]:
                running.remove(probe)
                with probe.err:
                    infos[probe.name] = _result(probe, timeout)
    return [infos[name] for name in sorted(infos)]
