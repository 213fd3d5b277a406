"""``compose``: module names in, a standing Moonbot morphology out.

Topologies mirror the real robot's assemblies:

* ``single`` — one module alone (Minimal).  It stands on its two wheels and its limb end, like a
  tripod, since a two-wheel module cannot stand alone.
* ``chain`` — module 0 leads; the limb end of module i+1 docks to the wheel module's out-port of
  module i (Dragon).  Module 0's limb is free and raised; the others bridge to the module ahead.
* ``star`` — every limb end docks to a hub of radius 0.2 m at equal angles (Tricycle); each wheel
  module turns its first joint so that its wheels roll along the hub's x axis.

Every morphology is a tree with one floating base (the root body: module 0's wheel-module body,
or the hub), entered from the root outwards; modules entered from their limb end use the asset's
``tipToBase`` joint variant.  Bodies are authored at the default standing pose, placed by forward
kinematics through the authored joints (:mod:`m2oe.morph.kinematics`).
"""

from __future__ import annotations

import functools
import math
import os
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import numpy as np
from pxr import Gf, Sdf, Usd, UsdGeom, UsdPhysics

from m2oe.morph.arm import (
    JOINT_NAMES,
    PORT_LIMB_END,
    ArmSpec,
    collide,
    define_body,
    define_port,
    port_rotation,
)
from m2oe.morph.kinematics import joint_tree_poses, matrix_to_quat, transform
from m2oe.morph.modules import module_type
from m2oe.morph.usd_file import write_stage

MAX_MODULES = 8
TOPOLOGIES = ("single", "chain", "star")
JOINTS_PER_MODULE = len(JOINT_NAMES)

HUB_RADIUS = 0.2
HUB_THICKNESS = 0.10
HUB_MASS = 4.0
STAR_PORT_HEIGHT = 0.30  # hub ports above the spoke modules' axles, m
REACH = 0.85  # shoulder (arm_joint2) to wrist (arm_joint6) distance of a docked limb, m
TRIPOD_FOOT_X = -0.70  # where Minimal's limb end touches the ground, behind the axle, m
HEAD_PITCH = (0.5, 1.0, 0.8)  # arm_joint2/4/6 of chain module 0's free, raised limb, rad

_PRESET_NAMES = {("single", 1): "minimal", ("chain", 2): "dragon", ("star", 3): "tricycle"}


@dataclass(frozen=True)
class ModuleLayout:
    """Where one module's parts are in the stage, in the order learning uses them."""

    index: int
    type_name: str
    prim_path: str
    joint_paths: tuple[str, ...]  # 9: arm_joint1..7, wheel_left_joint, wheel_right_joint
    base_body: str  # wheel-module body
    ee_body: str  # limb end link
    wheel_bodies: tuple[str, str]
    link_bodies: tuple[str, ...]
    wheel_radius: float

    @property
    def body_paths(self) -> tuple[str, ...]:
        return (self.base_body, *self.wheel_bodies, *self.link_bodies)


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
    default_joint_pos: np.ndarray  # [M, 9] rad
    default_root_pos: np.ndarray  # (3,) m, ground at z = 0
    default_root_quat: np.ndarray  # (4,) x, y, z, w
    total_mass: float

    @property
    def num_modules(self) -> int:
        return len(self.modules)

    @property
    def action_dim(self) -> int:
        return JOINTS_PER_MODULE * self.num_modules

    @property
    def joint_paths(self) -> tuple[str, ...]:
        return tuple(p for m in self.modules for p in m.joint_paths)

    @property
    def body_paths(self) -> tuple[str, ...]:
        hub = (self.hub_body,) if self.hub_body else ()
        return hub + tuple(b for m in self.modules for b in m.body_paths)

    @property
    def foot_bodies(self) -> tuple[str, ...]:
        """Bodies meant to touch the ground: the wheels, and Minimal's limb end."""
        feet = tuple(w for m in self.modules for w in m.wheel_bodies)
        return feet + ((self.modules[0].ee_body,) if self.topology == "single" else ())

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
    for name in names:
        module_type(name)
    topology = _default_topology(len(names)) if topology is None else topology
    if topology not in TOPOLOGIES:
        raise ValueError(f"unknown topology {topology!r}; expected one of {list(TOPOLOGIES)}")
    if (topology == "single") != (len(names) == 1):
        need = "exactly 1 module" if topology == "single" else "at least 2 modules"
        raise ValueError(f"topology {topology!r} needs {need}, got {len(names)}")
    return names, topology


def default_name(names: list[str], topology: str) -> str:
    preset = _PRESET_NAMES.get((topology, len(names)))
    if preset and all(n == "arm" for n in names):
        return preset
    return f"{topology}{len(names)}_" + "_".join(dict.fromkeys(names))


