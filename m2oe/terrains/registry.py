"""Terrain discovery through the entry-point group ``m2oe.terrains``, as backends are found.

A terrain kind is any installed distribution that declares, in its ``pyproject.toml``::

    [project.entry-points."m2oe.terrains"]
    ridges = "my_package:Ridges"

where ``Ridges`` subclasses :class:`m2oe.terrains.Terrain`; m2oe's own kinds register the same
way.  Duplicate names follow :func:`m2oe.plugins.registrations`, as for backends (a built-in
wins a clash, two plugins of one name are both refused), and a broken plugin cannot take the
others down: naming a kind imports that kind alone, and :func:`kinds` (the listing) leaves out a
plugin that fails to import and names it in one line.
"""

from __future__ import annotations

from dataclasses import dataclass
from importlib import metadata

from m2oe.plugins import Registrations, load_plugin, registrations
from m2oe.terrains.kinds import Terrain

ENTRY_POINT_GROUP = "m2oe.terrains"


class UnknownTerrainError(ValueError):
    """No installed terrain kind has the requested name."""


class TerrainLoadError(ImportError):
    """A registered terrain kind could not be imported, or is no Terrain subclass."""


def _registrations() -> Registrations:
    return registrations(ENTRY_POINT_GROUP, "terrain")


def available() -> list[str]:
    """Names of the installed terrain kinds, sorted; nothing is imported."""
    regs = _registrations()
    return sorted({*regs.entry_points, *regs.refused})


def _load(ep: metadata.EntryPoint) -> type[Terrain]:
    return load_plugin(ep, Terrain, "terrain", TerrainLoadError, subclass=True, name_attr="name")


def terrain_class(name: str) -> type[Terrain]:
    """Import the kind registered as ``name`` (and no other) and return its class."""
    regs = _registrations()
    if name in regs.refused:
        raise TerrainLoadError(regs.refused[name])
    if name not in regs.entry_points:
        known = (
            ", ".join(available()) or f"none (is m2oe installed? `pip install -e .` registers its {ENTRY_POINT_GROUP})"
        )
        raise UnknownTerrainError(f"terrain {name!r} is unknown; known terrains: {known}")
    return _load(regs.entry_points[name])


@dataclass(frozen=True)
class InstalledTerrain:
    """One registered kind for the listing: its entry point and distribution from the installed
    metadata, and the kind at its defaults, or why it cannot be used (``error``)."""

    name: str
    entry_point: str
    distribution: str
    default: Terrain | None = None
    error: str | None = None


def kinds() -> tuple[list[InstalledTerrain], list[str]]:
    """Every registered kind, sorted by name, each imported and made at its defaults to read its
    parameters, and the warnings about duplicate names.  A kind that fails to import or to be
    made, or whose name is refused, is listed with its one-line error instead."""
    regs = _registrations()
    found = []
    for name, ep in regs.entry_points.items():
        dist = f"{ep.dist.name} {ep.dist.version}" if ep.dist else "?"
        try:
            found.append(InstalledTerrain(name, ep.value, dist, default=_load(ep)()))
        except TerrainLoadError as exc:
            found.append(InstalledTerrain(name, ep.value, dist, error=str(exc)))
        except Exception as exc:  # the plugin's defaults are refused by its own checks
            error = f"terrain {name!r} ({ep.value}) cannot be made at its defaults: {type(exc).__name__}: {exc}"
            found.append(InstalledTerrain(name, ep.value, dist, error=error))
    found += [InstalledTerrain(name, "", "?", error=why) for name, why in regs.refused.items()]
    return sorted(found, key=lambda t: t.name), regs.warnings
