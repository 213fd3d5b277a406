"""Rigid transforms and forward kinematics of a composed stage, in numpy.

``compose`` places every body of a morphology at its default standing pose by walking the joint
tree it authored, from the root body outwards, with the joint frames read back from the stage.
So the poses written to the stage are exactly what the joints imply, and a mistake in a joint
frame shows up as a misplaced body (the tests check that every wheel stands on the ground).
"""

from __future__ import annotations

import numpy as np
from pxr import Gf, Usd, UsdPhysics


def quat_to_matrix(w: float, x: float, y: float, z: float) -> np.ndarray:
    n = np.sqrt(w * w + x * x + y * y + z * z)
    w, x, y, z = w / n, x / n, y / n, z / n
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def matrix_to_quat(r: np.ndarray) -> tuple[float, float, float, float]:
    """Rotation matrix → unit quaternion ``(w, x, y, z)`` with ``w >= 0``."""
    rot = Gf.Matrix3d(*r.T.flatten().tolist())  # Gf matrices act on row vectors
    q = rot.ExtractRotation().GetQuat()
    w, (x, y, z) = q.GetReal(), q.GetImaginary()
    return (w, x, y, z) if w >= 0 else (-w, -x, -y, -z)


def transform(pos=(0.0, 0.0, 0.0), quat_wxyz=(1.0, 0.0, 0.0, 0.0)) -> np.ndarray:
    t = np.eye(4)
    t[:3, :3] = quat_to_matrix(*quat_wxyz)
    t[:3, 3] = pos
    return t


def axis_rotation(axis: str, angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    t = np.eye(4)
    i, j = {"X": (1, 2), "Y": (2, 0), "Z": (0, 1)}[axis]
    t[i, i], t[i, j], t[j, i], t[j, j] = c, -s, s, c
    return t


def _gf_quat(q) -> tuple[float, float, float, float]:
    return (q.GetReal(), *q.GetImaginary())


def joint_tree_poses(
    stage: Usd.Stage, root_body: str, root_pose: np.ndarray, joint_angles: dict[str, float]
) -> dict[str, np.ndarray]:
    """World pose (4×4) of every body reachable from ``root_body`` through the stage's joints.

    Revolute joints turn by ``joint_angles[path]`` (rad, 0 if absent); fixed joints hold.  Each
    joint goes from ``physics:body0`` (parent) to ``physics:body1`` (child), as Newton requires.
    """
    children: dict[str, list[tuple[UsdPhysics.Joint, str]]] = {}
    for prim in stage.Traverse():
        if not prim.IsA(UsdPhysics.Joint):
            continue
        joint = UsdPhysics.Joint(prim)
        body0, body1 = (str(joint.GetBody0Rel().GetTargets()[0]), str(joint.GetBody1Rel().GetTargets()[0]))
        children.setdefault(body0, []).append((joint, body1))
    poses = {root_body: root_pose}
    stack = [root_body]
    while stack:
        parent = stack.pop()
        for joint, child in children.get(parent, []):
            if child in poses:
                raise ValueError(f"joint {joint.GetPath()} closes a loop at {child}: a morphology must be a tree")
            frame0 = transform(joint.GetLocalPos0Attr().Get(), _gf_quat(joint.GetLocalRot0Attr().Get()))
            frame1 = transform(joint.GetLocalPos1Attr().Get(), _gf_quat(joint.GetLocalRot1Attr().Get()))
            motion = np.eye(4)
            if joint.GetPrim().IsA(UsdPhysics.RevoluteJoint):
                axis = UsdPhysics.RevoluteJoint(joint.GetPrim()).GetAxisAttr().Get()
                motion = axis_rotation(axis, joint_angles.get(str(joint.GetPath()), 0.0))
            poses[child] = poses[parent] @ frame0 @ motion @ np.linalg.inv(frame1)
            stack.append(child)
    return poses