def limb_pitch(spec: ArmSpec, foot: tuple[float, float], tip_angle: float) -> tuple[float, float, float]:
    """arm_joint2/4/6 angles that put the limb end at ``foot`` (x, z in the module's limb plane,
    relative to the axle) pointing along ``tip_angle`` (from +z towards +x), elbow arched up."""
    links = spec.links
    shoulder_z = spec.mount_height + links[0].length
    upper, fore = links[1].length + links[2].length, links[3].length + links[4].length
    hand = links[5].length + links[6].length
    wx, wz = foot[0] - hand * math.sin(tip_angle), foot[1] - hand * math.cos(tip_angle) - shoulder_z
    dist = math.hypot(wx, wz)
    if not abs(upper - fore) < dist < upper + fore:
        raise ValueError(f"limb cannot reach {foot}: wrist {dist:.3f} m from the shoulder")
    best = None
    for sign in (1, -1):
        elbow = sign * math.acos((dist * dist - upper * upper - fore * fore) / (2 * upper * fore))
        shoulder = math.atan2(wx, wz) - math.atan2(fore * math.sin(elbow), upper + fore * math.cos(elbow))
        elbow_height = upper * math.cos(shoulder)
        if best is None or elbow_height > best[0]:
            best = (elbow_height, shoulder, elbow, tip_angle - shoulder - elbow)
    return best[1:]


def arm_angles(spec: ArmSpec, yaw: float, pitch: tuple[float, float, float]) -> np.ndarray:
    q = np.zeros(JOINTS_PER_MODULE)
    q[0], q[1], q[3], q[5] = yaw, *pitch
    return q


def wrap(angle: float) -> float:
    return (angle + math.pi) % (2 * math.pi) - math.pi


def _define_hub(stage: Usd.Stage, path: str, count: int, material: Sdf.Path) -> list[str]:
    inertia = Gf.Vec3f(
        *(
            HUB_MASS * v
            for v in (
                (3 * HUB_RADIUS**2 + HUB_THICKNESS**2) / 12,
                (3 * HUB_RADIUS**2 + HUB_THICKNESS**2) / 12,
                HUB_RADIUS**2 / 2,
            )
        )
    )
    define_body(stage, path, (0, 0, 0), HUB_MASS, inertia, (0, 0, 0))
    cyl = UsdGeom.Cylinder.Define(stage, f"{path}/collision")
    cyl.CreateRadiusAttr(HUB_RADIUS)
    cyl.CreateHeightAttr(HUB_THICKNESS)
    cyl.CreateAxisAttr("Z")
    collide(cyl, material)
    ports = []
    for i in range(count):
        a = 2 * math.pi * i / count
        port = f"{path}/port_{i}"
        define_port(
            stage,
            port,
            (HUB_RADIUS * math.cos(a), HUB_RADIUS * math.sin(a), 0),
            port_rotation((math.cos(a), math.sin(a), 0.0)),
        )
        ports.append(port)
    return ports


def _dock(stage: Usd.Stage, path: str, port: str, limb_end: str) -> None:
    """A fixed joint holding a limb end face to face on a port (its frame turned about x)."""
    port_xf = UsdGeom.Xformable(stage.GetPrimAtPath(port)).GetLocalTransformation()
    end_xf = UsdGeom.Xformable(stage.GetPrimAtPath(limb_end)).GetLocalTransformation()
    end_rot = end_xf.ExtractRotationQuat() * Gf.Quatd(0.0, 1.0, 0.0, 0.0)
    joint = UsdPhysics.FixedJoint.Define(stage, path)
    joint.CreateBody0Rel().SetTargets([Sdf.Path(port).GetParentPath()])
    joint.CreateBody1Rel().SetTargets([Sdf.Path(limb_end).GetParentPath()])
    joint.CreateLocalPos0Attr(Gf.Vec3f(port_xf.ExtractTranslation()))
    joint.CreateLocalRot0Attr(Gf.Quatf(port_xf.ExtractRotationQuat()))
    joint.CreateLocalPos1Attr(Gf.Vec3f(end_xf.ExtractTranslation()))
    joint.CreateLocalRot1Attr(Gf.Quatf(end_rot))


def compose(names: Sequence[str], topology: str | None = None, name: str | None = None) -> Morphology:
    """Assemble modules into a morphology.

    ``names`` lists module type names (``"arm"``), 1 to 8 of them.  ``topology`` is ``"single"``,
    ``"chain"`` or ``"star"`` (default: 1 → single, 2 → chain, 3+ → star).  Bad input raises a
    ``ValueError`` naming the bad value and what was expected.  Any other tree of modules:
    :func:`m2oe.morph.tree.compose_tree`, which this calls.
    """
    from m2oe.morph.tree import compose_tree, of_topology  # tree builds on this module's blocks

    names, topology = _check(names, topology)
    return compose_tree(of_topology(names, topology), default_name(names, topology) if name is None else name)


