"""The robot: Moonbot modules as USD prims and their composition into morphologies.

Nothing here knows about simulation or learning; see :func:`compose`.
"""

from m2oe.morph.arm import ARM, JOINT_NAMES, ArmSpec
from m2oe.morph.compose import (DRAGON, GENERAL_OBS_DIM, JOINTS_PER_MODULE, MAX_MODULES, MINIMAL, MODULE_OBS_DIM,
                                PRESET_MODULES, PRESETS, TOPOLOGIES, TRICYCLE, ModuleLayout, Morphology, compose,
                                morphology_from_string)
from m2oe.morph.modules import MODULE_TYPES, ModuleType, register_module_type

__all__ = [
    "ARM", "ArmSpec", "DRAGON", "GENERAL_OBS_DIM", "JOINTS_PER_MODULE", "JOINT_NAMES", "MAX_MODULES", "MINIMAL",
    "MODULE_OBS_DIM", "MODULE_TYPES", "ModuleLayout", "ModuleType", "Morphology", "PRESETS", "PRESET_MODULES",
    "TOPOLOGIES", "TRICYCLE", "compose", "morphology_from_string", "register_module_type",
]
