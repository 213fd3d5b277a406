"""The seam between learning and simulation: the contract (:mod:`.base`) and backend discovery.

Its names are imported on first use (PEP 562), so that ``m2oe.backends.registry`` — which lists
the installed backends from their metadata — loads without torch: ``m2oe backends`` answers in
well under a second."""

from __future__ import annotations

import importlib
from typing import Any

_HOMES = {
    **dict.fromkeys(
        (
            "EARTH_GRAVITY",
            "LUNAR_GRAVITY",
            "Backend",
            "PhysicsRandomization",
            "RobotGroup",
            "Scene",
            "SceneSpec",
            "TerrainSpec",
            "parse_gravity",
        ),
        "m2oe.backends.base",
    ),
    **dict.fromkeys(("BackendLoadError", "BackendNotFoundError", "available", "load"), "m2oe.backends.registry"),
}


def __getattr__(name: str) -> Any:
    if name not in _HOMES:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    return getattr(importlib.import_module(_HOMES[name]), name)


__all__ = [
    "EARTH_GRAVITY",
    "LUNAR_GRAVITY",
    "Backend",
    "BackendLoadError",
    "BackendNotFoundError",
    "PhysicsRandomization",
    "RobotGroup",
    "Scene",
    "SceneSpec",
    "TerrainSpec",
    "available",
    "load",
    "parse_gravity",
]