def build_morphology(
    name: str,
    names: list[str],
    topology: str,
    directions: list[str],
    angles: np.ndarray,
    root_z: float,
    docks: list[tuple[int, int | None, str]],
    hub_ports: int = 0,
) -> Morphology:
    """The stage and layout of modules ``names`` (entered ``directions``: the asset's joint
    variants) at default joint ``angles`` ``[M, 9]``, the root body ``root_z`` above the ground.
    ``docks`` lists ``(module, parent, port)``: the module's limb end held on ``port`` of module
    ``parent``, or, with ``parent`` None, on the next of the ``hub_ports`` hub ports."""
    if not isinstance(name, str) or not re.fullmatch(r"[a-z][a-z0-9_]*", name):
        raise ValueError(f"morphology name {name!r} must be lower-case letters, digits and '_', starting with a letter")
    types = [module_type(n) for n in names]
    stage = Usd.Stage.CreateInMemory()
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.z)
    UsdGeom.SetStageMetersPerUnit(stage, 1.0)
    UsdPhysics.SetStageKilogramsPerUnit(stage, 1.0)
    root_prim = "/" + "".join(part.capitalize() for part in name.split("_"))
    root = UsdGeom.Xform.Define(stage, root_prim).GetPrim()
    stage.SetDefaultPrim(root)
    UsdPhysics.ArticulationRootAPI.Apply(root)

    modules = []
    for i, (mtype, direction) in enumerate(zip(types, directions)):
        path = f"{root_prim}/module_{i}"
        prim = stage.DefinePrim(path, "Xform")
        prim.GetReferences().AddReference(str(mtype.asset_path))
        prim.GetVariantSets().GetVariantSet("jointDirection").SetVariantSelection(direction)
        links = tuple(f"{path}/{link.name}" for link in mtype.spec.links)
        modules.append(
            ModuleLayout(
                index=i,
                type_name=mtype.name,
                prim_path=path,
                joint_paths=tuple(f"{path}/joints/{j}" for j in JOINT_NAMES),
                base_body=f"{path}/wheel_body",
                ee_body=links[-1],
                wheel_bodies=(f"{path}/wheel_left", f"{path}/wheel_right"),
                link_bodies=links,
                wheel_radius=mtype.spec.wheel_radius,
            )
        )

    hub = None
    hub_port_paths: list[str] = []
    if hub_ports:
        hub = f"{root_prim}/hub"
        material = stage.GetPrimAtPath(f"{modules[0].prim_path}/rubber").GetPath()
        hub_port_paths = _define_hub(stage, hub, hub_ports, material)
    docks_scope = f"{root_prim}/docks"
    if docks:
        UsdGeom.Scope.Define(stage, docks_scope)
    free_hub_ports = iter(hub_port_paths)
    for child, parent, port in docks:
        port_path = next(free_hub_ports) if parent is None else f"{modules[parent].base_body}/{port}"
        _dock(stage, f"{docks_scope}/dock_{child}", port_path, f"{modules[child].ee_body}/{PORT_LIMB_END}")

    root_body = hub or modules[0].base_body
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

    layout = Morphology(
        name=name,
        module_types=tuple(names),
        topology=topology,
        stage=stage,
        root_prim=root_prim,
        root_body=root_body,
        hub_body=hub,
        modules=tuple(modules),
        default_joint_pos=angles,
        default_root_pos=np.array([0.0, 0.0, root_z]),
        default_root_quat=np.array([0.0, 0.0, 0.0, 1.0]),
        total_mass=sum(float(UsdPhysics.MassAPI(stage.GetPrimAtPath(b)).GetMassAttr().Get()) for b in poses),
    )
    missing = set(layout.body_paths) - set(poses)
    if missing:
        raise ValueError(f"bodies {sorted(missing)} are not connected to the root {root_body}")
    return layout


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


def __getattr__(attr: str) -> object:
    """``MINIMAL``, ``DRAGON``, ``TRICYCLE`` and ``PRESETS`` (name → morphology), built lazily."""
    if attr in PRESET_CONSTANTS:
        return preset(PRESET_CONSTANTS[attr])
    if attr == "PRESETS":
        return {name: preset(name) for name in PRESET_MODULES}
    raise AttributeError(f"module {__name__!r} has no attribute {attr!r}")
