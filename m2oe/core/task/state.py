"""The state the task's terms read: every env of every morphology in one padded batch.

The env gathers each :class:`~m2oe.backends.base.RobotGroup` into these ``[E_total, M_max, …]``
tensors once per control step; observation, reward and termination terms are then plain functions
of a :class:`TaskState`, with no knowledge of groups, so each one is testable on synthetic tensors.
Modules are in each morphology's own order here (the env permutes tokens only at the end), and
padded modules hold zeros.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import torch

if TYPE_CHECKING:
    from m2oe.backends.base import RobotGroup


@dataclass
class RobotState:
    """One control step's measurements; frames as in :mod:`m2oe.backends.base`."""

    joint_pos: torch.Tensor  # [E, M, J] rad, zero on padding
    joint_vel: torch.Tensor  # [E, M, J] rad/s
    joint_torque: torch.Tensor  # [E, M, J] N·m
    module_base_pos_b: torch.Tensor  # [E, M, 3] m, root frame
    ee_pos_b: torch.Tensor  # [E, M, 3] m, root frame
    root_pos_w: torch.Tensor  # [E, 3] m, world frame relative to the env origin
    root_quat_w: torch.Tensor  # [E, 4] xyzw
    root_lin_vel_b: torch.Tensor  # [E, 3] m/s, root frame
    root_ang_vel_b: torch.Tensor  # [E, 3] rad/s, root frame
    projected_gravity_b: torch.Tensor  # [E, 3] unit vector, root frame
    undesired_contact_force: torch.Tensor  # [E, B_max] N, padded with zeros
    nonfinite: torch.Tensor  # [E] bool: the row was non-finite and has been zeroed


@dataclass
class MorphologyBatch:
    """What each env's morphology is, per row; constant over training."""

    mask: torch.Tensor  # [E, M] bool, True for real modules
    limb_joint: torch.Tensor  # [E, M, J] bool: a real limb joint (position target around the standing pose)
    wheel_joint: torch.Tensor  # [E, M, J] bool: a real wheel joint (velocity target)
    module_type: torch.Tensor  # [E, M, T] one-hot over the run's module types (T = 0 for one type)
    default_joint_pos: torch.Tensor  # [E, M, J] rad, the standing pose
    default_root_height: torch.Tensor  # [E] m, standing height of the root above the ground
    wheel_radius: torch.Tensor  # [E, M] m (zero for padding)
    entry_joint: torch.Tensor  # [E, M, J] bool: the limb joint nearest the robot's root, per module
    base_contact: torch.Tensor  # [E, B_max] bool: which undesired-contact bodies are base bodies
    wheel_direction: torch.Tensor  # [E, M, J, 2]: where a wheel slot's positive spin rolls the robot, root frame

    @property
    def joint_mask(self) -> torch.Tensor:
        """``[E, M, J]`` bool: real joints (padding and padded modules are False)."""
        return self.limb_joint | self.wheel_joint

    @property
    def num_modules(self) -> torch.Tensor:
        """``[E]`` number of real modules."""
        return self.mask.sum(dim=1)


@dataclass
class TaskState:
    """Everything a term may read at one control step.

    ``groups`` are the scene's robot groups with their rows of this batch, for a term that needs a
    reading the batch does not gather (``body_pose_w``, ``root_lin_vel_w``, a plugin backend's own):
    :meth:`reading` concatenates one of equal shape in every group; otherwise iterate the groups.
    """

    robot: RobotState
    morph: MorphologyBatch
    command: torch.Tensor  # [E, 3]: v_x, v_y (root frame, m/s), ω_z (rad/s)
    action: torch.Tensor  # [E, M, J] the raw policy action just applied, module order, zero on padding
    last_action: torch.Tensor  # [E, M, J] the action of the step before (zero after a reset)
    last_joint_vel: torch.Tensor  # [E, M, J] joint velocities one control step ago
    dt: float  # control step, s
    groups: tuple[tuple[RobotGroup, slice], ...] = ()

    def reading(self, name: str) -> torch.Tensor:
        """The groups' reading ``name`` as one ``[E, …]`` tensor, rows in batch order (the groups hold
        consecutive rows); a group without it is an ``AttributeError`` naming it."""
        return torch.cat([getattr(group, name) for group, _ in self.groups])
