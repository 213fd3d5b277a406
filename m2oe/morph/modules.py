"""The registry of module types that ``compose`` can assemble.

A module type is a wheel-module-plus-limb with the joint structure of :mod:`m2oe.morph.arm`
(nine joints in :data:`~m2oe.morph.arm.JOINT_NAMES` order, ports ``limb_end`` and ``out_port``),
its numbers in an :class:`~m2oe.morph.arm.ArmSpec`, and its USD asset generated from them.
``"arm"`` is the Moonbot HERO module; register variants (another limb length, heavier wheels)
with :func:`register_module_type`.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from m2oe.morph.arm import ARM, ASSET_PATH, ArmSpec


@dataclass(frozen=True)
class ModuleType:
    name: str
    spec: ArmSpec
    asset_path: Path
    description: str = ""


MODULE_TYPES: dict[str, ModuleType] = {
    "arm": ModuleType("arm", ARM, ASSET_PATH, "Moonbot HERO: 7-DoF limb on a two-wheel module"),
}


def register_module_type(module_type: ModuleType) -> None:
    """Make ``module_type.name`` usable in ``compose``; its asset file must exist."""
    if module_type.name in MODULE_TYPES:
        raise ValueError(f"module type {module_type.name!r} is already registered")
    if not Path(module_type.asset_path).is_file():
        raise ValueError(f"module type {module_type.name!r}: asset {module_type.asset_path} does not exist")
    MODULE_TYPES[module_type.name] = module_type


def module_type(name: str) -> ModuleType:
    try:
        return MODULE_TYPES[name]
    except (KeyError, TypeError):
        raise ValueError(f"unknown module type {name!r}; known module types: {sorted(MODULE_TYPES)}") from None
