"""A morphology's USD stage, read with pxr, turned into MuJoCo bodies, joints, geoms and actuators.

Nothing here is written per preset: every number comes from the stage's UsdPhysics schemas, so
MuJoCo simulates the very robot that Newton imports.

* The joint tree runs from ``physics:body0`` (parent) to ``physics:body1`` (child), from the
  morphology's root body outwards; the root gets a free joint.  A fixed joint (a dock) makes its
  child a MuJoCo child body with no joint, so docked modules become one kinematic tree.
* Bodies are placed at zero joint angles, child in parent = ``frame0 · frame1⁻¹`` (the joint frames
  ``localPos/localRot``), and each hinge sits on ``frame1`` with its axis turned by ``localRot1``.
  So a MuJoCo joint angle is the USD joint angle, and the standing pose is a state
  (:func:`default_qpos`), not the model's reference configuration.
* USD angular drive gains are per degree; MuJoCo's per radian.  A drive with stiffness becomes a
  position actuator (kp, kv), one without a velocity actuator (kv).  ``maxForce`` clamps the
  torque at the joint (``actuatorfrcrange``), as Newton's converter does, not the actuator's own
  ``forcerange``: with the latter, a saturated drive on a light link (arm_joint7, 0.0023 kg·m²)
  chattered between ±150 N·m from step to step and spun up to 430 rad/s under ``implicitfast``
  (measured; the implicit damping term seems to stay on while the force is clamped); at the joint
  it turns at the ~60 rad/s that kp·error/kv allows (``tests/test_mujoco_scene.py`` checks it).
* Robot geoms collide with the terrain only (contype/conaffinity bits), so a robot never meets
  itself: the Newton backend turns self-collisions off too.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np
from pxr import Gf, Usd, UsdGeom, UsdPhysics, UsdShade

from m2oe.morph import Morphology
from m2oe.morph.kinematics import matrix_to_quat, transform
from m2oe.morph.shapes import CollisionShape, collision_shape, world_matrix

ROBOT_CONTYPE = 1
"""Collision bit of robot geoms; terrain geoms have it in their conaffinity, robot geoms do not."""

_AXES = {"X": np.array([1.0, 0.0, 0.0]), "Y": np.array([0.0, 1.0, 0.0]), "Z": np.array([0.0, 0.0, 1.0])}


def _frame(pos: Gf.Vec3f, rot: Gf.Quatf) -> np.ndarray:
    return transform(tuple(pos), (rot.GetReal(), *rot.GetImaginary()))


def _pos_quat(t: np.ndarray) -> tuple[list[float], list[float]]:
    """A 4×4 rigid transform as MuJoCo ``pos`` and ``quat`` (w, x, y, z)."""
    return t[:3, 3].tolist(), list(matrix_to_quat(t[:3, :3]))


def _friction(prim: Usd.Prim) -> float | None:
    material, _ = UsdShade.MaterialBindingAPI(prim).ComputeBoundMaterial("physics")
    if not material:
        return None
    return float(UsdPhysics.MaterialAPI(material.GetPrim()).GetDynamicFrictionAttr().Get())


_GEOM_TYPES = {
    "box": mujoco.mjtGeom.mjGEOM_BOX,
    "sphere": mujoco.mjtGeom.mjGEOM_SPHERE,
    "capsule": mujoco.mjtGeom.mjGEOM_CAPSULE,
    "cylinder": mujoco.mjtGeom.mjGEOM_CYLINDER,
}


def _add_geom(body: mujoco.MjsBody, shape: CollisionShape) -> None:
    """One collision shape, posed in its body's frame."""
    pos, quat = _pos_quat(shape.pose)
    geom = body.add_geom(
        name=str(shape.prim.GetPath()),
        type=_GEOM_TYPES[shape.kind],
        size=list(shape.size) + [0.0] * (3 - len(shape.size)),
        pos=pos,
        quat=quat,
        contype=ROBOT_CONTYPE,
        conaffinity=0,
    )
    friction = _friction(shape.prim)
    if friction is not None:
        geom.friction = [friction, *geom.friction[1:]]


