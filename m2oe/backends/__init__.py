"""The seam between learning and simulation: the contract (:mod:`.base`) and backend discovery."""

from m2oe.backends.base import Backend, RobotGroup, Scene, SceneSpec, TerrainSpec
from m2oe.backends.registry import BackendLoadError, BackendNotFoundError, available, load

__all__ = [
    "Backend", "BackendLoadError", "BackendNotFoundError", "RobotGroup", "Scene", "SceneSpec", "TerrainSpec",
    "available", "load",
]
