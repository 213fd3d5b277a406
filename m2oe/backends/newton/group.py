"""The robots of one morphology across all worlds, read and written as batched torch tensors.

Every tensor is gathered from the scene's state in one indexed copy per quantity; nothing loops
over envs.  Worlds are homogeneous, so a world's coordinates, DoFs and bodies are contiguous and a
robot's indices inside its world are the same in every world.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from m2oe.backends.base import ResetState, RobotGroup, Scene
from m2oe.backends.newton.robot import RobotIndices
from m2oe.backends.readings import quat_rotate_inverse, root_frame_readings, zero_where
from m2oe.morph import Morphology


@dataclass(frozen=True)
class StateViews:
    """Zero-copy torch views of the scene's current state, control and observables, per world."""

    joint_q: torch.Tensor  # [E, coords per world]
    joint_qd: torch.Tensor  # [E, dofs per world]
    body_q: torch.Tensor  # [E, bodies per world, 7]: position, quaternion xyzw
    body_qd: torch.Tensor  # [E, bodies per world, 6]: COM linear velocity, angular velocity (world)
    actuator_force: torch.Tensor  # [E, dofs per world], MuJoCo's qfrc_actuator of the last substep
    target_q: torch.Tensor  # [E, coords per world]
    target_qd: torch.Tensor  # [E, dofs per world]