def _set_inertia(body: mujoco.MjsBody, prim: Usd.Prim) -> None:
    mass = UsdPhysics.MassAPI(prim)
    if not prim.HasAPI(UsdPhysics.MassAPI) or mass.GetMassAttr().Get() is None:
        raise ValueError(f"body {prim.GetPath()} has no MassAPI mass; the MuJoCo backend needs authored inertia")
    axes = mass.GetPrincipalAxesAttr().Get() or Gf.Quatf(1.0)
    body.explicitinertial = True
    body.mass = float(mass.GetMassAttr().Get())
    body.inertia = list(mass.GetDiagonalInertiaAttr().Get())
    body.ipos = list(mass.GetCenterOfMassAttr().Get() or (0.0, 0.0, 0.0))
    body.iquat = [axes.GetReal(), *axes.GetImaginary()]


def _add_hinge(body: mujoco.MjsBody, joint: UsdPhysics.RevoluteJoint) -> None:
    path = joint.GetPath()
    axis = joint.GetAxisAttr().Get()
    frame1 = _frame(joint.GetLocalPos1Attr().Get(), joint.GetLocalRot1Attr().Get())
    lower, upper = joint.GetLowerLimitAttr().Get(), joint.GetUpperLimitAttr().Get()
    limited = lower is not None and upper is not None and math.isfinite(lower) and math.isfinite(upper)
    body.add_joint(
        name=str(path),
        type=mujoco.mjtJoint.mjJNT_HINGE,
        pos=frame1[:3, 3].tolist(),
        axis=(frame1[:3, :3] @ _AXES[axis]).tolist(),
        limited=mujoco.mjtLimited.mjLIMITED_TRUE if limited else mujoco.mjtLimited.mjLIMITED_FALSE,
        range=[math.radians(lower), math.radians(upper)] if limited else [0.0, 0.0],
    )


def _add_actuator(spec: mujoco.MjSpec, joint_prim: Usd.Prim) -> None:
    path = joint_prim.GetPath()
    drive = UsdPhysics.DriveAPI(joint_prim, "angular")
    if not joint_prim.HasAPI(UsdPhysics.DriveAPI, "angular"):
        raise ValueError(f"joint {path} has no angular DriveAPI; every actuated joint needs a drive")
    if drive.GetTypeAttr().Get() != "force":
        raise ValueError(f"joint {path} has a drive of type {drive.GetTypeAttr().Get()!r}; expected 'force'")
    per_rad = 180.0 / math.pi
    kp = float(drive.GetStiffnessAttr().Get() or 0.0) * per_rad
    kv = float(drive.GetDampingAttr().Get() or 0.0) * per_rad
    max_force = drive.GetMaxForceAttr().Get()
    actuator = spec.add_actuator(name=str(path), target=str(path), trntype=mujoco.mjtTrn.mjTRN_JOINT)
    if kp > 0:
        actuator.set_to_position(kp=kp, kv=kv)
    else:
        actuator.set_to_velocity(kv=kv)
    if max_force is not None and math.isfinite(max_force):
        joint = spec.joint(str(path))
        joint.actfrclimited = mujoco.mjtLimited.mjLIMITED_TRUE
        joint.actfrcrange = [-float(max_force), float(max_force)]


@dataclass(frozen=True)
class _Tree:
    """The stage's bodies and joints, indexed for a walk from the root."""

    bodies: dict[str, Usd.Prim]
    children: dict[str, list[Usd.Prim]]  # body0 path -> joints whose body0 it is
    shapes: dict[str, list[CollisionShape]]  # body path -> its collision shapes


def _read_tree(morphology: Morphology) -> _Tree:
    stage = morphology.stage
    if UsdGeom.GetStageUpAxis(stage) != UsdGeom.Tokens.z:
        raise ValueError(f"stage of {morphology.name!r} has up axis {UsdGeom.GetStageUpAxis(stage)!r}; expected 'Z'")
    units = (UsdGeom.GetStageMetersPerUnit(stage), UsdPhysics.GetStageKilogramsPerUnit(stage))
    if units != (1.0, 1.0):
        raise ValueError(
            f"stage of {morphology.name!r} has (metersPerUnit, kilogramsPerUnit) = {units}; expected (1, 1)"
        )
    bodies, children, shapes = {}, {}, {}
    for prim in Usd.PrimRange(stage.GetPrimAtPath(morphology.root_prim), Usd.TraverseInstanceProxies()):
        if prim.HasAPI(UsdPhysics.RigidBodyAPI):
            bodies[str(prim.GetPath())] = prim
        if prim.HasAPI(UsdPhysics.CollisionAPI):
            shape = collision_shape(prim)
            shapes.setdefault(shape.body, []).append(shape)
        if prim.IsA(UsdPhysics.Joint):
            if not (prim.IsA(UsdPhysics.RevoluteJoint) or prim.IsA(UsdPhysics.FixedJoint)):
                raise ValueError(f"joint {prim.GetPath()} is a {prim.GetTypeName()}; expected revolute or fixed joints")
            body0 = UsdPhysics.Joint(prim).GetBody0Rel().GetTargets()
            if len(body0) != 1:
                raise ValueError(f"joint {prim.GetPath()} has body0 targets {body0}; expected exactly one body")
            children.setdefault(str(body0[0]), []).append(prim)
    return _Tree(bodies, children, shapes)


