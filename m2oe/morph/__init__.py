"""The robot: Moonbot modules as USD prims and their composition into morphologies.

Nothing here knows about simulation or learning; see :func:`compose`.  The presets ``MINIMAL``,
``DRAGON``, ``TRICYCLE`` (and ``PRESETS``) are composed on first access, so importing this
package builds no USD stage.
"""

from m2oe.morph import compose as _compose  # the module; the name `compose` below is its function
from m2oe.morph.arm import ARM, JOINT_NAMES, ArmSpec, LimbSpec, WheelSpec
from m2oe.morph.compose import PRESET_MODULES, TOPOLOGIES, compose, morphology_from_string, preset
from m2oe.morph.modules import JointSpec, ModuleType, module_type, module_types, register_module_type
from m2oe.morph.morphology import MAX_MODULES, ModuleLayout, Morphology
from m2oe.morph.tree import Node, Tree, compose_tree

__all__ = [
    "ARM",
    "ArmSpec",
    "DRAGON",
    "JOINT_NAMES",
    "JointSpec",
    "LimbSpec",
    "MAX_MODULES",
    "MINIMAL",
    "Node",
    "ModuleLayout",
    "ModuleType",
    "Morphology",
    "PRESETS",
    "PRESET_MODULES",
    "TOPOLOGIES",
    "TRICYCLE",
    "Tree",
    "WheelSpec",
    "compose",
    "compose_tree",
    "module_type",
    "module_types",
    "morphology_from_string",
    "preset",
    "register_module_type",
]


def __getattr__(attr: str) -> object:
    """The lazily built presets, from :mod:`m2oe.morph.compose`."""
    if attr in _compose.PRESET_CONSTANTS or attr == "PRESETS":
        return getattr(_compose, attr)
    raise AttributeError(f"module {__name__!r} has no attribute {attr!r}")
