"""How ``compose`` joins modules: a hub with ports, fixed docks between ports, and a limb's first
joint bound to the port of the module that carries it."""

from __future__ import annotations

import math

from pxr import Gf, Sdf, Usd, UsdGeom, UsdPhysics

from m2oe.morph.usd_build import collide, define_body, define_port, port_rotation

HUB_RADIUS = 0.2
HUB_THICKNESS = 0.10
HUB_MASS = 4.0


def define_hub(stage: Usd.Stage, path: str, count: int, material: Sdf.Path) -> list[str]:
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


def dock(stage: Usd.Stage, path: str, port: str, other: str, gap: float = 0.0) -> None:
    """A fixed joint holding the frame ``other`` face to face on ``port`` (its frame turned about
    x), ``gap`` metres out along the port's +z."""
    port_xf = UsdGeom.Xformable(stage.GetPrimAtPath(port)).GetLocalTransformation()
    end_xf = UsdGeom.Xformable(stage.GetPrimAtPath(other)).GetLocalTransformation()
    end_rot = end_xf.ExtractRotationQuat() * Gf.Quatd(0.0, 1.0, 0.0, 0.0)
    joint = UsdPhysics.FixedJoint.Define(stage, path)
    joint.CreateBody0Rel().SetTargets([Sdf.Path(port).GetParentPath()])
    joint.CreateBody1Rel().SetTargets([Sdf.Path(other).GetParentPath()])
    joint.CreateLocalPos0Attr(Gf.Vec3f(port_xf.ExtractTranslation() + gap * port_xf.TransformDir(Gf.Vec3d(0, 0, 1))))
    joint.CreateLocalRot0Attr(Gf.Quatf(port_xf.ExtractRotationQuat()))
    joint.CreateLocalPos1Attr(Gf.Vec3f(end_xf.ExtractTranslation()))
    joint.CreateLocalRot1Attr(Gf.Quatf(end_rot))


def mount(stage: Usd.Stage, limb_prim: str, first_joint: str, port: str) -> None:
    """Bind a limb's first joint, whose carrier side its asset leaves open, to ``port``'s body."""
    joint = UsdPhysics.Joint(stage.GetPrimAtPath(f"{limb_prim}/joints/{first_joint}"))
    port_xf = UsdGeom.Xformable(stage.GetPrimAtPath(port)).GetLocalTransformation()
    joint.CreateBody0Rel().SetTargets([Sdf.Path(port).GetParentPath()])
    joint.CreateLocalPos0Attr(Gf.Vec3f(port_xf.ExtractTranslation()))
    rot = port_xf.ExtractRotationQuat() * Gf.Quatd(joint.GetLocalRot0Attr().Get())
    joint.CreateLocalRot0Attr(Gf.Quatf(rot))