def add_robot(spec: mujoco.MjSpec, morphology: Morphology) -> None:
    """Add ``morphology``'s robot to ``spec``: a free root body at its authored pose and the tree
    under it, then one actuator per joint in the morphology's action order.  MuJoCo names are the
    USD prim paths."""
    tree = _read_tree(morphology)
    root = tree.bodies.get(morphology.root_body)
    if root is None:
        raise ValueError(f"root body {morphology.root_body!r} of {morphology.name!r} is not a rigid body of its stage")
    root_pose = np.array(world_matrix(root)).T  # Gf row-vector matrix -> column convention
    pos, quat = _pos_quat(root_pose)
    root_body = spec.worldbody.add_body(name=morphology.root_body, pos=pos, quat=quat)
    root_body.add_freejoint(name=f"{morphology.root_body}/root")
    stack = [(morphology.root_body, root_body)]
    placed = {morphology.root_body}
    while stack:
        path, body = stack.pop()
        _set_inertia(body, tree.bodies[path])
        for shape in tree.shapes.get(path, []):
            _add_geom(body, shape)
        for joint_prim in tree.children.get(path, []):
            joint = UsdPhysics.Joint(joint_prim)
            child = str(joint.GetBody1Rel().GetTargets()[0])
            if child in placed:
                raise ValueError(f"joint {joint_prim.GetPath()} closes a loop at {child}; a morphology must be a tree")
            if child not in tree.bodies:
                raise ValueError(f"joint {joint_prim.GetPath()} moves {child}, which is not a rigid body")
            frame0 = _frame(joint.GetLocalPos0Attr().Get(), joint.GetLocalRot0Attr().Get())
            frame1 = _frame(joint.GetLocalPos1Attr().Get(), joint.GetLocalRot1Attr().Get())
            pos, quat = _pos_quat(frame0 @ np.linalg.inv(frame1))
            child_body = body.add_body(name=child, pos=pos, quat=quat)
            if joint_prim.IsA(UsdPhysics.RevoluteJoint):
                _add_hinge(child_body, UsdPhysics.RevoluteJoint(joint_prim))
            placed.add(child)
            stack.append((child, child_body))
    unplaced = set(tree.bodies) - placed
    if unplaced:
        raise ValueError(
            f"bodies {sorted(unplaced)} of {morphology.name!r} are not connected to {morphology.root_body}"
        )
    stage = morphology.stage
    for joint_path in morphology.joint_paths:
        prim = stage.GetPrimAtPath(joint_path)
        if not prim.IsA(UsdPhysics.RevoluteJoint):
            raise ValueError(
                f"actuated joint {joint_path!r} of {morphology.name!r} is not a revolute joint of its stage"
            )
        _add_actuator(spec, prim)


def default_qpos(model: mujoco.MjModel, morphology: Morphology) -> np.ndarray:
    """The standing state as a ``qpos`` vector: root at ``default_root_pos/quat``, joints at
    ``default_joint_pos`` (rad)."""
    qpos = model.qpos0.copy()
    root = model.joint(f"{morphology.root_body}/root").qposadr[0]
    x, y, z, w = morphology.default_root_quat
    qpos[root : root + 7] = [*morphology.default_root_pos, w, x, y, z]
    for path, q in zip(morphology.joint_paths, morphology.default_joint_pos[morphology.joint_mask]):
        qpos[model.joint(path).qposadr[0]] = q
    return qpos
