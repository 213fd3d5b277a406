"""Terrains: ground height functions with parameters, which every backend builds, one layer per
morphology (:mod:`.kinds`), found through the entry-point group ``m2oe.terrains``
(:mod:`.registry`), named on the command line as ``KIND`` or ``KIND:NAME=VALUE,…`` (:func:`parse`)."""

from __future__ import annotations

import dataclasses
from typing import Any

from m2oe.terrains.kinds import Flat, Rough, Terrain, Wave
from m2oe.terrains.registry import TerrainLoadError, UnknownTerrainError, available, kinds, terrain_class

__all__ = [
    "Flat",
    "Rough",
    "Terrain",
    "TerrainLoadError",
    "UnknownTerrainError",
    "Wave",
    "available",
    "kinds",
    "make",
    "parse",
    "terrain_class",
]


def make(name: str, **parameters: Any) -> Terrain:
    """The kind registered as ``name`` with ``parameters`` (the others at their defaults);
    parameters given as text (from :func:`parse`) are converted to the type of their default."""
    cls = terrain_class(name)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    values = {}
    for key, value in parameters.items():
        if key not in fields:
            raise ValueError(
                f"terrain {name!r} has no parameter {key!r}; its parameters: {', '.join(fields) or 'none'}"
            )
        values[key] = _typed(name, key, value, fields[key].default) if isinstance(value, str) else value
    return cls(**values)


def _typed(name: str, key: str, text: str, default: Any) -> Any:
    """``text`` as the type of ``default`` (int or float; anything else stays text)."""
    kind = type(default)
    if kind not in (int, float):
        return text
    try:
        return kind(text)
    except ValueError:
        what = "an integer" if kind is int else "a number"
        raise ValueError(f"terrain {name!r}: {key} = {text!r} is invalid; expected {what}") from None


def parse(text: str) -> Terrain:
    """``"rough"`` or ``"rough:amplitude=0.1,seed=3"`` → that kind with those parameters (the
    others at their defaults); ``str(terrain)`` gives text this reads back."""
    if not isinstance(text, str):
        raise ValueError(f"terrain {text!r} is invalid; expected text such as 'wave' or 'rough:amplitude=0.1'")
    name, _, rest = text.strip().partition(":")
    parameters = {}
    for item in filter(None, (i.strip() for i in rest.split(","))):
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise ValueError(f"terrain {text!r}: {item!r} is not NAME=VALUE (e.g. 'rough:amplitude=0.1,seed=3')")
        parameters[key.strip()] = value.strip()
    return make(name.strip(), **parameters)
