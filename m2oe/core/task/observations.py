"""Table I's observations as named terms: 33 values per module and 12 general ones.

Each term is a function of a :class:`~m2oe.core.task.state.TaskState`, in Isaac Lab's style; the
lists :data:`MODULE_TERMS` and :data:`GENERAL_TERMS` fix their order.  Frames:

* joint terms are in joint space, the module's nine joints in the order of
  :data:`m2oe.morph.JOINT_NAMES` (7 arm joints, left wheel, right wheel);
* module base and end-effector positions are in the root body's frame;
* base velocities and projected gravity are in the root body's frame;
* the command is ``(v_x, v_y)`` in the root frame and ``ω_z`` about z;
* the last action is the raw policy output the module received at the previous step.

Optional uniform noise (:class:`~m2oe.core.task.config.ObservationNoiseConfig`) is applied to the
actor's observation only; the privileged critic observation is exact.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import torch

from m2oe.backends.base import ARM, WHEELS
from m2oe.backends.readings import wrap_to_pi
from m2oe.core.task.config import ObservationNoiseConfig
from m2oe.core.task.state import TaskState
from m2oe.morph import Morphology


@dataclass(frozen=True)
class ObservationTerm:
    name: str
    fn: Callable[[TaskState], torch.Tensor]
    dim: int


def joint_pos(s: TaskState) -> torch.Tensor:
    """``[E, M, 9]``: arm joints relative to the standing pose (rad); wheel angles wrapped to
    ``[-π, π)``, since a wheel's absolute turn count carries no information."""
    rel = s.robot.joint_pos - s.morph.default_joint_pos
    return torch.cat([rel[..., ARM], wrap_to_pi(rel[..., WHEELS])], dim=-1)


def joint_vel(s: TaskState) -> torch.Tensor:
    """``[E, M, 9]`` joint velocities (rad/s)."""
    return s.robot.joint_vel


def module_base_pos(s: TaskState) -> torch.Tensor:
    """``[E, M, 3]`` each module's wheel-module body position in the root frame (m)."""
    return s.robot.module_base_pos_b


def ee_pos(s: TaskState) -> torch.Tensor:
    """``[E, M, 3]`` each module's limb-end position in the root frame (m)."""
    return s.robot.ee_pos_b


def last_action(s: TaskState) -> torch.Tensor:
    """``[E, M, 9]`` the raw action each module received at the previous step."""
    return s.action


def base_lin_vel(s: TaskState) -> torch.Tensor:
    """``[E, 3]`` root linear velocity in the root frame (m/s)."""
    return s.robot.root_lin_vel_b


def base_ang_vel(s: TaskState) -> torch.Tensor:
    """``[E, 3]`` root angular velocity in the root frame (rad/s)."""
    return s.robot.root_ang_vel_b


def velocity_command(s: TaskState) -> torch.Tensor:
    """``[E, 3]`` the command ``(v_x, v_y, ω_z)``."""
    return s.command


def projected_gravity(s: TaskState) -> torch.Tensor:
    """``[E, 3]`` unit gravity direction in the root frame."""
    return s.robot.projected_gravity_b


MODULE_TERMS: tuple[ObservationTerm, ...] = (
    ObservationTerm("joint_pos", joint_pos, 9),
    ObservationTerm("joint_vel", joint_vel, 9),
    ObservationTerm("module_base_pos", module_base_pos, 3),
    ObservationTerm("ee_pos", ee_pos, 3),
    ObservationTerm("last_action", last_action, 9),
)
GENERAL_TERMS: tuple[ObservationTerm, ...] = (
    ObservationTerm("base_lin_vel", base_lin_vel, 3),
    ObservationTerm("base_ang_vel", base_ang_vel, 3),
    ObservationTerm("velocity_command", velocity_command, 3),
    ObservationTerm("projected_gravity", projected_gravity, 3),
)
MODULE_OBS_DIM = sum(t.dim for t in MODULE_TERMS)
"""Values per module token (Table I: 33), the width every policy's module input has."""
GENERAL_OBS_DIM = sum(t.dim for t in GENERAL_TERMS)
"""Values of the general observation (Table I: 12)."""
CRITIC_OBS_DIM = GENERAL_OBS_DIM + 1
"""The privileged critic observation: the exact general observation and the root height."""


def obs_dim(morphology: Morphology) -> int:
    """Length of the morphology's flat observation (Eq. 1; Table I: 45/78/111 for 1/2/3 modules).
    The layout is the task's, not the robot's, so it is computed here rather than on
    :class:`~m2oe.morph.Morphology`."""
    return GENERAL_OBS_DIM + MODULE_OBS_DIM * morphology.num_modules


def _assemble(
    terms: tuple[ObservationTerm, ...],
    s: TaskState,
    noise: ObservationNoiseConfig | None,
    generator: torch.Generator | None,
) -> torch.Tensor:
    parts = []
    for term in terms:
        x = term.fn(s)
        scale = 0.0 if noise is None else getattr(noise, term.name, 0.0)
        if scale > 0.0:
            x = x + scale * (2.0 * torch.rand(x.shape, generator=generator, device=x.device, dtype=x.dtype) - 1.0)
        parts.append(x)
    return torch.cat(parts, dim=-1)


def module_observation(
    s: TaskState, noise: ObservationNoiseConfig | None = None, generator: torch.Generator | None = None
) -> torch.Tensor:
    """Module tokens ``[E, M, 33]`` in module order; padded modules are zero."""
    tokens = _assemble(MODULE_TERMS, s, noise, generator)
    return tokens * s.morph.mask.unsqueeze(-1).to(tokens.dtype)


def general_observation(
    s: TaskState, noise: ObservationNoiseConfig | None = None, generator: torch.Generator | None = None
) -> torch.Tensor:
    """General observation ``[E, 12]``."""
    return _assemble(GENERAL_TERMS, s, noise, generator)


def critic_observation(s: TaskState) -> torch.Tensor:
    """Privileged critic observation ``[E, 13]``: the exact general observation and the root's
    height above its standing height (relative to the env origin, so on wave terrain it includes
    the ground's own height there)."""
    height = s.robot.root_pos_w[:, 2] - s.morph.default_root_height
    return torch.cat([general_observation(s), height.unsqueeze(-1)], dim=-1)
