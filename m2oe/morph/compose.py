"""``compose``: module names in, a standing Moonbot morphology out.

Topologies mirror the real robot's assemblies:

* ``single`` — one module alone (Minimal).  It stands on its two wheels and its limb end, like a
  tripod, since a two-wheel module cannot stand alone.
* ``chain`` — module 0 leads; the limb end of module i+1 docks to the wheel module's out-port of
  module i (Dragon).  Module 0's limb is free and raised; the others bridge to the module ahead.
* ``star`` — every limb end docks to a hub of radius 0.2 m at equal angles (Tricycle); each wheel
  module turns its first joint so that its wheels roll along the hub's x axis.
* ``cart`` — ``wheel`` and ``limb`` modules, the parts of an ``arm``: the wheel modules in a row,
  each one's front port held 0.3 m behind the out-port of the one before (a rigid coupler), and
  limb k mounted by its first joint on wheel module k's top port.  One wheel module with one limb
  stands as Minimal does (``compose(["limb", "wheel"], "cart")`` is the ``arm`` of
  ``compose(["arm"])``, part for part); on two or more wheel modules the limbs are raised.

Single modules, chains and stars are trees of :mod:`m2oe.morph.tree`, which builds them (and any
other tree); a cart is built here.  Both end in :func:`m2oe.morph.morphology.build_morphology`.
"""

from __future__ import annotations

import functools
from typing import Sequence

import numpy as np

from m2oe.morph.arm import PORT_FRONT, PORT_LIMB_END, PORT_OUT, PORT_TOP
from m2oe.morph.modules import ModuleType, module_type
from m2oe.morph.morphology import MAX_MODULES, Morphology, build_morphology, default_name, is_carrier
from m2oe.morph.stance import HEAD_PITCH, module_angles, tripod_pitch
from m2oe.morph.tree import compose_tree, is_tree_text, of_topology

TOPOLOGIES = ("single", "chain", "star", "cart")


def _default_topology(count: int) -> str:
    return "single" if count == 1 else "chain" if count == 2 else "star"


def _check(names: Sequence[str], topology: str | None) -> tuple[list[str], str]:
    if isinstance(names, str) or not isinstance(names, Sequence):
        raise ValueError(f"module names must be a list of module type names, got {names!r}")
    names = list(names)
    if not names:
        raise ValueError("module list is empty; expected 1 to 8 module type names such as ['arm']")
    if len(names) > MAX_MODULES:
        raise ValueError(f"{len(names)} modules requested; at most {MAX_MODULES} modules compose")
    types = [module_type(name) for name in names]
    topology = _default_topology(len(names)) if topology is None else topology
    if topology not in TOPOLOGIES:
        raise ValueError(f"unknown topology {topology!r}; expected one of {list(TOPOLOGIES)}")
    if topology == "cart":
        _check_cart(types)
        return names, topology
    if (topology == "single") != (len(names) == 1):
        need = "exactly 1 module" if topology == "single" else "at least 2 modules"
        raise ValueError(f"topology {topology!r} needs {need}, got {len(names)}")
    for t in types:
        check_dockable(t, topology)
    return names, topology


def check_dockable(t: ModuleType, topology: str) -> None:
    """Refuse a module type that cannot be a module of a ``single``, ``chain``, ``star`` or tree."""
    if t.wheel is None or t.limb is None or not {PORT_OUT, PORT_LIMB_END} <= set(t.ports):
        raise ValueError(
            f"module type {t.name!r} cannot take part in a {topology!r}: it needs a limb on a wheel module "
            f"with ports {PORT_OUT!r} and {PORT_LIMB_END!r} (as 'arm' has); compose 'wheel' and 'limb' as a 'cart'"
        )


def _check_cart(types: list[ModuleType]) -> None:
    carriers = sum(is_carrier(t) for t in types)
    for t in types:
        if not (is_carrier(t) or (t.limb is not None and t.wheel is None)):
            raise ValueError(
                f"module type {t.name!r} cannot take part in a 'cart': it takes wheel modules (ports "
                f"{[PORT_FRONT, PORT_OUT, PORT_TOP]}) and limbs, such as 'wheel' and 'limb'"
            )
    if carriers == 0 or len(types) - carriers > carriers:
        raise ValueError(
            f"a cart of {carriers} wheel modules cannot carry {len(types) - carriers} limbs; expected at least one "
            "wheel module and at most one limb per wheel module"
        )
    if carriers == 1 and len(types) != 2:
        raise ValueError("a cart of one wheel module needs exactly one limb, its third foot, to stand")


