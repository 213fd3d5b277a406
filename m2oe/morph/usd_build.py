"""The UsdPhysics building blocks every module asset and ``compose`` author: rigid bodies,
collision shapes with a friction material, docking frames, revolute joints and their drives."""

from __future__ import annotations

import math

from pxr import Gf, Sdf, Usd, UsdGeom, UsdPhysics, UsdShade


def box_inertia(mass: float, size: tuple[float, float, float]) -> Gf.Vec3f:
    x, y, z = size
    return Gf.Vec3f(mass / 12 * (y * y + z * z), mass / 12 * (x * x + z * z), mass / 12 * (x * x + y * y))


def rod_inertia(mass: float, radius: float, length: float, axis: str) -> Gf.Vec3f:
    """Solid cylinder about its centre, long axis ``axis``."""
    along = 0.5 * mass * radius * radius
    across = mass * (3 * radius * radius + length * length) / 12
    return Gf.Vec3f(*(along if a == axis else across for a in "XYZ"))


def new_stage(root_path: str) -> tuple[Usd.Stage, Usd.Prim]:
    """An in-memory stage in metres and kilograms, z up, with ``root_path`` as its default prim."""
    stage = Usd.Stage.CreateInMemory()
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.z)
    UsdGeom.SetStageMetersPerUnit(stage, 1.0)
    UsdPhysics.SetStageKilogramsPerUnit(stage, 1.0)
    root = UsdGeom.Xform.Define(stage, root_path).GetPrim()
    stage.SetDefaultPrim(root)
    return stage, root


def define_material(stage: Usd.Stage, path: str, friction: float) -> Sdf.Path:
    """A physics material of equal static and dynamic friction and no restitution."""
    material = UsdShade.Material.Define(stage, path)
    mat_api = UsdPhysics.MaterialAPI.Apply(material.GetPrim())
    mat_api.CreateStaticFrictionAttr(friction)
    mat_api.CreateDynamicFrictionAttr(friction)
    mat_api.CreateRestitutionAttr(0.0)
    return material.GetPath()


def define_body(
    stage: Usd.Stage,
    path: str,
    pos: tuple[float, float, float],
    mass: float,
    inertia: Gf.Vec3f,
    com: tuple[float, float, float],
) -> Usd.Prim:
    xform = UsdGeom.Xform.Define(stage, path)
    xform.AddTranslateOp().Set(Gf.Vec3d(*pos))
    xform.AddOrientOp().Set(Gf.Quatf(1.0))
    prim = xform.GetPrim()
    UsdPhysics.RigidBodyAPI.Apply(prim)
    mass_api = UsdPhysics.MassAPI.Apply(prim)
    mass_api.CreateMassAttr(float(mass))
    mass_api.CreateDiagonalInertiaAttr(inertia)
    mass_api.CreateCenterOfMassAttr(Gf.Vec3f(*com))
    mass_api.CreatePrincipalAxesAttr(Gf.Quatf(1.0))
    return prim


def collide(gprim: UsdGeom.Gprim, friction_material: Sdf.Path) -> None:
    prim = gprim.GetPrim()
    UsdPhysics.CollisionAPI.Apply(prim)
    UsdShade.MaterialBindingAPI.Apply(prim).Bind(
        UsdShade.Material(prim.GetStage().GetPrimAtPath(friction_material)),
        UsdShade.Tokens.weakerThanDescendants,
        "physics",
    )


def port_rotation(outward: tuple[float, float, float]) -> Gf.Quatf:
    """Orientation of a horizontal docking frame: +z along ``outward``, +x down.

    With this convention a limb end whose own +z points along the limb docks with zero roll: the
    dock joint holds the limb end's frame turned half a revolution about x onto the port's.
    """
    z = Gf.Vec3d(*outward).GetNormalized()
    x = Gf.Vec3d(0, 0, -1)
    y = Gf.Cross(z, x)
    matrix = Gf.Matrix3d(x[0], x[1], x[2], y[0], y[1], y[2], z[0], z[1], z[2])  # rows: USD row vectors
    return Gf.Quatf(matrix.ExtractRotation().GetQuat())


def define_port(stage: Usd.Stage, path: str, pos: tuple[float, float, float], rot: Gf.Quatf) -> None:
    """A docking frame: its +z points out of the body it belongs to."""
    port = UsdGeom.Xform.Define(stage, path)
    port.AddTranslateOp().Set(Gf.Vec3d(*pos))
    port.AddOrientOp().Set(rot)


def revolute(
    stage: Usd.Stage,
    path: str,
    body0: str | None,
    body1: str | None,
    pos0,
    pos1,
    rot: Gf.Quatf,
    axis: str,
    limit: float | None,
) -> UsdPhysics.RevoluteJoint:
    """A revolute joint; a body left ``None`` is bound by whoever mounts the asset (``compose``)."""
    joint = UsdPhysics.RevoluteJoint.Define(stage, path)
    if body0 is not None:
        joint.CreateBody0Rel().SetTargets([body0])
    if body1 is not None:
        joint.CreateBody1Rel().SetTargets([body1])
    joint.CreateLocalPos0Attr(Gf.Vec3f(*pos0))
    joint.CreateLocalPos1Attr(Gf.Vec3f(*pos1))
    joint.CreateLocalRot0Attr(rot)
    joint.CreateLocalRot1Attr(rot)
    joint.CreateAxisAttr(axis)
    if limit is not None:
        joint.CreateLowerLimitAttr(-math.degrees(limit))
        joint.CreateUpperLimitAttr(math.degrees(limit))
    return joint


def velocity_limit(joint: UsdPhysics.RevoluteJoint, limit: float) -> None:
    """Author the joint's velocity limit (rad/s; USD wants deg/s) for simulators that enforce it."""
    joint.GetPrim().CreateAttribute("newton:velocityLimit", Sdf.ValueTypeNames.Float).Set(math.degrees(limit))


def drive(joint: UsdPhysics.RevoluteJoint, stiffness: float, damping: float, max_force: float) -> None:
    """An angular drive; USD gains are per degree, ours per radian."""
    api = UsdPhysics.DriveAPI.Apply(joint.GetPrim(), "angular")
    api.CreateTypeAttr("force")
    api.CreateStiffnessAttr(stiffness * math.pi / 180)
    api.CreateDampingAttr(damping * math.pi / 180)
    api.CreateMaxForceAttr(max_force)
    api.CreateTargetPositionAttr(0.0)
    api.CreateTargetVelocityAttr(0.0)