class NewtonRobotGroup(RobotGroup):
    """All copies of one morphology in a :class:`~m2oe.backends.newton.scene.NewtonScene`."""

    def __init__(
        self,
        morphology: Morphology,
        indices: RobotIndices,
        origins: torch.Tensor,
        views: StateViews,
        contact_force: torch.Tensor,
        scene: Scene,
        index: int,
    ):
        """``indices`` are world-local; ``origins`` ``[E, 3]`` are the env origins on this group's
        layer; ``contact_force`` ``[E, B_u, 3]`` views the contact sensor's totals; ``index`` is
        this group's position in ``scene.groups``."""
        self.morphology = morphology
        self.num_worlds = origins.shape[0]
        self.device = origins.device
        self.origins = origins
        self._views = views
        self._contact_force = contact_force
        self.scene = scene
        self.index = index

        def t(a: np.ndarray | int) -> torch.Tensor:
            return torch.as_tensor(np.asarray(a), dtype=torch.long, device=self.device)

        m, j = morphology.num_modules, self.num_joints
        pad = ((0, 0), (0, j - indices.joint_coords.shape[1]))
        coords, dofs = np.pad(indices.joint_coords, pad, constant_values=-1), np.pad(indices.joint_dofs, pad)
        limb, wheel = self.joint_masks()
        real = limb | wheel
        self._root_coords = t(indices.root_coords)
        self._root_dofs = t(indices.root_dofs)
        # each real joint: its coordinate and DoF in the state, and its slot in the flat [M·J] row
        self._coords, self._dofs, self._slots = t(coords[real]), t(dofs[real]), t(np.flatnonzero(real))
        self._limb_coords, self._limb_slots = t(coords[limb]), t(np.flatnonzero(limb))
        self._wheel_dofs, self._wheel_slots = t(dofs[wheel]), t(np.flatnonzero(wheel))
        self._root_body = int(indices.root_body)
        self._base_bodies = t(indices.base_bodies)
        self._ee_bodies = t(indices.ee_bodies)
        self._bodies = t(indices.bodies)

        f32 = dict(dtype=torch.float32, device=self.device)
        e = self.num_worlds
        self._joint_pos = torch.zeros(e, m, j, **f32)
        self._joint_vel = torch.zeros(e, m, j, **f32)
        self._joint_torque = torch.zeros(e, m, j, **f32)
        self._base_pos_b = torch.zeros(e, m, 3, **f32)
        self._ee_pos_b = torch.zeros(e, m, 3, **f32)
        self._body_pose_w = torch.zeros(e, len(indices.bodies), 7, **f32)
        self._root_pos_w = torch.zeros(e, 3, **f32)
        self._root_quat_w = torch.zeros(e, 4, **f32)
        self._root_lin_vel_w = torch.zeros(e, 3, **f32)
        self._root_ang_vel_w = torch.zeros(e, 3, **f32)
        self._root_lin_vel_b = torch.zeros(e, 3, **f32)
        self._root_ang_vel_b = torch.zeros(e, 3, **f32)
        self._gravity_b = torch.zeros(e, 3, **f32)
        self._undesired_force = torch.zeros(e, len(indices.undesired_bodies), **f32)
        self._nonfinite = torch.zeros(e, dtype=torch.bool, device=self.device)

    # --- reading ------------------------------------------------------------------------
    def refresh(self, nonfinite_worlds: torch.Tensor) -> None:
        """Re-read every tensor from the state; envs flagged now or earlier (until reset) read zeros."""
        v = self._views
        self._nonfinite |= nonfinite_worlds
        bad = self._nonfinite
        e, m = self.num_worlds, self.morphology.num_modules

        root = v.body_q[:, self._root_body]
        root_pos, root_quat = root[:, :3], root[:, 3:]
        root_vel = v.body_qd[:, self._root_body]

        def put(dst: torch.Tensor, src: torch.Tensor) -> None:
            dst.copy_(zero_where(bad, src))

        put(self._joint_pos, self._padded(v.joint_q[:, self._coords]))
        put(self._joint_vel, self._padded(v.joint_qd[:, self._dofs]))
        put(self._joint_torque, self._padded(v.actuator_force[:, self._dofs]))
        quat_m = root_quat[:, None, :].expand(e, m, 4)
        put(self._base_pos_b, quat_rotate_inverse(quat_m, v.body_q[:, self._base_bodies, :3] - root_pos[:, None]))
        put(self._ee_pos_b, quat_rotate_inverse(quat_m, v.body_q[:, self._ee_bodies, :3] - root_pos[:, None]))
        put(self._root_pos_w, root_pos - self.origins)
        poses = v.body_q[:, self._bodies]
        put(self._body_pose_w, torch.cat([poses[..., :3] - self.origins[:, None], poses[..., 3:]], dim=-1))
        put(self._root_quat_w, root_quat)
        put(self._root_lin_vel_w, root_vel[:, :3])
        put(self._root_ang_vel_w, root_vel[:, 3:])
        lin_vel_b, ang_vel_b, gravity_b = root_frame_readings(root_quat, root_vel[:, :3], root_vel[:, 3:])
        put(self._root_lin_vel_b, lin_vel_b)
        put(self._root_ang_vel_b, ang_vel_b)
        put(self._gravity_b, gravity_b)
        put(self._undesired_force, torch.linalg.vector_norm(self._contact_force, dim=-1))

    def _padded(self, values: torch.Tensor) -> torch.Tensor:
        """``[E, real joints]`` → ``[E, M, J]``, zeros on padding."""
        out = values.new_zeros(self.num_worlds, self.num_modules * self.num_joints)
        out[:, self._slots] = values
        return out.view(self.num_worlds, self.num_modules, self.num_joints)

    joint_pos = property(lambda self: self._joint_pos, doc=RobotGroup.joint_pos.__doc__)
    joint_vel = property(lambda self: self._joint_vel, doc=RobotGroup.joint_vel.__doc__)
    joint_torque = property(
        lambda self: self._joint_torque,
        doc="MuJoCo's actuator force (``qfrc_actuator``: the drives' PD law after effort clipping) "
        "at each joint in the last physics substep (N·m), ``[E, M, J]``.",
    )
    module_base_pos_b = property(lambda self: self._base_pos_b, doc=RobotGroup.module_base_pos_b.__doc__)
    ee_pos_b = property(lambda self: self._ee_pos_b, doc=RobotGroup.ee_pos_b.__doc__)
    body_pose_w = property(lambda self: self._body_pose_w, doc=RobotGroup.body_pose_w.__doc__)
    root_pos_w = property(lambda self: self._root_pos_w, doc=RobotGroup.root_pos_w.__doc__)
    root_quat_w = property(lambda self: self._root_quat_w, doc=RobotGroup.root_quat_w.__doc__)
    root_lin_vel_w = property(
        lambda self: self._root_lin_vel_w, doc="Root body's centre-of-mass velocity, world frame (m/s), ``[E, 3]``."
    )
    root_ang_vel_w = property(lambda self: self._root_ang_vel_w, doc=RobotGroup.root_ang_vel_w.__doc__)
    root_lin_vel_b = property(
        lambda self: self._root_lin_vel_b, doc="Root body's centre-of-mass velocity, root frame (m/s), ``[E, 3]``."
    )
    root_ang_vel_b = property(lambda self: self._root_ang_vel_b, doc=RobotGroup.root_ang_vel_b.__doc__)
    projected_gravity_b = property(lambda self: self._gravity_b, doc=RobotGroup.projected_gravity_b.__doc__)
    undesired_contact_force = property(
        lambda self: self._undesired_force, doc=RobotGroup.undesired_contact_force.__doc__
    )
    nonfinite = property(lambda self: self._nonfinite, doc=RobotGroup.nonfinite.__doc__)

    # --- writing ------------------------------------------------------------------------
    def set_targets(self, targets: torch.Tensor) -> None:
        expected = (self.num_worlds, self.morphology.num_modules, self.num_joints)
        if tuple(targets.shape) != expected:
            raise ValueError(
                f"targets for {self.morphology.name!r} have shape {tuple(targets.shape)}; expected {expected}"
            )
        flat = targets.to(device=self.device, dtype=torch.float32).reshape(self.num_worlds, -1)
        self._views.target_q[:, self._limb_coords] = flat[:, self._limb_slots]
        self._views.target_qd[:, self._wheel_dofs] = flat[:, self._wheel_slots]

    def push(self, env_ids: torch.Tensor, lin_vel_w: torch.Tensor) -> None:
        # MuJoCo-Warp takes the Newton state's joint velocities at every step, so writing the free
        # joint's linear velocity (its first three DoFs, world frame) is the whole push.
        rows = torch.as_tensor(env_ids, dtype=torch.long, device=self.device).reshape(-1, 1)
        self._views.joint_qd[rows, self._root_dofs[:3]] += lin_vel_w.to(device=self.device, dtype=torch.float32)

    def write_reset(self, mask: torch.Tensor, state: ResetState) -> None:
        """Write this group's rows of ``state`` into the scene's state and control for the worlds
        ``mask`` (``[G, W]``, the scene's reset mask) selects, keeping the others: masked writes,
        no host sync.  The scene then brings the solver and the body poses in line."""
        v, w, m = self._views, self.num_worlds, self.num_modules
        mine = mask[self.index]
        row = mine[:, None]
        q = state.joint_pos[self.index, :, :m].reshape(w, -1)[:, self._slots]
        root_q = torch.cat([state.root_pos[self.index] + self.origins, state.root_quat[self.index]], dim=1)
        for dst, cols, value in (
            (v.joint_q, self._root_coords, root_q),
            (v.joint_q, self._coords, q),
            (v.joint_qd, self._root_dofs, state.root_vel[self.index]),
            (v.joint_qd, self._dofs, state.joint_vel[self.index, :, :m].reshape(w, -1)[:, self._slots]),
            (v.target_q, self._coords, q),
            (v.target_qd, self._dofs, 0.0),
            (v.actuator_force, self._dofs, 0.0),
        ):
            dst[:, cols] = torch.where(row, value, dst[:, cols])
        self._contact_force.masked_fill_(mine[:, None, None], 0.0)
        self._nonfinite &= ~mine
