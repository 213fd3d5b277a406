"""A morphology's collision shapes, read from its USD stage: kind, size and pose in their body's frame.

One reading for every consumer of the robot's geometry (the MuJoCo backend's geoms, the video
renderer's bodies), so that what is simulated and what is drawn are the same shapes.  Sizes are
given as MuJoCo and most engines take them: a box by its half extents, a sphere by its radius, a
capsule or cylinder by its radius and half length along its local z; the pose turns local z onto
the USD shape's ``axis``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from pxr import Gf, Usd, UsdGeom, UsdPhysics

from m2oe.morph.kinematics import transform

# Cylinders and capsules lie along local z here; these (w, x, y, z) rotations turn z onto a USD axis.
_Z_ONTO = {
    "Z": (1.0, 0.0, 0.0, 0.0),
    "Y": (math.sqrt(0.5), -math.sqrt(0.5), 0.0, 0.0),
    "X": (math.sqrt(0.5), 0.0, math.sqrt(0.5), 0.0),
}


@dataclass(frozen=True)
class CollisionShape:
    """One collision prim of a rigid body."""

    prim: Usd.Prim
    body: str  # path of the rigid body it belongs to
    kind: str  # "box", "sphere", "capsule" or "cylinder"
    size: tuple[float, ...]  # half extents (box), radius (sphere), radius and half length (capsule, cylinder)
    pose: np.ndarray  # 4×4 in the body's frame, local z along the shape's axis


def body_of(prim: Usd.Prim) -> Usd.Prim:
    """The rigid body a collision shape belongs to: its nearest ancestor with RigidBodyAPI."""
    body = prim
    while body and not body.HasAPI(UsdPhysics.RigidBodyAPI):
        body = body.GetParent()
    if not body:
        raise ValueError(f"collision shape {prim.GetPath()} is under no rigid body")
    return body


def world_matrix(prim: Usd.Prim) -> Gf.Matrix4d:
    """``prim``'s local-to-world transform at the default time (a Gf matrix: it acts on row vectors)."""
    return UsdGeom.Xformable(prim).ComputeLocalToWorldTransform(Usd.TimeCode.Default())


def collision_shape(prim: Usd.Prim) -> CollisionShape:
    """The shape of the collision prim ``prim``, posed in its body's frame; only cubes may be scaled."""
    body = body_of(prim)
    local = Gf.Transform(world_matrix(prim) * world_matrix(body).GetInverse())
    scale = np.array(local.GetScale())
    rot = local.GetRotation().GetQuat()
    pose = transform(tuple(local.GetTranslation()), (rot.GetReal(), *rot.GetImaginary()))
    axis = "Z"
    if prim.IsA(UsdGeom.Cube):
        kind, size = "box", scale * UsdGeom.Cube(prim).GetSizeAttr().Get() / 2
    else:
        if not np.allclose(scale, 1.0):
            raise ValueError(
                f"collision shape {prim.GetPath()} is scaled by {scale.tolist()}; only cubes may be scaled"
            )
        if prim.IsA(UsdGeom.Sphere):
            kind, size = "sphere", [UsdGeom.Sphere(prim).GetRadiusAttr().Get()]
        elif prim.IsA(UsdGeom.Capsule) or prim.IsA(UsdGeom.Cylinder):
            shape = UsdGeom.Capsule(prim) if prim.IsA(UsdGeom.Capsule) else UsdGeom.Cylinder(prim)
            kind = "capsule" if prim.IsA(UsdGeom.Capsule) else "cylinder"
            size = [shape.GetRadiusAttr().Get(), shape.GetHeightAttr().Get() / 2]
            axis = shape.GetAxisAttr().Get()
        else:
            raise ValueError(
                f"collision shape {prim.GetPath()} is a {prim.GetTypeName()}; "
                "expected a Cube, Sphere, Capsule or Cylinder"
            )
    return CollisionShape(
        prim, str(body.GetPath()), kind, tuple(float(s) for s in size), pose @ transform(quat_wxyz=_Z_ONTO[axis])
    )


def collision_shapes(stage: Usd.Stage, root_prim: str) -> list[CollisionShape]:
    """Every collision shape under ``root_prim`` of ``stage``, in stage order."""
    return [
        collision_shape(prim)
        for prim in Usd.PrimRange(stage.GetPrimAtPath(root_prim), Usd.TraverseInstanceProxies())
        if prim.HasAPI(UsdPhysics.CollisionAPI)
    ]
