"""The robots of one morphology across all worlds, read and written as batched torch tensors.

Every tensor is gathered from the scene's state in one indexed copy per quantity; nothing loops
over envs.  Worlds are homogeneous, so a world's coordinates, DoFs and bodies are contiguous and a
robot's indices inside its world are the same in every world.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np
import torch

from m2oe.backends.base import ARM, WHEELS, RobotGroup
from m2oe.backends.newton.robot import RobotIndices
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


def quat_rotate_inverse(q: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
    """Rotate ``v [..., 3]`` by the inverse of unit quaternions ``q [..., 4]`` (x, y, z, w)."""
    u, w = -q[..., :3], q[..., 3:4]
    t = 2.0 * torch.linalg.cross(u, v, dim=-1)
    return v + w * t + torch.linalg.cross(u, t, dim=-1)


class NewtonRobotGroup(RobotGroup):
    """All copies of one morphology in a :class:`~m2oe.backends.newton.scene.NewtonScene`."""

    def __init__(
        self,
        morphology: Morphology,
        indices: RobotIndices,
        origins: torch.Tensor,
        spawn_clearance: float,
        views: StateViews,
        contact_force: torch.Tensor,
        sync_reset: Callable[[torch.Tensor, int], None],
        group_index: int,
    ):
        """``indices`` are world-local; ``origins`` ``[E, 3]`` are the env origins on this group's
        layer; ``spawn_clearance`` raises the default root above its standing height (m);
        ``contact_force`` ``[E, B_u, 3]`` views the contact sensor's totals; ``sync_reset``
        brings the solver and body poses in line after :meth:`reset` wrote joint state."""
        self.morphology = morphology
        self.num_worlds = origins.shape[0]
        self.device = origins.device
        self.origins = origins
        self._views = views
        self._contact_force = contact_force
        self._sync_reset = sync_reset
        self._group_index = group_index

        def t(a: np.ndarray | int) -> torch.Tensor:
            return torch.as_tensor(np.asarray(a), dtype=torch.long, device=self.device)

        m = morphology.num_modules
        self._root_coords = t(indices.root_coords)
        self._root_dofs = t(indices.root_dofs)
        self._coords = t(indices.joint_coords.reshape(-1))
        self._dofs = t(indices.joint_dofs.reshape(-1))
        self._arm_coords = t(indices.joint_coords[:, ARM].reshape(-1))
        self._wheel_dofs = t(indices.joint_dofs[:, WHEELS].reshape(-1))
        self._root_body = int(indices.root_body)
        self._base_bodies = t(indices.base_bodies)
        self._ee_bodies = t(indices.ee_bodies)
        self._bodies = t(indices.bodies)

        f32 = dict(dtype=torch.float32, device=self.device)
        self._default_root_pos = torch.as_tensor(morphology.default_root_pos + [0.0, 0.0, spawn_clearance], **f32)
        self._default_root_quat = torch.as_tensor(morphology.default_root_quat, **f32)
        self._default_joint_pos = torch.as_tensor(morphology.default_joint_pos, **f32)

        e = self.num_worlds
        self._joint_pos = torch.zeros(e, m, 9, **f32)
        self._joint_vel = torch.zeros(e, m, 9, **f32)
        self._joint_torque = torch.zeros(e, m, 9, **f32)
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
        self._down = torch.tensor([0.0, 0.0, -1.0], **f32).expand(e, 3)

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
            dst.copy_(torch.where(bad.view(-1, *([1] * (src.dim() - 1))), 0.0, src))

        put(self._joint_pos, v.joint_q[:, self._coords].view(e, m, 9))
        put(self._joint_vel, v.joint_qd[:, self._dofs].view(e, m, 9))
        put(self._joint_torque, v.actuator_force[:, self._dofs].view(e, m, 9))
        quat_m = root_quat[:, None, :].expand(e, m, 4)
        put(self._base_pos_b, quat_rotate_inverse(quat_m, v.body_q[:, self._base_bodies, :3] - root_pos[:, None]))
        put(self._ee_pos_b, quat_rotate_inverse(quat_m, v.body_q[:, self._ee_bodies, :3] - root_pos[:, None]))
        put(self._root_pos_w, root_pos - self.origins)
        poses = v.body_q[:, self._bodies]
        put(self._body_pose_w, torch.cat([poses[..., :3] - self.origins[:, None], poses[..., 3:]], dim=-1))
        put(self._root_quat_w, root_quat)
        put(self._root_lin_vel_w, root_vel[:, :3])
        put(self._root_ang_vel_w, root_vel[:, 3:])
        put(self._root_lin_vel_b, quat_rotate_inverse(root_quat, root_vel[:, :3]))
        put(self._root_ang_vel_b, quat_rotate_inverse(root_quat, root_vel[:, 3:]))
        put(self._gravity_b, quat_rotate_inverse(root_quat, self._down))
        put(self._undesired_force, torch.linalg.vector_norm(self._contact_force, dim=-1))

    joint_pos = property(lambda self: self._joint_pos, doc=RobotGroup.joint_pos.__doc__)
    joint_vel = property(lambda self: self._joint_vel, doc=RobotGroup.joint_vel.__doc__)
    joint_torque = property(
        lambda self: self._joint_torque,
        doc="MuJoCo's actuator force (``qfrc_actuator``: the drives' PD law after effort clipping) "
        "at each joint in the last physics substep (N·m), ``[E, M, 9]``.",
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
        expected = (self.num_worlds, self.morphology.num_modules, 9)
        if tuple(targets.shape) != expected:
            raise ValueError(
                f"targets for {self.morphology.name!r} have shape {tuple(targets.shape)}; expected {expected}"
            )
        targets = targets.to(device=self.device, dtype=torch.float32)
        self._views.target_q[:, self._arm_coords] = targets[..., ARM].reshape(self.num_worlds, -1)
        self._views.target_qd[:, self._wheel_dofs] = targets[..., WHEELS].reshape(self.num_worlds, -1)

    def push(self, env_ids: torch.Tensor, lin_vel_w: torch.Tensor) -> None:
        # MuJoCo-Warp takes the Newton state's joint velocities at every step, so writing the free
        # joint's linear velocity (its first three DoFs, world frame) is the whole push.
        rows = torch.as_tensor(env_ids, dtype=torch.long, device=self.device).reshape(-1, 1)
        self._views.joint_qd[rows, self._root_dofs[:3]] += lin_vel_w.to(device=self.device, dtype=torch.float32)

    def reset(
        self,
        env_ids: torch.Tensor,
        root_pos: torch.Tensor | None = None,
        root_quat: torch.Tensor | None = None,
        joint_pos: torch.Tensor | None = None,
        joint_vel: torch.Tensor | None = None,
        root_vel: torch.Tensor | None = None,
    ) -> None:
        env_ids = torch.as_tensor(env_ids, dtype=torch.long, device=self.device).reshape(-1)
        n, m = env_ids.shape[0], self.morphology.num_modules
        if n == 0:
            return
        if env_ids.min() < 0 or env_ids.max() >= self.num_worlds:
            raise ValueError(f"env_ids must lie in [0, {self.num_worlds}), got {env_ids.tolist()}")

        def given(x: torch.Tensor | None, default: torch.Tensor, shape: tuple[int, ...], name: str) -> torch.Tensor:
            if x is None:
                return default.expand(shape)
            x = torch.as_tensor(x, dtype=torch.float32, device=self.device)
            if tuple(x.shape) != shape:
                raise ValueError(
                    f"reset {name} for {self.morphology.name!r} has shape {tuple(x.shape)}; expected {shape}"
                )
            return x

        pos = given(root_pos, self._default_root_pos, (n, 3), "root_pos") + self.origins[env_ids]
        quat = given(root_quat, self._default_root_quat, (n, 4), "root_quat")
        norm = torch.linalg.vector_norm(quat, dim=-1, keepdim=True)
        if root_quat is not None and not bool((torch.isfinite(norm) & (norm > 1e-6)).all()):
            raise ValueError(
                f"reset root_quat for {self.morphology.name!r} holds a zero or non-finite quaternion; "
                "expected (x, y, z, w) of non-zero length"
            )
        quat = quat / norm
        q = given(joint_pos, self._default_joint_pos, (n, m, 9), "joint_pos").reshape(n, -1)
        qd = given(joint_vel, torch.zeros(m, 9, device=self.device), (n, m, 9), "joint_vel").reshape(n, -1)
        root_qd = given(root_vel, torch.zeros(6, device=self.device), (n, 6), "root_vel")

        v = self._views
        rows = env_ids[:, None]
        v.joint_q[rows, self._root_coords] = torch.cat([pos, quat], dim=1)
        v.joint_q[rows, self._coords] = q
        v.joint_qd[rows, self._root_dofs] = root_qd
        v.joint_qd[rows, self._dofs] = qd
        v.target_q[rows, self._coords] = q
        v.target_qd[rows, self._dofs] = 0.0
        v.actuator_force[rows, self._dofs] = 0.0

        self._sync_reset(env_ids, self._group_index)
        self._contact_force[env_ids] = 0.0
        self._nonfinite[env_ids] = False
        self.refresh(torch.zeros_like(self._nonfinite))
