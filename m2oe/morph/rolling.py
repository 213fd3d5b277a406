"""Which way each wheel rolls its robot: what a direction-aware wheel reward needs.

A wheel turning at ``ω`` about its joint axis ``a`` rolls its centre, without slip, at
``ω r (a × ẑ)``.  The robot's modules face different ways (Tricycle's spokes face opposite ways, a
yaw turns a module, a follower rolls parallel to its parent), so the sign and direction of a wheel's
spin in the root frame is a property of the morphology, read here from its stage at the standing
pose.
"""

from __future__ import annotations

import numpy as np
from pxr import Usd, UsdPhysics

from m2oe.morph.kinematics import quat_to_matrix
from m2oe.morph.morphology import Morphology
from m2oe.morph.shapes import world_matrix

_AXES = {"X": 0, "Y": 1, "Z": 2}


def _world(stage: Usd.Stage, path: str) -> np.ndarray:
    """A prim's 4×4 world transform at the authored (standing) pose, acting on column vectors."""
    return np.array(world_matrix(stage.GetPrimAtPath(path))).T


def wheel_directions(morphology: Morphology) -> np.ndarray:
    """``[M, J, 2]``: per joint slot, the unit direction ``(x, y)`` in the root frame in which a
    positive wheel speed rolls the robot, at the standing pose; zero for limb joints, padding and a
    wheel whose axle stands vertical (it cannot roll the robot)."""
    stage = morphology.stage
    root = _world(stage, morphology.root_body)
    up = root[:3, :3].T @ np.array([0.0, 0.0, 1.0])  # the ground normal in the root frame
    out = np.zeros((morphology.num_modules, morphology.joints_per_module, 2))
    for k, module in enumerate(morphology.modules):
        for j, (path, kind) in enumerate(zip(module.joint_paths, module.joint_kinds)):
            if kind != "wheel":
                continue
            joint = UsdPhysics.RevoluteJoint(stage.GetPrimAtPath(path))
            body0 = str(joint.GetBody0Rel().GetTargets()[0])
            q = joint.GetLocalRot0Attr().Get()
            frame = _world(stage, body0)[:3, :3] @ quat_to_matrix(q.GetReal(), *q.GetImaginary())
            axis = root[:3, :3].T @ frame[:, _AXES[joint.GetAxisAttr().Get()]]
            rolling = np.cross(axis, up)
            norm = np.linalg.norm(rolling[:2])
            out[k, j] = rolling[:2] / norm if norm > 1e-6 else 0.0
    return out