def _cart_roles(types: list[ModuleType]) -> tuple[list[str], list[np.ndarray], float, dict[int, int]]:
    """A cart's roles, joint angles and root height, and which wheel module carries each limb."""
    carriers = [i for i, t in enumerate(types) if is_carrier(t)]
    limbs = [i for i in range(len(types)) if i not in carriers]
    mounts = dict(zip(limbs, carriers))
    roles, angles = [], []
    for i, t in enumerate(types):
        if i in carriers:
            roles.append("carrier")
            angles.append(module_angles(t))
        elif len(carriers) == 1:
            roles.append("tripod")
            angles.append(module_angles(t, 0.0, tripod_pitch(t.limb, types[mounts[i]].wheel)))
        else:
            roles.append("head")
            angles.append(module_angles(t, 0.0, HEAD_PITCH))
    return roles, angles, types[carriers[0]].wheel_radius, mounts


def compose(names: Sequence[str], topology: str | None = None, name: str | None = None) -> Morphology:
    """Assemble modules into a morphology.

    ``names`` lists module type names (``"arm"``), 1 to 8 of them.  ``topology`` is ``"single"``,
    ``"chain"``, ``"star"`` (default: 1 → single, 2 → chain, 3+ → star), or ``"cart"`` (wheel
    modules and limbs).  Bad input raises a ``ValueError`` naming the bad value and what was expected.
    Single modules, chains and stars are trees: :func:`m2oe.morph.tree.compose_tree` builds them,
    as it builds any other tree of modules.
    """
    names, topology = _check(names, topology)
    name = default_name(names, topology) if name is None else name
    if topology != "cart":
        return compose_tree(of_topology(names, topology), name)
    roles, angles, root_z, mounts = _cart_roles([module_type(n) for n in names])
    carriers = [i for i, role in enumerate(roles) if role == "carrier"]
    couplings = list(zip(carriers[1:], carriers[:-1]))
    return build_morphology(name, names, topology, roles, angles, root_z, couplings=couplings, mounts=mounts)


PRESET_MODULES = {"minimal": ["arm"], "dragon": ["arm"] * 2, "tricycle": ["arm"] * 3}
PRESET_CONSTANTS = {"MINIMAL": "minimal", "DRAGON": "dragon", "TRICYCLE": "tricycle"}
"""The module attributes that name a preset (``morph.TRICYCLE``), built on first access."""


@functools.cache
def preset(name: str) -> Morphology:
    """The preset ``name`` (``"minimal"``, ``"dragon"``, ``"tricycle"``), composed on first use and
    then shared: composing builds a USD stage, which importing :mod:`m2oe.morph` (and so ``m2oe
    --help`` or ``import m2oe.backends``) must not pay for."""
    if name not in PRESET_MODULES:
        raise ValueError(f"preset {name!r} is unknown; expected one of {sorted(PRESET_MODULES)}")
    return compose(PRESET_MODULES[name])


def morphology_from_string(text: str) -> Morphology:
    """A preset name (``tricycle``), a tree's text (``hub(arm>arm,arm,arm)``) or a comma-separated
    module list, optionally with a topology after a colon (``arm,arm,arm,arm:chain``) — the forms
    the command line takes."""
    if text in PRESET_MODULES:
        return preset(text)
    if is_tree_text(text):
        return compose_tree(text)
    modules, _, topology = text.partition(":")
    if not modules or any(not m for m in modules.split(",")):
        raise ValueError(
            f"morphology {text!r} is neither a preset {sorted(PRESET_MODULES)}, a tree like 'hub(arm>arm,arm,arm)' "
            "nor a module list like 'arm,arm'"
        )
    return compose(modules.split(","), topology or None)


def __getattr__(attr: str) -> object:
    """``MINIMAL``, ``DRAGON``, ``TRICYCLE`` and ``PRESETS`` (name → morphology), built lazily."""
    if attr in PRESET_CONSTANTS:
        return preset(PRESET_CONSTANTS[attr])
    if attr == "PRESETS":
        return {name: preset(name) for name in PRESET_MODULES}
    raise AttributeError(f"module {__name__!r} has no attribute {attr!r}")
