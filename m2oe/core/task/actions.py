"""Policy actions → drive targets, kept inside the drives' limits.

The original code maps an arm action to the position target ``q0 + 0.1·a`` and a wheel action to
the velocity target ``10·a`` and leaves the limits to PhysX, which caps joint velocities.  MuJoCo
(Newton's training solver and the plugin) does not enforce velocity limits, so here the targets
themselves obey them: an arm target stays inside its joint range and moves at most
``velocity_limit · dt`` per control step, a wheel target stays within ``±velocity_limit``.  A
non-finite action entry is taken as zero first, so no backend ever sees NaN or inf.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from m2oe.backends.base import ARM, WHEELS
from m2oe.core.task.config import ActionsConfig

__all__ = ["ARM", "WHEELS", "DriveLimits", "drive_targets", "sanitize"]  # ARM, WHEELS: the contract's slices


@dataclass
class DriveLimits:
    """Per env and module, the limits of its drives (padding rows hold zeros)."""

    arm_lower: torch.Tensor  # [E, M, 7] rad
    arm_upper: torch.Tensor  # [E, M, 7] rad
    arm_velocity: torch.Tensor  # [E, M, 7] rad/s
    wheel_velocity: torch.Tensor  # [E, M, 2] rad/s


def sanitize(actions: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Actions with non-finite entries replaced by zero, and ``[E]`` counts of such entries."""
    finite = torch.isfinite(actions)
    return torch.where(finite, actions, torch.zeros_like(actions)), (~finite).flatten(1).sum(dim=1)


def drive_targets(
    action: torch.Tensor,
    default_joint_pos: torch.Tensor,
    previous_arm_target: torch.Tensor,
    limits: DriveLimits,
    cfg: ActionsConfig,
    dt: float,
) -> tuple[torch.Tensor, torch.Tensor]:
    """``[E, M, 9]`` targets for the finite, module-ordered ``action``: arm position targets (rad)
    around the standing pose, then wheel velocity targets (rad/s); and ``[E]`` counts of the
    targets the limits changed.  With ``cfg.limit_targets`` the arm targets move from
    ``previous_arm_target`` at most at the joints' velocity limits and stay in their ranges, and
    the wheel targets are clipped to the wheels' velocity limits."""
    asked = torch.cat(
        [default_joint_pos[..., ARM] + cfg.arm_scale * action[..., ARM], cfg.wheel_scale * action[..., WHEELS]], dim=-1
    )
    if not cfg.limit_targets:
        return asked, torch.zeros(asked.shape[0], dtype=torch.long, device=asked.device)
    step = limits.arm_velocity * dt
    arm = torch.minimum(torch.maximum(asked[..., ARM], previous_arm_target - step), previous_arm_target + step)
    arm = torch.minimum(torch.maximum(arm, limits.arm_lower), limits.arm_upper)
    wheels = torch.minimum(torch.maximum(asked[..., WHEELS], -limits.wheel_velocity), limits.wheel_velocity)
    targets = torch.cat([arm, wheels], dim=-1)
    return targets, (targets != asked).flatten(1).sum(dim=1)
