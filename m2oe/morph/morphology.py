"""The composed robot: :class:`Morphology`, the USD stage and the layout of its modules that
learning and simulation need, and :func:`build_morphology`, which authors one from module types in
their roles.  :mod:`m2oe.morph.compose` (module lists) and :mod:`m2oe.morph.tree` (trees of
modules) decide the roles, poses and docks; this module turns them into a stage.

Every morphology has one floating base (the root body: module 0's wheel-module body, the first
wheel module's body of a cart, or the hub), entered from the root outwards; modules entered from
their limb end use the asset's ``tipToBase`` joint variant.  Bodies are authored at the default
standing pose, placed by forward kinematics through the authored joints
(:mod:`m2oe.morph.kinematics`).
"""

from __future__ import annotations

import math
import os
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import numpy as np
from pxr import Gf, Sdf, Usd, UsdGeom, UsdPhysics

from m2oe.morph.arm import BASE_TO_TIP, PORT_FRONT, PORT_LIMB_END, PORT_OUT, PORT_TOP, TIP_TO_BASE
from m2oe.morph.docking import define_hub, dock, mount
from m2oe.morph.kinematics import joint_tree_poses, matrix_to_quat, transform
from m2oe.morph.modules import ModuleType, module_type
from m2oe.morph.usd_file import write_stage

MAX_MODULES = 8

CART_GAP = 0.30  # between the faces of two coupled wheel modules of a cart, m (their wheels clear)

_ROLE_DIRECTION = {
    "tripod": BASE_TO_TIP,
    "head": BASE_TO_TIP,
    "bridge": TIP_TO_BASE,
    "spoke": TIP_TO_BASE,
    "carrier": None,
}
_PRESET_NAMES = {("single", 1): "minimal", ("chain", 2): "dragon", ("star", 3): "tricycle"}


@dataclass(frozen=True)
class ModuleLayout:
    """Where one module's parts are in the stage, in the order learning uses them."""

    index: int
    type_name: str
    prim_path: str
    joint_paths: tuple[str, ...]  # the module type's joints, in its order (arm: arm_joint1..7, wheels)
    joint_kinds: tuple[str, ...]  # "limb" or "wheel", per joint
    role: str  # tripod, head, bridge, spoke (a limb's pose) or carrier (a cart's wheel module)
    entry_joint: int | None  # index of the limb joint nearest the robot's root, if it has a limb
    base_body: str  # wheel-module body (a limb's first link)
    ee_body: str  # limb end link (a wheel module's body)
    wheel_bodies: tuple[str, ...]
    link_bodies: tuple[str, ...]
    wheel_radius: float

    @property
    def body_paths(self) -> tuple[str, ...]:
        return tuple(dict.fromkeys((self.base_body, *self.wheel_bodies, *self.link_bodies)))


