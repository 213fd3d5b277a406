"""Overlapping bodies at spawn: collision shapes of different modules that interpenetrate in the
default standing pose, beyond the joined neighbours (a limb end docked on its parent's port, a
cart's coupled wheel modules, a limb mounted on its wheel module touch each other).

Distances are MuJoCo's (``mujoco.mj_geomDistance``, the signed distance of two convex shapes) on a
drawing-only model of the shapes at their authored world poses: geometry, no simulation.
"""

from __future__ import annotations

import mujoco
import numpy as np
from pxr import UsdPhysics

from m2oe.morph.morphology import Morphology
from m2oe.morph.shapes import collision_shapes, world_matrix

OVERLAP_TOLERANCE = 0.005
"""How deep (m) two shapes of different modules may interpenetrate at spawn."""

_GEOM_TYPES = {
    "box": mujoco.mjtGeom.mjGEOM_BOX,
    "sphere": mujoco.mjtGeom.mjGEOM_SPHERE,
    "capsule": mujoco.mjtGeom.mjGEOM_CAPSULE,
    "cylinder": mujoco.mjtGeom.mjGEOM_CYLINDER,
}


def _part(morphology: Morphology, body: str) -> str:
    """The module (``module_3``) or the hub a body belongs to."""
    return body[len(morphology.root_prim) + 1 :].split("/")[0]


def _docked_pairs(morphology: Morphology) -> set[frozenset[str]]:
    pairs = set()
    for prim in morphology.stage.Traverse():
        if prim.IsA(UsdPhysics.Joint):
            joint = UsdPhysics.Joint(prim)
            targets = [rel.GetTargets() for rel in (joint.GetBody0Rel(), joint.GetBody1Rel())]
            if all(targets):
                pairs.add(frozenset(_part(morphology, str(t[0])) for t in targets))
    return pairs


def spawn_overlaps(morphology: Morphology) -> list[tuple[str, str, float]]:
    """``(body, body, depth m)`` of every pair of shapes of non-neighbouring parts that
    interpenetrate deeper than :data:`OVERLAP_TOLERANCE`, deepest first."""
    shapes = collision_shapes(morphology.stage, morphology.root_prim)
    spec = mujoco.MjSpec()
    for shape in shapes:
        body = np.array(world_matrix(morphology.stage.GetPrimAtPath(shape.body))).T  # Gf acts on row vectors
        pose = body @ shape.pose
        quat = np.zeros(4)
        mujoco.mju_mat2Quat(quat, pose[:3, :3].flatten())
        spec.worldbody.add_geom(
            type=_GEOM_TYPES[shape.kind],
            size=list(shape.size) + [0.0] * (3 - len(shape.size)),
            pos=pose[:3, 3].tolist(),
            quat=quat.tolist(),
        )
    model = spec.compile()
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    docked = _docked_pairs(morphology)
    parts = [_part(morphology, s.body) for s in shapes]
    found = []
    for a in range(len(shapes)):
        for b in range(a + 1, len(shapes)):
            if parts[a] == parts[b] or frozenset((parts[a], parts[b])) in docked:
                continue
            distance = mujoco.mj_geomDistance(model, data, a, b, 0.0, None)
            if distance < -OVERLAP_TOLERANCE:
                found.append((shapes[a].body, shapes[b].body, -distance))
    return sorted(found, key=lambda f: -f[2])


def check_spawn(morphology: Morphology) -> None:
    """Refuse, in one line, a morphology whose modules overlap at spawn."""
    found = spawn_overlaps(morphology)
    if found:
        a, b, depth = found[0]
        raise ValueError(
            f"morphology {morphology.name!r}: bodies {a} and {b} overlap by {depth * 1000:.0f} mm at spawn "
            f"({len(found)} overlapping pair(s); at most {OVERLAP_TOLERANCE * 1000:.0f} mm allowed)"
        )


def body_poses(morphology: Morphology) -> np.ndarray:
    """Every body's authored pose ``[B, 7]`` (position, quaternion xyzw) in ``body_paths`` order."""
    out = []
    for path in morphology.body_paths:
        m = np.array(world_matrix(morphology.stage.GetPrimAtPath(path))).T
        quat = np.zeros(4)
        mujoco.mju_mat2Quat(quat, m[:3, :3].flatten())
        out.append([*m[:3, 3], quat[1], quat[2], quat[3], quat[0]])
    return np.array(out)
