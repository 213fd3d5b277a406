"""Backend discovery through the entry-point group ``m2oe.backends``.

A backend is any installed distribution that declares, in its ``pyproject.toml``::

    [project.entry-points."m2oe.backends"]
    mysim = "my_package:MySimBackend"

where ``MySimBackend`` subclasses :class:`m2oe.backends.base.Backend`.  The built-in Newton backend
registers the same way, so nothing here knows any backend by name.
"""

from __future__ import annotations

from dataclasses import dataclass
from importlib import metadata
from typing import Any

from m2oe.backends.base import Backend

ENTRY_POINT_GROUP = "m2oe.backends"


class BackendNotFoundError(LookupError):
    """No installed backend has the requested name."""


class BackendLoadError(ImportError):
    """A registered backend could not be imported or instantiated."""


def _entry_points() -> dict[str, metadata.EntryPoint]:
    found: dict[str, metadata.EntryPoint] = {}
    for ep in metadata.entry_points(group=ENTRY_POINT_GROUP):
        if ep.name in found and found[ep.name].value != ep.value:
            raise BackendLoadError(
                f"backend name {ep.name!r} is registered twice, by {found[ep.name].value!r} and {ep.value!r}; "
                "uninstall one of them"
            )
        found[ep.name] = ep
    return found


def available() -> list[str]:
    """Names of the installed backends, sorted.  Listing imports none of them."""
    return sorted(_entry_points())


def backend_class(name: str) -> type[Backend]:
    """Import the backend registered as ``name`` and return its class."""
    eps = _entry_points()
    if name not in eps:
        raise BackendNotFoundError(f"no backend named {name!r}; installed backends: {sorted(eps) or 'none'}")
    ep = eps[name]
    try:
        cls = ep.load()
    except Exception as exc:  # any failure inside a plugin's import is that plugin's, not ours
        raise BackendLoadError(f"backend {name!r} ({ep.value}) failed to import: {type(exc).__name__}: {exc}") from exc
    if not (isinstance(cls, type) and issubclass(cls, Backend)):
        raise BackendLoadError(f"backend {name!r} points at {ep.value}, which is {cls!r}, not a Backend subclass")
    return cls


def load(name: str, **options: Any) -> Backend:
    """Instantiate the backend registered as ``name`` with ``options`` as constructor arguments."""
    cls = backend_class(name)
    try:
        return cls(**options)
    except TypeError as exc:
        raise BackendLoadError(f"backend {name!r} rejected options {sorted(options)}: {exc}") from exc


@dataclass(frozen=True)
class BackendInfo:
    """What ``m2oe backends`` prints for one backend: its version and devices, or why it failed."""

    name: str
    version: str = ""
    devices: tuple[str, ...] = ()
    error: str | None = None


def describe() -> list[BackendInfo]:
    """Load every installed backend in turn; one that fails is reported and the others still load."""
    infos = []
    for name in available():
        try:
            backend = load(name)
            infos.append(BackendInfo(name, backend.version, tuple(backend.devices())))
        except Exception as exc:  # reported per backend, so that one broken plugin hides no other
            infos.append(BackendInfo(name, error=str(exc)))
    return infos