@dataclass(frozen=True, eq=False)
class Morphology:
    """A composed robot: its USD stage and the layout that learning and simulation need."""

    name: str
    module_types: tuple[str, ...]
    topology: str
    stage: Usd.Stage
    root_prim: str
    root_body: str
    hub_body: str | None
    modules: tuple[ModuleLayout, ...]
    default_joint_pos: np.ndarray  # [M, J] rad, J = joints_per_module, zero where a module has fewer
    default_root_pos: np.ndarray  # (3,) m, ground at z = 0
    default_root_quat: np.ndarray  # (4,) x, y, z, w
    total_mass: float

    @property
    def num_modules(self) -> int:
        return len(self.modules)

    @property
    def joints_per_module(self) -> int:
        """The most joints a module of this morphology has: the width of its per-module tensors."""
        return max(len(m.joint_paths) for m in self.modules)

    @property
    def joint_mask(self) -> np.ndarray:
        """``[M, J]`` bool: which entries of a module's row are real joints (the rest is padding)."""
        return (
            np.arange(self.joints_per_module)[None, :] < np.array([len(m.joint_paths) for m in self.modules])[:, None]
        )

    @property
    def action_dim(self) -> int:
        return sum(len(m.joint_paths) for m in self.modules)

    @property
    def joint_paths(self) -> tuple[str, ...]:
        return tuple(p for m in self.modules for p in m.joint_paths)

    @property
    def body_paths(self) -> tuple[str, ...]:
        hub = (self.hub_body,) if self.hub_body else ()
        return hub + tuple(b for m in self.modules for b in m.body_paths)

    @property
    def foot_bodies(self) -> tuple[str, ...]:
        """Bodies meant to touch the ground: the wheels, and a tripod's limb end (Minimal's)."""
        feet = tuple(w for m in self.modules for w in m.wheel_bodies)
        return feet + tuple(m.ee_body for m in self.modules if m.role == "tripod")

    @property
    def undesired_contact_bodies(self) -> tuple[str, ...]:
        feet = set(self.foot_bodies)
        return tuple(b for b in self.body_paths if b not in feet)

    def __eq__(self, other: object) -> bool:
        """Same content: the same authored stage (which encodes the name, the modules, the
        topology and every pose), whether composed now or taken from a preset."""
        if not isinstance(other, Morphology):
            return NotImplemented
        return (self.name, self.module_types, self.topology) == (
            other.name,
            other.module_types,
            other.topology,
        ) and self.stage.GetRootLayer().ExportToString() == other.stage.GetRootLayer().ExportToString()

    def __hash__(self) -> int:
        return hash((self.name, self.module_types, self.topology))

    def __repr__(self) -> str:
        return (
            f"Morphology({self.name!r}, modules={list(self.module_types)}, topology={self.topology!r}, "
            f"action_dim={self.action_dim}, mass={self.total_mass:.1f} kg)"
        )

    def save(self, path: str | os.PathLike, flatten: bool = False, replace: bool = True) -> Path:
        """Write the stage to ``path`` (``.usda`` text, ``.usdc`` binary, ``.usd`` either) atomically.

        The module assets are copied into a folder beside ``path`` named after it
        (``tricycle.usda`` -> ``tricycle_assets/arm.usda``) and referenced there by relative path,
        so the file and its folder open identically wherever they are moved, without m2oe
        installed; saving again replaces the copies.  ``flatten=True`` writes one self-contained
        stage instead (no references, variants resolved).  Files get the process's normal umask
        mode.  Refused with a ``ValueError`` before anything is written: another extension, a
        missing or unwritable directory, a directory or a read-only file as target, a file where
        the asset folder goes, a module asset that needs other files, an asset folder or copy that
        is a symbolic link (nothing is written through a link), and, with ``replace=False``, an
        asset copy that exists already.
        """
        return write_stage(self.stage, path, flatten, replace)


def is_carrier(t: ModuleType) -> bool:
    """A bare wheel module that couples to others and carries a limb (as ``wheel``)."""
    return t.wheel is not None and t.limb is None and {PORT_FRONT, PORT_OUT, PORT_TOP} <= set(t.ports)


def default_name(names: list[str], topology: str) -> str:
    preset = _PRESET_NAMES.get((topology, len(names)))
    if preset and all(n == "arm" for n in names):
        return preset
    return f"{topology}{len(names)}_" + "_".join(dict.fromkeys(names))


def _layout(i: int, path: str, mtype: ModuleType, role: str) -> ModuleLayout:
    direction = _ROLE_DIRECTION[role]
    limb = [k for k, kind in enumerate(mtype.joint_kinds) if kind == "limb"]
    entry = None if direction is None or not limb else limb[0] if direction == BASE_TO_TIP else limb[-1]
    return ModuleLayout(
        index=i,
        type_name=mtype.name,
        prim_path=path,
        joint_paths=tuple(f"{path}/joints/{j}" for j in mtype.joint_names),
        joint_kinds=mtype.joint_kinds,
        role=role,
        entry_joint=entry,
        base_body=f"{path}/{mtype.base_body}",
        ee_body=f"{path}/{mtype.ee_body}",
        wheel_bodies=tuple(f"{path}/{b}" for b in mtype.wheel_bodies),
        link_bodies=tuple(f"{path}/{b}" for b in mtype.link_bodies),
        wheel_radius=mtype.wheel_radius,
    )


