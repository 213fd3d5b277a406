"""Table I's observations as named terms: per module token ``3·J + 6`` values (33 for the HERO
``arm``'s nine joints) plus the module-type feature, and 12 general ones.

Each term is a function of a :class:`~m2oe.core.task.state.TaskState`, in Isaac Lab's style; the
lists :func:`module_terms` and :data:`GENERAL_TERMS` fix their order.  Frames:

* joint terms are in joint space, ``J`` slots per module (:mod:`m2oe.core.task.layout`): its
  type's joints in order (the ``arm``: 7 limb joints, left wheel, right wheel), zero on padding;
* module base and end-effector positions are in the root body's frame;
* base velocities and projected gravity are in the root body's frame;
* the command is ``(v_x, v_y)`` in the root frame and ``ω_z`` about z;
* the last action is the raw policy output the module received at the previous step;
* the module type is a one-hot over the run's module types (no values in a run of one type);
* the rolling direction, if the layout has it, is in the root frame at the standing pose.

Optional uniform noise (:class:`~m2oe.core.task.config.ObservationNoiseConfig`) is applied to the
actor's observation only; the privileged critic observation is exact.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import torch

from m2oe.backends.readings import wrap_to_pi
from m2oe.core.task.config import ObservationNoiseConfig
from m2oe.core.task.layout import TokenLayout, token_layout
from m2oe.core.task.state import TaskState
from m2oe.morph import Morphology


@dataclass(frozen=True)
class ObservationTerm:
    name: str
    fn: Callable[[TaskState], torch.Tensor]
    dim: int
    per_joint: bool = False  # one value per joint slot: padding slots are zeroed, noise included


def joint_pos(s: TaskState) -> torch.Tensor:
    """``[E, M, J]``: limb joints relative to the standing pose (rad); wheel angles wrapped to
    ``[-π, π)``, since a wheel's absolute turn count carries no information."""
    rel = s.robot.joint_pos - s.morph.default_joint_pos
    return torch.where(s.morph.wheel_joint, wrap_to_pi(rel), rel)


def joint_vel(s: TaskState) -> torch.Tensor:
    """``[E, M, J]`` joint velocities (rad/s)."""
    return s.robot.joint_vel


def module_base_pos(s: TaskState) -> torch.Tensor:
    """``[E, M, 3]`` each module's wheel-module body position in the root frame (m)."""
    return s.robot.module_base_pos_b


def ee_pos(s: TaskState) -> torch.Tensor:
    """``[E, M, 3]`` each module's limb-end position in the root frame (m)."""
    return s.robot.ee_pos_b


def last_action(s: TaskState) -> torch.Tensor:
    """``[E, M, J]`` the raw action each module received at the previous step."""
    return s.action


def rolling_direction(s: TaskState) -> torch.Tensor:
    """``[E, M, 2]`` the unit direction, in the root frame at the standing pose, in which a
    positive spin of the module's wheels rolls the robot; zero for a module without wheels.  The
    positions do not show it: a module turned by 180° at a hub port has the same base and limb-end
    positions as one that is not, and its wheels roll the other way."""
    direction = s.morph.wheel_direction.sum(dim=2)
    return direction / direction.norm(dim=-1, keepdim=True).clamp_min(1e-6)


def module_type(s: TaskState) -> torch.Tensor:
    """``[E, M, T]`` one-hot of each module's type among the run's."""
    return s.morph.module_type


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


def module_terms(layout: TokenLayout) -> tuple[ObservationTerm, ...]:
    """The terms of a module token, in order, for ``layout``."""
    return (
        ObservationTerm("joint_pos", joint_pos, layout.joints, per_joint=True),
        ObservationTerm("joint_vel", joint_vel, layout.joints, per_joint=True),
        ObservationTerm("module_base_pos", module_base_pos, 3),
        ObservationTerm("ee_pos", ee_pos, 3),
        ObservationTerm("last_action", last_action, layout.joints, per_joint=True),
        ObservationTerm("module_type", module_type, layout.type_dim),
    ) + ((ObservationTerm("rolling_direction", rolling_direction, 2),) if layout.rolling_direction else ())


GENERAL_TERMS: tuple[ObservationTerm, ...] = (
    ObservationTerm("base_lin_vel", base_lin_vel, 3),
    ObservationTerm("base_ang_vel", base_ang_vel, 3),
    ObservationTerm("velocity_command", velocity_command, 3),
    ObservationTerm("projected_gravity", projected_gravity, 3),
)
GENERAL_OBS_DIM = sum(t.dim for t in GENERAL_TERMS)
"""Values of the general observation (Table I: 12)."""
CRITIC_OBS_DIM = GENERAL_OBS_DIM + 1
"""The privileged critic observation: the exact general observation and the root height."""


def obs_dim(morphology: Morphology) -> int:
    """Length of the morphology's flat observation alone in a run (Eq. 1; Table I: 45/78/111 for
    1/2/3 ``arm`` modules).  The layout is the task's, not the robot's, so it is computed here
    rather than on :class:`~m2oe.morph.Morphology`."""
    return GENERAL_OBS_DIM + token_layout([morphology]).module_obs_dim * morphology.num_modules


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
        if term.per_joint:
            x = x * s.morph.joint_mask.to(x.dtype)
        parts.append(x)
    return torch.cat(parts, dim=-1)


def module_observation(
    s: TaskState,
    layout: TokenLayout,
    noise: ObservationNoiseConfig | None = None,
    generator: torch.Generator | None = None,
) -> torch.Tensor:
    """Module tokens ``[E, M, layout.module_obs_dim]`` in module order; padded modules are zero."""
    tokens = _assemble(module_terms(layout), s, noise, generator)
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
