"""One morphology imported into a Newton builder, with the indices the scene needs to read it.

The importer, not this module, decides the physics: bodies, shapes, joints, limits and drive gains
come from the morphology's USD stage through :meth:`newton.ModelBuilder.add_usd`.  What is added
here is bookkeeping: which joint coordinates, DoFs and bodies of the imported robot belong to which
module, in each module type's joint order (``ModuleLayout.joint_paths``), padded to the widest
module of the morphology with ``-1``.
"""

from __future__ import annotations

from dataclasses import dataclass

import newton
import numpy as np

from m2oe.backends.newton.terrain import layer_collision_group
from m2oe.morph import Morphology


@dataclass(frozen=True)
class RobotIndices:
    """Indices of one robot inside one world (or, shifted, inside a larger builder)."""

    root_coords: np.ndarray  # [7] free-joint coordinates: position, quaternion xyzw
    root_dofs: np.ndarray  # [6] free-joint DoFs
    joint_coords: np.ndarray  # [M, J] one coordinate per actuated (revolute) joint, -1 for padding
    joint_dofs: np.ndarray  # [M, J], -1 for padding
    root_body: int
    base_bodies: np.ndarray  # [M]
    ee_bodies: np.ndarray  # [M]
    undesired_bodies: np.ndarray  # [B_u]
    bodies: np.ndarray  # [B] every body, in the morphology's body_paths order

    def shifted(self, coords: int, dofs: int, bodies: int) -> RobotIndices:
        """The same robot placed after ``coords`` coordinates, ``dofs`` DoFs and ``bodies`` bodies."""
        return RobotIndices(
            root_coords=self.root_coords + coords,
            root_dofs=self.root_dofs + dofs,
            joint_coords=np.where(self.joint_coords >= 0, self.joint_coords + coords, -1),
            joint_dofs=np.where(self.joint_dofs >= 0, self.joint_dofs + dofs, -1),
            root_body=self.root_body + bodies,
            base_bodies=self.base_bodies + bodies,
            ee_bodies=self.ee_bodies + bodies,
            undesired_bodies=self.undesired_bodies + bodies,
            bodies=self.bodies + bodies,
        )


def _lookup(table: dict[str, int], path: str, what: str, morphology: Morphology) -> int:
    if path not in table:
        raise ValueError(
            f"{what} {path!r} of morphology {morphology.name!r} was not imported from its USD stage; "
            f"the importer found {sorted(table)[:8]}{'...' if len(table) > 8 else ''}"
        )
    return table[path]


def import_robot(morphology: Morphology, layer: int) -> tuple[newton.ModelBuilder, RobotIndices]:
    """Import ``morphology``'s stage into a fresh builder whose shapes collide only with layer ``layer``.

    The robot keeps the pose authored in the stage (standing on ``z = 0``), with a free base joint.
    The importer leaves joint coordinates at zero although the stage is authored at the default
    pose, so the default joint positions are written into the builder's coordinates and position
    targets here; forward kinematics then reproduces the authored body poses.
    """
    builder = newton.ModelBuilder()
    newton.solvers.SolverMuJoCo.register_custom_attributes(builder)
    # A robot's own links never collide with each other, as in the morphology checks, the
    # differentiable scene and the MuJoCo plugin.
    result = builder.add_usd(
        morphology.stage, root_path=morphology.root_prim, floating=True, enable_self_collisions=False
    )
    group = layer_collision_group(layer)
    builder.shape_collision_group = [group if g != 0 else 0 for g in builder.shape_collision_group]

    joints, bodies = result["path_joint_map"], result["path_body_map"]
    q_start, qd_start = builder.joint_q_start, builder.joint_qd_start

    free = [j for j, t in enumerate(builder.joint_type) if t == newton.JointType.FREE]
    if len(free) != 1:
        raise ValueError(f"morphology {morphology.name!r} imported with {len(free)} free joints; expected 1")
    root_body = _lookup(bodies, morphology.root_body, "root body", morphology)
    if builder.joint_child[free[0]] != root_body:
        raise ValueError(
            f"the free joint of {morphology.name!r} moves body {builder.body_label[builder.joint_child[free[0]]]!r}, "
            f"expected the root body {morphology.root_body!r}"
        )

    mask = morphology.joint_mask
    joint_ids = np.full(mask.shape, -1, dtype=np.int64)
    joint_ids[mask] = [_lookup(joints, p, "joint", morphology) for p in morphology.joint_paths]
    for j in joint_ids[mask]:
        if builder.joint_type[j] != newton.JointType.REVOLUTE:
            raise ValueError(
                f"joint {builder.joint_label[j]!r} is {builder.joint_type[j]!r}; expected a revolute joint"
            )

    def body_ids(paths: tuple[str, ...], what: str) -> np.ndarray:
        return np.array([_lookup(bodies, p, what, morphology) for p in paths], dtype=np.int64)

    indices = RobotIndices(
        root_coords=np.arange(q_start[free[0]], q_start[free[0]] + 7),
        root_dofs=np.arange(qd_start[free[0]], qd_start[free[0]] + 6),
        joint_coords=np.where(mask, np.array(q_start)[joint_ids], -1),
        joint_dofs=np.where(mask, np.array(qd_start)[joint_ids], -1),
        root_body=root_body,
        base_bodies=body_ids(tuple(m.base_body for m in morphology.modules), "module base body"),
        ee_bodies=body_ids(tuple(m.ee_body for m in morphology.modules), "end-effector body"),
        undesired_bodies=body_ids(morphology.undesired_contact_bodies, "body"),
        bodies=body_ids(morphology.body_paths, "body"),
    )
    for coord, value in zip(indices.joint_coords[mask], morphology.default_joint_pos[mask]):
        builder.joint_q[coord] = float(value)
        builder.joint_target_q[coord] = float(value)
    return builder, indices