def build_morphology(
    name: str,
    names: list[str],
    topology: str,
    roles: list[str],
    angles: list[np.ndarray],
    root_z: float,
    docks: Sequence[tuple[int, int | None]] = (),
    hub_ports: int = 0,
    couplings: Sequence[tuple[int, int]] = (),
    mounts: dict[int, int] | None = None,
) -> Morphology:
    """The stage and layout of modules ``names`` in ``roles`` (which set the asset's joint
    variant) at default joint ``angles`` (one array per module, in its joint order), the root body
    ``root_z`` above the ground.  ``docks`` lists ``(module, parent)``: the module's limb end held
    on the out-port of module ``parent``, or, with ``parent`` None, on the next of the
    ``hub_ports`` hub ports.  ``couplings`` lists ``(follower, ahead)`` wheel modules of a cart,
    ``mounts`` maps a limb to the wheel module whose top port carries it."""
    if not isinstance(name, str) or not re.fullmatch(r"[a-z][a-z0-9_]*", name):
        raise ValueError(f"morphology name {name!r} must be lower-case letters, digits and '_', starting with a letter")
    types = [module_type(n) for n in names]
    for mtype in dict.fromkeys(types):
        mtype.check_asset()
    stage = Usd.Stage.CreateInMemory()
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.z)
    UsdGeom.SetStageMetersPerUnit(stage, 1.0)
    UsdPhysics.SetStageKilogramsPerUnit(stage, 1.0)
    root_prim = "/" + "".join(part.capitalize() for part in name.split("_"))
    root = UsdGeom.Xform.Define(stage, root_prim).GetPrim()
    stage.SetDefaultPrim(root)
    UsdPhysics.ArticulationRootAPI.Apply(root)

    modules = []
    for i, (mtype, role) in enumerate(zip(types, roles)):
        path = f"{root_prim}/module_{i}"
        prim = stage.DefinePrim(path, "Xform")
        prim.GetReferences().AddReference(str(mtype.asset_path))
        missing = mtype.missing_prims(stage, path)
        if missing:
            raise ValueError(
                f"module type {mtype.name!r}: asset {str(mtype.asset_path)!r} has no prims {missing} under its "
                "default prim; expected the bodies and joints the module type names"
            )
        if _ROLE_DIRECTION[role] is not None:
            prim.GetVariantSets().GetVariantSet("jointDirection").SetVariantSelection(_ROLE_DIRECTION[role])
        modules.append(_layout(i, path, mtype, role))

    hub = None
    hub_port_paths: list[str] = []
    if hub_ports:
        hub = f"{root_prim}/hub"
        material = stage.GetPrimAtPath(f"{modules[0].prim_path}/rubber").GetPath()
        hub_port_paths = define_hub(stage, hub, hub_ports, material)
    docks_scope = f"{root_prim}/docks"
    if docks or couplings:
        UsdGeom.Scope.Define(stage, docks_scope)
    free_hub_ports = iter(hub_port_paths)
    for child, parent in docks:
        port = next(free_hub_ports) if parent is None else f"{modules[parent].base_body}/{PORT_OUT}"
        dock(stage, f"{docks_scope}/dock_{child}", port, f"{modules[child].ee_body}/{PORT_LIMB_END}")
    for follower, ahead in couplings:
        front, out = f"{modules[follower].base_body}/{PORT_FRONT}", f"{modules[ahead].base_body}/{PORT_OUT}"
        dock(stage, f"{docks_scope}/dock_{follower}", out, front, CART_GAP)
    for limb, carrier in (mounts or {}).items():
        first = types[limb].joint_names[modules[limb].entry_joint]
        mount(stage, modules[limb].prim_path, first, f"{modules[carrier].base_body}/{PORT_TOP}")

    root_body = hub or next(m.base_body for m in modules if m.wheel_bodies)  # a tree's module 0, a cart's first carrier
    joint_angles = {p: float(q) for m, qs in zip(modules, angles) for p, q in zip(m.joint_paths, qs)}
    poses = joint_tree_poses(stage, root_body, transform((0.0, 0.0, root_z)), joint_angles)
    for body, pose in poses.items():
        xform = UsdGeom.Xformable(stage.GetPrimAtPath(body))
        ops = {op.GetOpName(): op for op in xform.GetOrderedXformOps()}
        ops["xformOp:translate"].Set(Gf.Vec3d(*pose[:3, 3]))
        w, x, y, z = matrix_to_quat(pose[:3, :3])
        ops["xformOp:orient"].Set(Gf.Quatf(w, x, y, z))
    for path, q in joint_angles.items():
        stage.GetPrimAtPath(path).CreateAttribute("state:angular:physics:position", Sdf.ValueTypeNames.Float).Set(
            math.degrees(q)
        )

    width = max(len(q) for q in angles)
    layout = Morphology(
        name=name,
        module_types=tuple(names),
        topology=topology,
        stage=stage,
        root_prim=root_prim,
        root_body=root_body,
        hub_body=hub,
        modules=tuple(modules),
        default_joint_pos=np.stack([np.pad(q, (0, width - len(q))) for q in angles]),
        default_root_pos=np.array([0.0, 0.0, root_z]),
        default_root_quat=np.array([0.0, 0.0, 0.0, 1.0]),
        total_mass=sum(float(UsdPhysics.MassAPI(stage.GetPrimAtPath(b)).GetMassAttr().Get()) for b in poses),
    )
    missing = set(layout.body_paths) - set(poses)
    if missing:
        raise ValueError(f"bodies {sorted(missing)} are not connected to the root {root_body}")
    return layout
