"""The seam between learning and simulation: the contract (:mod:`.base`) and backend discovery."""

from m2oe.backends.base import (
    EARTH_GRAVITY,
    LUNAR_GRAVITY,
    Backend,
    PhysicsRandomization,
    RobotGroup,
    Scene,
    SceneSpec,
    TerrainSpec,
    parse_gravity,
)
from m2oe.backends.registry import BackendLoadError, BackendNotFoundError, available, load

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
